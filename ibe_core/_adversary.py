r"""The TV adversary of one pair, spelled out (:func:`planning.adversary`).

For a row ``p`` and values ``V`` the worst case over the TV ball

.. math:: \min \{ q \cdot V : q \in \Delta,\ \tfrac12 \|q - p\|_1 \le \rho \}

moves up to ``rho`` of mass away from the highest-valued next states,
highest first, onto a lowest-valued one (the closed form behind
:func:`planning.worst_case_tv`).  This module returns that ``q`` together with
what it did, for one pair: how much each state gave, which state received it,
and the ranking of ``V`` that decided it.  Mass is taken only from states
valued strictly above the minimum (moving it between equally valued states
would change nothing), and ties in ``V`` are ranked by state index.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ibe_core.checks import ROW_SUM_TOL, as_float_array, check_real, check_values
from ibe_core.limits import MAX_MAGNITUDE


@dataclass(frozen=True, eq=False)
class Adversary:
    """The adversary's reply at one pair.

    Attributes
    ----------
    nominal : ndarray of shape (S,)
        The row ``p`` of the model.
    worst : ndarray of shape (S,)
        The worst-case row ``q`` in the TV ball (a probability vector).
    removed : ndarray of shape (S,)
        Mass taken from each next state (``>= 0``; zero at the receiver).
    receiver : int
        The lowest-valued next state, which receives ``removed.sum()``.
    ranking : ndarray of shape (S,), int
        Next states by decreasing ``V`` (ties by index).
    radius : float
        The TV radius used (values above 1 act like 1).
    nominal_value, worst_value : float
        ``p · V`` and ``q · V = σ``.
    """

    nominal: np.ndarray
    worst: np.ndarray
    removed: np.ndarray
    receiver: int
    ranking: np.ndarray
    radius: float
    nominal_value: float
    worst_value: float

    @property
    def moved(self) -> float:
        """Total mass moved, ``TV(p, q)`` (at most the radius)."""
        return float(self.removed.sum())


def _check_row(p, name: str) -> np.ndarray:
    p = as_float_array(p, name, ndim=1)
    if p.size == 0:
        raise ValueError(f"{name} is empty; it needs one probability per next state")
    if (p < 0).any() or abs(p.sum() - 1.0) > ROW_SUM_TOL:
        raise ValueError(f"{name} sums to {p.sum():.10g} with minimum {p.min():.3g}; it must be a probability vector")
    return p


def adversary(p, V, radius: float) -> Adversary:
    """The worst-case row of ``p`` in the TV ball of ``radius``, with the mass it moved.

    Parameters
    ----------
    p : array_like of shape (S,)
        A probability vector (one row ``P[s, a]``).
    V : array_like of shape (S,)
        Values of the next states.
    radius : float >= 0
        TV radius.

    Returns
    -------
    Adversary
    """
    p = _check_row(p, "row p")
    V = check_values(V, p.size)
    rho = min(check_real(radius, "radius", 0.0, MAX_MAGNITUDE), 1.0)
    ranking = np.argsort(-V, kind="stable")
    receiver = int(ranking[-1])
    above = V[ranking] > V[receiver]  # only these can give mass usefully
    mass = np.where(above, p[ranking], 0.0)
    before = np.cumsum(mass) - mass
    taken = np.clip(rho - before, 0.0, mass)
    removed = np.zeros_like(p)
    removed[ranking] = taken
    worst = p - removed
    worst[receiver] += taken.sum()
    return Adversary(p.copy(), worst, removed, receiver, ranking, rho, float(p @ V), float(worst @ V))
