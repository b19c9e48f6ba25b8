"""Solvers of the IBE programs (paper eq. 5, Table 1), one module per constraint.

Every solver takes the sampled rows only, flattened to ``(P, S)``: counts
``n`` (each row with at least one count), source rows ``q`` and the row's
bounds, and returns ``(P, S)`` stochastic rows.  Inputs are trusted (the
public :func:`ibe_core.estimation.estimate` validates them).

- :mod:`.density`  — water-filling by sorting the ratios ``n_j / c_j``;
- :mod:`.distance` — two water-fillings (raise / lower) by sorting ``n_j / q_j``;
- :mod:`.moment`   — batched primal–dual interior point, ``(M+1)``-sized Newton systems;
- :mod:`.moment_jit` — the same method row by row, compiled by numba, for the common case;
- :mod:`.barrier`  — a primal barrier in relative coordinates, for the moment rows whose prices
  span too many orders for the interior point;
- :mod:`.reference` — one cvxpy program per pair, the slow twin of all three.
"""
from __future__ import annotations

from ibe_core._ibe.density import solve_density
from ibe_core._ibe.distance import solve_distance
from ibe_core._ibe.moment import solve_moment

__all__ = ["solve_density", "solve_distance", "solve_moment"]
