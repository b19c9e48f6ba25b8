"""The KL worst case where floating point bites: near-ties on a row's support, minimisers of rounding-size mass.

The reference is the worst case's one-dimensional dual,
``max_{λ>0} -λ log E_p[exp(-V/λ)] - λ r``, evaluated with ``logsumexp``
and maximised on a grid refined by a bounded scalar search: slow, plain and
accurate where cvxpy's exponential cone gives up (masses of 1e-15).
"""
from __future__ import annotations

import warnings

import numpy as np
import pytest
from scipy.optimize import minimize_scalar
from scipy.special import logsumexp

from ibe_core import _uncertainty as U
from ibe_core import planning


def dual_worst_case(p: np.ndarray, V: np.ndarray, r: float) -> float:
    sup = p > 0
    log_p, v = np.log(p[sup] / p[sup].sum()), V[sup]

    def negative_dual(z):
        lam = np.exp(z)
        return lam * logsumexp(log_p - v / lam) + lam * r

    starts = np.arange(-40.0, 12.0, 2.0)
    best = min((minimize_scalar(negative_dual, bounds=(a, a + 2.5), method="bounded", options={"xatol": 1e-12})
                for a in starts), key=lambda o: o.fun)
    return min(-best.fun, float(p[sup] @ v) / p[sup].sum())


def test_a_near_tie_on_a_two_state_support_converges():
    # Values 3e-11 apart beside values of size 10: the variance from shared-offset sums cancels to 0.
    V = np.array([-9.79024109869, -9.79024109869 + 3.277e-11, 41.36])
    p = np.array([[0.5103703703703703, 0.48962962962962975, 0.0]])
    sigma, t, _ = U.kl_tilts(p, V, np.array([0.1]))
    assert np.isfinite(t[0]) and t[0] > 0
    tolerance = 2 * U.KL_TOL * (V.max() - V.min())  # the solver's certificate
    assert sigma[0] == pytest.approx(dual_worst_case(p[0], V, 0.1), abs=tolerance)


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("r", [0.05, 0.5, 2.0])
def test_minimisers_of_rounding_size_mass(seed, r):
    # Estimates keep unobserved next states at masses near 1e-15; the worst case may pile onto them.
    rng = np.random.default_rng(seed)
    S = 40
    p = rng.dirichlet(np.ones(5), size=8)
    rows = np.full((8, S), 1e-15)
    rows[:, :5] = p
    rows /= rows.sum(axis=1, keepdims=True)
    V = rng.normal(size=S) * 10.0
    V[5:] -= 15.0  # the rounding-size states are the cheap ones
    sigma, t, _ = U.kl_tilts(rows, V, np.full(8, r))
    expected = np.array([dual_worst_case(row, V, r) for row in rows])
    assert np.all(sigma >= expected - 1e-9 * np.abs(V).max())  # never below the true worst case
    assert np.allclose(sigma, expected, atol=1e-8 * np.abs(V).max())


def test_robust_planning_on_an_estimate_with_rounding_size_masses_converges():
    rng = np.random.default_rng(3)
    S, A = 30, 3
    P = np.full((S, A, S), 1e-15)
    for s in range(S):
        for a in range(A):
            nxt = rng.choice(S, 3, replace=False)
            P[s, a, nxt] = rng.dirichlet(np.ones(3))
    P /= P.sum(axis=2, keepdims=True)
    R = rng.normal(size=(S, A))
    for radius in (0.1, 0.5, 1.0):
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # a stall would warn
            res = planning.solve(P, R, 0.9, radius=radius, uncertainty="kl", tol=1e-8)
        assert res.converged and res.residual <= 1e-8
