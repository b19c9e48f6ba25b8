"""Planning on sparse kernels: the same answers as on their dense twins, the LP where it is cheap, and scale."""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import given, settings
from hypothesis import strategies as st

from ibe_core import kernels, planning
from ibe_core._planning import sparse_tv
from ibe_core._planning.sparse_tv import SparseTVWorstCase, removed_mass, removed_mass_numpy
from tests.test_planning import mdp_lp, random_radius, sigma_lp

# The Garnet generator is the scale benchmark's own (bench/bench_scale.py).
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
from bench_scale import garnet  # noqa: E402

SETTINGS = settings(max_examples=40, deadline=None)
instances = st.tuples(st.integers(0, 2**32 - 1), st.integers(1, 9), st.integers(1, 3), st.integers(1, 9),
                      st.booleans())


def problem(seed, S, A, width, ties):
    """A dense kernel whose rows hold at most ``width`` next states (ties in masses and rewards if ``ties``)."""
    rng = np.random.default_rng(seed)
    P = rng.random((S, A, S))
    keep = np.zeros((S, A, S), dtype=bool)
    for s in range(S):
        for a in range(A):
            keep[s, a, rng.choice(S, size=min(width, S), replace=False)] = True
    P = np.where(keep, np.round(P * 3) + 1 if ties else P + 0.01, 0.0)
    P /= P.sum(axis=2, keepdims=True)
    R = rng.integers(-2, 3, (S, A)).astype(float) if ties else rng.normal(size=(S, A))
    V = rng.integers(0, 3, S).astype(float) if ties else rng.normal(size=S)
    return rng, P, R, V


def case(inst):
    """``(P, its CSR twin, R, V, radius)`` of a drawn instance."""
    rng, P, R, V = problem(*inst)
    return P, kernels.to_sparse(P), R, V, random_radius(rng, *R.shape)


# --------------------------------------------------------------------------- operators


@SETTINGS
@given(instances)
def test_sparse_operators_match_dense(inst):
    P, Q, R, V, rho = case(inst)
    np.testing.assert_allclose(planning.worst_case_tv(Q, V, rho), planning.worst_case_tv(P, V, rho), atol=1e-12)
    for u in planning.UNCERTAINTIES:
        np.testing.assert_allclose(planning.q_values(Q, R, 0.9, V, rho, u), planning.q_values(P, R, 0.9, V, rho, u),
                                   atol=1e-10)


@SETTINGS
@given(instances)
def test_sparse_worst_kernels_are_sparse_minimisers_on_their_support(inst):
    P, Q, R, V, rho = case(inst)
    S, A = R.shape
    rho_pairs = np.minimum(np.broadcast_to(rho, (S, A)), 1.0).reshape(S * A)
    sigma = planning.worst_case_tv(P, V, rho).reshape(S * A)
    for u in planning.UNCERTAINTIES:
        W = planning.worst_case(Q, V, rho, u)
        assert kernels.is_sparse(W) and W.shape == Q.shape
        kernels.check_kernel(W, "worst kernel")
        dense = W.toarray()
        support = Q.toarray() > 0
        if u == "tv":
            support[:, np.argmin(V)] = True  # the TV worst case adds the lowest-valued state
            np.testing.assert_allclose(dense @ V, sigma, atol=1e-12)
            assert (0.5 * np.abs(dense - Q.toarray()).sum(axis=1) <= rho_pairs + 1e-12).all()
        else:
            reference = planning.worst_case(P, V, rho, u).reshape(S * A, S)
            np.testing.assert_allclose(dense @ V, reference @ V, atol=1e-10)
        assert not (dense[~support] > 0).any()


def test_sparse_tv_worst_case_matches_the_lp():
    rng = np.random.default_rng(5)
    for _ in range(30):
        _, P, _, V = problem(int(rng.integers(0, 2**31)), 7, 2, int(rng.integers(1, 5)), bool(rng.integers(0, 2)))
        Q = kernels.to_sparse(P)
        rho = float(rng.choice([0.05, 0.2, 0.6]))
        sigma = planning.worst_case_tv(Q, V, rho)
        for s in range(7):
            for a in range(2):
                assert sigma[s, a] == pytest.approx(sigma_lp(P[s, a], V, rho), abs=1e-9)


@given(instances)
@SETTINGS
def test_the_compiled_kernel_and_its_numpy_twin_agree(inst):
    rng, P, _, V = problem(*inst)
    Q = kernels.to_sparse(P)
    rho = np.minimum(np.broadcast_to(random_radius(rng, *P.shape[:2]), P.shape[:2]), 1.0).reshape(-1)
    for w in (removed_mass(Q, V, rho), removed_mass_numpy(Q, V, rho)):
        assert (w >= 0).all() and (w <= Q.data + 1e-15).all()
        moved = np.bincount(kernels.row_ids(Q.indptr), weights=w, minlength=Q.shape[0])
        above = kernels.row_sums(sp.csr_array((Q.data * (V[Q.indices] > V.min()), Q.indices, Q.indptr),
                                              shape=Q.shape))
        np.testing.assert_allclose(moved, np.minimum(rho, above), atol=1e-12)
    w = removed_mass_numpy(Q, V, rho)
    moved = np.bincount(kernels.row_ids(Q.indptr), weights=w, minlength=Q.shape[0])
    twin = sp.csr_array((Q.data - w, Q.indices, Q.indptr), shape=Q.shape) @ V + moved * V.min()
    np.testing.assert_allclose(SparseTVWorstCase(Q, rho).sweep(V), twin, atol=1e-12)


def test_the_numpy_path_alone(monkeypatch):
    """Without numba the same answers come from the numpy twin (also the deep-row sort of both paths)."""
    rng = np.random.default_rng(8)
    S = 60
    P = np.full((S, 2, S), 1.0 / S)  # long rows of small masses: many picks, then the sort
    Q = kernels.to_sparse(P)
    V = rng.normal(size=S)
    compiled = planning.worst_case_tv(Q, V, 0.4)
    kernel_compiled = planning.worst_case(Q, V, 0.4).toarray()
    monkeypatch.setattr(sparse_tv, "_compiled", lambda: None)
    np.testing.assert_allclose(planning.worst_case_tv(Q, V, 0.4), compiled, atol=1e-13)
    np.testing.assert_allclose(planning.worst_case(Q, V, 0.4).toarray() @ V, kernel_compiled @ V, atol=1e-13)
    np.testing.assert_allclose(compiled, planning.worst_case_tv(P, V, 0.4), atol=1e-13)
    R = rng.normal(size=(S, 2))
    np.testing.assert_allclose(planning.solve(Q, R, 0.9, 0.4, tol=1e-11).values,
                               planning.solve(P, R, 0.9, 0.4, tol=1e-11).values, atol=1e-10)


# --------------------------------------------------------------------------- solvers


@SETTINGS
@given(instances, st.sampled_from(planning.UNCERTAINTIES), st.sampled_from([0.0, 0.5, 0.9]))
def test_sparse_solve_and_evaluate_match_dense(inst, uncertainty, gamma):
    rng, P, R, _ = problem(*inst)
    Q = kernels.to_sparse(P)
    S, A = R.shape
    rho = random_radius(rng, S, A)
    dense = planning.solve(P, R, gamma, rho, tol=1e-11, uncertainty=uncertainty)
    sparse = planning.solve(Q, R, gamma, rho, tol=1e-11, uncertainty=uncertainty)
    assert dense.converged and sparse.converged and sparse.residual <= 1e-11 * (1 - gamma)
    np.testing.assert_allclose(sparse.values, dense.values, atol=1e-10)
    for pi in (sparse.policy, rng.dirichlet(np.ones(A), S)):
        np.testing.assert_allclose(planning.evaluate(pi, Q, R, gamma, rho, tol=1e-11, uncertainty=uncertainty),
                                   planning.evaluate(pi, P, R, gamma, rho, tol=1e-11, uncertainty=uncertainty),
                                   atol=1e-10)


def test_sparse_solve_matches_the_lp():
    rng = np.random.default_rng(11)
    for _ in range(10):
        _, P, R, _ = problem(int(rng.integers(0, 2**31)), 12, 3, 3, False)
        res = planning.solve(kernels.to_sparse(P), R, 0.9)
        np.testing.assert_allclose(res.values, mdp_lp(P, R, 0.9), atol=1e-7)


@pytest.mark.parametrize("method", ["vi", "pi"])
def test_sparse_traces_match_dense(method):
    _, P, R, _ = problem(3, 8, 2, 3, False)
    for rho in (0.0, 0.2):
        a = planning.trace(P, R, 0.9, rho, method=method)
        b = planning.trace(kernels.to_sparse(P), R, 0.9, rho, method=method)
        assert len(a) == len(b) and b.converged
        np.testing.assert_allclose(b.values, a.values, atol=1e-9)


def test_value_iteration_on_a_sparse_kernel():
    _, P, R, _ = problem(4, 10, 3, 4, False)
    for rho in (0.0, 0.3):
        a = planning.value_iteration(kernels.to_sparse(P), R, 0.9, rho)
        np.testing.assert_allclose(a.values, planning.solve(P, R, 0.9, rho).values, atol=2e-8)


def test_a_garnet_of_twenty_thousand_states_solves_with_its_certificate():
    P, R = garnet(20_000)
    for rho in (0.0, 0.1):
        res = planning.solve(P, R, 0.9, rho)
        assert res.converged and res.residual <= 1e-8 * 0.1
        assert res.solves == 0 and res.sweeps < 40
        # the certificate, recomputed from scratch
        assert np.abs(planning.bellman_operator(P, R, 0.9, res.values, rho) - res.values).max() <= 1e-9


def test_modified_policy_iteration_beats_value_iteration_in_sweeps():
    P, R = garnet(2000)
    mpi = planning.solve(P, R, 0.9)
    vi = planning.value_iteration(P, R, 0.9)
    assert mpi.sweeps * 5 < vi.sweeps
    np.testing.assert_allclose(mpi.values, vi.values, atol=2e-8)


def test_sparse_inputs_give_sparse_outputs_and_dense_give_dense():
    _, P, R, V = problem(1, 5, 2, 2, False)
    Q = kernels.to_sparse(P, cls=sp.csr_matrix)
    assert isinstance(planning.worst_case(Q, V, 0.2), sp.csr_matrix)
    assert isinstance(planning.worst_case(Q, V, 0.0), sp.csr_matrix)
    assert isinstance(planning.worst_case(P, V, 0.2), np.ndarray)


def test_the_lower_bound_on_a_sparse_estimate():
    from ibe_core import theory

    _, P_hat, R, _ = problem(6, 8, 2, 3, False)
    _, Pt, _, _ = problem(7, 8, 2, 3, False)
    pi = planning.solve(P_hat, R, 0.9).policy
    dense = theory.lower_bound(pi, P_hat, R, 0.9, 0.2, Pt=Pt)
    sparse = theory.lower_bound(pi, kernels.to_sparse(P_hat), R, 0.9, 0.2, Pt=kernels.to_sparse(Pt))
    np.testing.assert_allclose(sparse.values, dense.values, atol=1e-9)
    np.testing.assert_allclose(sparse.target, dense.target, atol=1e-9)
    assert sparse.assumption == dense.assumption
    with pytest.raises(ValueError, match="give both kernels in the same kind"):
        theory.tv_per_pair(P_hat, kernels.to_sparse(Pt))


@pytest.mark.parametrize("read_only", [False, True])
def test_the_compiled_kernels_are_built_once_whatever_the_index_width(read_only):
    # every variant is compiled when the kernels are first built: no call compiles again
    compiled = sparse_tv._compiled()
    if compiled is None:
        pytest.skip("numba is not available here")
    built = {name: len(kernel.signatures) for name, kernel in compiled.items()}
    _, P, R, V = problem(9, 6, 2, 3, False)
    Q = sp.csr_array(kernels.to_sparse(P))  # scipy's default: 32-bit indices
    Q.data.flags.writeable = not read_only  # (the physics worlds' kernels are read-only)
    assert Q.indices.dtype == np.int32
    res = planning.solve(Q, R, 0.9, 0.2)
    planning.evaluate(res.policy, Q, R, 0.9, 0.2)
    planning.worst_case(Q, V, 0.2)
    assert {name: len(kernel.signatures) for name, kernel in compiled.items()} == built
