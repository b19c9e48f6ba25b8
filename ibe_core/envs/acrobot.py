"""Discretised Acrobot with the Table-4 shift (paper, Appendix D.2).

Observation ``(cos theta1, cos theta2, V_theta1, V_theta2)`` on
``[-1, 1] x [-1, 1] x [-4 pi, 4 pi] x [-9 pi, 9 pi]`` cut into
``6 x 6 x 2 x 2 = 144`` states (C order).  Three actions: torques
``-1, 0, +1`` Nm.  Defaults ``r_s = 0.6``, ``r_t = 0.7``, ``alpha = 0.2``; the
random states of Table 4 come from ``seed``.

Rewards (evaluated at the bin centres)
--------------------------------------
With ``phi = -cos(theta1) - cos(theta1 + theta2)`` (the height of the free
end): ``20`` for ``phi >= 1``, ``15`` for ``0.5 <= phi < 1``, ``10`` for
``0.25 <= phi < 0.5``, ``5`` for ``0 <= phi < 0.25``.

Modelling choices (the paper is silent)
---------------------------------------
- ``cos(theta1 + theta2)`` needs the sines, which the discretised state does
  not hold; we take ``theta_i = arccos(cos theta_i) in [0, pi]``, i.e. both
  sines nonnegative.
- At a shared boundary the higher tier wins (within ``TIER_TOL``); ``phi < 0`` earns ``0``.
- ``R[s, a]`` is the reward of the current state for every action.
- Drawn as cos theta1 (rows) x cos theta2 (columns).
- Discount ``gamma = 0.9`` (the paper gives none).
"""
from __future__ import annotations

import numpy as np

from ibe_core.envs.control import ControlSpec, Dimension, maker

NAME = "acrobot"
TITLE = "Acrobot"


#: Tolerance of the tier boundaries: a height within it of a boundary is on it (and earns the higher tier).
TIER_TOL = 1e-9


def reward(centres: np.ndarray) -> np.ndarray:
    """State rewards from bin centres of shape ``(S, 4)``; returns ``(S,)``.

    ``phi = -c1 - (c1 c2 - s1 s2)`` with ``s_i = sqrt(1 - c_i^2)`` uses only
    correctly rounded operations, and the tiers are compared within
    :data:`TIER_TOL`: twelve bin centres lie exactly on a boundary
    (``phi = 1, 0.5, 0``), where a last-digit difference (trigonometric
    kernels differ between CPUs) would otherwise decide the tier.
    """
    c1, c2 = centres[:, 0], centres[:, 1]
    s1, s2 = np.sqrt(np.maximum(1.0 - c1 * c1, 0.0)), np.sqrt(np.maximum(1.0 - c2 * c2, 0.0))
    phi = -c1 - (c1 * c2 - s1 * s2)
    tiers = [phi >= edge - TIER_TOL for edge in (1.0, 0.5, 0.25, 0.0)]
    return np.select(tiers, [20.0, 15.0, 10.0, 5.0], 0.0)


SPEC = ControlSpec(
    env=NAME,
    title="Acrobot 6x6x2x2",
    dims=(
        Dimension("cos theta1", -1.0, 1.0, 6),
        Dimension("cos theta2", -1.0, 1.0, 6),
        Dimension("V theta1", -4 * np.pi, 4 * np.pi, 2),
        Dimension("V theta2", -9 * np.pi, 9 * np.pi, 2),
    ),
    action_names=("torque -1", "torque 0", "torque +1"),
    reward=reward,
    layout_dims=(0, 1),
)


make = maker(SPEC)
