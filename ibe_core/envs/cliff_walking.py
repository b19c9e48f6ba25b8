"""Cliff Walking with the Table-3 shift (paper, Appendix D.1).

The paper's environment has 38 states: a start, an end state and 36 others.
We read it as gymnasium's 4x12 grid in which the ten cliff cells are not
states::

    F F F F F F F F F F F F
    F F F F F F F F F F F F
    F F F F F F F F F F F F
    S C C C C C C C C C C G

giving 36 + start + goal = 38 states, numbered row-major over the non-cliff
cells (start 36, goal 37).  Four moves, ``left, down, right, up``.  Rewards:
stepping into the cliff ``-100``, entering the goal ``+50``, else ``-1``;
defaults ``r_s = 0.8``, ``r_t = 0.2``, ``alpha = 0.3``.

Modelling choices (the paper is silent)
---------------------------------------
- A move into a cliff cell sends the agent back to the start (gymnasium's
  rule): the intended state is the start and the move costs ``-100``.  The
  opposite state is the one reached by the reverse move (into the cliff:
  the start as well; off the map: the agent stays).  Where intended and
  opposite coincide (from the start, "right" into the cliff and the blocked
  "left" both give the start) their weights are added.
- ``R[s, a]`` is the reward of the cell the action intends to enter (the
  current cell when a wall blocks the move), independent of the kernel.
- The goal is an ordinary, non-absorbing state with the Table-3 kernel;
  entering it (or bumping a wall while on it) pays ``goal_reward``
  (default ``+50``, the paper's value).
- Discount ``gamma = 0.9`` (the paper gives none).
- Custom maps (``desc``): ``S`` start (exactly one), ``F`` free cell, ``C``
  cliff (not a state), ``G`` goal (at least one); at most 30x30.
"""
from __future__ import annotations

from types import MappingProxyType

from ibe_core.envs import grid
from ibe_core.envs.params import check_reward_value, check_shift
from ibe_core.mdp import ShiftProblem

NAME = "cliff_walking"
TITLE = "Cliff Walking"
DEFAULT_DESC = ("FFFFFFFFFFFF", "FFFFFFFFFFFF", "FFFFFFFFFFFF", "SCCCCCCCCCCG")
ALPHABET = MappingProxyType({"S": "start", "F": "free", "C": "cliff", "G": "goal"})
CLIFF_REWARD = -100.0
STEP_REWARD = -1.0


def make(
    r_s: float = 0.8,
    r_t: float = 0.2,
    alpha: float = 0.3,
    gamma: float = 0.9,
    desc=DEFAULT_DESC,
    goal_reward: float = 50.0,
) -> ShiftProblem:
    """Build the Cliff Walking shift problem.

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
    goal_reward : float
        Reward for entering a goal cell.

    Returns
    -------
    ShiftProblem
        One state per non-cliff cell (38 for the default map), 4 actions;
        features ``(S, 2)``: row and column scaled to [0, 1].  The layout
        draws the whole map, cliff cells labelled ``C`` but holding no state.
    """
    shift = check_shift(r_s, r_t, alpha, gamma)
    goal_reward = check_reward_value(goal_reward, "goal_reward")
    rewards = {"S": STEP_REWARD, "F": STEP_REWARD, "C": CLIFF_REWARD, "G": goal_reward}
    return grid.walking_problem(env=NAME, title=TITLE, desc=desc, alphabet=ALPHABET, cell_rewards=rewards,
                                shift=shift, params={"goal_reward": goal_reward}, non_states="C")
