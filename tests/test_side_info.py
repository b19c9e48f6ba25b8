"""Side-information types, oracle values, perturbation, membership and feasibility."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ibe_core import side_info as si


def _kernels(rng, S=4, A=2, zeros=False):
    Ps = rng.dirichlet(np.ones(S), size=(S, A))
    Pt = rng.dirichlet(np.ones(S), size=(S, A))
    if zeros:  # zero both kernels on a few shared entries
        hole = rng.random((S, A, S)) < 0.3
        hole[..., 0] = False
        Ps, Pt = np.where(hole, 0.0, Ps), np.where(hole, 0.0, Pt)
        Ps, Pt = Ps / Ps.sum(2, keepdims=True), Pt / Pt.sum(2, keepdims=True)
    return Ps, Pt


@st.composite
def problems(draw):
    seed = draw(st.integers(0, 2**32 - 1))
    S, A, M = draw(st.integers(2, 8)), draw(st.integers(1, 3)), draw(st.integers(1, 3))
    rng = np.random.default_rng(seed)
    Ps, Pt = _kernels(rng, S, A, zeros=draw(st.booleans()))
    return Ps, Pt, rng.normal(size=(S, M)), draw(st.sampled_from([0.0, 0.1, 1.0]))


# --------------------------------------------------------------------------- oracle values


def test_oracle_values_follow_the_paper():
    rng = np.random.default_rng(0)
    Ps, Pt = _kernels(rng)
    phi = rng.normal(size=(4, 2))
    d = si.oracle("distance", Ps, Pt)
    np.testing.assert_allclose(d.d, np.abs(Ps - Pt).sum(axis=2))
    mom = si.oracle("moment", Ps, Pt, features=phi)
    np.testing.assert_allclose(mom.delta, np.abs(Pt @ phi - Ps @ phi))
    glob = si.oracle("density_global", Ps, Pt)
    np.testing.assert_allclose(glob.B, (Pt / Ps).max(axis=2))
    loc = si.oracle("density_local", Ps, Pt, slack=0.5)
    np.testing.assert_allclose(loc.B, 1.5 * (Pt / Ps + 1.0))
    assert [x.kind for x in (d, mom, glob, loc)] == list(si.KINDS)


@settings(max_examples=40, deadline=None)
@given(problems())
def test_oracle_contains_the_target(problem):
    Ps, Pt, phi, slack = problem
    for kind in si.KINDS:
        info = si.oracle(kind, Ps, Pt, features=phi, slack=slack)
        assert si.contains(info, Ps, Pt).all(), kind
        si.check_feasible(info, Ps)  # the target is a member, so the set is not empty


@settings(max_examples=30, deadline=None)
@given(problems())
def test_oracle_sets_contain_the_source(problem):
    Ps, Pt, phi, slack = problem
    for kind in si.KINDS:
        assert si.contains(si.oracle(kind, Ps, Pt, features=phi, slack=slack), Ps, Ps).all(), kind


def test_zero_over_zero_ratio_is_zero_and_its_cap_is_zero():
    Ps = np.array([[[0.5, 0.5, 0.0]]] * 3).reshape(3, 1, 3)
    Pt = np.array([[[0.2, 0.8, 0.0]]] * 3).reshape(3, 1, 3)
    np.testing.assert_allclose(si.density_ratio(Ps, Pt)[0, 0], [0.4, 1.6, 0.0])
    loc = si.oracle("density_local", Ps, Pt)
    np.testing.assert_allclose(loc.B[0, 0], [1.4, 2.6, 1.0])
    np.testing.assert_allclose(loc.caps(Ps)[0, 0], [0.7, 1.3, 0.0])


def test_infinite_ratio_has_no_density_bound():
    Ps = np.tile(np.array([0.5, 0.5, 0.0]), (3, 2, 1))
    Pt = Ps.copy()
    Pt[1, 0] = [0.4, 0.4, 0.2]
    with pytest.raises(ValueError, match=r"Pt\[1, 0, 2\] = 0.2 where Ps\[1, 0, 2\] = 0.*infinite.*\(1, 0\)"):
        si.oracle("density_global", Ps, Pt)
    si.oracle("distance", Ps, Pt)  # the other kinds do not need absolute continuity


# --------------------------------------------------------------------------- perturbation


def test_perturb_scales_the_bounds_and_can_exclude_the_target():
    rng = np.random.default_rng(1)
    Ps, Pt = _kernels(rng)
    phi = rng.normal(size=(4, 2))
    for kind in si.KINDS:
        info = si.oracle(kind, Ps, Pt, features=phi)
        loose = si.perturb(info, 2.0)
        assert si.contains(loose, Ps, Pt).all()
        tight = si.perturb(info, 0.5)
        bound = {"distance": "d", "moment": "delta"}.get(kind, "B")
        np.testing.assert_allclose(getattr(tight, bound), 0.5 * getattr(info, bound))
        assert not si.contains(tight, Ps, Pt).all(), kind


def test_perturbed_global_density_can_be_infeasible():
    rng = np.random.default_rng(2)
    Ps, Pt = _kernels(rng)
    info = si.perturb(si.oracle("density_global", Ps, Pt), 1e-3)
    with pytest.raises(si.InfeasibleSideInformation):
        si.check_feasible(info, Ps)


@pytest.mark.parametrize("factor", [0.0, -1.0, float("nan"), float("inf"), "2", True])
def test_perturb_rejects_bad_factors(factor):
    info = si.Distance(np.ones((2, 1)))
    with pytest.raises(ValueError, match="factor"):
        si.perturb(info, factor)


def test_perturb_rejects_other_objects():
    with pytest.raises(ValueError, match="must be a side_info.Distance, Moment or Density"):
        si.perturb(np.ones((2, 2)), 0.5)


# --------------------------------------------------------------------------- construction


@pytest.mark.parametrize(
    "build, match",
    [
        (lambda: si.Distance(np.ones(3)), "d must have 2 dimensions"),
        (lambda: si.Distance(-np.ones((2, 2))), r"d\[0, 0\] = -1; bounds must be nonnegative"),
        (lambda: si.Distance(np.full((2, 2), np.nan)), "must be finite"),
        (lambda: si.Distance(np.zeros((0, 2))), "at least one state"),
        (lambda: si.Distance("abc"), "numeric array"),
        (lambda: si.Moment(np.ones((3, 2)), np.ones((3, 2, 3))), r"delta must have shape \(S, A, M\) = \(3, A, 2\)"),
        (lambda: si.Moment(np.ones((3, 2)), np.ones((4, 2, 2))), "delta has shape"),
        (lambda: si.Moment(np.ones((3, 0)), np.ones((3, 2, 0))), "at least one"),
        (lambda: si.Moment(np.ones(3), np.ones((3, 2, 1))), "features must have 2 dimensions"),
        (lambda: si.Moment(np.ones((3, 1)), -np.ones((3, 2, 1))), "nonnegative"),
        (lambda: si.Moment(np.full((3, 1), np.inf), np.ones((3, 2, 1))), "finite"),
        (lambda: si.Density(np.ones(3)), r"shape \(S, A\) \(global\) or \(S, A, S\) \(local\)"),
        (lambda: si.Density(np.ones((3, 2, 4))), r"a local bound must have shape \(S, A, S\)"),
        (lambda: si.Density(-np.ones((3, 2))), "nonnegative"),
    ],
)
def test_invalid_side_information(build, match):
    with pytest.raises(ValueError, match=match):
        build()


def test_side_information_is_frozen_and_copied():
    d = np.ones((2, 3))
    info = si.Distance(d)
    d[0, 0] = 5.0
    assert info.d[0, 0] == 1.0
    with pytest.raises(ValueError):
        info.d[0, 0] = 2.0
    with pytest.raises(AttributeError):
        info.d = d
    assert (info.n_states, info.n_actions, info.shape) == (2, 3, (2, 3))


def test_describe_names_the_kind():
    rng = np.random.default_rng(3)
    Ps, Pt = _kernels(rng)
    for kind in si.KINDS:
        text = si.oracle(kind, Ps, Pt, features=np.eye(4)[:, :2]).describe()
        assert text.startswith(kind) and "max" in text


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda Ps, Pt: si.oracle("wasserstein", Ps, Pt), r"Unknown side-information kind 'wasserstein'; allowed: distance"),
        (lambda Ps, Pt: si.oracle("moment", Ps, Pt), r"needs features of shape \(S, M\) with S = 4"),
        (lambda Ps, Pt: si.oracle("moment", Ps, Pt, features=np.ones((3, 1))), r"expected \(S, M\) with S = 4"),
        (lambda Ps, Pt: si.oracle("distance", Ps, Pt, slack=-0.1), r"slack must be a number in \[0, 1e\+150\], got -0.1"),
        (lambda Ps, Pt: si.oracle("distance", Ps, Pt, slack="x"), r"slack must be a number in \[0, 1e\+150\], got 'x'"),
        (lambda Ps, Pt: si.oracle("distance", Ps, np.full((3, 2, 3), 1 / 3)), r"Ps has shape \(4, 2, 4\) but Pt has shape \(3, 2, 3\)"),
        (lambda Ps, Pt: si.oracle("distance", Ps * 2, Pt), r"Ps\[0, 0\] sums to 2"),
    ],
)
def test_invalid_oracle_arguments(call, match):
    Ps, Pt = _kernels(np.random.default_rng(4))
    with pytest.raises(ValueError, match=match):
        call(Ps, Pt)


# --------------------------------------------------------------------------- membership and feasibility


def test_contains_uses_the_tolerance():
    Ps = np.full((2, 1, 2), 0.5)
    P = np.array([[[0.6, 0.4]], [[0.5, 0.5]]])
    info = si.Distance(np.full((2, 1), 0.2 - 1e-10))
    np.testing.assert_array_equal(si.contains(info, Ps, P), [[True], [True]])
    np.testing.assert_array_equal(si.contains(info, Ps, P, tol=0.0), [[False], [True]])
    np.testing.assert_allclose(si.violation(info, Ps, P), [[1e-10], [0.0]], atol=1e-15)


def test_contains_checks_its_arguments():
    Ps = np.full((2, 1, 2), 0.5)
    info = si.Distance(np.ones((2, 1)))
    with pytest.raises(ValueError, match=r"P\[0, 0\] sums to 1.5"):
        si.contains(info, Ps, Ps * 1.5)
    with pytest.raises(ValueError, match=r"side information is for \(S, A\) = \(2, 1\) but the kernel has shape \(3, 1, 3\)"):
        si.contains(info, np.full((3, 1, 3), 1 / 3), np.full((3, 1, 3), 1 / 3))
    with pytest.raises(ValueError, match="tol"):
        si.contains(info, Ps, Ps, tol=-1.0)
    with pytest.raises(ValueError, match=r"P has shape \(3, 1, 3\) but Ps has shape \(2, 1, 2\)"):
        si.violation(info, Ps, np.full((3, 1, 3), 1 / 3))


def test_infeasible_density_names_the_pairs():
    S, A = 3, 4
    Ps = np.full((S, A, S), 1.0 / S)
    B = np.full((S, A), 2.0)
    B[1, 0], B[2, 3] = 0.5, 0.9
    with pytest.raises(si.InfeasibleSideInformation, match=r"2 pair\(s\) \(s, a\) = \(1, 0\), \(2, 3\).*sum to 0.5, 0.9 < 1.*B\[s, a\] >= 1") as err:
        si.check_feasible(si.Density(B), Ps)
    assert isinstance(err.value, ValueError)
    np.testing.assert_array_equal(err.value.pairs, [[1, 0], [2, 3]])


def test_infeasible_listing_is_truncated():
    S, A = 4, 3
    Ps = np.full((S, A, S), 1.0 / S)
    B = np.full((S, A, S), 0.5)
    with pytest.raises(si.InfeasibleSideInformation, match=r"12 pair\(s\).*and 7 more.*Σ_j B\[s, a, j\]"):
        si.check_feasible(si.Density(B), Ps)


def test_capacity_within_tolerance_is_feasible():
    Ps = np.full((2, 1, 2), 0.5)
    si.check_feasible(si.Density(np.full((2, 1), 1.0 - 5e-10)), Ps)
    with pytest.raises(si.InfeasibleSideInformation):
        si.check_feasible(si.Density(np.full((2, 1), 1.0 - 5e-9)), Ps)


def test_distance_and_moment_are_always_feasible():
    Ps = np.full((2, 1, 2), 0.5)
    si.check_feasible(si.Distance(np.zeros((2, 1))), Ps)
    si.check_feasible(si.Moment(np.ones((2, 1)), np.zeros((2, 1, 1))), Ps)


def test_check_feasible_rejects_mismatched_shapes_and_types():
    Ps = np.full((2, 1, 2), 0.5)
    with pytest.raises(ValueError, match=r"is for \(S, A\) = \(3, 1\)"):
        si.check_feasible(si.Distance(np.ones((3, 1))), Ps)
    with pytest.raises(ValueError, match="got dict"):
        si.check_feasible({"d": 1}, Ps)
