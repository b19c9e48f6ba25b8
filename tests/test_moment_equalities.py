"""Moment IBE with zero bounds (equalities): the physics worlds' common case.

The oracle bounds of the physics worlds are zero for most features of most
pairs (the two kernels agree there), over sources with a handful of next
cells.  These rows run in the compiled loop with the pinned coordinates
fixed; the support LP that decides which states an equality forces to zero
is one LP per row, checked against one LP per state; a bound narrower than a
moment's rounding is an equality.
"""
from __future__ import annotations

import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import linprog
from test_estimation import _compare

from ibe_core import envs, sampling
from ibe_core import estimation as est
from ibe_core import side_info as si
from ibe_core._ibe import moment, moment_jit

PHYSICS = [name for name in envs.names() if envs.is_physics(name)]


@pytest.fixture(scope="module", params=PHYSICS)
def world(request):
    prob = envs.make(request.param)
    return prob, si.oracle("moment", prob.source.P, prob.target.P, prob.features)


def test_physics_worlds_are_solved_quickly_and_inside_the_box(world):
    prob, info = world
    counts = sampling.sample_counts(prob.target.P, 500, np.random.default_rng(0))
    moment_jit.warm()  # (a first call may compile; that is not what is timed)
    start = time.perf_counter()
    P = est.estimate(counts, prob.source.P, info)
    elapsed = time.perf_counter() - start
    sampled = counts.sum(axis=2) > 0
    assert si.violation(info, prob.source.P, P)[sampled].max() <= 1e-9
    np.testing.assert_allclose(P.sum(axis=2), 1.0, atol=1e-12)
    assert elapsed < 20.0  # (about 0.2-0.8 s on a quiet 2-core machine; it took 100-600 s with the numpy path)


def test_physics_rows_with_equalities_match_the_reference(world):
    # four sampled pairs with zero bounds against the per-pair cvxpy program
    prob, info = world
    rng = np.random.default_rng(1)
    with_zero = np.argwhere((info.delta <= 0).any(axis=2))
    counts = np.zeros(prob.source.P.shape)
    for s, a in with_zero[rng.choice(len(with_zero), size=min(4, len(with_zero)), replace=False)]:
        counts[s, a] = rng.multinomial(20, prob.target.P[s, a])
    _compare(counts, prob.source.P, info)


def _reachable_one_lp_per_state(A, b, q):
    """The twin: state ``j`` is reachable when ``max x_j`` over the slice is positive."""
    reachable = q > 0
    for j in np.flatnonzero(q <= 0):
        cost = np.zeros(q.size)
        cost[j] = -1.0
        res = linprog(cost, A_eq=A, b_eq=b, bounds=(0, None), method="highs")
        reachable[j] = res.x[j] > 1e-9
    return reachable


def _pinned_instance(seed, S, M):
    """Integer features (ties make forced zeros common), a source with zeros, some bounds 0.

    Returns the frame, the zero bounds among its kept features and the source row, or None.
    """
    rng = np.random.default_rng(seed)
    features = rng.integers(0, 3, size=(S, M)).astype(float)
    q = np.where(rng.random(S) < 0.5, 0.0, rng.random(S))
    q[rng.integers(S)] += 1.0
    q /= q.sum()
    closed = rng.random(M) < 0.7
    std, _ = moment._standardised(features, np.zeros((1, M)))
    frame = moment._Frame.of(std)
    if frame.rank == 0 or not closed[frame.keep].any():
        return None
    return frame, closed[frame.keep], q


@settings(max_examples=120, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(3, 12), st.integers(1, 3))
def test_support_lp_and_face_rule_match_one_lp_per_state(seed, S, M):
    if (drawn := _pinned_instance(seed, S, M)) is None:
        return
    frame, closed, q = drawn
    reachable, point = moment._reachable_states(frame, closed, q)
    A = np.concatenate([np.ones((1, S)), (frame.basis @ frame.G[closed].T).T])
    np.testing.assert_array_equal(reachable, _reachable_one_lp_per_state(A, A @ q, q))
    assert (point[reachable] > 0).all() and (point[~reachable] == 0).all()
    np.testing.assert_allclose(A @ point, A @ q, atol=1e-9)
    # the face rule (no LP) removes only states no feasible point uses, and all of them for one equality
    face = moment._face_states(frame.phi, closed[None], q[None])[0]
    assert not (reachable & ~face).any()
    if closed.sum() == 1:
        np.testing.assert_array_equal(face, reachable)


def test_a_bound_below_a_moments_rounding_is_an_equality():
    features = np.array([[0.0, 2.0], [1.0, 2.0], [2.0, 0.0]])
    _, delta = moment._standardised(features, np.array([[1e-16, 1e-14], [3e-15, 0.1]]))
    np.testing.assert_array_equal(delta == 0, [[True, False], [False, False]])  # (3e-15 / 2 >= 1e-15)
    np.testing.assert_allclose(delta[0, 1], 0.5e-14)


def test_rounding_width_boxes_of_an_absorbing_cell_are_solved():
    # Cart Pole's physics world: a pair whose only sample is the absorbing "fell" cell, pinned by a zero
    # bound, with three other bounds of 4e-17 (the oracle's rounding); the barrier could not meet them
    prob = envs.make("cart_pole_physics")
    info = si.oracle("moment", prob.source.P, prob.target.P, prob.features)
    fell = prob.features.shape[0] - 1
    tiny = (info.delta > 0) & (info.delta < 1e-15)
    rows = np.argwhere(tiny.any(axis=2) & (prob.source.P[..., fell] > 0))
    assert len(rows)
    counts = np.zeros(prob.source.P.shape)
    counts[rows[:, 0], rows[:, 1], fell] = 1.0
    P = est.estimate(counts, prob.source.P, info)
    assert si.violation(info, prob.source.P, P)[rows[:, 0], rows[:, 1]].max() <= 1e-9


def test_few_physics_rows_leave_the_compiled_path(world, monkeypatch):
    # degenerate rows (one sample on the absorbing cell: the optimum ties over most states) need a
    # logarithmic number of working-set rounds, and forced zeros are removed first
    # (0 of 3,500-6,000 rows per world now; 2-8 per world before the compiled repair had the numpy
    # method's minimum-norm metrics and the full-program fallback)
    prob, info = world
    left, sampled = [], 0
    solve_group = moment._solve_group
    monkeypatch.setattr(moment, "_solve_group", lambda grp, seeds: left.append(grp.q.shape[0]) or
                        solve_group(grp, seeds))
    for seed in range(3):
        counts = sampling.sample_counts(prob.target.P, 500, np.random.default_rng(seed))
        est.estimate(counts, prob.source.P, info)
        sampled += (counts.sum(axis=2) > 0).sum()
    assert sum(left) <= 0.001 * sampled
