"""Tests for ibe_core.simplex: feasible regions on a slice against brute-force membership on a grid."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ibe_core import estimation, side_info, simplex

SETTINGS = settings(max_examples=40, deadline=None)
KINDS = side_info.KINDS


def simplex_grid(N):
    """Every barycentric point with coordinates in {0, 1/N, ..., 1}, shape (K, 3)."""
    i, j = np.meshgrid(np.arange(N + 1), np.arange(N + 1), indexing="ij")
    keep = i + j <= N
    i, j = i[keep], j[keep]
    return np.stack([i, j, N - i - j], axis=1) / N


def signed_excess(kind, info, q, s, a, rows):
    """Twin of the constraint definitions (Table 1), signed: <= 0 inside, > 0 outside; rows (K, S)."""
    if kind == "distance":
        return np.abs(rows - q).sum(axis=1) - info.d[s, a]
    if kind == "moment":
        return (np.abs((rows - q) @ info.features) - info.delta[s, a]).max(axis=1)
    B = info.B[s, a] if info.B.ndim == 3 else info.B[s, a] * np.ones_like(q)
    return (rows - B * q).max(axis=1)


def in_polygon(vertices, x, tol=1e-12):
    """Point-in-convex-polygon from the corners alone (cross products of consecutive edges)."""
    if len(vertices) == 0:
        return np.zeros(len(x), dtype=bool)
    V = simplex.to_cartesian(vertices)
    P = simplex.to_cartesian(x)
    if len(V) < 3:  # a point or a segment: nothing of positive area
        return np.zeros(len(x), dtype=bool)
    edges = np.roll(V, -1, axis=0) - V
    rel = P[:, None, :] - V[None, :, :]
    cross = edges[None, :, 0] * rel[..., 1] - edges[None, :, 1] * rel[..., 0]
    return (cross >= -tol).all(axis=1)


def random_problem(rng, S=6, A=2):
    Ps = rng.random((S, A, S)) + 0.05
    Ps /= Ps.sum(axis=2, keepdims=True)
    Pt = rng.random((S, A, S)) ** 3 + 0.01
    Pt /= Pt.sum(axis=2, keepdims=True)
    features = rng.normal(size=(S, 2))
    return Ps, Pt, features


def make_info(kind, Ps, Pt, features, scale):
    info = side_info.oracle(kind, Ps, Pt, features=features)
    return side_info.perturb(info, scale)


def check_region_against_grid(kind, info, Ps, s, a, states, base, N=70, margin=1e-7):
    region = simplex.region_on_simplex(info, Ps, s, a, states, base=base)
    x = simplex_grid(N)
    rows = region.slice.rows(x)
    amount = signed_excess(kind, info, Ps[s, a], s, a, rows)
    inside = in_polygon(region.vertices, x)
    sure_in, sure_out = amount < -margin, amount > margin
    assert not (sure_in & ~inside).any(), "a feasible grid point lies outside the polygon"
    assert not (sure_out & inside).any(), "an infeasible grid point lies inside the polygon"
    # The corners themselves are feasible (the polygon is exact, not an approximation).
    if len(region.vertices):
        corner = signed_excess(kind, info, Ps[s, a], s, a, region.slice.rows(region.vertices))
        assert corner.max() <= 1e-9
        np.testing.assert_allclose(region.vertices.sum(axis=1), 1.0, atol=1e-12)
        assert region.vertices.min() >= -1e-12
    return region, sure_in.mean()


@SETTINGS
@given(seed=st.integers(0, 10_000), kind=st.sampled_from(KINDS),
       scale=st.sampled_from([0.3, 0.7, 1.0, 1.5, 4.0]), base_kind=st.sampled_from(["source", "target", "mixed"]))
def test_region_matches_brute_force_membership(seed, kind, scale, base_kind):
    rng = np.random.default_rng(seed)
    Ps, Pt, features = random_problem(rng)
    info = make_info(kind, Ps, Pt, features, scale)
    s, a = int(rng.integers(0, Ps.shape[0])), int(rng.integers(0, Ps.shape[1]))
    states = tuple(int(t) for t in rng.choice(Ps.shape[0], 3, replace=False))
    base = {"source": Ps[s, a], "target": Pt[s, a], "mixed": 0.5 * (Ps[s, a] + Pt[s, a])}[base_kind]
    check_region_against_grid(kind, info, Ps, s, a, states, base)


@pytest.mark.parametrize("kind", KINDS)
def test_binding_loose_and_empty(kind):
    rng = np.random.default_rng(3)
    Ps, Pt, features = random_problem(rng, S=3, A=1)  # a teaching world: the slice is the whole simplex
    # Binding: the oracle at the target's own value cuts the triangle, and the target is on its edge or inside.
    info = make_info(kind, Ps, Pt, features, 1.0)
    region, _ = check_region_against_grid(kind, info, Ps, 0, 0, (0, 1, 2), Ps[0, 0])
    assert not region.whole and 0 < simplex.polygon_area(region.vertices) < 1
    assert region.contains(Pt[0, 0], tol=1e-9)
    # Loose: a huge slack leaves the whole triangle.
    loose = make_info(kind, Ps, Pt, features, 1e3)
    region, _ = check_region_against_grid(kind, loose, Ps, 0, 0, (0, 1, 2), Ps[0, 0])
    assert region.whole and simplex.polygon_area(region.vertices) == pytest.approx(1.0)
    # Mis-specified: a tight bound excludes the target (and empties a density set).
    tight = make_info(kind, Ps, Pt, features, 0.2)
    region, _ = check_region_against_grid(kind, tight, Ps, 0, 0, (0, 1, 2), Ps[0, 0])
    assert not region.contains(Pt[0, 0])
    if kind.startswith("density"):
        assert region.empty or simplex.polygon_area(region.vertices) < 1e-12
    else:  # distance and moment sets always hold the source row
        assert region.contains(Ps[0, 0])


def test_density_cap_off_the_slice_empties_the_region():
    q = np.array([0.1, 0.2, 0.3, 0.4])
    Ps = np.tile(q, (4, 1, 1))
    info = side_info.Density(np.full((4, 1), 1.2))
    base = np.array([0.05, 0.05, 0.0, 0.9])  # state 3 above its cap 0.48
    region = simplex.region_on_simplex(info, Ps, 0, 0, (0, 1, 2), base=base)
    assert region.empty


@SETTINGS
@given(seed=st.integers(0, 10_000), kind=st.sampled_from(KINDS), n=st.sampled_from([5, 30, 200]))
def test_constrained_estimate_maximises_the_likelihood_on_its_slice(seed, kind, n):
    rng = np.random.default_rng(seed)
    S = 5
    Ps, Pt, features = random_problem(rng, S=S, A=1)
    info = make_info(kind, Ps, Pt, features, 1.0)
    counts = np.zeros((S, 1, S))
    counts[0, 0] = rng.multinomial(n, Pt[0, 0])
    P_hat = estimation.estimate(counts, Ps, info)
    states = tuple(int(t) for t in np.argsort(-counts[0, 0])[:3])
    if counts[0, 0, list(states)].sum() == 0:
        return
    region = simplex.region_on_simplex(info, Ps, 0, 0, states, base=P_hat[0, 0])
    x_hat = region.slice.point(P_hat[0, 0])
    assert region.contains(x_hat, tol=1e-7)
    x = simplex_grid(60)
    x = x[in_polygon(region.vertices, x)]
    nT = counts[0, 0, list(states)]
    ll = simplex._loglik(nT, x)
    assert ll.max() <= simplex._loglik(nT, x_hat) + 1e-6 * max(1.0, abs(ll.max()))


@SETTINGS
@given(counts=st.lists(st.integers(0, 50), min_size=4, max_size=4).filter(lambda c: sum(c[:3]) > 0))
def test_level_sets_lie_on_their_level(counts):
    counts = np.array(counts)
    levels = simplex.loglik_levels(counts, (0, 1, 2), n_rays=64)
    n = counts[:3].astype(float)
    top = simplex._loglik(n, levels.maximiser)
    np.testing.assert_allclose(levels.maximiser, n / n.sum())
    for drop, curve in zip(levels.drops, levels.curves):
        pts = curve[~np.isnan(curve).any(axis=1)]
        if (n > 0).all():
            assert len(pts) == len(curve)  # every count positive: closed curves inside the triangle
        np.testing.assert_allclose(simplex._loglik(n, pts), top - drop, atol=1e-7 * max(1.0, abs(top)))
        assert (pts >= -1e-12).all()
        np.testing.assert_allclose(curve[0], curve[-1])


def test_slice_rows_and_points_round_trip():
    base = np.array([0.1, 0.2, 0.3, 0.4])
    slc = simplex.make_slice(base, (3, 0, 2))
    assert slc.mass == pytest.approx(0.8)
    x = np.array([0.5, 0.25, 0.25])
    row = slc.rows(x)
    np.testing.assert_allclose(row, [0.2, 0.2, 0.2, 0.4])
    np.testing.assert_allclose(slc.point(row), x)
    assert slc.point(np.array([0.0, 1.0, 0.0, 0.0])) is None
    np.testing.assert_allclose(slc.point(base), base[[3, 0, 2]] / 0.8)


def test_clip_polygon_square_cut():
    square = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], dtype=float)
    out = simplex.clip_polygon(square, np.array([[1.0, 1.0]]), np.array([1.0]))
    assert len(out) == 3 and polygon_area_2d(out) == pytest.approx(0.5)
    assert len(simplex.clip_polygon(square, np.array([[1.0, 0.0]]), np.array([-1.0]))) == 0


def polygon_area_2d(v):
    x, y = v[:, 0], v[:, 1]
    return 0.5 * abs(x @ np.roll(y, -1) - y @ np.roll(x, -1))


@pytest.mark.parametrize(
    "states, base, match",
    [
        ((0, 0, 1), None, "repeat a next state"),
        ((0, 1, 9), None, "out of range"),
        ((0, 1), None, "three next-state indices"),
        ((0, 1, 2), np.array([0.0, 0.0, 0.0, 1.0]), "no mass on next states"),
        ((0, 1, 2), np.array([0.5, 0.5, 0.5, 0.0]), "probability vector"),
        ((0, 1, 2), np.array([0.5, 0.5]), "at least three"),
    ],
)
def test_bad_slices_raise(states, base, match):
    Ps = np.full((4, 1, 4), 0.25)
    info = side_info.Distance(np.full((4, 1), 0.3))
    with pytest.raises(ValueError, match=match):
        simplex.region_on_simplex(info, Ps, 0, 0, states, base=base)


def test_bad_pair_and_counts_raise():
    Ps = np.full((4, 1, 4), 0.25)
    info = side_info.Distance(np.full((4, 1), 0.3))
    with pytest.raises(ValueError, match="state s = 5"):
        simplex.region_on_simplex(info, Ps, 5, 0, (0, 1, 2))
    with pytest.raises(ValueError, match="action a"):
        simplex.region_on_simplex(info, Ps, 0, 1, (0, 1, 2))
    with pytest.raises(ValueError, match="likelihood is flat"):
        simplex.loglik_levels(np.array([0, 0, 0, 7]), (0, 1, 2))
    with pytest.raises(ValueError, match="drops"):
        simplex.loglik_levels(np.array([1, 2, 3, 0]), (0, 1, 2), drops=[-1.0])
    with pytest.raises(ValueError, match="whole numbers"):
        simplex.loglik_levels(np.array([1.5, 2, 3, 0]), (0, 1, 2))

