"""Gymnasium's discrete worlds as shift problems: two configurations of one environment.

``from_gymnasium("FrozenLake-v1", {"is_slippery": False}, {"is_slippery": True})``
builds gymnasium's environment twice with ``gymnasium.make(env_id, **kwargs)``
and reads the model it exposes as ``env.unwrapped.P``
(``P[s][a] = [(prob, next_state, reward, terminated), ...]``): FrozenLake
(``is_slippery``, ``success_rate``, ``desc`` -- e.g. from gymnasium's
``generate_random_map`` --, ``reward_schedule``), CliffWalking
(``is_slippery``), Taxi (``is_rainy``, ``fickle_passenger``).

Conventions
-----------
- **Kernel.** ``P[s, a, s']`` is the sum of the probabilities gymnasium lists
  for ``s'`` (an outcome may be listed more than once).
- **Rewards.** Gymnasium attaches a reward to each *transition*; IBE Lab's
  rewards ``R[s, a]`` are shared by source and target, so we take the
  expected reward under the **source** configuration,
  ``R[s, a] = sum_k prob_k reward_k`` over the source's list.  (Where the two
  configurations reward transitions alike, as in FrozenLake and CliffWalking,
  the target's own expectation differs only through its kernel.)
- **Episode ends.** A next state reached by a transition that gymnasium flags
  ``terminated`` is made **absorbing** (self-loop, reward 0) when
  ``absorb_terminal=True`` (the default), so that the discounted tabular MDP
  stops where gymnasium's episode does -- FrozenLake's holes and goal are
  absorbing in gymnasium's own model already; CliffWalking's goal and Taxi's
  delivered states are not.  With ``absorb_terminal=False`` the kernel is
  gymnasium's ``P`` exactly.
- **Features.** Taxi: its ``decode(s)`` (taxi row, column, passenger
  location, destination), each scaled to [0, 1]; grid worlds: row and column;
  anything else: the state index scaled to [0, 1].
- **Layout.** Grid worlds are drawn on their map (FrozenLake's letters;
  CliffWalking's start ``S``, goal ``G`` and cliff drawn as holes ``H``);
  Taxi on its 5x5 grid, the passenger/destination combinations sharing a cell.
"""
from __future__ import annotations

import copy
from collections.abc import Mapping

import numpy as np

from ibe_core.checks import MAX_ACTIONS, MAX_STATES, check_gamma
from ibe_core.mdp import Layout, ShiftProblem, TabularMDP

GRID_ARROWS = np.array([[0, -1], [1, 0], [0, 1], [-1, 0]], dtype=float)  # FrozenLake/CliffWalking: L D R U


def _make_unwrapped(env_id: str, kwargs: Mapping[str, object] | None, which: str):
    """``gymnasium.make(env_id, **kwargs).unwrapped``, every failure as a ValueError."""
    import gymnasium

    if not isinstance(env_id, str) or not env_id:
        raise ValueError(f"env_id must be a gymnasium id such as 'FrozenLake-v1', got {env_id!r}")
    if kwargs is not None and not isinstance(kwargs, Mapping):
        raise ValueError(f"{which}_kwargs must be a mapping of keyword arguments, got {type(kwargs).__name__}")
    try:
        gymnasium.spec(env_id)
    except gymnasium.error.Error as exc:
        raise ValueError(f"unknown gymnasium environment {env_id!r} ({exc})") from None
    try:
        env = gymnasium.make(env_id, disable_env_checker=True, **dict(kwargs or {}))
    except (TypeError, ValueError, KeyError, gymnasium.error.Error) as exc:
        raise ValueError(f"gymnasium.make({env_id!r}, **{which}_kwargs) failed: {exc}") from None
    model = getattr(env.unwrapped, "P", None)
    if not isinstance(model, Mapping):
        raise ValueError(
            f"{env_id} does not expose its model as env.unwrapped.P; only tabular environments "
            "such as FrozenLake-v1, CliffWalking-v1 and Taxi-v4 can be imported"
        )
    return env.unwrapped


def _sizes(model: Mapping, env_id: str) -> tuple[int, int]:
    S = len(model)
    A = len(model[0]) if S else 0
    if S == 0 or A == 0:
        raise ValueError(f"{env_id}: env.unwrapped.P is empty")
    if S > MAX_STATES or A > MAX_ACTIONS:
        raise ValueError(f"{env_id} has {S} states and {A} actions; at most {MAX_STATES} and {MAX_ACTIONS} "
                         "are supported")
    return S, A


def tables(model: Mapping, S: int, A: int, env_id: str = "env") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Gymnasium's ``P`` dict as arrays.

    Returns
    -------
    P : ndarray of shape (S, A, S)
    R : ndarray of shape (S, A)
        Expected reward of each pair.
    terminal : ndarray of shape (S,), bool
        States that some transition flagged ``terminated`` reaches.
    """
    P = np.zeros((S, A, S))
    R = np.zeros((S, A))
    terminal = np.zeros(S, dtype=bool)
    if sorted(model) != list(range(S)):
        raise ValueError(f"{env_id}: the states of env.unwrapped.P must be 0..{S - 1}")
    for s in range(S):
        if sorted(model[s]) != list(range(A)):
            raise ValueError(f"{env_id}: state {s} must list actions 0..{A - 1} in env.unwrapped.P")
        for a in range(A):
            for prob, nxt, reward, done in model[s][a]:
                nxt = int(nxt)
                if not 0 <= nxt < S:
                    raise ValueError(f"{env_id}: P[{s}][{a}] leads to state {nxt}, outside 0..{S - 1}")
                P[s, a, nxt] += prob
                R[s, a] += prob * reward
                terminal[nxt] |= bool(done)
    return P, R, terminal


def _features(unwrapped, S: int) -> tuple[np.ndarray, tuple[str, ...]]:
    if hasattr(unwrapped, "decode"):
        decoded = np.array([list(unwrapped.decode(s)) for s in range(S)], dtype=float)
        span = np.maximum(decoded.max(axis=0) - decoded.min(axis=0), 1.0)
        names = ("taxi row", "taxi column", "passenger", "destination")[: decoded.shape[1]]
        return (decoded - decoded.min(axis=0)) / span, names
    shape = _grid_shape(unwrapped)
    if shape is not None:
        rows, cols = np.unravel_index(np.arange(S), shape)
        return np.column_stack([rows / max(shape[0] - 1, 1), cols / max(shape[1] - 1, 1)]), ("row", "column")
    return (np.arange(S, dtype=float) / max(S - 1, 1))[:, None], ("state index",)


def _grid_shape(unwrapped) -> tuple[int, int] | None:
    if hasattr(unwrapped, "nrow") and hasattr(unwrapped, "ncol"):
        return int(unwrapped.nrow), int(unwrapped.ncol)
    shape = getattr(unwrapped, "shape", None)
    if isinstance(shape, tuple) and len(shape) == 2:
        return int(shape[0]), int(shape[1])
    return None


def _layout(unwrapped, S: int, A: int) -> Layout | None:
    shape = _grid_shape(unwrapped)
    if shape is not None and shape[0] * shape[1] == S and A == 4:
        labels = np.full(shape, "F", dtype=object)
        desc = getattr(unwrapped, "desc", None)
        if desc is not None:
            labels = np.vectorize(lambda b: b.decode() if isinstance(b, bytes) else str(b), otypes=[object])(desc)
        else:
            cliff = getattr(unwrapped, "_cliff", None)
            if cliff is not None:
                labels[np.asarray(cliff, dtype=bool)] = "H"
            labels[np.unravel_index(int(getattr(unwrapped, "start_state_index", 0)), shape)] = "S"
            labels[shape[0] - 1, shape[1] - 1] = "G"
        cells = np.column_stack(np.unravel_index(np.arange(S), shape))
        return Layout(shape, cells, labels, ("left", "down", "right", "up"), GRID_ARROWS, ("row", "column"))
    if hasattr(unwrapped, "decode") and A == 6:
        cells = np.array([list(unwrapped.decode(s))[:2] for s in range(S)])
        shape = (int(cells[:, 0].max()) + 1, int(cells[:, 1].max()) + 1)
        arrows = np.array([[1, 0], [-1, 0], [0, 1], [0, -1], [0, 0], [0, 0]], dtype=float)
        return Layout(shape, cells, np.full(shape, "", dtype=object),
                      ("south", "north", "east", "west", "pick-up", "drop-off"), arrows, ("taxi row", "taxi column"))
    return None


def from_gymnasium(env_id: str, source_kwargs: Mapping[str, object] | None = None,
                   target_kwargs: Mapping[str, object] | None = None, *, gamma: float = 0.9,
                   absorb_terminal: bool = True) -> ShiftProblem:
    """Source and target: two configurations of one gymnasium tabular environment.

    Parameters
    ----------
    env_id : str
        A gymnasium id whose environment exposes ``unwrapped.P`` (``FrozenLake-v1``,
        ``CliffWalking-v1``, ``Taxi-v4``, ...).
    source_kwargs, target_kwargs : mapping, optional
        Keyword arguments of ``gymnasium.make`` for each configuration.
    gamma : float in [0, 1)
    absorb_terminal : bool
        Make the states that gymnasium's terminating transitions reach absorbing (reward 0).

    Returns
    -------
    ShiftProblem
        ``name`` is ``"gymnasium:<env_id>"``; ``params`` holds the arguments, so
        ``from_gymnasium(**prob.params)`` rebuilds it.

    Raises
    ------
    ValueError
        Unknown id, keyword arguments gymnasium refuses, no ``unwrapped.P``, or
        source and target with different state or action spaces.
    """
    gamma = check_gamma(gamma)
    src = _make_unwrapped(env_id, source_kwargs, "source")
    tgt = _make_unwrapped(env_id, target_kwargs, "target")
    S, A = _sizes(src.P, env_id)
    St, At = _sizes(tgt.P, env_id)
    if (S, A) != (St, At):
        raise ValueError(f"{env_id}: the source has {S} states and {A} actions but the target {St} and {At}; "
                         "both configurations must have the same state and action spaces (e.g. maps of one size)")
    Ps, R, term_s = tables(src.P, S, A, env_id)
    Pt, _, term_t = tables(tgt.P, S, A, env_id)
    if absorb_terminal:
        ends = np.flatnonzero(term_s | term_t)
        for P in (Ps, Pt):
            P[ends] = 0.0
            P[ends, :, ends] = 1.0     # P[s, a, s] = 1 for every end state s and action a
        R[ends] = 0.0
    features, names = _features(src, S)
    params = {"env_id": env_id, "source_kwargs": copy.deepcopy(dict(source_kwargs or {})),
              "target_kwargs": copy.deepcopy(dict(target_kwargs or {})), "gamma": gamma,
              "absorb_terminal": bool(absorb_terminal)}
    return ShiftProblem(
        source=TabularMDP(Ps, R, gamma, f"{env_id} {dict(source_kwargs or {})}"),
        target=TabularMDP(Pt, R, gamma, f"{env_id} {dict(target_kwargs or {})}"),
        features=features,
        layout=_layout(src, S, A),
        name=f"gymnasium:{env_id}",
        feature_names=names,
        params=params,
    )
