"""Frozen Lake with the Table-3 shift (paper, Appendix D.1).

A grid of cells, every cell a state, numbered row-major
(``s = row * n_cols + col``).  Four moves, in gymnasium's order
``left, down, right, up``.  Rewards: hole ``-1``, prize ``+5``, any other
frozen cell (including the start) ``-0.04``; defaults ``r_s = 0.3``,
``r_t = 0.8``, ``alpha = 0.7``.

Modelling choices (the paper is silent)
---------------------------------------
- Default map: 4x4 with a start, an end (goal) state, two holes and one
  prize, as the paper describes (its Figure 5a is not reproduced in the
  text)::

      S F F F
      F H F F
      F F F H
      P F F G

- The opposite state of a move is the cell reached by the reverse move from
  ``s``; a move off the map leaves the agent in place.  Where the intended
  and the opposite state coincide (a one-row or one-column map) their
  weights are added.
- ``R[s, a]`` is the reward of the cell the action *intends* to enter (the
  cell itself when a wall blocks the move), so rewards do not depend on the
  kernel and source and target share them.
- Holes and the goal are ordinary, non-absorbing states with the Table-3
  kernel (an absorbing state would contradict "every other state gets
  (1 - r)/|S|" and make source entries zero).  Entering the goal pays
  ``goal_reward`` (default ``+1``, gymnasium's goal reward; the paper gives
  none).
- Discount ``gamma = 0.9`` (the paper gives none).
- Custom maps (``desc``): characters ``S`` start (exactly one), ``F``
  frozen, ``H`` hole, ``P`` prize, ``G`` goal (at least one); at most 30x30.
"""
from __future__ import annotations

from types import MappingProxyType

from ibe_core.envs import grid
from ibe_core.envs.params import check_reward_value, check_shift
from ibe_core.mdp import ShiftProblem

NAME = "frozen_lake"
TITLE = "Frozen Lake"
DEFAULT_DESC = ("SFFF", "FHFF", "FFFH", "PFFG")
ALPHABET = MappingProxyType({"S": "start", "F": "frozen", "H": "hole", "P": "prize", "G": "goal"})
HOLE_REWARD = -1.0
PRIZE_REWARD = 5.0
FROZEN_REWARD = -0.04


def make(
    r_s: float = 0.3,
    r_t: float = 0.8,
    alpha: float = 0.7,
    gamma: float = 0.9,
    desc=DEFAULT_DESC,
    goal_reward: float = 1.0,
) -> ShiftProblem:
    """Build the Frozen Lake shift problem.

    Parameters
    ----------
    r_s, r_t : float in [0, 1]
        Concentration of the source / target kernel (Table 3).
    alpha : float in [0, 1]
        Intended/opposite split; the source puts ``1 - alpha`` on the
        intended state, the target ``alpha``.
    gamma : float in [0, 1)
    desc : list of str
        The map (see the module docstring for the alphabet).
    goal_reward : float
        Reward for entering a goal cell.

    Returns
    -------
    ShiftProblem
        ``S = n_rows * n_cols`` states, 4 actions; features ``(S, 2)``: row
        and column scaled to [0, 1].
    """
    shift = check_shift(r_s, r_t, alpha, gamma)
    goal_reward = check_reward_value(goal_reward, "goal_reward")
    rewards = {"S": FROZEN_REWARD, "F": FROZEN_REWARD, "H": HOLE_REWARD, "P": PRIZE_REWARD, "G": goal_reward}
    return grid.walking_problem(env=NAME, title=TITLE, desc=desc, alphabet=ALPHABET, cell_rewards=rewards,
                                shift=shift, params={"goal_reward": goal_reward})
