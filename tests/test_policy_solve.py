"""The sparse policy-evaluation solve against the dense LAPACK solve it stands in for."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ibe_core import envs
from ibe_core._planning import TVModel, policy_solve


def _local_kernel(rng, S, per_row, spread):
    """A row-stochastic (S, S) kernel with ``per_row`` nonzeros near the diagonal (``spread`` wide), dense layout."""
    Q = np.zeros((S, S))
    cols = (np.arange(S)[:, None] + rng.integers(-spread, spread + 1, (S, per_row))) % S
    np.add.at(Q, (np.repeat(np.arange(S), per_row), cols.ravel()), rng.dirichlet(np.ones(per_row), size=S).ravel())
    return Q


def _random_kernel(rng, S, density):
    """A row-stochastic (S, S) kernel with about ``density`` nonzeros at random places (at least one a row)."""
    Q = rng.random((S, S)) * (rng.random((S, S)) < density)
    Q[np.arange(S), rng.integers(0, S, S)] += 0.5
    return Q / Q.sum(axis=1, keepdims=True)


def _close(fast, slow):
    scale = max(1.0, float(np.abs(slow).max()))
    return float(np.abs(fast - slow).max()) <= 1e-12 * scale


@settings(max_examples=80)
@given(st.integers(0, 2**32 - 1), st.integers(1, 120), st.sampled_from(["local", "random", "dense", "absorbing"]),
       st.sampled_from([0.0, 0.5, 0.9, 0.99, 0.999]))
def test_the_sparse_lu_solves_what_the_dense_solve_does(seed, S, kind, gamma):
    rng = np.random.default_rng(seed)
    if kind == "local":
        Q = _local_kernel(rng, S, int(rng.integers(1, 6)), int(rng.integers(1, 4)))
    elif kind == "random":
        Q = _random_kernel(rng, S, 0.05)
    elif kind == "dense":
        Q = rng.dirichlet(np.ones(S), size=S)
    else:  # absorbing states and a shared sink column, as a TV adversary's reply has
        Q = _local_kernel(rng, S, 3, 2)
        Q[rng.random(S) < 0.3] = 0.0
        Q[:, int(rng.integers(0, S))] += 1e-3
        Q[Q.sum(axis=1) == 0, 0] = 1.0
        Q /= Q.sum(axis=1, keepdims=True)
    r = rng.normal(size=S) * 10.0 ** rng.integers(-3, 4)
    slow = np.linalg.solve(np.eye(S) - gamma * Q, r)
    assert _close(policy_solve.solve_sparse(Q, gamma, r), slow)
    assert _close(policy_solve.solve(Q, gamma, r), slow)
    assert np.array_equal(policy_solve.solve_dense(Q, gamma, r), slow)  # the dense twin is the old solve


@settings(max_examples=10)
@given(st.integers(0, 2**32 - 1), st.sampled_from([300, 441]), st.sampled_from(["local", "random"]))
def test_the_chosen_solve_on_large_sparse_kernels(seed, S, kind):
    rng = np.random.default_rng(seed)
    Q = _local_kernel(rng, S, 5, 3) if kind == "local" else _random_kernel(rng, S, 0.01)
    r = rng.normal(size=S)
    M = policy_solve.system(Q, 0.9)
    if kind == "local":  # banded: the sparse LU is chosen
        assert policy_solve.sparse_plan(M) is not None
    assert _close(policy_solve.solve(Q, 0.9, r), np.linalg.solve(np.eye(S) - 0.9 * Q, r))


def test_the_system_is_the_old_one_bit_for_bit():
    rng = np.random.default_rng(0)
    Q = rng.dirichlet(np.ones(50), size=50)
    assert np.array_equal(policy_solve.system(Q, 0.95), np.eye(50) - 0.95 * Q)


def test_dense_and_small_kernels_keep_the_dense_solve():
    rng = np.random.default_rng(1)
    dense = rng.dirichlet(np.ones(400), size=400)
    assert policy_solve.sparse_plan(policy_solve.system(dense, 0.9)) is None
    small = _local_kernel(rng, 100, 3, 1)
    assert policy_solve.sparse_plan(policy_solve.system(small, 0.9)) is None


def test_a_wide_envelope_keeps_the_dense_solve():
    # sparse, but scattered: a pivot-free LU in this order would fill most of the matrix
    Q = _random_kernel(np.random.default_rng(2), 400, 0.01)
    assert policy_solve.sparse_plan(policy_solve.system(Q, 0.9)) is None


def test_heavy_states_go_last_and_keep_the_sparse_lu():
    # the TV adversary's reply: every row sends some mass to one low-valued state
    rng = np.random.default_rng(4)
    Q = _local_kernel(rng, 400, 3, 1)
    Q[:, 7] += 0.1
    Q[3, :] += 0.5 / 400
    Q /= Q.sum(axis=1, keepdims=True)
    M = policy_solve.system(Q, 0.9)
    pattern = policy_solve.sparse_plan(M)
    assert pattern is not None
    perm = pattern.perm
    assert sorted(perm[-2:]) == [3, 7] and np.array_equal(np.sort(perm), np.arange(400))
    r = rng.normal(size=400)
    assert _close(policy_solve.solve(Q, 0.9, r), np.linalg.solve(np.eye(400) - 0.9 * Q, r))


@pytest.mark.parametrize("name", ["cart_pole_physics", "pendulum_physics", "mountain_car_physics"])
def test_physics_policy_kernels_take_the_sparse_lu_and_agree(name):
    prob = envs.make(name)
    P, R, gamma = prob.target.P, prob.target.R, prob.target.gamma
    S, A = R.shape
    rng = np.random.default_rng(3)
    for radius in (0.0, 0.1, 0.1, 0.3):
        model = TVModel(P, R, gamma, np.full((S, A), radius))
        pi = rng.integers(0, A, S)
        Q = model.action_kernel(rng.normal(size=S), pi)
        r = R[np.arange(S), pi]
        assert policy_solve.sparse_plan(policy_solve.system(Q, gamma)) is not None
        assert _close(policy_solve.solve_sparse(Q, gamma, r), np.linalg.solve(np.eye(S) - gamma * Q, r))
        assert _close(policy_solve.solve(Q, gamma, r), np.linalg.solve(np.eye(S) - gamma * Q, r))
