"""Tests for ibe_core.planning: fast solvers against LPs and obviously-correct twins."""
from __future__ import annotations

import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import linprog

from ibe_core import planning
from ibe_core._planning import TVModel, solvers

SETTINGS = settings(max_examples=60, deadline=None)


# ---------------------------------------------------------------------------
# Random instances and slow twins
# ---------------------------------------------------------------------------


def random_mdp(rng, S, A, sparse=False, ties=False):
    P = rng.random((S, A, S))
    if sparse:
        P *= rng.random((S, A, S)) < 0.4
        P[np.arange(S), :, rng.integers(0, S, S)] += 0.1  # every row keeps some mass
    P /= P.sum(axis=2, keepdims=True)
    R = rng.integers(-2, 3, (S, A)).astype(float) if ties else rng.normal(size=(S, A))
    return P, R


def random_radius(rng, S, A):
    kind = rng.integers(0, 4)
    if kind == 0:
        return 0.0
    if kind == 1:
        return float(rng.choice([0.05, 0.1, 0.3, 0.7]))
    if kind == 2:
        return float(rng.choice([1.0, 1.5]))
    return rng.choice([0.0, 0.05, 0.2, 0.6, 1.0, 2.0], size=(S, A))


def sigma_lp(p, V, rho):
    """min q.V over q in the simplex with 1/2 ||q - p||_1 <= rho, as an LP in (q, u), u >= |q - p|."""
    S = p.size
    c = np.concatenate([V, np.zeros(S)])
    eye = np.eye(S)
    A_ub = np.block([[eye, -eye], [-eye, -eye], [np.zeros((1, S)), np.ones((1, S))]])
    b_ub = np.concatenate([p, -p, [2 * rho]])
    A_eq = np.concatenate([np.ones(S), np.zeros(S)])[None]
    res = linprog(c, A_ub=A_ub, b_ub=b_ub, A_eq=A_eq, b_eq=[1.0], bounds=[(0, None)] * (2 * S), method="highs")
    assert res.status == 0
    return res.fun


def sigma_sorted(P, V, rho):
    """Twin of worst_case_tv: sort every row, remove mass greedily from the top."""
    rho = np.minimum(np.broadcast_to(rho, P.shape[:2]), 1.0)
    order = np.argsort(-V)
    Ps = P[..., order]
    before = np.cumsum(Ps, axis=-1) - Ps
    w = np.clip(rho[..., None] - before, 0.0, Ps)
    return P @ V - w @ (V[order] - V.min())


def sweeps_to_1e13(R, gamma):
    """Sweeps from V = 0 after which ||V_n - V*|| <= gamma^n max|R| / (1 - gamma) <= 1e-13."""
    if gamma == 0:
        return 1
    scale = (np.abs(R).max() + 1.0) / (1 - gamma)
    return int(np.ceil(np.log(1e-13 / scale) / np.log(gamma))) + 1


def robust_vi_twin(P, R, gamma, radius):
    """Plain robust value iteration run to ~1e-13."""
    V = np.zeros(P.shape[0])
    for _ in range(sweeps_to_1e13(R, gamma)):
        V = (R + gamma * sigma_sorted(P, V, radius)).max(axis=1)
    return V


def robust_eval_twin(pi, P, R, gamma, radius):
    """Algorithm 2 with the sorted twin, run to ~1e-12."""
    S, A = R.shape
    pi = np.eye(A)[pi] if pi.ndim == 1 else pi
    V = np.zeros(S)
    for _ in range(sweeps_to_1e13(R, gamma)):
        V = (pi * (R + gamma * sigma_sorted(P, V, radius))).sum(axis=1)
    return V


def mdp_lp(P, R, gamma):
    """min sum V s.t. V(s) >= R[s,a] + gamma P[s,a].V for every pair."""
    S, A = R.shape
    A_ub = gamma * P.reshape(S * A, S) - np.repeat(np.eye(S), A, axis=0)
    res = linprog(np.ones(S), A_ub=A_ub, b_ub=-R.reshape(S * A), bounds=[(None, None)] * S, method="highs")
    assert res.status == 0
    return res.x


def robust_eval_lp(pi, P, R, gamma, rho):
    """max sum V s.t. V(s) <= r_pi(s) + gamma sum_a pi(a|s) sigma_{s,a}(V), with sigma in dual form.

    sigma(V) = max_{mu >= 0} p.(V - mu) - rho span(V - mu) (paper eq. 34); the
    feasible V are those below T_pi V, whose largest element is the robust
    value.  Variables: V (S), mu (A' x S), top t (A'), bottom b (A') for the
    pairs A' used by the policy.
    """
    S, A = R.shape
    pairs = [(s, a) for s in range(S) for a in range(A) if pi[s, a] > 0]
    n = len(pairs)
    nv = S + n * S + 2 * n

    def iv():
        return slice(0, S)

    def imu(k):
        return slice(S + k * S, S + (k + 1) * S)

    def it(k):
        return S + n * S + k

    def ib(k):
        return S + n * S + n + k

    rows, rhs = [], []
    # V(s) - gamma sum_k pi [p.(V - mu_k) - rho (t_k - b_k)] <= r_pi(s)
    for s in range(S):
        row = np.zeros(nv)
        row[s] += 1.0
        for k, (s2, a) in enumerate(pairs):
            if s2 != s:
                continue
            w = gamma * pi[s, a]
            row[iv()] -= w * P[s, a]
            row[imu(k)] += w * P[s, a]
            row[it(k)] += w * rho[s, a]
            row[ib(k)] -= w * rho[s, a]
        rows.append(row)
        rhs.append((pi[s] * R[s]).sum())
    for k in range(n):
        for j in range(S):
            row = np.zeros(nv)  # V_j - mu_kj - t_k <= 0
            row[j] = 1.0
            row[imu(k).start + j] = -1.0
            row[it(k)] = -1.0
            rows.append(row)
            rhs.append(0.0)
            row = np.zeros(nv)  # b_k - V_j + mu_kj <= 0
            row[j] = -1.0
            row[imu(k).start + j] = 1.0
            row[ib(k)] = 1.0
            rows.append(row)
            rhs.append(0.0)
    c = np.zeros(nv)
    c[:S] = -1.0
    bounds = [(None, None)] * S + [(0, None)] * (n * S) + [(None, None)] * (2 * n)
    res = linprog(c, A_ub=np.array(rows), b_ub=np.array(rhs), bounds=bounds, method="highs")
    assert res.status == 0
    return res.x[:S]


instance = st.tuples(st.integers(0, 2**32 - 1), st.integers(1, 7), st.integers(1, 3))


# ---------------------------------------------------------------------------
# worst_case_tv
# ---------------------------------------------------------------------------


@SETTINGS
@given(instance, st.booleans(), st.booleans())
def test_worst_case_tv_matches_lp(inst, sparse, ties):
    seed, S, A = inst
    rng = np.random.default_rng(seed)
    P, _ = random_mdp(rng, S, A, sparse=sparse)
    V = rng.integers(-2, 3, S).astype(float) if ties else rng.normal(size=S) * 10
    rho = random_radius(rng, S, A)
    sigma = planning.worst_case_tv(P, V, rho)
    rho_sa = np.broadcast_to(rho, (S, A))
    ref = np.array([[sigma_lp(P[s, a], V, rho_sa[s, a]) for a in range(A)] for s in range(S)])
    np.testing.assert_allclose(sigma, ref, atol=1e-8 * (1 + np.abs(V).max()))
    assert (sigma >= V.min() - 1e-12).all() and (sigma <= P @ V + 1e-12).all()


@SETTINGS
@given(st.integers(0, 2**32 - 1), st.integers(2, 60), st.integers(1, 4))
def test_worst_case_tv_matches_sorted_twin_larger(seed, S, A):
    # Larger instances exercise the top-K gathering and its doubling.
    rng = np.random.default_rng(seed)
    P, _ = random_mdp(rng, S, A, sparse=bool(seed % 2))
    V = rng.normal(size=S)
    rho = random_radius(rng, S, A)
    np.testing.assert_allclose(planning.worst_case_tv(P, V, rho), sigma_sorted(P, V, rho), atol=1e-12)


def test_worst_case_tv_edge_radii():
    rng = np.random.default_rng(0)
    P, _ = random_mdp(rng, 6, 2)
    V = rng.normal(size=6)
    np.testing.assert_allclose(planning.worst_case_tv(P, V, 0.0), P @ V, atol=1e-14)
    np.testing.assert_allclose(planning.worst_case_tv(P, V, 1.0), np.full((6, 2), V.min()), atol=1e-14)
    np.testing.assert_allclose(planning.worst_case_tv(P, V, 5.0), np.full((6, 2), V.min()), atol=1e-14)
    # A deterministic row moves exactly rho of its mass to the worst state.
    P1 = np.zeros((2, 1, 2))
    P1[:, 0, 1] = 1.0
    assert planning.worst_case_tv(P1, np.array([0.0, 10.0]), 0.25)[0, 0] == pytest.approx(7.5)


# ---------------------------------------------------------------------------
# solve
# ---------------------------------------------------------------------------


@SETTINGS
@given(instance, st.sampled_from([0.0, 0.5, 0.9, 0.95]))
def test_solve_matches_mdp_lp(inst, gamma):
    seed, S, A = inst
    rng = np.random.default_rng(seed)
    P, R = random_mdp(rng, S, A, sparse=bool(seed % 2), ties=bool(seed % 3 == 0))
    res = planning.solve(P, R, gamma)
    assert res.converged
    np.testing.assert_allclose(res.values, mdp_lp(P, R, gamma), atol=1e-7)
    # the policy is greedy: its exact value is optimal to the certificate
    assert np.abs(planning.evaluate(res.policy, P, R, gamma) - res.values).max() <= 1e-7


@SETTINGS
@given(st.integers(0, 2**32 - 1), st.integers(1, 30), st.integers(1, 4), st.sampled_from([0.0, 0.5, 0.9, 0.95]))
def test_robust_solve_matches_value_iteration_twin(seed, S, A, gamma):
    rng = np.random.default_rng(seed)
    P, R = random_mdp(rng, S, A, sparse=bool(seed % 2), ties=bool(seed % 3 == 0))
    rho = random_radius(rng, S, A)
    res = planning.solve(P, R, gamma, rho, tol=1e-9)
    assert res.converged and res.residual <= 1e-9 * (1 - gamma)
    np.testing.assert_allclose(res.values, robust_vi_twin(P, R, gamma, rho), atol=1e-9)
    # the returned policy is robust-optimal (its robust value is V* up to the tolerance)
    V_pi = robust_eval_twin(res.policy, P, R, gamma, rho)
    assert np.abs(V_pi - res.values).max() <= 1e-8


def test_value_iteration_agrees_with_solve():
    rng = np.random.default_rng(3)
    P, R = random_mdp(rng, 12, 3)
    for rho in (0.0, 0.2):
        a = planning.solve(P, R, 0.9, rho)
        b = planning.value_iteration(P, R, 0.9, rho)
        assert a.converged and b.converged
        assert np.abs(a.values - b.values).max() <= 2e-8
        assert b.sweeps == b.iterations > a.sweeps


def test_textbook_two_state_mdp():
    # state 0: "stay" pays 1, "go" moves to 1 for 0; state 1: "stay" pays 2, "go" moves to 0 for 0.
    P = np.zeros((2, 2, 2))
    P[0, 0, 0] = P[0, 1, 1] = P[1, 0, 1] = P[1, 1, 0] = 1.0
    R = np.array([[1.0, 0.0], [2.0, 0.0]])
    V, pi = planning.solve(P, R, 0.9)
    np.testing.assert_allclose(V, [18.0, 20.0], atol=1e-8)  # V1 = 2/(1-g), V0 = g V1
    np.testing.assert_array_equal(pi, [1, 0])
    # Robust, rho = 0.1: V0 = g(0.9 V1 + 0.1 V0), V1 = 2 + g(0.9 V1 + 0.1 V0)
    # => V1 = 2 * 0.91 / 0.1 = 18.2, V0 = 0.81 V1 / 0.91 = 16.2.
    V, pi = planning.solve(P, R, 0.9, 0.1)
    np.testing.assert_allclose(V, [16.2, 18.2], atol=1e-8)
    np.testing.assert_array_equal(pi, [1, 0])


@SETTINGS
@given(instance, st.sampled_from([0.5, 0.9]))
def test_robust_value_properties(inst, gamma):
    seed, S, A = inst
    rng = np.random.default_rng(seed)
    P, R = random_mdp(rng, S, A, sparse=bool(seed % 2))
    nominal = planning.solve(P, R, gamma).values
    np.testing.assert_allclose(planning.solve(P, R, gamma, 0.0).values, nominal, atol=1e-12)
    previous = nominal
    for rho in (0.05, 0.1, 0.3, 0.6, 1.0):
        V = planning.solve(P, R, gamma, rho).values
        assert (V <= previous + 2e-8).all()  # robust <= nominal, non-increasing in the radius
        previous = V
    # radius >= 1: every next state is the worst one, V(s) = max_a R + gamma min V
    r_max = R.max(axis=1)
    expected = r_max + gamma * r_max.min() / (1 - gamma)
    for rho in (1.0, 3.0):
        np.testing.assert_allclose(planning.solve(P, R, gamma, rho).values, expected, atol=1e-8)


def test_per_pair_radius():
    rng = np.random.default_rng(7)
    P, R = random_mdp(rng, 15, 3)
    rho = rng.uniform(0, 0.4, (15, 3))
    rho[0] = 0.0
    res = planning.solve(P, R, 0.9, rho)
    np.testing.assert_allclose(res.values, robust_vi_twin(P, R, 0.9, rho), atol=1e-8)
    lo = planning.solve(P, R, 0.9, rho.max()).values
    hi = planning.solve(P, R, 0.9, rho.min()).values
    assert (lo <= res.values + 1e-8).all() and (res.values <= hi + 1e-8).all()


def test_plan_result_unpacks_and_is_frozen():
    rng = np.random.default_rng(1)
    P, R = random_mdp(rng, 5, 2)
    res = planning.solve(P, R, 0.8, 0.1)
    V, pi = res
    assert V is res.values and pi is res.policy
    assert V.shape == (5,) and pi.shape == (5,) and pi.dtype == np.int64
    assert isinstance(res.iterations, int) and res.converged is True
    with pytest.raises(AttributeError):
        res.values = V  # type: ignore[misc]


def test_max_iter_too_small_warns_and_flags():
    rng = np.random.default_rng(2)
    P, R = random_mdp(rng, 40, 4)
    for solver in (planning.solve, planning.value_iteration):
        with pytest.warns(RuntimeWarning, match="increase max_iter"):
            res = solver(P, R, 0.95, 0.1, max_iter=1)
        assert not res.converged and res.iterations == 1
        assert res.residual > 1e-8 * 0.05
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert planning.solve(P, R, 0.95, 0.1).converged


def test_gamma_zero_is_myopic():
    rng = np.random.default_rng(4)
    P, R = random_mdp(rng, 6, 3)
    V, pi = planning.solve(P, R, 0.0, 0.3)
    np.testing.assert_allclose(V, R.max(axis=1))
    np.testing.assert_array_equal(pi, R.argmax(axis=1))


def test_solve_is_certified_on_a_large_dense_mdp():
    rng = np.random.default_rng(5)
    P, R = random_mdp(rng, 240, 5)
    res = planning.solve(P, R, 0.9, 0.1)
    assert res.converged and res.residual <= 1e-8 * 0.1
    # an independent check of the residual with the sorted twin
    TV = (R + 0.9 * sigma_sorted(P, res.values, 0.1)).max(axis=1)
    assert np.abs(TV - res.values).max() <= 1e-9


# ---------------------------------------------------------------------------
# evaluate and performance
# ---------------------------------------------------------------------------


@SETTINGS
@given(instance, st.sampled_from([0.0, 0.6, 0.9]), st.booleans())
def test_evaluate_matches_linear_solve(inst, gamma, stochastic):
    seed, S, A = inst
    rng = np.random.default_rng(seed)
    P, R = random_mdp(rng, S, A)
    pi = rng.dirichlet(np.ones(A), S) if stochastic else rng.integers(0, A, S)
    probs = pi if stochastic else np.eye(A)[pi]
    P_pi = np.einsum("sa,sat->st", probs, P)
    r_pi = (probs * R).sum(axis=1)
    expected = np.linalg.solve(np.eye(S) - gamma * P_pi, r_pi)
    np.testing.assert_allclose(planning.evaluate(pi, P, R, gamma), expected, atol=1e-10)


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(1, 5), st.integers(1, 2), st.booleans())
def test_robust_evaluate_matches_lp(seed, S, A, stochastic):
    rng = np.random.default_rng(seed)
    P, R = random_mdp(rng, S, A, sparse=bool(seed % 2))
    gamma = 0.8
    rho = np.broadcast_to(random_radius(rng, S, A), (S, A))
    pi = rng.dirichlet(np.ones(A), S) if stochastic else np.eye(A)[rng.integers(0, A, S)]
    V = planning.evaluate(pi, P, R, gamma, rho)
    np.testing.assert_allclose(V, robust_eval_lp(pi, P, R, gamma, rho), atol=1e-7)
    np.testing.assert_allclose(V, robust_eval_twin(pi, P, R, gamma, rho), atol=1e-9)


def test_robust_evaluate_of_optimal_policy_is_optimal_value():
    rng = np.random.default_rng(6)
    P, R = random_mdp(rng, 30, 4)
    V, pi = planning.solve(P, R, 0.9, 0.15)
    np.testing.assert_allclose(planning.evaluate(pi, P, R, 0.9, 0.15), V, atol=1e-8)
    assert (planning.evaluate(pi, P, R, 0.9, 0.15) <= planning.evaluate(pi, P, R, 0.9) + 1e-10).all()


def test_performance_is_state_average():
    assert planning.performance(np.array([1.0, 2.0, 6.0])) == pytest.approx(3.0)


def test_operators_are_consistent():
    rng = np.random.default_rng(8)
    P, R = random_mdp(rng, 8, 3)
    V = rng.normal(size=8)
    q = planning.q_values(P, R, 0.9, V, 0.2)
    np.testing.assert_allclose(q, R + 0.9 * planning.worst_case_tv(P, V, 0.2))
    np.testing.assert_allclose(planning.bellman_operator(P, R, 0.9, V, 0.2), q.max(axis=1))
    np.testing.assert_array_equal(planning.greedy_policy(P, R, 0.9, V, 0.2), q.argmax(axis=1))


# ---------------------------------------------------------------------------
# validation
# ---------------------------------------------------------------------------


def _good():
    rng = np.random.default_rng(0)
    return random_mdp(rng, 3, 2)


@pytest.mark.parametrize(
    "change, match",
    [
        ({"P": np.full((3, 2, 3), 0.3)}, r"P\[0, 0\] sums to 0.9; each row must sum to 1"),
        ({"P": np.ones((3, 2, 4)) / 4}, "a kernel must have shape"),
        ({"R": np.zeros((2, 2))}, r"expected \(S, A\) = \(3, 2\)"),
        ({"R": np.full((3, 2), np.nan)}, "must be finite"),
        ({"gamma": 1.0}, r"gamma must be a number in \[0, 1\), got 1.0"),
        ({"gamma": "0.9"}, r"gamma must be a number in \[0, 1\), got '0.9'"),
        ({"gamma": 10**400}, r"gamma must be a number in \[0, 1\), got an integer of 401 digits"),
        ({"radius": -0.1}, "a TV radius must be nonnegative"),
        ({"radius": np.zeros((2, 2))}, "it must be a scalar or an"),
        ({"tol": 0.0}, r"tol must be a number in \(0, 1e\+150\], got 0.0"),
        ({"tol": "small"}, r"tol must be a number in \(0, 1e\+150\], got 'small'"),
        ({"max_iter": 0}, r"max_iter must be a whole number in \[1, 10,000,000\], got 0"),
        ({"max_iter": 2.5}, r"max_iter must be a whole number in \[1, 10,000,000\], got 2.5"),
    ],
)
@pytest.mark.parametrize("func", ["solve", "value_iteration", "evaluate"])
def test_validation_messages(func, change, match):
    P, R = _good()
    args = {"P": P, "R": R, "gamma": 0.9, "radius": 0.1, "tol": 1e-8, "max_iter": 100} | change
    with pytest.raises(ValueError, match=match):
        if func == "evaluate":
            planning.evaluate(np.zeros(3, dtype=int), **args)
        else:
            getattr(planning, func)(**args)


def test_operator_validation_messages():
    P, R = _good()
    with pytest.raises(ValueError, match=r"V has shape \(2,\); expected \(S,\) = \(3,\)"):
        planning.worst_case_tv(P, np.zeros(2), 0.1)
    with pytest.raises(ValueError, match="a TV radius must be nonnegative"):
        planning.worst_case_tv(P, np.zeros(3), -1.0)
    with pytest.raises(ValueError, match="each row must sum to 1"):
        planning.worst_case_tv(P * 2, np.zeros(3), 0.1)
    with pytest.raises(ValueError, match=r"V has shape \(4,\)"):
        planning.q_values(P, R, 0.9, np.zeros(4))
    with pytest.raises(ValueError, match="must have 1 dimensions"):
        planning.bellman_operator(P, R, 0.9, np.zeros((3, 1)))
    with pytest.raises(ValueError, match=r"gamma must be a number in \[0, 1\), got 1.5"):
        planning.greedy_policy(P, R, 1.5, np.zeros(3))
    with pytest.raises(ValueError, match=r"policy\[1\] = 5; actions must lie in \[0, 2\)"):
        planning.evaluate(np.array([0, 5, 1]), P, R, 0.9)
    with pytest.raises(ValueError, match="stochastic policy's rows"):
        planning.evaluate(np.full((3, 2), 0.4), P, R, 0.9)
    with pytest.raises(ValueError, match=r"policy\[1\] = 0.5; a deterministic policy must hold whole-number actions"):
        planning.evaluate(np.array([0.0, 0.5, 1.0]), P, R, 0.9)
    with pytest.raises(ValueError, match=r"policy has shape \(4,\); expected \(3,\) ints or \(3, 2\)"):
        planning.evaluate(np.zeros(4, dtype=int), P, R, 0.9)
    with pytest.raises(ValueError, match=r"tol must be a number in \(0, 1e\+150\], got inf"):
        planning.solve(P, R, 0.9, tol=float("inf"))
    with pytest.raises(ValueError, match="V is empty"):
        planning.performance(np.zeros(0))
    with pytest.raises(ValueError, match="must have 1 dimensions"):
        planning.performance(np.zeros((2, 2)))


# ---------------------------------------------------------------------------
# fallback paths stay exact
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("rho", [0.0, 0.2])
def test_the_iterative_path_for_large_state_spaces(monkeypatch, rho):
    rng = np.random.default_rng(9)
    P, R = random_mdp(rng, 12, 3)
    expected = planning.solve(P, R, 0.9, rho).values
    pi = rng.integers(0, 3, 12)
    expected_eval = planning.evaluate(pi, P, R, 0.9, rho)
    monkeypatch.setattr(solvers, "MAX_STATES_FOR_SOLVES", 5)  # pretend 12 states is large
    res = planning.solve(P, R, 0.9, rho)
    assert res.converged and res.solves == 0 and res.policy_sweeps > 0
    np.testing.assert_allclose(res.values, expected, atol=2e-8)
    np.testing.assert_allclose(planning.evaluate(pi, P, R, 0.9, rho), expected_eval, atol=1e-9)


def test_stalled_solver_falls_back_to_value_iteration(monkeypatch):
    rng = np.random.default_rng(10)
    P, R = random_mdp(rng, 25, 4)
    expected = robust_vi_twin(P, R, 0.9, 0.3)
    # One adversary step per exact evaluation cannot settle it, and a span that never falls is a stall.
    monkeypatch.setattr(solvers, "MAX_ADVERSARY_STEPS", 1)
    shift = solvers.macqueen_shift
    monkeypatch.setattr(solvers, "macqueen_shift", lambda d, gamma: (0.0, np.inf))
    res = planning.solve(P, R, 0.9, 0.3)
    assert res.converged and res.sweeps > res.policy_sweeps + 50  # value iteration finished it
    np.testing.assert_allclose(res.values, expected, atol=1e-8)
    monkeypatch.setattr(solvers, "macqueen_shift", shift)  # the evaluation's own iteration finishes it
    pi = rng.dirichlet(np.ones(4), 25)
    np.testing.assert_allclose(planning.evaluate(pi, P, R, 0.9, 0.3), robust_eval_twin(pi, P, R, 0.9, 0.3),
                               atol=1e-9)


@pytest.mark.parametrize("kernel", ["dense", "heavy"])
@pytest.mark.parametrize("radius", [0.1, 0.3, "per-pair"])
def test_sweep_hints_never_change_the_answer(kernel, radius):
    # One model reused across V's (as in value iteration): the depth hints of one
    # call (how deep to sum, how many top ranks to fold) must be re-checked, not
    # trusted, on the next.  Small perturbations keep the hints valid (the fold
    # path); fresh random V's, sorted V's and ties break them.
    rng = np.random.default_rng(11)
    S, A = 120, 3
    P, R = random_mdp(rng, S, A)
    if kernel == "heavy":  # a quarter of the rows: one heavy state and thin mass elsewhere
        h = S // 4
        P[:h] = 0.3 / S
        P[np.arange(h), :, rng.integers(0, S, h)] += 0.7
    rho = rng.uniform(0.05, 0.3, (S, A)) if radius == "per-pair" else np.full((S, A), radius)
    worst = TVModel(P, R, 0.9, rho).worst
    V0 = rng.normal(size=S)
    folded = 0
    for i in range(60):
        if i % 10 == 9:
            V0 = rng.normal(size=S) * 10  # the previous hints are now wrong
        V = V0 + rng.normal(size=S) * (0.3 if i % 3 else 0.0)
        if i % 11 == 5:
            V = np.sort(V)
        if i % 13 == 7:
            V = np.round(V)  # ties
        folded += worst._k0_hint > 1
        np.testing.assert_allclose(worst.sweep(V), sigma_sorted(P, V, rho).reshape(S * A), atol=1e-11)
    if kernel == "dense":
        assert folded > 10  # the fold of uncapped top ranks was exercised


# ---------------------------------------------------------------------------
# the cached worst kernel (same ranking of V -> one product with a stored kernel)
# ---------------------------------------------------------------------------


def value_sequence(rng, S, n):
    """Iterates that keep, nearly keep, or break their ranking, with and without ties."""
    V = rng.normal(size=S)
    for _ in range(n):
        kind = rng.integers(0, 8)
        if kind == 0:
            V = 0.7 * V + 0.3  # increasing map: the same ranking (rounding may merge values)
        elif kind == 1:
            V = V + rng.normal(size=S) * 10.0 ** rng.integers(-12, 0)  # small moves: a few ranks swap, or none
        elif kind == 2 and S > 1:
            i, j = rng.choice(S, 2, replace=False)
            V = V.copy()
            V[[i, j]] = V[[j, i]]
        elif kind == 3:
            V = np.round(V, int(rng.integers(0, 2)))  # ties
        elif kind == 4:
            V = rng.normal(size=S)
        elif kind == 5 and S > 1:
            V = V.copy()
            V[np.argmin(V)] = np.partition(V, 1)[1]  # a tie at the bottom, where the mass goes
        elif kind == 6:
            V = np.full(S, float(rng.normal()))  # all tied
        yield np.array(V)  # kind 7 (and the guards): the same V again


def assert_cached_sweeps_exact(rng, P, rho, n):
    """Drive one sweeper through a value sequence; every answer must match the uncached ones."""
    S, A, _ = P.shape
    model = TVModel(P, np.zeros((S, A)), 0.9, np.broadcast_to(rho, (S, A)))
    hits = 0
    for V in value_sequence(rng, S, n):
        hit = model.worst is not None and model.worst._built and model.worst.same_ranking(V)
        hits += hit
        sigma = model.sigma(V).reshape(S, A)
        scale = 1.0 + np.abs(V).max()
        np.testing.assert_allclose(sigma, planning.worst_case_tv(P, V, rho), rtol=0, atol=1e-13 * scale)
        np.testing.assert_allclose(sigma, sigma_sorted(P, V, rho), rtol=0, atol=1e-12 * scale)
        if hit:  # the stored kernel is a stochastic kernel (next-state-major)
            QT = model.worst._QT
            assert (QT >= 0).all() and np.allclose(QT.sum(axis=0), 1.0, atol=1e-12)
    return hits


@SETTINGS
@given(st.integers(0, 2**32 - 1), st.integers(1, 40), st.integers(1, 3), st.booleans())
def test_cached_sweeps_equal_uncached_worst_case(seed, S, A, sparse):
    rng = np.random.default_rng(seed)
    P, _ = random_mdp(rng, S, A, sparse=sparse)
    rho = random_radius(rng, S, A)  # 0, small, >= 1 or per pair (with zeros and >= 1)
    hits = assert_cached_sweeps_exact(rng, P, rho, 40)
    assert np.all(rho == 0) or hits > 0  # the cached path ran


@pytest.mark.parametrize("radius", [0.1, 0.4, 1.0, "per-pair"])
def test_cached_sweeps_on_a_pendulum_like_kernel(radius):
    # Thin uniform mass plus one heavy next state per row: deep K, no fold.
    rng = np.random.default_rng(12)
    S, A = 90, 3
    P = np.full((S, A, S), 0.4 / S)
    P[np.arange(S)[:, None], np.arange(A), rng.integers(0, S, (S, A))] += 0.6
    rho = rng.choice([0.0, 0.05, 0.3, 1.0], size=(S, A)) if radius == "per-pair" else radius
    assert assert_cached_sweeps_exact(rng, P, rho, 80) > 10


def test_cache_reused_exactly_when_the_ranking_allows():
    # (i) permuting the top f values, (ii) keeping ranks f..K-1, (iii) keeping
    # the lowest state and shuffling ranks K..S-2 all leave the worst kernel
    # valid; swapping two capped ranks or moving the minimum does not.
    rng = np.random.default_rng(13)
    S, A = 60, 2
    P, _ = random_mdp(rng, S, A)
    worst = TVModel(P, np.zeros((S, A)), 0.9, np.full((S, A), 0.2)).worst
    V = rng.permutation(np.arange(S, dtype=float))
    cases = {  # name: (positions in the cached order, their new values from u = V[order]), still valid
        "top set permuted": (lambda f, K: (np.arange(f), rng.permutation(f)), True),
        "deep ranks shuffled": (lambda f, K: (np.arange(K, S - 1), K + rng.permutation(S - 1 - K)), True),
        "tie inside the capped run": (lambda f, K: ([f + 1], [f]), True),
        "tie with the lowest state": (lambda f, K: ([S - 2], [S - 1]), True),
        "capped ranks swapped": (lambda f, K: ([f, f + 1], [f + 1, f]), False),
        "deep rank above rank K-1": (lambda f, K: ([K], [K - 2]), False),
        "new lowest state": (lambda f, K: ([S - 2, S - 1], [S - 1, S - 2]), False),
        "top rank below the run": (lambda f, K: ([0], [f + 1]), False),
    }
    for name, (change, valid) in cases.items():
        for _ in range(4):  # settle the hints, then see the ranking twice: the kernel is built
            worst.sigma(V)
        assert worst._built and worst.same_ranking(V)
        order, f, K = worst._order, worst._f, worst._K
        assert 1 < f < K < S - 2
        u = V[order]
        positions, ranks = change(f, K)
        W = V.copy()
        W[order[positions]] = u[ranks]
        assert worst.same_ranking(W) == valid, name
        assert worst.same_ranking(np.exp(W / 10)) == valid, name  # an increasing map changes nothing
        expected = sigma_sorted(P, W, 0.2).reshape(S * A)
        np.testing.assert_allclose(worst.sigma(W), expected, atol=1e-12, err_msg=name)


def test_cached_sweeps_when_the_top_set_is_the_whole_depth():
    # Rows with half their mass on one of three states that V ranks first and
    # half deeper, radius 1/2: every row empties its top ranks and is covered
    # exactly there (fold depth f == covering depth K < S).
    rng = np.random.default_rng(15)
    S, A = 12, 2
    P = np.zeros((S, A, S))
    pairs = np.arange(S)[:, None], np.arange(A)
    P[pairs + (rng.integers(0, 3, (S, A)),)] = 0.5
    P[pairs + (rng.integers(3, S, (S, A)),)] += 0.5
    P[0, 0] = 0.0
    P[0, 0, [0, 5]] = 0.5  # a row on top state 0 and deep state 5
    worst = TVModel(P, np.zeros((S, A)), 0.9, np.full((S, A), 0.5)).worst
    base = -np.arange(S, dtype=float)
    degenerate_hits = 0
    for i in range(50):
        V = base.copy()
        if i % 5 == 1:
            V[:3] = V[rng.permutation(3)]  # reorder the top set: still valid
        elif i % 5 == 2:
            V[3:-1] = rng.permutation(V[3:-1])  # reorder the untouched ranks: still valid
        elif i % 5 == 3:
            V[[2, 3]] = V[[3, 2]]  # the lowest top state drops out
        elif i % 5 == 4:
            V[0], V[5] = -2.6, -2.5  # another one drops out, below a deep state
        for X in (base, base, V, V):  # the kernel of the base ranking is cached when V comes
            degenerate_hits += worst._built and worst._f == worst._K < S and worst.same_ranking(X)
            np.testing.assert_allclose(worst.sigma(X), sigma_sorted(P, X, 0.5).reshape(S * A), atol=1e-13)
    assert degenerate_hits > 50


def test_value_iteration_builds_few_kernels():
    # The ranking of the iterates settles early: after that every sweep is Q @ V.
    rng = np.random.default_rng(14)
    P, R = random_mdp(rng, 80, 4)
    model = TVModel(P, R, 0.9, np.full((80, 4), 0.1))
    V, _, residual, sweeps = solvers.value_iteration(model, np.zeros(80), 1e-9, 10_000)
    assert residual <= 1e-9 and sweeps > 100
    assert 1 <= model.worst.builds <= 10
    np.testing.assert_allclose(V, robust_vi_twin(P, R, 0.9, 0.1), atol=1e-8)


@pytest.mark.parametrize("seed", range(4))
def test_tolerance_below_rounding_warns_quickly_instead_of_spinning(seed):
    # |V| ~ 7e4 at gamma = 0.999: certifying tol = 1e-11 needs a residual of 1e-14,
    # below double-precision rounding of these values.  Either rounding happens to
    # land on an exact fixed point (residual 0), or the solver must say it stalled
    # -- never spin through max_iter sweeps.
    rng = np.random.default_rng(seed)
    P = rng.random((50, 4, 50))
    P /= P.sum(axis=2, keepdims=True)
    R = rng.normal(size=(50, 4)) * 100
    loose = planning.solve(P, R, 0.999, 0.1, tol=1e-6)
    assert loose.converged
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = planning.solve(P, R, 0.999, 0.1, tol=1e-11)
        V = planning.evaluate(res.policy, P, R, 0.999, 0.1, tol=1e-14)
    assert res.iterations < 500
    messages = [str(w.message) for w in caught]
    assert res.converged or any("cannot be certified in double precision" in m for m in messages)
    assert all("cannot be certified in double precision" in m for m in messages)
    assert np.abs(res.values - loose.values).max() <= 1e-6
    assert np.abs(V - loose.values).max() <= 1e-6
