"""Discretised Cart Pole with the Table-4 shift (paper, Appendix D.2).

Observation ``(cart position, cart velocity, pole angle, pole angular
velocity)`` on ``[-4.8, 4.8] x [-0.5, 0.5] x [-24 deg, 24 deg] x [-5, 5]``
cut into ``4 x 4 x 5 x 3 = 240`` states (C order: the angular velocity
varies fastest).  Two actions, ``push left`` and ``push right``.  Defaults
``r_s = 0.6``, ``r_t = 0.7``, ``alpha = 0.2``; the random states of Table 4
come from ``seed``.

Rewards (evaluated at the bin centres)
--------------------------------------
- ``25`` when the pole angle "is 0" -- read as the centre angle bin, the one
  containing 0 deg -- and the cart velocity lies in ``[-0.17, 0.17]``;
  ``+25`` more when, in addition, the cart position lies in
  ``[-1.6, 1.6]``;
- otherwise ``10`` when the pole angle lies in ``(-12 deg, 12 deg)`` and the
  cart velocity in ``[-0.17, 0.17]``;
- otherwise ``0``.

Modelling choices (the paper is silent)
---------------------------------------
- The open ranges ``(-inf, inf)`` of the velocities are replaced by the
  paper's finite discretisation ranges; bins are of equal width, so the
  centres are: position ``+-1.2, +-3.6``; velocity ``+-0.125, +-0.375``;
  angle ``0, +-9.6, +-19.2`` deg; angular velocity ``0, +-10/3``.
- The tiers are exclusive ("for all other cases, no rewards") and the
  position bonus belongs to the first tier ("an additional reward").
- ``R[s, a]`` is the reward of the current state for every action.
- Drawn as pole angle (rows) x cart position (columns).
- Discount ``gamma = 0.9`` (the paper gives none).
"""
from __future__ import annotations

import numpy as np

from ibe_core.envs.control import ControlSpec, Dimension, maker

NAME = "cart_pole"
TITLE = "Cart Pole"
ANGLE = Dimension("pole angle (deg)", -24.0, 24.0, 5)


def reward(centres: np.ndarray) -> np.ndarray:
    """State rewards from bin centres of shape ``(S, 4)``; returns ``(S,)``."""
    x, v, theta = centres[:, 0], centres[:, 1], centres[:, 2]
    half_bin = (ANGLE.high - ANGLE.low) / ANGLE.bins / 2
    upright = np.abs(theta) < half_bin
    slow = np.abs(v) <= 0.17
    central = np.abs(x) <= 1.6
    tilted = np.abs(theta) < 12.0
    return np.where(upright & slow, 25.0 + 25.0 * central, np.where(tilted & slow, 10.0, 0.0))


SPEC = ControlSpec(
    env=NAME,
    title="Cart Pole 4x4x5x3",
    dims=(
        Dimension("cart position", -4.8, 4.8, 4),
        Dimension("cart velocity", -0.5, 0.5, 4),
        ANGLE,
        Dimension("pole angular velocity", -5.0, 5.0, 3),
    ),
    action_names=("push left", "push right"),
    reward=reward,
    layout_dims=(2, 0),
)


make = maker(SPEC)
