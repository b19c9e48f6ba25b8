"""KL and chi-square worst cases: the vectorised closed forms against per-pair cvxpy programs."""
from __future__ import annotations

import warnings

import cvxpy as cp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ibe_core import _uncertainty as U
from ibe_core import planning, theory

SETTINGS = settings(max_examples=40, deadline=None)
RADII = [0.0, 1e-12, 1e-6, 0.05, 0.3, 1.0, 4.0, 1e6]


def random_rows(rng, N, S, zeros, values):
    P2 = rng.random((N, S))
    if zeros:
        P2 *= rng.random((N, S)) < 0.6
        P2[np.arange(N), rng.integers(0, S, N)] += rng.random(N) + 0.01
    P2 /= P2.sum(axis=1, keepdims=True)
    if values == "ties":
        V = rng.integers(-2, 3, S).astype(float)
    elif values == "constant":
        V = np.full(S, 1.5)
    else:
        V = rng.normal(size=S) * 10.0 ** rng.integers(-1, 3)
    return P2, V


rows = st.tuples(
    st.integers(0, 2**32 - 1),
    st.integers(1, 7),
    st.booleans(),
    st.sampled_from(["normal", "ties", "constant"]),
    st.lists(st.sampled_from(RADII), min_size=3, max_size=3),
)


def build(instance):
    seed, S, zeros, values, radii = instance
    P2, V = random_rows(np.random.default_rng(seed), 3, S, zeros, values)
    return P2, V, np.array(radii)


def reference(p, V, r, kind):
    """min q . V over the ball, by cvxpy on the support of p (q << p)."""
    on = p > 0
    q = cp.Variable(int(on.sum()), nonneg=True)
    ball = cp.sum(cp.kl_div(q, p[on])) <= r if kind == "kl" else cp.sum(cp.square(q - p[on]) / p[on]) <= r
    problem = cp.Problem(cp.Minimize(q @ V[on]), [cp.sum(q) == 1, ball])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # "solution may be inaccurate": retried below
        try:
            problem.solve(solver="CLARABEL")
        except cp.SolverError:
            pass
        if problem.status != cp.OPTIMAL:
            problem.solve(solver="SCS", eps=1e-10)
    return problem.value


def solve_rows(kind, P2, V, rho):
    if kind == "kl":
        sigma, t, _ = U.kl_tilts(P2, V, rho)
        return sigma, U.kl_kernel(P2, V, t), U.kl_divergence
    return U.chi2_sigma(P2, V, rho), U.chi2_kernel(P2, V, rho), U.chi2_divergence


@SETTINGS
@given(rows, st.sampled_from(["kl", "chi2"]))
def test_worst_case_matches_cvxpy(instance, kind):
    P2, V, rho = build(instance)
    sigma, Q, divergence = solve_rows(kind, P2, V, rho)
    scale = 1.0 + np.abs(V).max()
    # the adversary's kernel: rows on the simplex, on the support of p, in the ball, attaining sigma
    assert (Q >= 0).all() and np.allclose(Q.sum(axis=1), 1.0, atol=1e-12)
    assert (Q[P2 == 0] == 0).all()
    assert (divergence(Q, P2) <= rho * (1 + 1e-9) + 1e-13).all()
    np.testing.assert_allclose(Q @ V, sigma, atol=1e-11 * scale, rtol=0)
    on_support = np.where(P2 > 0, V, np.inf).min(axis=1)
    assert (sigma >= on_support - 1e-12 * scale).all() and (sigma <= P2 @ V + 1e-12 * scale).all()
    for i in range(P2.shape[0]):
        if rho[i] == 0:
            assert sigma[i] == pytest.approx(P2[i] @ V, abs=1e-13 * scale)
            continue
        if rho[i] < 1e-9:  # conic solvers are unreliable here; the small-radius expansion is not
            mean = P2[i] @ V
            var = P2[i] @ (V - mean) ** 2
            c = 2.0 if kind == "kl" else 1.0  # KL ~ t^2 var / 2; chi2 is exact while no state is emptied
            assert sigma[i] == pytest.approx(mean - np.sqrt(c * rho[i] * var), abs=1e-9 * scale)
            continue
        ref = reference(P2[i], V, rho[i], kind)
        # ours is the exact minimum: never above the reference (beyond its accuracy), and close to it
        assert sigma[i] <= ref + 1e-6 * scale
        assert sigma[i] == pytest.approx(ref, abs=2e-5 * scale)


@SETTINGS
@given(rows)
def test_kl_tilt_is_certified_by_its_dual(instance):
    P2, V, rho = build(instance)
    sigma, t, _ = U.kl_tilts(P2, V, rho)
    m = np.where(P2 > 0, V, np.inf).min(axis=1)
    for i in np.flatnonzero(np.isfinite(t) & (t > 0)):
        w = np.where(P2[i] > 0, V - m[i], 0.0)
        # a lower bound for every t > 0; extended precision, since tiny radii need log(1 - tiny)
        p, wl, tl = (np.asarray(x, dtype=np.longdouble) for x in (P2[i], w, t[i]))
        p = p / p.sum()  # the divergence is taken from the normalised row
        dual = float(m[i] - (np.log(p @ np.exp(-tl * wl)) + rho[i]) / tl)
        span = w.max()
        assert dual <= sigma[i] + 1e-12 * (1 + np.abs(V).max())
        assert sigma[i] - dual <= 2 * U.KL_TOL * span + 1e-13 * (1 + np.abs(V).max())


def test_point_mass_at_the_threshold():
    p = np.array([[0.2, 0.5, 0.3, 0.0]])
    V = np.array([1.0, 3.0, 1.0, -5.0])  # -5 is off the support: never reachable
    mass = 0.5  # on the minimisers {0, 2}
    for kind, threshold in (("kl", -np.log(mass)), ("chi2", 1 / mass - 1)):
        sigma, Q, _ = solve_rows(kind, p, V, np.array([threshold]))
        assert sigma[0] == pytest.approx(1.0, abs=1e-12)
        np.testing.assert_allclose(Q[0], [0.4, 0.0, 0.6, 0.0], atol=1e-9)
        below, _, _ = solve_rows(kind, p, V, np.array([0.9 * threshold]))
        assert below[0] > 1.0 + 1e-6


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(2, 60), st.booleans(), st.booleans())
def test_chi2_window_sweep_equals_the_closed_form(seed, S, zeros, ties):
    rng = np.random.default_rng(seed)
    N = 3 * S
    P2, _ = random_rows(rng, N, S, zeros, "normal")
    rho = rng.choice(RADII, size=N) if rng.random() < 0.5 else np.full(N, rng.choice(RADII))
    worst = U.Chi2WorstCase(P2, rho)
    for _ in range(4):  # successive sweeps start from the last depth
        V = rng.integers(-3, 4, S).astype(float) if ties else rng.normal(size=S) * 50
        np.testing.assert_allclose(worst.sweep(V), U.chi2_sigma(P2, V, rho), rtol=0,
                                   atol=1e-12 * (1 + np.abs(V).max()))
        rows = rng.choice(N, size=min(N, 5), replace=False)
        np.testing.assert_allclose(worst.worst_rows(V, rows), U.chi2_kernel(P2[rows], V, rho[rows]),
                                   rtol=0, atol=1e-9)


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(2, 40))
def test_kl_warm_starts_change_nothing(seed, S):
    rng = np.random.default_rng(seed)
    P2, V = random_rows(rng, 2 * S, S, True, "normal")
    rho = rng.choice(RADII, size=2 * S)
    worst = U.KLWorstCase(P2, rho)
    for _ in range(4):
        V = V + rng.normal(size=S) * rng.choice([1e-6, 1e-2, 1.0])
        scale = (1 + np.abs(V).max())
        np.testing.assert_allclose(worst.sweep(V), U.kl_tilts(P2, V, rho)[0], rtol=0, atol=1e-11 * scale)


@SETTINGS
@given(rows, st.sampled_from(["kl", "chi2"]))
def test_balls_sit_inside_their_tv_balls(instance, kind):
    # Pinsker: TV <= sqrt(KL / 2); Cauchy-Schwarz: TV <= sqrt(chi2) / 2.  A smaller set has a larger minimum.
    P2, V, rho = build(instance)
    sigma, _, _ = solve_rows(kind, P2, V, rho)
    tv = theory.tv_radius(rho, kind)
    np.testing.assert_allclose(tv, np.minimum(np.sqrt(rho / 2) if kind == "kl" else np.sqrt(rho) / 2, 1.0))
    S, N = V.size, P2.shape[0]  # every state of a kernel with these rows as its actions
    tv_sigma = planning.worst_case_tv(np.broadcast_to(P2, (S, N, S)), V, np.broadcast_to(tv, (S, N)))[0]
    assert (sigma >= tv_sigma - 1e-12 * (1 + np.abs(V).max())).all()


@settings(max_examples=20, deadline=None)
@given(st.integers(0, 2**32 - 1), st.sampled_from(["kl", "chi2"]))
def test_worst_case_falls_as_the_radius_grows(seed, kind):
    rng = np.random.default_rng(seed)
    P2, V = random_rows(rng, 1, 6, True, "normal")
    radii = np.array(sorted(RADII))
    sigma = np.array([solve_rows(kind, P2, V, np.array([r]))[0][0] for r in radii])
    assert (np.diff(sigma) <= 1e-12 * (1 + np.abs(V).max())).all()


def test_tv_radius_refuses_bad_input():
    with pytest.raises(ValueError, match="Unknown uncertainty 'wasserstein'; allowed: tv, kl, chi2"):
        theory.tv_radius(0.1, "wasserstein")
    with pytest.raises(ValueError, match="negative"):
        theory.tv_radius(-0.1, "kl")
    with pytest.raises(ValueError, match="must be finite"):
        theory.tv_radius(float("nan"), "chi2")
    assert theory.tv_radius(0.3) == 0.3 and theory.tv_radius(100.0, "kl") == 1.0


# ---------------------------------------------------------------------------
# Planning over KL and chi-square balls
# ---------------------------------------------------------------------------


def sigma_twin(kind, P2, V, rho):
    """The per-row worst cases, straight from the closed forms (no caching, no windows)."""
    return U.kl_tilts(P2, V, rho)[0] if kind == "kl" else U.chi2_sigma(P2, V, rho)


def robust_vi(kind, P, R, gamma, radius, sweeps):
    S, A, _ = P.shape
    P2, rho = P.reshape(S * A, S), np.full(S * A, radius)
    V = np.zeros(S)
    for _ in range(sweeps):
        V = (R + gamma * sigma_twin(kind, P2, V, rho).reshape(S, A)).max(axis=1)
    return V


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(1, 8), st.integers(1, 3), st.sampled_from(["kl", "chi2"]),
       st.sampled_from([0.0, 0.01, 0.2, 1.0, 50.0]), st.sampled_from([0.5, 0.9]))
def test_solve_matches_robust_value_iteration(seed, S, A, kind, radius, gamma):
    rng = np.random.default_rng(seed)
    P2, _ = random_rows(rng, S * A, S, True, "normal")
    P, R = P2.reshape(S, A, S), rng.normal(size=(S, A))
    res = planning.solve(P, R, gamma, radius=radius, uncertainty=kind, tol=1e-9)
    sweeps = int(np.ceil(np.log(1e-12 / (1 + np.abs(R).max() / (1 - gamma))) / np.log(gamma))) + 1
    np.testing.assert_allclose(res.values, robust_vi(kind, P, R, gamma, radius, sweeps), atol=1e-8)
    V_pi = planning.evaluate(res.policy, P, R, gamma, radius=radius, uncertainty=kind)
    np.testing.assert_allclose(V_pi, res.values, atol=2e-8)
    if radius > 0:  # a larger set: no better than the nominal value, no worse than the TV ball it sits in
        assert (res.values <= planning.solve(P, R, gamma).values + 1e-8).all()
        tv = planning.solve(P, R, gamma, radius=theory.tv_radius(radius, kind))
        assert (res.values >= tv.values - 1e-8).all()


@pytest.mark.parametrize("kind", ["tv", "kl", "chi2"])
def test_worst_case_kernel(kind):
    rng = np.random.default_rng(4)
    S, A = 9, 3
    P2, V = random_rows(rng, S * A, S, True, "ties")
    P = P2.reshape(S, A, S)
    Q = planning.worst_case(P, V, 0.2, uncertainty=kind)
    assert Q.shape == P.shape and (Q >= 0).all() and np.allclose(Q.sum(axis=2), 1.0)
    sigma = Q @ V
    if kind == "tv":
        np.testing.assert_allclose(sigma, planning.worst_case_tv(P, V, 0.2), atol=1e-12)
        return
    divergence = U.kl_divergence if kind == "kl" else U.chi2_divergence
    assert (divergence(Q.reshape(S * A, S), P2) <= 0.2 * (1 + 1e-9)).all()
    np.testing.assert_allclose(sigma.reshape(-1), sigma_twin(kind, P2, V, np.full(S * A, 0.2)), atol=1e-11)
    np.testing.assert_array_equal(planning.worst_case(P, V, 0.0, uncertainty=kind), P)


@pytest.mark.parametrize(
    ("call", "match"),
    [
        (lambda P, R, V: planning.solve(P, R, 0.9, 0.1, uncertainty="wasserstein"),
         r"Unknown uncertainty 'wasserstein'; allowed: tv, kl, chi2"),
        (lambda P, R, V: planning.evaluate(np.zeros(3, int), P, R, 0.9, 0.1, uncertainty="KL"),
         r"Unknown uncertainty 'KL'"),
        (lambda P, R, V: planning.worst_case(P, V, 0.1, uncertainty=None), r"Unknown uncertainty None"),
        (lambda P, R, V: planning.solve(P, R, 0.9, -0.1, uncertainty="kl"), r"radius\[0, 0\] = -0.1; .* nonnegative"),
        (lambda P, R, V: planning.worst_case(P, V, float("nan"), uncertainty="chi2"), r"radius.* must be finite"),
    ],
)
def test_bad_uncertainty_input_is_refused(call, match):
    P = np.full((3, 2, 3), 1 / 3)
    with pytest.raises(ValueError, match=match):
        call(P, np.zeros((3, 2)), np.zeros(3))
