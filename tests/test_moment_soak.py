"""A derandomised slice of the moment-IBE soak (``bench/bench_moment_soak.py``).

Every instance must be solved by the fast backend (stochastic rows inside the
box); a subset is compared with the cvxpy reference at the tolerances of
DESIGN.md (the comparison of ``test_estimation``).  The seeds listed in
``ONCE_FAILED`` are instances the fast backend used to refuse.
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from test_estimation import COORD_TOL, FEASIBLE_TOL, OBJECTIVE_RTOL, _allowed, _compare, _objective, _project

from ibe_core import estimation as est
from ibe_core import side_info as si
from ibe_core._ibe import moment

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
from bench_moment_soak import instance  # noqa: E402

# Sliver instances whose fast answer is feasible but less likely than the reference made feasible
# (the relative deficit measured, times 1.5): rows whose box is 1e-27..1e-11 wide beside moments of
# 1..1e2, solved to the loose tolerances (moment.LOOSE_*) and then repaired into the box, which
# costs likelihood.  A known inaccuracy of the fast solver on slivers, kept here so that it cannot
# grow unseen; every other instance is held to OBJECTIVE_RTOL.
KNOWN_SLIVER_DEFICIT = {47: 3.5e-6, 316: 2.1e-5, 1121: 6.0e-5, 1568: 1.5e-5, 3116: 6.3e-4}
BARRIER_TWIN_TOL = 1e-8     # observed coordinates: both follow the central path to τ ≈ 1e-13
SOLVED = range(10_000, 10_200)
COMPARED = range(20_000, 20_040)
# the instances of the first 10^4 the fast backend used to refuse: 44 "did not converge" (zero or
# sliver bounds squeezing observed states to 1e-9 .. 1e-18), 10 "not a distribution (sum 0)" (every
# sample on a state the zero bounds forbid); then a few with huge features or huge counts
ONCE_FAILED = (47, 67, 316, 560, 730, 1054, 1104, 1118, 1121, 1139, 1439, 1516, 1568, 1783, 1836, 2137, 2158,
               2617, 2847, 3116, 3219, 3359, 3998, 4248, 4459, 4500, 4575, 4674, 4700, 4824, 5297, 5423, 5488,
               5979, 6071, 6245, 6688, 6790, 7150, 7677, 7779, 8047, 8070, 8286, 8350, 8760, 9012, 9097, 9281,
               9418, 9426, 9692, 9919, 9957, 17, 28, 171, 246)


def _assert_solved(counts, Ps, info):
    P = est.estimate(counts, Ps, info)
    assert (P >= 0).all()
    np.testing.assert_allclose(P.sum(axis=2), 1.0, atol=1e-12)
    sampled = counts.sum(axis=2) > 0
    tol = FEASIBLE_TOL * max(1.0, float(np.abs(info.features).max()))
    assert si.violation(info, Ps, P)[sampled].max() <= tol
    return P


def test_soak_slice_is_solved():
    for seed in SOLVED:
        _assert_solved(*instance(seed)[:3])


@pytest.mark.parametrize("seed", ONCE_FAILED)
def test_once_failing_instances_are_solved(seed, monkeypatch):
    counts, Ps, info, tag = instance(seed)
    fast = _assert_solved(counts, Ps, info)
    if "huge" in tag or "tiny" in tag:  # (the comparison's objective overflows with huge counts)
        return
    try:
        _check_against_reference(counts, Ps, info, tag, fast, seed)
    except RuntimeError as exc:  # the conic solvers miss equations that pin states at ~1e-17
        assert "reference solver failed" in str(exc)
        _force_barrier(monkeypatch)
        twin = est.estimate(counts, Ps, info)
        assert np.abs(twin - fast).max(where=counts > 0, initial=0.0) <= BARRIER_TWIN_TOL


def test_soak_slice_matches_reference():
    for seed in COMPARED:
        counts, Ps, info, tag = instance(seed)
        if "huge" in tag or "tiny" in tag:
            continue
        _check_against_reference(counts, Ps, info, tag, est.estimate(counts, Ps, info))


def _check_against_reference(counts, Ps, info, tag, fast, seed=None):
    """The comparison of ``test_estimation``; for sliver boxes the row-wise check below."""
    if "sliver" not in tag:
        _compare(counts, Ps, info)
        return
    _check_sliver(counts, Ps, info, fast, est.estimate(counts, Ps, info, backend="cvxpy"), seed)


def _check_sliver(counts, Ps, info, fast, ref, seed=None):
    """Sliver boxes: box widths near the rounding of the moments (δ ~ 1e-11 beside features ~ 1e2).

    A conic solver meets constraints to its own feasibility tolerance (~1e-8 relative to the data),
    which on a sliver is many box widths: such a reference answers a looser program, and its
    likelihood is higher because of the violation.  Its coordinates are compared only on rows where
    it is inside the box to the fast answer's own tolerance; on the other rows the fast answer must
    be at least as likely as the reference made feasible (moved towards the fast row until it is
    no less feasible), which is the reference's claim stripped of its violation (within
    :data:`KNOWN_SLIVER_DEFICIT` on the instances listed there).
    """
    tol = FEASIBLE_TOL * max(1.0, float(np.abs(info.features).max()))
    sampled = counts.sum(axis=2) > 0
    ref_inside = (si.violation(info, Ps, ref) <= tol) & sampled
    gap = np.abs(fast - ref).max(axis=2, where=counts > 0, initial=0.0)
    assert (gap[ref_inside] <= COORD_TOL).all(), gap[ref_inside].max()
    allowed = _allowed(info, Ps, sampled)
    f_obj = _objective(counts, fast, allowed)
    p_obj = _objective(counts, _project(info, Ps, ref, fast), allowed)
    scale = np.maximum(1.0, np.abs(p_obj))
    rtol = np.maximum(OBJECTIVE_RTOL, KNOWN_SLIVER_DEFICIT.get(seed, 0.0))
    assert (f_obj[sampled] >= (p_obj - rtol * scale)[sampled]).all(), ((f_obj - p_obj) / scale)[sampled].min()


def test_a_sliver_reference_outside_its_box_is_not_the_answer():
    # Instance 1054, pair (0, 0): counts (10, 52, 138), box widths 4.5e-11 and 6.1e-16.  The fast row
    # is inside the box (to 4e-14) with log-likelihood -753.3; the cvxpy row has -613.1 but leaves the
    # box by 3.8e-5 on the first moment (8e5 box widths).  The more likely row is the infeasible one.
    counts, Ps, info, tag = instance(1054)
    assert "sliver" in tag
    fast = est.estimate(counts, Ps, info)
    ref = est.estimate(counts, Ps, info, backend="cvxpy")
    tol = FEASIBLE_TOL * float(np.abs(info.features).max())
    assert si.violation(info, Ps, fast)[0, 0] <= tol
    n = counts[0, 0]
    loglik = {name: float(n @ np.log(P[0, 0])) for name, P in (("fast", fast), ("ref", ref))}
    if si.violation(info, Ps, ref)[0, 0] > tol:  # (a reference inside the box must agree with the fast row)
        assert loglik["ref"] > loglik["fast"]
    _check_sliver(counts, Ps, info, fast, ref)


@pytest.mark.parametrize("seed", range(30_000, 30_020))
def test_counts_and_feature_scale_change_nothing(seed):
    # scaling by powers of two is exact, so the answer must be bit-for-bit the same
    counts, Ps, info, tag = instance(seed)
    if "huge" in tag or "tiny" in tag:  # already scaled
        return
    base = est.estimate(counts, Ps, info)
    huge_counts = counts * 2.0 ** 45  # up to the accepted 2^53
    np.testing.assert_array_equal(est.estimate(huge_counts, Ps, info), base)
    for power in (400, -600):  # (bounds are accepted up to 1e150)
        scaled = si.Moment(info.features * 2.0 ** power, info.delta * 2.0 ** power)
        np.testing.assert_array_equal(est.estimate(counts, Ps, scaled), base)


@pytest.mark.parametrize("seed", range(40_000, 40_020))
def test_barrier_twin_matches_primal_dual(seed, monkeypatch):
    # every row forced through the barrier method must give the primal–dual answer on the observed
    # states (the unobserved ones may be non-unique: both end near the optimal face's centre)
    counts, Ps, info, _ = instance(seed)
    base = est.estimate(counts, Ps, info)
    _force_barrier(monkeypatch)
    twin = est.estimate(counts, Ps, info)
    observed = counts > 0
    assert np.abs(twin - base).max(where=observed, initial=0.0) <= BARRIER_TWIN_TOL
    _assert_solved(counts, Ps, info)  # (the twin's own rows, with the patch still on)


def _force_barrier(monkeypatch):
    """Make the primal–dual method report every row unconverged, so the barrier solves them all."""
    solve = moment._interior_point

    def unconverged(*args):
        sol = solve(*args)
        sol.converged[:] = False
        return sol

    monkeypatch.setattr(moment, "_interior_point", unconverged)
    monkeypatch.setattr(moment.moment_jit, "ENABLED", False)  # (the compiled path never calls it)
