"""Baselines: known answers on tiny MDPs, the FQI twin, IWFQI weights, DRO radii, validation."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ibe_core import baselines, planning, sampling
from ibe_core.baselines import FQIConfig, QLearningConfig
from ibe_core.sampling import Transitions

GAMMA = 0.9


def two_state_mdp():
    """Stay or switch, 10 % slip; only staying in state 1 pays.

    Optimal: switch in 0, stay in 1; V* = (8.1, 9.1) (exact: V1 = 1 + 0.9(0.9 V1 + 0.1 V0),
    V0 = 0.9(0.1 V0 + 0.9 V1)).
    """
    P = np.zeros((2, 2, 2))
    P[0, 0] = [0.9, 0.1]
    P[0, 1] = [0.1, 0.9]
    P[1, 0] = [0.1, 0.9]
    P[1, 1] = [0.9, 0.1]
    R = np.array([[0.0, 0.0], [1.0, 0.0]])
    return P, R


def random_mdp(rng, S, A, min_gap=0.3):
    """A random MDP whose optimal actions beat the others by at least ``min_gap``."""
    while True:
        P = rng.dirichlet(np.full(S, 0.7), size=(S, A))
        R = rng.normal(size=(S, A))
        V, _ = planning.solve(P, R, GAMMA)
        q = np.sort(planning.q_values(P, R, GAMMA, V), axis=1)
        if (q[:, -1] - q[:, -2]).min() >= min_gap:
            return P, R


def test_two_state_known_values():
    P, R = two_state_mdp()
    V, pi = planning.solve(P, R, GAMMA)
    np.testing.assert_allclose(V, [8.1, 9.1], atol=1e-7)
    np.testing.assert_array_equal(pi, [1, 0])


def test_q_learning_plentiful_data_reaches_known_optimum():
    P, R = two_state_mdp()
    tr = sampling.sample_transitions(P, 4000, np.random.default_rng(0))
    Q = baselines.q_learning_values(tr, R, GAMMA, np.random.default_rng(1))
    V, _ = planning.solve(P, R, GAMMA)
    np.testing.assert_allclose(Q, planning.q_values(P, R, GAMMA, V), atol=0.15)
    np.testing.assert_array_equal(baselines.q_learning(tr, R, GAMMA, np.random.default_rng(1)), [1, 0])


@pytest.mark.parametrize("seed", range(4))
def test_q_learning_and_fqi_reach_the_optimal_policy(seed):
    rng = np.random.default_rng(seed)
    S, A = 5, 3
    P, R = random_mdp(rng, S, A)
    _, pi_star = planning.solve(P, R, GAMMA)
    tr = sampling.sample_transitions(P, 300 * S * A, rng)
    features = rng.normal(size=(S, 2))
    np.testing.assert_array_equal(baselines.q_learning(tr, R, GAMMA, rng), pi_star)
    np.testing.assert_array_equal(baselines.fqi(tr, R, GAMMA, features, rng), pi_star)


def test_fqi_forests_reach_the_optimal_policy():
    # backend "rows" always fits real forests (no interpolation shortcut)
    rng = np.random.default_rng(7)
    P, R = random_mdp(rng, 4, 2)
    _, pi_star = planning.solve(P, R, GAMMA)
    tr = sampling.sample_transitions(P, 1000, rng)
    config = FQIConfig(n_estimators=5, iterations=40, backend="rows")
    np.testing.assert_array_equal(baselines.fqi(tr, R, GAMMA, np.eye(4), rng, config), pi_star)


def test_q_learning_is_deterministic_given_the_generator():
    P, R = two_state_mdp()
    tr = sampling.sample_transitions(P, 50, np.random.default_rng(0))
    a = baselines.q_learning_values(tr, R, GAMMA, np.random.default_rng(3))
    b = baselines.q_learning_values(tr, R, GAMMA, np.random.default_rng(3))
    np.testing.assert_array_equal(a, b)


def test_q_learning_first_visit_sets_the_target():
    # one transition, one pass: alpha_1 = 1 so Q(s, a) = R + gamma * max Q(s') = R
    R = np.array([[2.0, -1.0], [0.5, 0.0]])
    tr = Transitions(np.array([0]), np.array([1]), np.array([1]))
    Q = baselines.q_learning_values(tr, R, GAMMA, np.random.default_rng(0), QLearningConfig(passes=1))
    np.testing.assert_array_equal(Q, [[0.0, -1.0], [0.0, 0.0]])


def test_empty_data_gives_zero_q():
    R = np.ones((3, 2))
    tr = Transitions(np.array([], dtype=int), np.array([], dtype=int), np.array([], dtype=int))
    assert not baselines.q_learning_values(tr, R, GAMMA, np.random.default_rng(0)).any()
    assert not baselines.fqi_values(tr, R, GAMMA, np.eye(3), np.random.default_rng(0)).any()


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**32 - 1), S=st.integers(2, 5), A=st.integers(1, 3), per_pair=st.integers(1, 6))
def test_fqi_pairs_backend_equals_row_forests_on_covered_data(seed, S, A, per_pair):
    """Fast path (one row per pair, interpolation) == forests fitted on every transition."""
    rng = np.random.default_rng(seed)
    P = rng.dirichlet(np.ones(S), size=(S, A))
    R = rng.normal(size=(S, A))
    # cover every pair, then add random extra transitions
    s = np.repeat(np.arange(S), A * per_pair)
    a = np.tile(np.repeat(np.arange(A), per_pair), S)
    s_next = np.array([rng.choice(S, p=P[i, j]) for i, j in zip(s, a)])
    tr = Transitions(s, a, s_next)
    features = rng.normal(size=(S, 2))
    fast = baselines.fqi_values(tr, R, GAMMA, features, np.random.default_rng(0), FQIConfig(iterations=4))
    slow = baselines.fqi_values(tr, R, GAMMA, features, np.random.default_rng(1),
                                FQIConfig(n_estimators=3, iterations=4, backend="rows"))
    np.testing.assert_allclose(fast, slow, rtol=1e-9, atol=1e-9)


def test_fqi_pairs_forest_path_equals_rows_on_observed_pairs_after_one_backup():
    # with gaps in the data the forests are fitted; after one backup (Q_0 = 0) every
    # fully grown tree reproduces R at the observed pairs in both backends
    rng = np.random.default_rng(2)
    S, A = 6, 2
    R = rng.normal(size=(S, A))
    tr = Transitions(np.array([0, 0, 3, 5]), np.array([1, 1, 0, 1]), np.array([2, 4, 1, 0]))
    for backend in ("fast", "pairs", "rows"):
        Q = baselines.fqi_values(tr, R, GAMMA, rng.normal(size=(S, 2)), rng,
                                 FQIConfig(n_estimators=4, iterations=1, backend=backend))
        np.testing.assert_allclose(Q[[0, 3, 5], [1, 0, 1]], R[[0, 3, 5], [1, 0, 1]])


@pytest.mark.parametrize("min_samples_leaf", [1, 2])
def test_fqi_fast_backend_matches_scikit_learn_forests_within_monte_carlo_noise(min_samples_leaf):
    """Gappy data, several backups: the fast trees and scikit-learn's agree on average over seeds.

    Each FQI run has its own forests; over 40 runs per backend the mean ``Q``
    at every pair, observed or not, differs by at most 5 standard errors.
    """
    rng = np.random.default_rng(5)
    S, A = 7, 2
    P = rng.dirichlet(np.ones(S), size=(S, A))
    R = rng.normal(size=(S, A))
    features = rng.normal(size=(S, 2))
    tr = sampling.sample_transitions(P, 8, rng)  # about half of the 14 pairs seen
    config = {"n_estimators": 10, "iterations": 3, "min_samples_leaf": min_samples_leaf}
    runs = {backend: np.array([baselines.fqi_values(tr, R, GAMMA, features, np.random.default_rng(k),
                                                    FQIConfig(backend=backend, **config))
                               for k in range(40)])
            for backend in ("fast", "pairs")}
    fast, sk = runs["fast"], runs["pairs"]
    se = np.sqrt(fast.var(axis=0) / len(fast) + sk.var(axis=0) / len(sk))
    assert np.all(np.abs(fast.mean(axis=0) - sk.mean(axis=0)) <= 5 * se + 1e-9)
    assert se.max() > 0  # some pair is interpolated: the comparison is not vacuous


def test_pair_inputs_disambiguates_equal_feature_rows():
    X = baselines.pair_inputs(np.array([[1.0], [1.0], [2.0]]), 2)
    assert X.shape == (6, 1 + 1 + 2)
    assert np.unique(X, axis=0).shape[0] == 6
    X = baselines.pair_inputs(np.array([[1.0], [3.0], [2.0]]), 2)
    assert X.shape == (6, 1 + 2)
    np.testing.assert_array_equal(X[3], [3.0, 0.0, 1.0])  # s = 1, a = 1


def source_target(rng, S, A):
    Ps = rng.dirichlet(np.ones(S), size=(S, A))
    Pt = rng.dirichlet(np.ones(S), size=(S, A))
    return Ps, Pt


def test_iwfqi_weights_equal_true_density_ratios():
    rng = np.random.default_rng(0)
    Ps, Pt = source_target(rng, 4, 3)
    tr = sampling.sample_transitions(Ps, 500, rng)
    w = baselines.importance_weights(tr, Ps, Pt)
    assert w.shape == (500,)
    for i in range(500):
        assert w[i] == Pt[tr.s[i], tr.a[i], tr.s_next[i]] / Ps[tr.s[i], tr.a[i], tr.s_next[i]]
    # importance weighting makes source frequencies unbiased for the target kernel
    # (a source bounded away from 0 keeps the weights' variance small)
    Ps = 0.5 * Ps + 0.5 / 4
    big = sampling.sample_transitions(Ps, 200_000, np.random.default_rng(1))
    W = np.zeros_like(Pt)
    np.add.at(W, (big.s, big.a, big.s_next), baselines.importance_weights(big, Ps, Pt))
    visits = np.bincount(big.s * 3 + big.a, minlength=12).reshape(4, 3)
    np.testing.assert_allclose(W / visits[..., None], Pt, atol=0.03)


def test_iwfqi_from_source_data_alone_finds_the_target_optimum():
    rng = np.random.default_rng(5)
    S, A = 4, 2
    for _ in range(200):  # a shift where source- and target-optimal policies differ
        Ps, Pt = source_target(rng, S, A)
        R = rng.normal(size=(S, A))
        Vt, pi_t = planning.solve(Pt, R, GAMMA)
        _, pi_s = planning.solve(Ps, R, GAMMA)
        q = np.sort(planning.q_values(Pt, R, GAMMA, Vt), axis=1)
        if (pi_t != pi_s).any() and (q[:, -1] - q[:, -2]).min() > 0.3:
            break
    empty = Transitions(np.array([], dtype=int), np.array([], dtype=int), np.array([], dtype=int))
    source = sampling.sample_transitions(Ps, 4000 * S * A, rng)
    pi = baselines.iwfqi(empty, source, Ps, Pt, R, GAMMA, np.eye(S), rng, FQIConfig(iterations=60))
    np.testing.assert_array_equal(pi, pi_t)
    assert (pi != pi_s).any()


def test_importance_weights_reject_impossible_source_transitions():
    Ps = np.zeros((2, 1, 2))
    Ps[:, 0, 0] = 1.0
    Pt = np.full((2, 1, 2), 0.5)
    tr = Transitions(np.array([0, 1]), np.array([0, 0]), np.array([0, 1]))
    with pytest.raises(ValueError, match=r"source transition 1 .* has Ps = 0"):
        baselines.importance_weights(tr, Ps, Pt)


def test_over_conservative_radius_and_containment():
    rng = np.random.default_rng(3)
    Ps, Pt = source_target(rng, 5, 2)
    r = baselines.over_conservative_radius(Ps, Pt, 0.1)
    np.testing.assert_allclose(r, 0.1 + 0.5 * np.abs(Ps - Pt).sum(axis=2))
    # the ball around Ps with that radius contains the radius-0.1 ball around Pt,
    # so its worst case is never better
    for _ in range(20):
        V = rng.normal(size=5)
        assert (planning.worst_case_tv(Ps, V, r) <= planning.worst_case_tv(Pt, V, 0.1) + 1e-12).all()


def test_planner_baselines_are_the_planning_optima():
    rng = np.random.default_rng(4)
    Ps, Pt = source_target(rng, 6, 3)
    R = rng.normal(size=(6, 3))
    np.testing.assert_array_equal(baselines.dro_policy(Ps, R, GAMMA, 0.1),
                                  planning.solve(Ps, R, GAMMA, radius=0.1).policy)
    np.testing.assert_array_equal(baselines.source_optimal_policy(Ps, R, GAMMA), planning.solve(Ps, R, GAMMA).policy)
    np.testing.assert_array_equal(baselines.target_optimal_policy(Pt, R, GAMMA, 0.2),
                                  planning.solve(Pt, R, GAMMA, radius=0.2).policy)
    r = baselines.over_conservative_radius(Ps, Pt, 0.1)
    np.testing.assert_array_equal(baselines.over_conservative_dro_policy(Ps, Pt, R, GAMMA, 0.1),
                                  planning.solve(Ps, R, GAMMA, radius=r).policy)


# --------------------------------------------------------------------------- validation


def test_rejects_bad_transitions():
    R = np.zeros((3, 2))
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match=r"transitions\.s_next\[1\] = 3; it must lie in \[0, 3\)"):
        baselines.q_learning(Transitions(np.array([0, 1]), np.array([0, 1]), np.array([1, 3])), R, GAMMA, rng)
    with pytest.raises(ValueError, match=r"transitions\.a\[0\] = 2; it must lie in \[0, 2\)"):
        baselines.fqi(Transitions(np.array([0]), np.array([2]), np.array([1])), R, GAMMA, np.eye(3), rng)
    with pytest.raises(ValueError, match="must have integer arrays s, a and s_next"):
        baselines.q_learning([(0, 1, 2)], R, GAMMA, rng)


def test_rejects_bad_learning_inputs():
    R = np.zeros((3, 2))
    tr = Transitions(np.array([0]), np.array([0]), np.array([1]))
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="features has 2 rows but R has 3 states"):
        baselines.fqi(tr, R, GAMMA, np.eye(2), rng)
    with pytest.raises(ValueError, match="rng must be a numpy.random.Generator"):
        baselines.q_learning(tr, R, GAMMA, 0)
    with pytest.raises(ValueError, match=r"gamma must be a number in \[0, 1\), got 1.0"):
        baselines.q_learning(tr, R, 1.0, rng)


@pytest.mark.parametrize(
    "make, match",
    [
        (lambda: QLearningConfig(passes=0), r"passes must be a whole number in \[1, 10,000\], got 0"),
        (lambda: QLearningConfig(passes=10**9), r"passes must be a whole number in \[1, 10,000\], got 1000000000"),
        (lambda: FQIConfig(n_estimators=0), r"n_estimators must be a whole number in \[1, 10,000\], got 0"),
        (lambda: FQIConfig(iterations=2.5), r"iterations must be a whole number in \[1, 10,000\], got 2.5"),
        (lambda: FQIConfig(min_samples_leaf=0), r"min_samples_leaf must be a whole number in \[1, 10,000,000\], got 0"),
        (lambda: FQIConfig(backend="gpu"), r"Unknown FQI backend 'gpu'; allowed: fast, pairs, rows"),
    ],
)
def test_rejects_bad_configs(make, match):
    with pytest.raises(ValueError, match=match):
        make()


def test_rejects_mismatched_kernels():
    rng = np.random.default_rng(0)
    Ps = rng.dirichlet(np.ones(3), size=(3, 2))
    Pt = rng.dirichlet(np.ones(4), size=(4, 2))
    with pytest.raises(ValueError, match="Ps has shape .* but Pt has .*; they must match"):
        baselines.over_conservative_radius(Ps, Pt, 0.1)
    with pytest.raises(ValueError, match="a TV radius must be nonnegative"):
        baselines.over_conservative_radius(Ps, Ps, -0.1)
