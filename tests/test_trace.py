"""Tests for planning.trace (value / policy iteration step by step) and planning.adversary (one pair's worst case)."""
from __future__ import annotations

import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from test_planning import random_mdp, sigma_lp

from ibe_core import envs, planning

SETTINGS = settings(max_examples=60, deadline=None)
TOL = 1e-8


def optimal_gap_states(P, R, gamma, radius, V, margin=1e-6):
    """States whose best action beats the second best by more than ``margin`` at the optimum."""
    q = np.sort(planning.q_values(P, R, gamma, V, radius), axis=1)
    return q[:, -1] - q[:, -2] > margin if q.shape[1] > 1 else np.ones(q.shape[0], dtype=bool)


@pytest.mark.parametrize("env", envs.names())
@pytest.mark.parametrize("radius", [0.0, 0.1])
@pytest.mark.parametrize("method", ["vi", "pi"])
def test_last_iterate_equals_solve(env, radius, method):
    prob = envs.make(env)
    P, R, gamma = prob.target.P, prob.R, prob.gamma
    ref = planning.solve(P, R, gamma, radius=radius, tol=TOL)
    tr = planning.trace(P, R, gamma, radius=radius, method=method, tol=TOL)
    assert tr.converged and tr.residuals[-1] <= TOL * (1 - gamma)
    # Both are certified within tol of the optimum.
    np.testing.assert_allclose(tr.values[-1], ref.values, atol=2 * TOL, rtol=0)
    clear = optimal_gap_states(P, R, gamma, radius, ref.values)
    assert (tr.policies[-1][clear] == ref.policy[clear]).all()
    # The last policy is optimal to the greedy-policy bound.
    V_pi = planning.evaluate(tr.policies[-1], P, R, gamma, radius=radius)
    assert np.abs(V_pi - ref.values).max() <= 4 * TOL / (1 - gamma)


@SETTINGS
@given(seed=st.integers(0, 10_000), S=st.integers(2, 8), A=st.integers(1, 4),
       gamma=st.sampled_from([0.0, 0.5, 0.9]), radius=st.sampled_from([0.0, 0.05, 0.3, 1.0]))
def test_trace_properties(seed, S, A, gamma, radius):
    rng = np.random.default_rng(seed)
    P, R = random_mdp(rng, S, A)
    vi = planning.trace(P, R, gamma, radius=radius, method="vi")
    pi = planning.trace(P, R, gamma, radius=radius, method="pi")
    for tr in (vi, pi):
        assert tr.converged and len(tr) >= 1
        assert tr.values.shape == (len(tr), S) and tr.policies.shape == (len(tr), S)
        assert not tr.changed[0].any()
        np.testing.assert_array_equal(tr.n_changed[1:], (tr.policies[1:] != tr.policies[:-1]).sum(axis=1))
        # Residuals are what they say: ||T V_k - V_k||.
        for k in range(len(tr)):
            TV = planning.bellman_operator(P, R, gamma, tr.values[k], radius)
            assert abs(np.abs(TV - tr.values[k]).max() - tr.residuals[k]) <= 1e-9 * max(1.0, np.abs(TV).max())
    # Value iteration: V_{k+1} = T V_k, residuals within the contraction envelope.
    for k in range(len(vi) - 1):
        np.testing.assert_allclose(vi.values[k + 1], planning.bellman_operator(P, R, gamma, vi.values[k], radius),
                                   atol=1e-12)
    assert (vi.residuals <= vi.contraction * (1 + 1e-9) + 1e-12).all()
    # Policy iteration: each entry is the exact value of its policy, and values never decrease.
    for k in range(len(pi)):
        np.testing.assert_allclose(pi.values[k], planning.evaluate(pi.policies[k], P, R, gamma, radius=radius),
                                   atol=1e-8)
    assert (np.diff(pi.values, axis=0) >= -1e-8).all()
    np.testing.assert_allclose(vi.values[-1], pi.values[-1], atol=2e-8)


def test_max_iter_exhausted_warns_and_flags():
    prob = envs.make("frozen_lake")
    with pytest.warns(RuntimeWarning, match="increase max_iter"):
        tr = planning.trace(prob.target.P, prob.R, prob.gamma, method="vi", max_iter=3)
    assert len(tr) == 3 and not tr.converged


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"method": "qi"}, "Unknown trace method 'qi'"),
        ({"max_iter": 0}, "max_iter"),
        ({"max_iter": 10**7}, "would record"),
        ({"radius": -0.1}, "radius"),
        ({"gamma": 1.0}, r"gamma must be a number in \[0, 1\), got 1.0"),
    ],
)
def test_trace_validation(kwargs, match):
    prob = envs.make("frozen_lake")
    args = {"P": prob.target.P, "R": prob.R, "gamma": prob.gamma, **kwargs}
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(ValueError, match=match):
            planning.trace(**args)


# --------------------------------------------------------------------------- adversary
@SETTINGS
@given(seed=st.integers(0, 10_000), S=st.integers(1, 9), radius=st.sampled_from([0.0, 0.02, 0.1, 0.4, 1.0, 3.0]),
       ties=st.booleans())
def test_adversary_matches_lp_and_worst_case_tv(seed, S, radius, ties):
    rng = np.random.default_rng(seed)
    p = rng.random(S) * (rng.random(S) < 0.7)
    p[rng.integers(S)] += 0.1
    p /= p.sum()
    V = rng.integers(-2, 3, S).astype(float) if ties else rng.normal(size=S)
    adv = planning.adversary(p, V, radius)
    q = adv.worst
    assert (q >= 0).all() and q.sum() == pytest.approx(1.0)
    assert 0.5 * np.abs(q - p).sum() <= min(radius, 1.0) + 1e-12
    assert adv.worst_value == pytest.approx(sigma_lp(p, V, radius), abs=1e-9)
    sigma = planning.worst_case_tv(np.tile(p, (S, 1, 1)), V, radius)[0, 0]
    assert adv.worst_value == pytest.approx(sigma, abs=1e-12)
    # Mass leaves only states valued above the receiver, and the receiver is a lowest-valued state.
    assert V[adv.receiver] == V.min() and adv.removed[adv.receiver] == 0
    assert (adv.removed[V == V.min()] == 0).all()
    assert adv.moved == pytest.approx(0.5 * np.abs(q - p).sum(), abs=1e-12)
    np.testing.assert_array_equal(np.sort(adv.ranking), np.arange(S))
    assert (np.diff(V[adv.ranking]) <= 0).all()
    # Highest first: a state gives only once every higher-valued state has given all it has.
    r = adv.ranking
    gave = adv.removed[r]
    for k in range(1, S):
        if gave[k] > 0:
            assert np.allclose(gave[:k][V[r][:k] > V[adv.receiver]], p[r][:k][V[r][:k] > V[adv.receiver]])


def test_adversary_example():
    adv = planning.adversary([0.5, 0.3, 0.2], [10.0, 5.0, 0.0], 0.6)
    np.testing.assert_allclose(adv.removed, [0.5, 0.1, 0.0])
    np.testing.assert_allclose(adv.worst, [0.0, 0.2, 0.8])
    assert adv.receiver == 2 and adv.moved == pytest.approx(0.6)
    assert adv.nominal_value == pytest.approx(6.5) and adv.worst_value == pytest.approx(1.0)


@pytest.mark.parametrize(
    "p, V, radius, match",
    [
        ([0.5, 0.6], [0.0, 1.0], 0.1, "probability vector"),
        ([0.5, 0.5], [0.0, 1.0, 2.0], 0.1, r"V has shape \(3,\); expected \(S,\) = \(2,\)"),
        ([0.5, 0.5], [1e308, -1e308], 0.1, r"V\[0\] is 1e\+308; entries must lie in \[-1e\+200, 1e\+200\]"),
        ([0.5, 0.5], [0.0, 1.0], 10**400, r"radius must be a number in \[0, 1e\+150\], got an integer of 401 digits"),
        ([0.5, 0.5], [0.0, np.nan], 0.1, "finite"),
        ([0.5, 0.5], [0.0, 1.0], -0.1, "radius"),
        ([], [], 0.1, "empty"),
    ],
)
def test_adversary_validation(p, V, radius, match):
    with pytest.raises(ValueError, match=match):
        planning.adversary(p, V, radius)
