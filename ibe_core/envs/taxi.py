"""Taxi with the Table-3 shift (paper, Appendix D.1).

A 6x6 grid with a fixed pick-up and a fixed drop-off location; the passenger
is waiting at the pick-up, in the taxi, or delivered at the drop-off, so
there are 36 x 3 = 108 states.  State ``s = status * n_cells + cell`` with
``status`` 0 waiting, 1 in taxi, 2 delivered and ``cell`` the row-major
index of the taxi's cell.  Six actions: ``left, down, right, up, pick-up,
drop-off``.  Rewards: every move ``-1``; pick-up at the pick-up cell with the
passenger waiting ``+20``; drop-off at the drop-off cell with the passenger
in the taxi ``+50``; any other pick-up or drop-off ``-10``.  Defaults
``r_s = 0.4``, ``r_t = 0.8``, ``alpha = 0.2``.

Modelling choices (the paper is silent)
---------------------------------------
- Default map (the paper's Figure 5b is not reproduced in the text): an
  open 6x6 grid, pick-up ``P`` in the top-left corner, drop-off ``D`` in the
  bottom-right corner, no internal walls::

      P F F F F F
      F F F F F F
      F F F F F F
      F F F F F F
      F F F F F F
      F F F F F D

- Moves keep the passenger status; the opposite state is the reverse move
  (walls and the border leave the taxi in place).
- Pick-up and drop-off have no direction: their *opposite* state is staying
  put (``s`` itself).  A successful pick-up intends ``(cell, in taxi)``, a
  successful drop-off ``(cell, delivered)``; a wrong one intends ``s``, so
  intended and opposite coincide and their weights are added.
- ``R[s, a]`` is the reward of the event the action intends, independent of
  the kernel (a move costs ``-1`` even when a wall blocks it).
- Delivered states are ordinary, non-absorbing states with the Table-3
  kernel; from them every pick-up or drop-off is wrong.
- Discount ``gamma = 0.9`` (the paper gives none).
- Custom maps (``desc``): ``F`` free cell, ``W`` wall (a blocked cell, not a
  state; moving into it leaves the taxi in place), ``P`` pick-up (exactly
  one), ``D`` drop-off (exactly one).  There is no start cell: the
  state-average performance metric needs none.  At most 30x30 and 900 states
  (300 free cells).
"""
from __future__ import annotations

from types import MappingProxyType

import numpy as np

from ibe_core.envs import grid
from ibe_core.envs.params import check_shift
from ibe_core.mdp import ShiftProblem

NAME = "taxi"
TITLE = "Taxi"
DEFAULT_DESC = ("PFFFFF", "FFFFFF", "FFFFFF", "FFFFFF", "FFFFFF", "FFFFFD")
ALPHABET = MappingProxyType({"F": "free", "W": "wall", "P": "pick-up", "D": "drop-off"})
ACTION_NAMES = grid.MOVE_NAMES + ("pick-up", "drop-off")
PICK_UP, DROP_OFF = 4, 5
WAITING, IN_TAXI, DELIVERED = 0, 1, 2
N_STATUS = 3
MOVE_REWARD = -1.0
WRONG_REWARD = -10.0
PICK_UP_REWARD = 20.0
DROP_OFF_REWARD = 50.0


def make(
    r_s: float = 0.4,
    r_t: float = 0.8,
    alpha: float = 0.2,
    gamma: float = 0.9,
    desc=DEFAULT_DESC,
) -> ShiftProblem:
    """Build the Taxi shift problem.

    Parameters
    ----------
    r_s, r_t : float in [0, 1]
        Concentration of the source / target kernel (Table 3).
    alpha : float in [0, 1]
        The source puts ``1 - alpha`` of the heavy weight on the intended
        state, the target ``alpha``.
    gamma : float in [0, 1)
    desc : list of str
        The map (see the module docstring).

    Returns
    -------
    ShiftProblem
        ``S = 3 * n_free_cells`` states (108 by default), 6 actions;
        features ``(S, 3)``: row and column scaled to [0, 1] and passenger
        status / 2.
    """
    shift = check_shift(r_s, r_t, alpha, gamma)
    rows = grid.parse_desc(desc, ALPHABET, exactly_one="PD")
    chars = grid.char_grid(rows)
    cells, state_of = grid.state_cells(chars, non_states="W")
    n_cells = cells.shape[0]
    grid.check_state_count(N_STATUS * n_cells, "taxi map")
    pick_cell = int(state_of[chars == "P"][0])
    drop_cell = int(state_of[chars == "D"][0])

    intended, opposite, R = _transitions(cells, state_of, chars.shape, pick_cell, drop_cell)
    status = np.repeat(np.arange(N_STATUS), n_cells)
    all_cells = np.tile(cells, (N_STATUS, 1))
    features = np.column_stack([grid.scaled_coordinates(all_cells, chars.shape), status / (N_STATUS - 1)])
    layout = grid.grid_layout(chars, all_cells, ACTION_NAMES)   # three statuses share each cell
    params = {"r_s": shift[0], "r_t": shift[1], "alpha": shift[2], "gamma": shift[3], "desc": rows}
    return grid.toy_text_problem(
        env=NAME,
        title=f"{TITLE} {chars.shape[0]}x{chars.shape[1]}",
        intended=intended,
        opposite=opposite,
        R=R,
        shift=shift,
        features=features,
        feature_names=("row", "column", "passenger"),
        layout=layout,
        params=params,
    )


def _transitions(
    cells: np.ndarray,
    state_of: np.ndarray,
    shape: tuple[int, int],
    pick_cell: int,
    drop_cell: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Intended and opposite next states and rewards.

    Returns
    -------
    intended, opposite : ndarray of shape (S, 6), int
    R : ndarray of shape (S, 6)
    """
    n_cells = cells.shape[0]
    S = N_STATUS * n_cells
    targets = grid.move_targets(cells, shape)                             # (n_cells, 4, 2)
    target_cell = state_of[targets[..., 0], targets[..., 1]]
    here = np.arange(n_cells)
    target_cell = np.where(target_cell < 0, here[:, None], target_cell)   # a wall cell blocks the move
    offset = (np.arange(N_STATUS) * n_cells)[:, None, None]
    moves = (target_cell[None] + offset).reshape(S, 4)                    # status is kept

    s = np.arange(S)
    status, cell = np.divmod(s, n_cells)
    can_pick = (status == WAITING) & (cell == pick_cell)
    can_drop = (status == IN_TAXI) & (cell == drop_cell)
    pick = np.where(can_pick, s + n_cells, s)                             # waiting -> in taxi
    drop = np.where(can_drop, s + n_cells, s)                             # in taxi -> delivered

    intended = np.column_stack([moves, pick, drop])
    opposite = np.column_stack([moves[:, grid.OPPOSITE_MOVE], s, s])      # pick-up/drop-off: stay put
    R = np.column_stack([
        np.full((S, 4), MOVE_REWARD),
        np.where(can_pick, PICK_UP_REWARD, WRONG_REWARD),
        np.where(can_drop, DROP_OFF_REWARD, WRONG_REWARD),
    ])
    return intended, opposite, R
