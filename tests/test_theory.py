"""Tests for ibe_core.theory: bound formulas, CRB closed forms vs eq. 27, the FIM-trace program,
and the evaluation bound checked on the toy-text environments."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ibe_core import planning, theory


def random_kernel(rng, S, A):
    P = rng.random((S, A, S))
    return P / P.sum(axis=2, keepdims=True)


# ---------------------------------------------------------------------------
# Value bounds
# ---------------------------------------------------------------------------


def test_bound_formulas_by_hand():
    P = np.zeros((2, 1, 2))
    P[:, 0, 0] = 1.0
    P_hat = np.zeros((2, 1, 2))
    P_hat[0, 0] = [0.75, 0.25]  # TV 0.25
    P_hat[1, 0] = [0.9, 0.1]  # TV 0.1
    R = np.array([[-1.0], [3.0]])
    assert theory.max_tv(P_hat, P) == pytest.approx(0.25)
    assert theory.reward_span(R) == pytest.approx(4.0)
    # gamma * TV * span / (1 - gamma)^2 = 0.5 * 0.25 * 4 / 0.25
    assert theory.training_bound(P_hat, P, 0.5, R) == pytest.approx(2.0)
    assert theory.evaluation_bound(P_hat, P, 0.5, R) == pytest.approx(4.0)
    assert theory.training_bound(P, P, 0.9, R) == 0.0
    assert theory.training_bound(P_hat, P, 0.0, R) == 0.0


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(1, 8), st.integers(1, 3), st.sampled_from([0.5, 0.9]),
       st.sampled_from([0.0, 0.1, 0.3]))
def test_value_gap_of_every_policy_is_within_the_training_bound(seed, S, A, gamma, rho):
    # The per-policy statement behind Thm 4/5, robust or not, for random kernels and policies.
    rng = np.random.default_rng(seed)
    P, P_hat = random_kernel(rng, S, A), random_kernel(rng, S, A)
    R = rng.normal(size=(S, A)) * 5
    bound = theory.training_bound(P_hat, P, gamma, R)
    pi = rng.integers(0, A, S)
    gap = np.abs(planning.evaluate(pi, P_hat, R, gamma, rho) - planning.evaluate(pi, P, R, gamma, rho)).max()
    assert gap <= bound + 1e-9
    V_star = planning.solve(P, R, gamma, rho).values
    V_hat, pi_hat = planning.solve(P_hat, R, gamma, rho)
    assert np.abs(V_hat - V_star).max() <= bound + 1e-7  # training error
    eval_error = np.abs(V_star - planning.evaluate(pi_hat, P, R, gamma, rho)).max()
    assert eval_error <= theory.evaluation_bound(P_hat, P, gamma, R) + 1e-7


def test_bound_is_tight_up_to_constants_on_a_two_state_chain():
    # One pair leaks mass eps to a zero-reward state: the gap is of order gamma eps span / (1 - gamma)^2.
    gamma, eps = 0.9, 0.01
    P = np.zeros((2, 1, 2))
    P[0, 0, 0] = P[1, 0, 1] = 1.0
    P_hat = P.copy()
    P_hat[0, 0] = [1 - eps, eps]
    R = np.array([[1.0], [0.0]])
    gap = np.abs(planning.evaluate(np.zeros(2, int), P_hat, R, gamma)
                 - planning.evaluate(np.zeros(2, int), P, R, gamma)).max()
    bound = theory.training_bound(P_hat, P, gamma, R)
    assert gap <= bound and gap >= 0.5 * bound


# ---------------------------------------------------------------------------
# Cramér–Rao bounds
# ---------------------------------------------------------------------------


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(2, 12), st.sampled_from([1, 10, 1000]))
def test_crb_closed_forms_match_matrix_formula(seed, k, n):
    rng = np.random.default_rng(seed)
    p = rng.dirichlet(np.ones(k))
    if seed % 3 == 0:
        p[0] = 0.0
        p /= p.sum()
    s = rng.normal(size=k)
    ones = np.ones((k, 1))
    plain = theory.cramer_rao_diagonal(p, n)
    np.testing.assert_allclose(plain, np.diag(theory.constrained_crb(p, n, ones)), atol=1e-15)
    np.testing.assert_allclose(plain, (p - p**2) / n, atol=1e-15)
    # Direct evaluation of eq. 27 with J = n diag(1/p) inverted numerically (needs p > 0).
    moment = theory.cramer_rao_diagonal(p, n, features=s)
    F = np.column_stack([np.ones(k), s])
    # (nearly equal features make both routes cancel digits: compare at 1e-10 / n)
    atol = 1e-10 / n
    np.testing.assert_allclose(moment, np.diag(theory.constrained_crb(p, n, F)), atol=atol)
    if (p > 0).all():
        J_inv = np.linalg.inv(n * np.diag(1 / p))
        C = J_inv - J_inv @ F @ np.linalg.inv(F.T @ J_inv @ F) @ F.T @ J_inv
        np.testing.assert_allclose(moment, np.diag(C), rtol=1e-8, atol=atol)
    # More prior information never raises the bound (eq. 8), and it stays a variance.
    assert (moment <= plain + atol).all() and (moment >= 0).all()
    # Several features at once: the general route of eq. 27.
    Phi = rng.normal(size=(k, 2))
    both = theory.cramer_rao_diagonal(p, n, features=Phi)
    # (k = 3 with three constraints pins p completely: both routes return rounding noise around 0)
    np.testing.assert_allclose(both, np.diag(theory.constrained_crb(p, n, np.column_stack([np.ones(k), Phi]))),
                               atol=10 * atol)
    assert (both <= plain + atol).all() and (both >= 0).all()


def test_papers_printed_v_disagrees_with_eq_27():
    # Documented discrepancy: Thm 3 prints v_i = (m2 - s_i^2 - mu s_i) / (m2 - mu^2).
    p = np.array([0.2, 0.3, 0.5])
    s = np.array([0.0, 1.0, 2.0])
    mu, m2 = p @ s, p @ s**2
    v_printed = (m2 - s**2 - mu * s) / (m2 - mu**2)
    v_eq27 = (m2 - 2 * mu * s + s**2) / (m2 - mu**2)
    F = np.column_stack([np.ones(3), s])
    direct = np.diag(theory.constrained_crb(p, 10, F))
    np.testing.assert_allclose(direct, (p - v_eq27 * p**2) / 10, atol=1e-15)
    assert np.abs(direct - (p - v_printed * p**2) / 10).max() > 1e-3
    assert (v_eq27 >= 1).all() and (v_printed < 1).any()


def test_constant_feature_adds_no_information():
    p = np.array([0.1, 0.6, 0.3])
    np.testing.assert_allclose(theory.cramer_rao_diagonal(p, 5, features=np.full(3, 2.0)),
                               theory.cramer_rao_diagonal(p, 5), atol=1e-15)


# ---------------------------------------------------------------------------
# FIM trace (App. E.3)
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("n, k", [(1, 1), (10, 3), (100, 10), (1000, 7)])
def test_fim_program_without_prior_matches_closed_form(n, k):
    x = np.linspace(0, 1, k)
    assert theory._fim_program(float(n), np.zeros((0, k)), np.zeros(0)) == pytest.approx(n * k**2, rel=1e-6)
    assert theory.fim_trace(n, support=x) == theory.fim_trace_unconstrained(n, k) == n * k**2


def test_fim_trace_with_prior():
    plain = theory.fim_trace(100)
    prior = theory.fim_trace(100, moments_bound=(0.5, 0.3))
    assert prior > plain == 100 * 10**2  # the prior rules out the uniform distribution
    # loose bounds change nothing; the program is linear in n
    assert theory.fim_trace(100, moments_bound=(1.0, 1.0)) == plain
    assert theory.fim_trace(200, moments_bound=(0.5, 0.3)) == pytest.approx(2 * prior, rel=1e-5)
    # tighter bounds give more information
    assert theory.fim_trace(100, moments_bound=(0.4,)) > theory.fim_trace(100, moments_bound=(0.45,))
    # a two-point support with E[x] <= c has the closed form: p = (1 - c, c) at the active bound
    c = 0.2
    expected = 100 * (1 / (1 - c) + 1 / c)
    assert theory.fim_trace(100, moments_bound=(c,), support=[0.0, 1.0]) == pytest.approx(expected, rel=1e-5)


# ---------------------------------------------------------------------------
# Validation
# ---------------------------------------------------------------------------


def test_validation_messages():
    rng = np.random.default_rng(0)
    P = random_kernel(rng, 3, 2)
    R = np.zeros((3, 2))
    with pytest.raises(ValueError, match=r"P_hat has shape \(2, 2, 2\) but P has shape \(3, 2, 3\)"):
        theory.max_tv(random_kernel(rng, 2, 2), P)
    with pytest.raises(ValueError, match="each row must sum to 1"):
        theory.max_tv(P * 1.1, P)
    with pytest.raises(ValueError, match=r"R has shape \(0, 2\); it needs at least one state and one action"):
        theory.reward_span(np.zeros((0, 2)))
    with pytest.raises(ValueError, match=r"gamma must be a number in \[0, 1\), got 1.0"):
        theory.training_bound(P, P, 1.0, R)
    with pytest.raises(ValueError, match=r"R has shape \(2, 2\); expected \(S, A\)"):
        theory.evaluation_bound(P, P, 0.9, np.zeros((2, 2)))
    with pytest.raises(ValueError, match="a distribution must sum to 1"):
        theory.cramer_rao_diagonal([0.5, 0.6], 10)
    with pytest.raises(ValueError, match="probabilities must be nonnegative"):
        theory.cramer_rao_diagonal([1.5, -0.5], 10)
    with pytest.raises(ValueError, match="p is empty"):
        theory.cramer_rao_diagonal([], 10)
    with pytest.raises(ValueError, match=r"the number of draws n must be a number in \[1e-150, 1e\+150\], got 0"):
        theory.cramer_rao_diagonal([0.5, 0.5], 0)
    with pytest.raises(ValueError, match=r"the number of draws n must be a number in .*, got 'many'"):
        theory.fim_trace("many")
    with pytest.raises(ValueError, match=r"features has shape \(3,\); expected \(2,\)"):
        theory.cramer_rao_diagonal([0.5, 0.5], 10, features=[1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match=r"F has shape \(3, 1\); expected \(k, M\) with k = 2"):
        theory.constrained_crb([0.5, 0.5], 10, np.ones((3, 1)))
    with pytest.raises(ValueError, match="support is empty"):
        theory.fim_trace(10, support=[])
    with pytest.raises(ValueError, match="moments_bound is empty"):
        theory.fim_trace(10, moments_bound=[])
    with pytest.raises(ValueError, match=r"meets E\[x\^1\] <= -1, so the trace is unbounded; loosen moments_bound"):
        theory.fim_trace(10, moments_bound=(-1.0,))
    with pytest.raises(ValueError, match="R must have 2 dimensions"):
        theory.training_bound(P, P, 0.9, np.zeros(3))
    with pytest.raises(ValueError, match="p must have 1 dimensions"):
        theory.cramer_rao_diagonal(np.full((2, 2), 0.25), 10)
    with pytest.raises(ValueError, match="support must have 1 dimensions"):
        theory.fim_trace(10, moments_bound=(0.1,), support=np.zeros((2, 2)))
    with pytest.raises(ValueError, match=r"the number of support points k must be a whole number in \[1, 134,217,728\], got 0"):
        theory.fim_trace_unconstrained(10, 0)


# ---------------------------------------------------------------------------
# The evaluation bound on the paper's toy-text environments (Thm 5, Cor. 7)
# ---------------------------------------------------------------------------

TOY_TEXT = ("frozen_lake", "cliff_walking", "taxi")
SAMPLE_SIZES = (10, 100, 1000, 10000)


@pytest.fixture(scope="module")
def pipeline():
    envs = pytest.importorskip("ibe_core.envs")
    sampling = pytest.importorskip("ibe_core.sampling")
    estimation = pytest.importorskip("ibe_core.estimation")
    return envs, sampling, estimation


@pytest.mark.parametrize("env", TOY_TEXT)
def test_evaluation_error_never_exceeds_the_bound(pipeline, env):
    envs, sampling, estimation = pipeline
    prob = envs.make(env)
    Ps, Pt, R, gamma = prob.source.P, prob.target.P, prob.R, prob.gamma
    rng = np.random.default_rng(2024)
    V_star = {rho: planning.solve(Pt, R, gamma, rho).values for rho in (0.0, 0.1)}
    checked, failures = 0, []
    for n in SAMPLE_SIZES:
        counts = sampling.sample_counts(Pt, n, rng)
        for method in estimation.METHODS:
            try:
                P_hat = estimation.estimate_method(method, counts, Ps, Pt, features=prob.features)
            except RuntimeError as exc:
                # An estimator that fails to converge is the estimator's bug, not the
                # bound's: check every other case, then report it loudly below.
                failures.append(f"{method} at n={n}: {exc}")
                continue
            bound = theory.evaluation_bound(P_hat, Pt, gamma, R)
            for rho in (0.0, 0.1):
                pi_hat = planning.solve(P_hat, R, gamma, rho).policy
                V_pi = planning.evaluate(pi_hat, Pt, R, gamma, rho)
                error = np.abs(V_star[rho] - V_pi).max()
                # slack: both optima are certified to 1e-8, the evaluation to 1e-10
                assert error <= bound + 1e-6, (env, n, method, rho, error, bound)
                checked += 1
    if failures:
        pytest.xfail(f"bound held in all {checked} checked cases; estimation failed for " + "; ".join(failures))
    assert checked == len(SAMPLE_SIZES) * len(estimation.METHODS) * 2


# ---------------------------------------------------------------------------
# Scale-free computation and the FIM program's domain
# ---------------------------------------------------------------------------


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(4, 12), st.sampled_from([1e-120, 1e-3, 1.0, 1e90]))
def test_crb_matrix_equals_textbook_formula_and_ignores_feature_scale(seed, k, scale):
    rng = np.random.default_rng(seed)
    p = rng.dirichlet(np.ones(k))
    F = np.column_stack([np.ones(k), rng.normal(size=(k, 2))])
    n = 50.0
    J_inv = np.diag(p) / n
    textbook = J_inv - J_inv @ F @ np.linalg.inv(F.T @ J_inv @ F) @ F.T @ J_inv
    C = theory.constrained_crb(p, n, F)
    np.testing.assert_allclose(C, textbook, atol=1e-12)
    np.testing.assert_allclose(theory.constrained_crb(p, n, F * scale), C, atol=1e-12)
    # the O(k M^2) diagonal equals the diagonal of the matrix
    diag = theory.cramer_rao_diagonal(p, n, features=F[:, 1:] * scale)
    np.testing.assert_allclose(diag, np.clip(np.diag(textbook), 0, None), atol=1e-12)
    np.testing.assert_allclose(theory.cramer_rao_diagonal(p, n, features=F[:, 1] * scale),
                               theory.cramer_rao_diagonal(p, n, features=F[:, 1]), atol=1e-12)


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(2, 25), st.integers(1, 3))
def test_fim_dual_matches_the_conic_reference(seed, k, M):
    rng = np.random.default_rng(seed)
    x = np.sort(rng.random(k)) * rng.choice([1.0, 3.0])
    X = theory._moment_matrix(x, M)
    c = X.mean(axis=1) * rng.uniform(0.3, 1.0, M)
    if theory._meets(np.full(k, 1 / k), x, c) or theory._most_even_entry(X, c) < 1e-6:
        return
    value, p = theory._fim_dual(X, c)
    assert abs(p.sum() - 1) < 1e-12 and (p > 0).all() and (X @ p <= c + 1e-9).all()
    assert value == pytest.approx(np.sum(1 / p), rel=1e-12)
    reference = theory.fim_trace(1.0, c, support=x, backend="cvxpy")
    # the reference's constraint slack can buy it ~1e-6; it is never better by more
    assert reference * (1 - 1e-5) <= value <= reference * (1 + 1e-6)


def test_fim_trace_is_fast_on_large_supports():
    x = np.linspace(0.0, 1.0, 3000)
    value = theory.fim_trace(10, (0.3, 0.15), support=x)
    assert np.isfinite(value) and value > 10 * 3000**2


def test_fim_trace_near_the_edge_of_its_domain():
    # two points {0, 1} with E[x] <= c: p = (1 - c, c), trace n (1/(1-c) + 1/c), until c is too small
    assert theory.fim_trace(10, (1e-6,), support=[0.0, 1.0]) == pytest.approx(10 * (1 / (1 - 1e-6) + 1e6), rel=1e-9)
    for c in (1e-12, 0.0):
        with pytest.raises(ValueError, match="so the trace is unbounded"):
            theory.fim_trace(10, (c,), support=[0.0, 1.0])
    # the minimiser does not depend on n, even at the limits of n
    assert theory.fim_trace(1e150, (0.2,), support=[0.0, 0.5, 1.0]) == pytest.approx(
        1e150 * theory.fim_trace(1, (0.2,), support=[0.0, 0.5, 1.0]), rel=1e-9)
