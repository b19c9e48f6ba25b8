"""Grid maps and the Table-3 kernel shared by the toy-text environments.

Paper, Appendix D.1, Table 3.  From a pair ``(s, a)`` let ``i`` be the
*intended* next state and ``o`` the *opposite* one (the state reached by the
reverse move from ``s``).  With ``|S|`` states and concentration ``r``::

    w_heavy = r + 2 (1 - r) / |S|
    P[s, a, i] = w     * w_heavy
    P[s, a, o] = (1-w) * w_heavy
    P[s, a, j] = (1 - r) / |S|         every other j

with ``w = 1 - alpha`` in the source and ``w = alpha`` in the target, and
each row normalised.  When ``i == o`` (both moves blocked by walls, or an
action with no movement) the two weights are added.  For ``i != o`` the row
already sums to 1; only merged rows change under the normalisation.

Maps follow gymnasium's ``desc`` convention: a list of equal-length strings,
one per row, one character per cell.  Moves are clipped at the border (a
move into the border leaves the agent where it is).  Error messages count map
rows and columns from 1, as a reader of the map does.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from ibe_core.mdp import Layout, ShiftProblem, TabularMDP

MAX_SIDE = 30
MAX_GRID_STATES = 900

MOVE_NAMES = ("left", "down", "right", "up")
MOVE_ARROWS = np.array([(0, -1), (1, 0), (0, 1), (-1, 0)], dtype=np.int64)
MOVE_ARROWS.setflags(write=False)
# OPPOSITE_MOVE[a] is the move in the reverse direction of move a.
OPPOSITE_MOVE = np.array([2, 3, 0, 1], dtype=np.int64)
OPPOSITE_MOVE.setflags(write=False)


def parse_desc(
    desc,
    alphabet: Mapping[str, str],
    exactly_one: str = "",
    at_least_one: str = "",
) -> tuple[str, ...]:
    """Validate a gymnasium-style map.

    Parameters
    ----------
    desc : list or tuple of str
        One string per map row, all of the same length.
    alphabet : mapping char -> meaning
        The allowed characters and what they stand for (used in messages).
    exactly_one, at_least_one : str
        Characters that must occur exactly once / at least once.

    Returns
    -------
    tuple of str
        The validated rows.
    """
    rows = _check_rows(desc)
    _check_characters(rows, alphabet)
    positions = {ch: [(i, j) for i, row in enumerate(rows) for j, c in enumerate(row) if c == ch]
                 for ch in alphabet}
    for ch in exactly_one:
        found = positions[ch]
        if len(found) != 1:
            where = "" if not found else " at " + ", ".join(f"({_cell(i, j)})" for i, j in found)
            raise ValueError(
                f"desc has {len(found)} {alphabet[ch]} cells {ch!r}{where}; exactly one is required"
            )
    for ch in at_least_one:
        if not positions[ch]:
            raise ValueError(f"desc has no {alphabet[ch]} cell {ch!r}; at least one is required")
    return rows


def _check_rows(desc) -> tuple[str, ...]:
    if isinstance(desc, str) or not isinstance(desc, Sequence):
        raise ValueError(
            "desc must be a list of strings, one per map row (e.g. ['SFFF', 'FHFH', 'FFFH', 'HFFG']), "
            f"got {type(desc).__name__}"
        )
    if len(desc) == 0:
        raise ValueError("desc is empty; a map needs at least one row")
    for i, row in enumerate(desc):
        if not isinstance(row, str):
            raise ValueError(f"desc row {i + 1} is a {type(row).__name__}; every row must be a string")
    width = len(desc[0])
    if width == 0:
        raise ValueError("desc row 1 is empty; every row needs at least one cell")
    for i, row in enumerate(desc):
        if len(row) != width:
            raise ValueError(
                f"map row {i + 1} has {len(row)} characters, row 1 has {width}; all rows must have the same length"
            )
    if len(desc) > MAX_SIDE or width > MAX_SIDE:
        raise ValueError(
            f"desc is {len(desc)}x{width}; maps may have at most {MAX_SIDE} rows and {MAX_SIDE} columns"
        )
    return tuple(desc)


def _check_characters(rows: tuple[str, ...], alphabet: Mapping[str, str]) -> None:
    for i, row in enumerate(rows):
        for j, ch in enumerate(row):
            if ch not in alphabet:
                allowed = ", ".join(f"{c} ({m})" for c, m in alphabet.items())
                raise ValueError(f"unknown character {ch!r} at {_cell(i, j)}; allowed: {allowed}")


def _cell(i: int, j: int) -> str:
    """A map cell as the user counts it: rows and columns from 1."""
    return f"row {i + 1}, column {j + 1}"


def char_grid(rows: tuple[str, ...]) -> np.ndarray:
    """The map as an ``(n_rows, n_cols)`` array of one-character strings."""
    return np.array([list(row) for row in rows], dtype=object)


def state_cells(chars: np.ndarray, non_states: str = "") -> tuple[np.ndarray, np.ndarray]:
    """Number the cells that are states in row-major order.

    Parameters
    ----------
    chars : ndarray of shape (n_rows, n_cols), str
    non_states : str
        Characters whose cells are not states (cliff, wall).

    Returns
    -------
    cells : ndarray of shape (S, 2), int
        ``(row, col)`` of each state.
    state_of : ndarray of shape (n_rows, n_cols), int
        The state in each cell, ``-1`` where the cell is not a state.
    """
    is_state = ~np.isin(chars, list(non_states)) if non_states else np.ones(chars.shape, dtype=bool)
    cells = np.argwhere(is_state)
    state_of = np.full(chars.shape, -1, dtype=np.int64)
    state_of[is_state] = np.arange(cells.shape[0])
    return cells, state_of


def move_targets(cells: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """The cell each move aims at, clipped at the border.

    Parameters
    ----------
    cells : ndarray of shape (S, 2), int
    shape : (n_rows, n_cols)

    Returns
    -------
    ndarray of shape (S, 4, 2), int
        ``targets[s, m]`` is the ``(row, col)`` the move ``MOVE_NAMES[m]``
        aims at from ``cells[s]``; a move off the map stays in place.
    """
    raw = cells[:, None, :] + MOVE_ARROWS[None, :, :]
    upper = np.array(shape, dtype=np.int64) - 1
    return np.clip(raw, 0, upper)


def check_state_count(n_states: int, what: str) -> None:
    """Keep the dense (S, A, S) kernels of custom maps small enough to plan on."""
    if n_states > MAX_GRID_STATES:
        raise ValueError(
            f"the {what} has {n_states} states; at most {MAX_GRID_STATES} are supported (use a smaller map)"
        )


def table3_kernel(intended: np.ndarray, opposite: np.ndarray, r: float, w_intended: float) -> np.ndarray:
    """Table-3 kernel from intended/opposite next states.

    Parameters
    ----------
    intended, opposite : ndarray of shape (S, A), int
        Next states in ``[0, S)``.
    r : float in [0, 1]
        Concentration (``r_s`` or ``r_t``).
    w_intended : float in [0, 1]
        Share of the heavy weight on the intended state (``1 - alpha`` in the
        source, ``alpha`` in the target).

    Returns
    -------
    ndarray of shape (S, A, S)
        Row-stochastic kernel.
    """
    S, A = intended.shape
    other = (1.0 - r) / S
    heavy = r + 2.0 * other
    P = np.full((S, A, S), other)
    s_idx, a_idx = np.indices((S, A))
    P[s_idx, a_idx, intended] = 0.0
    P[s_idx, a_idx, opposite] = 0.0
    # Each fancy-index += touches one entry per row, so where intended ==
    # opposite the two weights accumulate, as Table 3 with walls requires.
    P[s_idx, a_idx, intended] += w_intended * heavy
    P[s_idx, a_idx, opposite] += (1.0 - w_intended) * heavy
    return P / P.sum(axis=2, keepdims=True)


def scaled_coordinates(cells: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Row and column scaled to [0, 1] (a single row/column maps to 0).

    Returns
    -------
    ndarray of shape (S, 2)
    """
    span = np.maximum(np.array(shape, dtype=np.float64) - 1.0, 1.0)
    return cells.astype(np.float64) / span


def toy_text_problem(
    *,
    env: str,
    title: str,
    intended: np.ndarray,
    opposite: np.ndarray,
    R: np.ndarray,
    shift: tuple[float, float, float, float],
    features: np.ndarray,
    feature_names: tuple[str, ...],
    layout: Layout,
    params: Mapping[str, object],
) -> ShiftProblem:
    """Assemble source and target MDPs from the Table-3 kernel.

    Parameters
    ----------
    intended, opposite : ndarray of shape (S, A), int
    R : ndarray of shape (S, A)
    shift : (r_s, r_t, alpha, gamma)
    features : ndarray of shape (S, M)
    """
    r_s, r_t, alpha, gamma = shift
    Ps = table3_kernel(intended, opposite, r_s, 1.0 - alpha)
    Pt = table3_kernel(intended, opposite, r_t, alpha)
    return ShiftProblem(
        source=TabularMDP(Ps, R, gamma, f"{title} source"),
        target=TabularMDP(Pt, R, gamma, f"{title} target"),
        features=features,
        layout=layout,
        name=env,
        feature_names=feature_names,
        params=dict(params),
    )


def grid_layout(
    chars: np.ndarray,
    cells: np.ndarray,
    action_names: tuple[str, ...] = MOVE_NAMES,
) -> Layout:
    """Layout drawing the map; non-move actions get a ``(0, 0)`` arrow."""
    n_extra = len(action_names) - len(MOVE_NAMES)
    arrows = np.vstack([MOVE_ARROWS, np.zeros((n_extra, 2), dtype=np.int64)])
    return Layout(
        shape=chars.shape,
        cells=cells,
        labels=chars,
        action_names=action_names,
        action_arrows=arrows,
        axis_names=("row", "column"),
    )


def walking_problem(
    *,
    env: str,
    title: str,
    desc,
    alphabet: Mapping[str, str],
    cell_rewards: Mapping[str, float],
    shift: tuple[float, float, float, float],
    params: Mapping[str, object],
    non_states: str = "",
) -> ShiftProblem:
    """A single-layer walking grid (Frozen Lake, Cliff Walking) with 4 moves.

    Parameters
    ----------
    desc : list of str
        The map; exactly one ``S``, at least one ``G``.
    alphabet : mapping of character -> meaning
    cell_rewards : mapping of character -> reward
        ``R[s, a]`` is the reward of the cell the move intends to enter.
    shift : (r_s, r_t, alpha, gamma), already validated
    params : mapping
        The environment's other keywords, recorded with the map.
    non_states : str
        Characters of cells that hold no state; a move into one sends the
        agent back to the start (Cliff Walking's cliff).

    Returns
    -------
    ShiftProblem
        One state per state cell, 4 actions; features ``(S, 2)``: row and
        column scaled to [0, 1].
    """
    rows = parse_desc(desc, alphabet, exactly_one="S", at_least_one="G")
    chars = char_grid(rows)
    cells, state_of = state_cells(chars, non_states=non_states)
    check_state_count(cells.shape[0], f"{title.lower()} map")
    start = int(state_of[chars == "S"][0])

    targets = move_targets(cells, chars.shape)                            # (S, 4, 2)
    target_state = state_of[targets[..., 0], targets[..., 1]]
    intended = np.where(target_state < 0, start, target_state)
    cell_reward = np.vectorize(cell_rewards.__getitem__, otypes=[np.float64])(chars)
    r_s, r_t, alpha, gamma = shift
    return toy_text_problem(
        env=env,
        title=f"{title} {chars.shape[0]}x{chars.shape[1]}",
        intended=intended,
        opposite=intended[:, OPPOSITE_MOVE],
        R=cell_reward[targets[..., 0], targets[..., 1]],
        shift=shift,
        features=scaled_coordinates(cells, chars.shape),
        feature_names=("row", "column"),
        layout=grid_layout(chars, cells),
        params={"r_s": r_s, "r_t": r_t, "alpha": alpha, "gamma": gamma, "desc": rows, **params},
    )
