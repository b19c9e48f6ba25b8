"""IBE estimation: the fast exact solvers against the cvxpy reference, tie-break rules, priors, errors."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from ibe_core import estimation as est
from ibe_core import side_info as si
from ibe_core._ibe import reference

FEASIBLE_TOL = 1e-9      # the fast answer meets every constraint to this
OBJECTIVE_RTOL = 1e-6    # never worse than the (projected) reference by more than this, relative
COORD_TOL = 1e-5         # observed coordinates agree with the reference
SLOPPY_REF_TOL = 1e-4    # ... unless the reference is itself visibly suboptimal

COMPARE = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])


# --------------------------------------------------------------------------- random instances


@st.composite
def instances(draw, kind):
    """A small problem with sparse counts and side information of ``kind``.

    ``scale`` 0 makes the bound bind exactly at the source (d = 0, δ = 0, or
    caps summing to exactly 1); other scales loosen or tighten the oracle.
    """
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    S, A = draw(st.integers(2, 12)), draw(st.integers(1, 3))
    Ps = rng.dirichlet(np.full(S, draw(st.sampled_from([0.3, 1.0, 5.0]))), size=(S, A))
    if draw(st.booleans()):  # source zeros
        Ps = np.where(rng.random(Ps.shape) < 0.3, 0.0, Ps)
        Ps[..., 0] += (Ps.sum(axis=2) == 0)
        Ps /= Ps.sum(axis=2, keepdims=True)
    mix = draw(st.sampled_from([0.0, 0.5, 0.9]))
    Pt = mix * Ps + (1 - mix) * rng.dirichlet(np.ones(S), size=(S, A)) * (Ps > 0)
    Pt /= Pt.sum(axis=2, keepdims=True)
    sizes = rng.choice([0, 1, 2, 3, 6, 20], size=(S, A))
    counts = np.stack([[rng.multinomial(sizes[s, a], Pt[s, a]) for a in range(A)] for s in range(S)])
    phi = _features(rng, S, draw(st.sampled_from(["normal", "ties", "duplicate", "constant", "one_hot"])))
    scale = draw(st.sampled_from([0.0, 0.2, 0.7, 1.0, 3.0]))
    info = _side_info(kind, Ps, Pt, phi, scale)
    assume(si.capacity(info, Ps).min() >= 1 - 1e-12 if isinstance(info, si.Density) else True)
    return counts, Ps, info


def _features(rng, S, style):
    phi = rng.normal(size=(S, 2))
    if style == "ties":  # grid-like features: many states share a coordinate
        phi = np.stack([np.arange(S) % 2, np.arange(S) // 2], axis=1).astype(float)
    elif style == "duplicate":
        phi = np.concatenate([phi, phi[:, :1], phi[:, :1] + phi[:, 1:]], axis=1)
    elif style == "constant":
        phi = np.concatenate([phi, np.full((S, 1), 3.0)], axis=1)
    elif style == "one_hot":
        phi = np.eye(S)
    return phi


def _side_info(kind, Ps, Pt, phi, scale):
    if kind.startswith("density") and scale == 0.0:
        return si.Density(np.ones(Ps.shape[:2]) if kind == "density_global" else np.ones(Ps.shape))
    info = si.oracle(kind, Ps, Pt, features=phi)
    if kind.startswith("density"):
        scale = max(scale, 1.0)  # below 1 a density set is often empty
    return si.perturb(info, scale) if scale > 0 else info.scaled(0.0)


# --------------------------------------------------------------------------- comparison helpers


def _allowed(info, Ps, rows=None):
    """Next states the side information lets carry mass (samples elsewhere are ignored).

    For moment side information only the pairs in ``rows`` (a (S, A) mask, default all) are decided.
    """
    if isinstance(info, si.Distance):
        return (Ps > 0) | (info.d[:, :, None] > 0)
    if isinstance(info, si.Density):
        return info.caps(Ps) > 0
    allowed = np.ones(Ps.shape, dtype=bool)
    rows = np.ones(Ps.shape[:2], dtype=bool) if rows is None else rows
    for s, a in np.argwhere(rows & (info.delta == 0).any(axis=2) & (Ps <= 0).any(axis=2)):
        allowed[s, a] = reference._reachable(Ps[s, a], info.features, info.delta[s, a])
    return allowed


def _objective(counts, P, allowed):
    n = np.where(allowed, counts, 0)
    with np.errstate(divide="ignore"):
        return (n * np.where(n > 0, np.log(np.where(n > 0, P, 1.0)), 0.0)).sum(axis=2)


def _assert_stochastic(P, shape):
    assert P.shape == shape
    assert (P >= 0).all()
    np.testing.assert_allclose(P.sum(axis=2), 1.0, atol=1e-12)


def _project(info, Ps, ref, fast):
    """Move each reference row towards the fast one until it is no less feasible.

    Conic solvers violate constraints by ~1e-10, which can buy likelihood where
    the source is tiny; the sets are convex, so the closest point on the
    segment that violates the constraint no more than the fast row does is
    found by bisection (the fast row itself qualifies).
    """
    if isinstance(info, si.Density):  # entries with a zero cap must be 0: drop the solver's rounding-level mass
        ref = np.where(info.caps(Ps) > 0, ref, 0.0)
        ref /= ref.sum(axis=2, keepdims=True)
    allowed_excess = _violations(info, Ps, fast)
    lo, hi = np.zeros(Ps.shape[:2]), np.ones(Ps.shape[:2])
    hi[(_violations(info, Ps, ref) <= allowed_excess).all(axis=2)] = 0.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        ok = (_violations(info, Ps, ref + mid[:, :, None] * (fast - ref)) <= allowed_excess).all(axis=2)
        hi, lo = np.where(ok, mid, hi), np.where(ok, lo, mid)
    return ref + hi[:, :, None] * (fast - ref)


def _violations(info, Ps, P):
    """Violation per constraint, shape (S, A, C): per feature for moment side information.

    (Per feature, so that a rounding-level slack the fast row has on one feature does not let
    the reference buy likelihood on another, e.g. one pinning a state at 1e-24.)
    """
    if isinstance(info, si.Moment):
        return np.maximum(np.abs((P - Ps) @ info.features) - info.delta, 0.0)
    return si.violation(info, Ps, P)[:, :, None]


def _compare(counts, Ps, info):
    fast = est.estimate(counts, Ps, info)
    ref = est.estimate(counts, Ps, info, backend="cvxpy")
    _assert_stochastic(fast, Ps.shape)
    sampled = counts.sum(axis=2) > 0
    tol = FEASIBLE_TOL * max(1.0, float(np.abs(getattr(info, "features", 0.0)).max()))
    assert si.violation(info, Ps, fast)[sampled].max(initial=0.0) <= tol
    np.testing.assert_array_equal(fast[~sampled], Ps[~sampled])

    allowed = _allowed(info, Ps, sampled)
    f_obj, r_obj = _objective(counts, fast, allowed), _objective(counts, ref, allowed)
    p_obj = _objective(counts, _project(info, Ps, ref, fast), allowed)
    assert np.isfinite(f_obj).all()
    scale = np.maximum(1.0, np.abs(r_obj))
    # against the reference made feasible, the fast answer is never worse (it is the optimum)
    assert (f_obj >= p_obj - OBJECTIVE_RTOL * scale).all(), (f_obj - p_obj).min()

    observed = (counts > 0) & allowed
    gap = np.abs(fast - ref).max(axis=2, where=observed, initial=0.0)
    # the reference is visibly suboptimal when the fast answer beats it (as returned, or made feasible)
    # (or when it is itself outside the set by more than the fast answer may be)
    ref_sloppy = (f_obj > r_obj + 1e-12 * scale) | (f_obj > p_obj + 1e-12 * scale) | (
        si.violation(info, Ps, ref) > tol)
    limit = np.where(ref_sloppy, SLOPPY_REF_TOL, COORD_TOL)
    assert (gap <= limit).all(), (gap.max(), np.argwhere(gap > limit)[:3])
    return fast, ref


# --------------------------------------------------------------------------- fast == reference


@COMPARE
@given(instances("distance"))
def test_distance_matches_reference(instance):
    _compare(*instance)


@COMPARE
@given(instances("density_global"))
def test_density_global_matches_reference(instance):
    _compare(*instance)


@COMPARE
@given(instances("density_local"))
def test_density_local_matches_reference(instance):
    _compare(*instance)


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(instances("moment"))
def test_moment_matches_reference(instance):
    _compare(*instance)


# --------------------------------------------------------------------------- exact answers


def _one_pair(q, n):
    """A 1-state-action problem: kernel (S, 1, S) whose every row is ``q``, counts ``n`` in row 0."""
    q = np.asarray(q, dtype=float)
    S = q.size
    Ps = np.tile(q, (S, 1, 1))
    counts = np.zeros((S, 1, S), dtype=int)
    counts[0, 0] = n
    return counts, Ps


def test_distance_known_answers():
    counts, Ps = _one_pair([0.5, 0.3, 0.2], [4, 0, 0])
    # budget binds: t = 0.2 moves onto state 0, taken from the unobserved states in proportion to the source
    P = est.estimate(counts, Ps, si.Distance(np.full((3, 1), 0.4)))
    np.testing.assert_allclose(P[0, 0], [0.7, 0.3 * 0.6, 0.2 * 0.6])
    # the unobserved mass (0.5) is too small: they go to 0 and observed state 1 is lowered
    # (t = 0.4 > q_U = 0.2; state 0 is raised to n_0/λ with λ = 3/0.7, state 1 lowered to n_1/μ with μ = 1/0.3)
    counts, Ps = _one_pair([0.3, 0.5, 0.2], [3, 1, 0])
    P = est.estimate(counts, Ps, si.Distance(np.full((3, 1), 0.8)))
    np.testing.assert_allclose(P[0, 0], [0.7, 0.3, 0.0])
    # d = 0 pins the source; d = 2 frees the MLE
    np.testing.assert_allclose(est.estimate(counts, Ps, si.Distance(np.zeros((3, 1))))[0, 0], Ps[0, 0])
    np.testing.assert_allclose(est.estimate(counts, Ps, si.Distance(np.full((3, 1), 2.0)))[0, 0], [0.75, 0.25, 0])


def test_density_known_answers():
    counts, Ps = _one_pair([0.3, 0.4, 0.3], [5, 1, 0])
    B = np.tile([1.0, 2.0, 5.0 / 3.0], (3, 1, 1))
    P = est.estimate(counts, Ps, si.Density(B))  # caps (0.3, 0.8, 0.5)
    np.testing.assert_allclose(P[0, 0], [0.3, 0.7, 0.0])
    # the observed caps hold only 0.6: the rest goes to state 2 ... and to state 3, by capacity
    counts, Ps = _one_pair([0.2, 0.2, 0.3, 0.3], [2, 1, 0, 0])
    B = np.tile([1.5, 1.5, 2.0, 1.0], (4, 1, 1))  # caps (0.3, 0.3, 0.6, 0.3)
    np.testing.assert_allclose(est.estimate(counts, Ps, si.Density(B))[0, 0], [0.3, 0.3, 0.4 * 2 / 3, 0.4 / 3])
    # global B = 1: the caps are the source itself
    np.testing.assert_allclose(est.estimate(counts, Ps, si.Density(np.ones((4, 1))))[0, 0], Ps[0, 0])


def test_density_ignores_samples_on_zero_caps():
    counts, Ps = _one_pair([0.5, 0.5, 0.0], [1, 1, 7])
    P = est.estimate(counts, Ps, si.Density(np.full((3, 1), 1.5)))
    np.testing.assert_allclose(P[0, 0], [0.5, 0.5, 0.0])


def test_moment_known_answer_needs_an_unobserved_state():
    # mean of φ = (0, 1, 2) must stay within 0.1 of the source mean 1; all samples on state 2
    counts, Ps = _one_pair([1 / 3, 1 / 3, 1 / 3], [0, 0, 5])
    info = si.Moment(np.array([[0.0], [1.0], [2.0]]), np.full((3, 1, 1), 0.1))
    P = est.estimate(counts, Ps, info)
    np.testing.assert_allclose(P[0, 0], [0.45, 0.0, 0.55], atol=1e-10)
    np.testing.assert_allclose(est.estimate(counts, Ps, info, backend="cvxpy")[0, 0], [0.45, 0.0, 0.55], atol=1e-5)


def test_moment_splits_tied_states_evenly():
    # states 0 and 1 share their feature, so any split of their mass is optimal: the
    # central path's limit splits it evenly (to the precision of prices of order 1e-13)
    counts, Ps = _one_pair([0.1, 0.4, 0.25, 0.25], [0, 0, 0, 6])
    info = si.Moment(np.array([[0.0], [0.0], [1.0], [2.0]]), np.full((4, 1, 1), 0.05))
    P = est.estimate(counts, Ps, info)[0, 0]
    assert P[0] == pytest.approx(P[1], rel=1e-2) and P[0] > 0.1
    assert P @ [0.0, 0.0, 1.0, 2.0] == pytest.approx(0.75 + 0.05, abs=1e-10)


def test_moment_zero_bound_forces_states_to_zero():
    # all source mass on the state with the smallest feature and δ = 0: the mean must stay 0,
    # so the other states are impossible and their samples are ignored
    counts, Ps = _one_pair([1.0, 0.0, 0.0, 0.0], [1, 0, 4, 0])
    info = si.Moment(np.array([[0.0], [1.0], [2.0], [3.0]]), np.zeros((4, 1, 1)))
    np.testing.assert_array_equal(est.estimate(counts, Ps, info)[0, 0], [1.0, 0.0, 0.0, 0.0])
    # one-hot features with δ = 0 on the empty states: only states 0 and 1 may move
    counts, Ps = _one_pair([0.6, 0.4, 0.0], [1, 3, 2])
    info = si.Moment(np.eye(3), np.tile([0.1, 0.1, 0.0], (3, 1, 1)))
    np.testing.assert_allclose(est.estimate(counts, Ps, info)[0, 0], [0.5, 0.5, 0.0], atol=1e-10)


def test_moment_samples_only_on_forbidden_states():
    # δ = 0 at a source with all its mass on state 2: every sample contradicts the side information
    counts, Ps = _one_pair([0.0, 0.0, 1.0], [0, 1, 0])
    for phi in (np.array([[0.0], [1.0], [2.0]]), np.eye(3)):
        info = si.Moment(phi, np.zeros((3, 1, phi.shape[1])))
        np.testing.assert_array_equal(est.estimate(counts, Ps, info)[0, 0], [0.0, 0.0, 1.0])
        np.testing.assert_allclose(est.estimate(counts, Ps, info, backend="cvxpy")[0, 0], [0.0, 0.0, 1.0], atol=1e-8)


def test_moment_zero_bound_pins_an_observed_state_to_a_tiny_mass():
    # the indicator of state 1 pinned to its source mass 1e-18: the rest splits by the counts
    counts, Ps = _one_pair([0.1, 1e-18, 0.9], [2, 2, 2])
    P = est.estimate(counts, Ps, si.Moment(np.eye(3)[:, 1:2], np.zeros((3, 1, 1))))[0, 0]
    np.testing.assert_allclose(P, [0.5, 1e-18, 0.5], rtol=1e-9)


def test_fast_backend_refuses_invalid_answers(monkeypatch):
    counts, Ps = _one_pair([0.5, 0.5, 0.0], [1, 1, 0])
    monkeypatch.setattr(est, "solve_distance", lambda n, q, d: np.full(q.shape, np.nan))
    with pytest.raises(RuntimeError, match="not a distribution"):
        est.estimate(counts, Ps, si.Distance(np.full((3, 1), 0.1)))
    monkeypatch.setattr(est, "solve_distance", lambda n, q, d: np.tile([0.0, 0.0, 1.0], (q.shape[0], 1)))
    with pytest.raises(RuntimeError, match="violates the distance side information"):
        est.estimate(counts, Ps, si.Distance(np.full((3, 1), 0.1)))


def test_moment_mle_inside_the_box_is_returned():
    counts, Ps = _one_pair([0.25, 0.25, 0.25, 0.25], [1, 2, 1, 0])
    info = si.Moment(np.array([[0.0], [1.0], [2.0], [3.0]]), np.full((4, 1, 1), 1.0))
    np.testing.assert_allclose(est.estimate(counts, Ps, info)[0, 0], [0.25, 0.5, 0.25, 0.0])


def test_moment_zero_bound_keeps_the_source_moments():
    rng = np.random.default_rng(5)
    S, A = 6, 2
    Ps = rng.dirichlet(np.ones(S), size=(S, A))
    counts = rng.multinomial(4, np.ones(S) / S, size=(S, A))
    phi = rng.normal(size=(S, 2))
    P = est.estimate(counts, Ps, si.Moment(phi, np.zeros((S, A, 2))))
    np.testing.assert_allclose(P @ phi, Ps @ phi, atol=1e-10)


def test_moment_with_scaled_features_is_unchanged():
    rng = np.random.default_rng(6)
    S, A = 5, 2
    Ps = rng.dirichlet(np.ones(S), size=(S, A))
    Pt = rng.dirichlet(np.ones(S), size=(S, A))
    counts = rng.multinomial(5, np.ones(S) / S, size=(S, A))
    phi = rng.normal(size=(S, 2))
    base = est.estimate(counts, Ps, si.oracle("moment", Ps, Pt, features=phi))
    scaled = est.estimate(counts, Ps, si.oracle("moment", Ps, Pt, features=1e3 * phi + 7.0))
    np.testing.assert_allclose(base, scaled, atol=1e-8)


# --------------------------------------------------------------------------- vanilla, priors, oracle


def _random_problem(seed=7, S=5, A=3):
    rng = np.random.default_rng(seed)
    Ps = rng.dirichlet(np.ones(S), size=(S, A))
    Pt = rng.dirichlet(np.ones(S), size=(S, A))
    counts = rng.multinomial(6, np.ones(S) / S, size=(S, A)) * (rng.random((S, A, 1)) < 0.6)
    return counts, Ps, Pt, rng.normal(size=(S, 2))


def test_vanilla_is_the_mle_with_its_prior():
    counts, Ps, _, _ = _random_problem()
    N = counts.sum(axis=2, keepdims=True)
    sampled = N[..., 0] > 0
    assert (~sampled).any() and sampled.any()
    for prior, fill in (("uniform", np.full(Ps.shape, 1 / Ps.shape[0])), ("source", Ps)):
        P = est.estimate(counts, Ps, None, prior=prior)
        np.testing.assert_allclose(P[sampled], (counts / np.maximum(N, 1))[sampled])
        np.testing.assert_allclose(P[~sampled], fill[~sampled])
    np.testing.assert_allclose(est.estimate(counts, Ps, None), est.estimate(counts, Ps, None, prior="uniform"))


@pytest.mark.parametrize("method", est.METHODS)
def test_estimate_method_uses_the_oracle(method):
    counts, Ps, Pt, phi = _random_problem()
    P = est.estimate_method(method, counts, Ps, Pt, features=phi, slack=0.1)
    _assert_stochastic(P, Ps.shape)
    unsampled = counts.sum(axis=2) == 0
    if method == "vanilla":
        np.testing.assert_allclose(P[unsampled], 1 / Ps.shape[0])
        return
    np.testing.assert_allclose(P[unsampled], Ps[unsampled])
    if method == "vanilla_source":
        return
    info = si.oracle(method, Ps, Pt, features=phi, slack=0.1)
    np.testing.assert_array_equal(P, est.estimate(counts, Ps, info))
    assert si.contains(info, Ps, P).all()


def test_unsampled_pairs_get_the_prior_even_outside_a_mis_specified_set():
    counts, Ps, Pt, _ = _random_problem()
    info = si.perturb(si.oracle("distance", Ps, Pt), 0.01)
    P = est.estimate(counts, Ps, info, prior="uniform")
    unsampled = counts.sum(axis=2) == 0
    np.testing.assert_allclose(P[unsampled], 1 / Ps.shape[0])


def test_no_samples_at_all():
    _, Ps, Pt, _ = _random_problem()
    zero = np.zeros(Ps.shape, dtype=int)
    np.testing.assert_array_equal(est.estimate(zero, Ps, si.oracle("distance", Ps, Pt)), Ps)
    np.testing.assert_allclose(est.estimate(zero, Ps, None), 1 / Ps.shape[0])


def test_log_likelihood():
    counts, Ps = _one_pair([0.5, 0.5, 0.0], [2, 0, 1])
    ll = est.log_likelihood(counts, Ps)
    assert ll[0, 0] == -np.inf and ll[1, 0] == 0.0
    counts[0, 0] = [2, 1, 0]
    assert est.log_likelihood(counts, Ps)[0, 0] == pytest.approx(3 * np.log(0.5))


def test_pendulum_sized_problem_is_consistent():
    """Every fast estimator on a 240 x 5 Table-4 kernel: stochastic and inside its set."""
    from ibe_core import envs, sampling

    prob = envs.make("pendulum")
    Ps, Pt = prob.source.P, prob.target.P
    counts = sampling.sample_counts(Pt, 3000, np.random.default_rng(0))
    for kind in si.KINDS:
        info = si.oracle(kind, Ps, Pt, features=prob.features)
        P = est.estimate(counts, Ps, info)
        _assert_stochastic(P, Ps.shape)
        assert si.contains(info, Ps, P).all(), kind


# --------------------------------------------------------------------------- errors


def test_infeasible_density_names_the_pair():
    counts, Ps, _, _ = _random_problem()
    B = np.full(Ps.shape[:2], 2.0)
    B[1, 0] = 0.5
    with pytest.raises(si.InfeasibleSideInformation, match=r"\(1, 0\)"):
        est.estimate(counts, Ps, si.Density(B))


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda c, P, Pt: est.estimate(c[:2], P, None), r"counts has shape \(2, 3, 5\); expected \(5, 3, 5\)"),
        (lambda c, P, Pt: est.estimate(-c, P, None), "counts must be nonnegative"),
        (lambda c, P, Pt: est.estimate(c + 0.5, P, None), "counts must be whole numbers"),
        (lambda c, P, Pt: est.estimate(c, P * 2, None), r"Ps\[0, 0\] sums to 2"),
        (lambda c, P, Pt: est.estimate(c, P, None, backend="gpu"), "Unknown backend 'gpu'; allowed: fast, cvxpy"),
        (lambda c, P, Pt: est.estimate(c, P, None, prior="flat"), "Unknown prior 'flat'; allowed: uniform, source"),
        (lambda c, P, Pt: est.estimate(c, P, "distance"), "must be a side_info.Distance, Moment or Density, got str"),
        (lambda c, P, Pt: est.estimate(c, P, si.Distance(np.ones((4, 3)))), r"is for \(S, A\) = \(4, 3\)"),
        (lambda c, P, Pt: est.estimate_method("kl", c, P, Pt), "Unknown method 'kl'; allowed: vanilla"),
        (lambda c, P, Pt: est.estimate_method("moment", c, P, Pt), "needs features"),
        (lambda c, P, Pt: est.estimate_method("distance", c, P, Pt, slack=-1.0), "slack"),
        (lambda c, P, Pt: est.log_likelihood(c[:, :1], P), r"counts has shape \(5, 1, 5\)"),
    ],
)
def test_invalid_arguments(call, match):
    counts, Ps, Pt, _ = _random_problem()
    with pytest.raises(ValueError, match=match):
        call(counts, Ps, Pt)


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(1, 4), st.integers(2, 40))
def test_moment_seeds_per_pattern_match_per_row(seed, n_features, n_rows):
    # the working-set seeds are built once per overshoot pattern; row by row they must be the same
    from ibe_core._ibe import moment

    rng = np.random.default_rng(seed)
    features = rng.integers(0, 4, size=(80, n_features)).astype(float)  # ties at the extremes
    frame = moment._Frame.of(features)
    assume(frame.rank > 0)
    delta = rng.uniform(0.0, 1.0, size=(n_rows, frame.G.shape[0]))
    excess = rng.normal(scale=1.5, size=delta.shape)
    got = moment._extreme_candidates(moment._far_sides(frame), excess, delta)
    phi = frame.basis @ frame.G.T
    spread = np.ptp(phi, axis=0)
    for p in range(n_rows):
        sides = []
        for k in range(phi.shape[1]):
            if excess[p, k] > delta[p, k]:
                sides.append(phi[:, k] <= phi[:, k].min() + 1e-9 * spread[k])
            if excess[p, k] < -delta[p, k]:
                sides.append(phi[:, k] >= phi[:, k].max() - 1e-9 * spread[k])
        union = np.any(sides, axis=0) if sides else np.zeros(features.shape[0], dtype=bool)
        corner = np.all(sides, axis=0) if sides else union
        want = union if union.sum() <= moment._MAX_UNION or not corner.any() else corner
        if want.sum() > moment._MAX_SEED:
            want[:] = False
        np.testing.assert_array_equal(got[p], want)
