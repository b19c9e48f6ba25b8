"""IBE Lab core: robust policy adaptation under environment shift.

Array conventions, used by every module:

- ``P[s, a, s']`` : ndarray of shape ``(S, A, S)``, float64; each row ``P[s, a]``
  is a probability vector.
- ``R[s, a]`` : ndarray of shape ``(S, A)``, shared by source and target.
- ``V`` : ndarray of shape ``(S,)``; ``policy`` : int ndarray of shape ``(S,)``.
- ``counts[s, a, s']`` : int ndarray of shape ``(S, A, S)``.
- TV(p, q) = ½‖p − q‖₁ everywhere; every uncertainty-set radius is a TV radius.
  The *distance* side information ``d`` is an L1 bound (paper, Table 1).
- Randomness only through an explicit ``numpy.random.Generator``.
- Invalid input raises ``ValueError`` saying what was wrong and what is allowed.

The package never imports Streamlit; the app layer wraps :mod:`ibe_core.service`.
"""
from __future__ import annotations

from ibe_core.mdp import Layout, ShiftProblem, TabularMDP

__all__ = ["Layout", "ShiftProblem", "TabularMDP"]
