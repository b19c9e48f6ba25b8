"""Discretised Pendulum with the Table-4 shift (paper, Appendix D.2).

Observation ``(angle, angular velocity)`` on ``[-pi, pi] x [-10, 10]`` cut
into ``12 x 20 = 240`` states (C order: the velocity varies fastest); angle
0 is upright (gymnasium's convention).  Five actions: torques
``-2, -1, 0, 1, 2`` Nm.  Defaults ``r_s = 0.6``, ``r_t = 0.7``,
``alpha = 0.2``; the random states of Table 4 come from ``seed``.

Rewards (evaluated at the bin centres)
--------------------------------------
``100`` when ``|angle| <= 1`` and ``|velocity| <= 1``; otherwise ``50``
when ``|angle| <= 0.5``; otherwise ``10``.

Modelling choices (the paper is silent)
---------------------------------------
- The paper's tiers are read literally, first match wins (the 50-point tier
  has the narrower angle window but no velocity condition).  With bin
  centres ``+-0.26, +-0.79, ...`` rad and ``+-0.5, +-1.5, ...`` rad/s all
  three tiers occur.
- ``R[s, a]`` is the reward of the current state for every action.
- Drawn as angle (rows) x angular velocity (columns).
- Discount ``gamma = 0.9`` (the paper gives none).
"""
from __future__ import annotations

import numpy as np

from ibe_core.envs.control import ControlSpec, Dimension, maker

NAME = "pendulum"
TITLE = "Pendulum"


def reward(centres: np.ndarray) -> np.ndarray:
    """State rewards from bin centres of shape ``(S, 2)``; returns ``(S,)``."""
    angle, velocity = np.abs(centres[:, 0]), np.abs(centres[:, 1])
    return np.select([(angle <= 1.0) & (velocity <= 1.0), angle <= 0.5], [100.0, 50.0], 10.0)


SPEC = ControlSpec(
    env=NAME,
    title="Pendulum 12x20",
    dims=(
        Dimension("angle (rad)", -np.pi, np.pi, 12),
        Dimension("angular velocity (rad/s)", -10.0, 10.0, 20),
    ),
    action_names=("torque -2", "torque -1", "torque 0", "torque +1", "torque +2"),
    reward=reward,
    layout_dims=(0, 1),
)


make = maker(SPEC)
