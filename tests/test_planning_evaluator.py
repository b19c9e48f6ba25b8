"""planning.PolicyEvaluator: the same numbers as planning.evaluate, and a warm start that changes nothing."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ibe_core import kernels, planning
from tests.test_planning import random_mdp


def _policy(rng, S, A, stochastic):
    if not stochastic:
        return rng.integers(0, A, S)
    pi = rng.random((S, A))
    return pi / pi.sum(axis=1, keepdims=True)


@settings(max_examples=60)
@given(st.integers(0, 2**32 - 1), st.integers(1, 40), st.integers(1, 4), st.sampled_from([0.0, 0.1, 0.3]),
       st.sampled_from([0.5, 0.9, 0.95]), st.booleans(), st.booleans())
def test_evaluator_is_evaluate(seed, S, A, radius, gamma, stochastic, ties):
    rng = np.random.default_rng(seed)
    P, R = random_mdp(rng, S, A, ties=ties)
    evaluator = planning.PolicyEvaluator(P, R, gamma, radius)
    for _ in range(3):  # one evaluator, several policies: each is what a fresh evaluate gives
        pi = _policy(rng, S, A, stochastic)
        assert np.array_equal(evaluator(pi), planning.evaluate(pi, P, R, gamma, radius))


@settings(max_examples=80)
@given(st.integers(0, 2**32 - 1), st.integers(2, 60), st.integers(1, 5), st.sampled_from([0.05, 0.1, 0.3, 1.0]),
       st.sampled_from([0.5, 0.9, 0.95]), st.booleans(), st.booleans())
def test_robust_start_from_nominal_values_gives_the_same_values(seed, S, A, radius, gamma, stochastic, ties):
    rng = np.random.default_rng(seed)
    P, R = random_mdp(rng, S, A, ties=ties)
    pi = _policy(rng, S, A, stochastic)
    nominal = planning.evaluate(pi, P, R, gamma)
    cold = planning.evaluate(pi, P, R, gamma, radius)
    warm = planning.PolicyEvaluator(P, R, gamma, radius)(pi, start=nominal)
    scale = max(1.0, float(np.abs(cold).max()))
    assert np.abs(warm - cold).max() <= 1e-12 * scale


def test_a_start_leaves_a_nominal_or_sparse_evaluation_alone():
    rng = np.random.default_rng(3)
    P, R = random_mdp(rng, 30, 3, sparse=True)
    pi = rng.integers(0, 3, 30)
    start = rng.normal(size=30) * 10
    assert np.array_equal(planning.PolicyEvaluator(P, R, 0.9)(pi, start=start), planning.evaluate(pi, P, R, 0.9))
    Ps = kernels.to_sparse(P)
    robust = planning.PolicyEvaluator(Ps, R, 0.9, 0.2)
    assert np.array_equal(robust(pi, start=start), planning.evaluate(pi, Ps, R, 0.9, 0.2))


def test_the_start_does_not_change_and_is_checked():
    rng = np.random.default_rng(4)
    P, R = random_mdp(rng, 8, 2)
    evaluator = planning.PolicyEvaluator(P, R, 0.9, 0.1)
    start = np.ones(8)
    evaluator(np.zeros(8, dtype=int), start=start)
    assert np.array_equal(start, np.ones(8))
    with pytest.raises(ValueError, match="start has shape"):
        evaluator(np.zeros(8, dtype=int), start=np.ones(7))
    with pytest.raises(ValueError, match="policy"):
        evaluator(np.full(8, 5))
    with pytest.raises(ValueError, match="gamma"):
        planning.PolicyEvaluator(P, R, 1.5)


def test_threads_sharing_an_evaluator_get_each_their_own_values():
    # the dashboard's sessions share one evaluator per problem and radius; its worst case keeps state
    from concurrent.futures import ThreadPoolExecutor

    rng = np.random.default_rng(11)
    S, A = 300, 3
    P, R = random_mdp(rng, S, A, ties=False)
    evaluator = planning.PolicyEvaluator(P, R, 0.95, 0.2)
    policies = [rng.integers(0, A, S) for _ in range(16)]
    expected = [planning.evaluate(pi, P, R, 0.95, 0.2) for pi in policies]
    with ThreadPoolExecutor(4) as pool:
        got = list(pool.map(evaluator, policies * 3))
    for k, V in enumerate(got):
        assert np.array_equal(V, expected[k % len(policies)]), k
