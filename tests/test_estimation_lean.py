"""Estimation on sparse kernels (agreement with the dense path) and its peak memory."""
from __future__ import annotations

import functools
import sys
import tracemalloc
from pathlib import Path

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ibe_core import estimation as est
from ibe_core import kernels, sampling
from ibe_core import side_info as si
from ibe_core._ibe import rows

# The scale benchmark's Garnet pairs (bench/bench_scale_estimation.py)
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
from bench_scale_estimation import PER_PAIR, garnet_pair  # noqa: E402

AGREE = 1e-10           # distance, density and vanilla: the same exact rule on the same rows
MOMENT_OBSERVED = 1e-8  # moment: observed coordinates, both at the end of the central path (τ ≈ 1e-13)
PEAK_KERNELS = 3.0      # peak memory of an estimate, in units of one kernel array (dense) or its entries (sparse)


def _problem(rng, S, A, full_support):
    Ps = rng.dirichlet(np.ones(S), size=(S, A))
    if not full_support:  # a handful of next states per pair, as in the physics worlds
        Ps = np.where(rng.random(Ps.shape) < 0.7, 0.0, Ps)
        Ps[np.arange(S)[:, None], np.arange(A)[None, :], rng.integers(0, S, size=(S, A))] += 0.1
        Ps /= Ps.sum(axis=2, keepdims=True)
    Pt = 0.6 * Ps + 0.4 * rng.dirichlet(np.ones(S), size=(S, A)) * (Ps > 0)
    Pt /= Pt.sum(axis=2, keepdims=True)
    sizes = rng.choice([0, 1, 3, 10], size=(S, A))
    counts = np.stack([[rng.multinomial(sizes[s, a], Pt[s, a]) for a in range(A)] for s in range(S)])
    return counts, Ps, Pt, rng.normal(size=(S, 2))


def _sparse(x):
    S, A = x.shape[:2]
    return sp.csr_array(x.reshape(S * A, -1))


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**32 - 1), S=st.integers(2, 9), A=st.integers(1, 3), full=st.booleans(),
       method=st.sampled_from(["vanilla", "vanilla_source", "distance", "density_global", "density_local"]))
def test_sparse_agrees_with_dense(seed, S, A, full, method):
    counts, Ps, Pt, phi = _problem(np.random.default_rng(seed), S, A, full)
    dense = est.estimate_method(method, counts, Ps, Pt, features=phi)
    sparse = est.estimate_method(method, _sparse(counts), _sparse(Ps), _sparse(Pt), features=phi)
    assert isinstance(sparse, sp.csr_array)
    expected = dense.copy()
    if method == "vanilla" and not full:  # the uniform prior is uniform over the source row's support
        empty = counts.sum(axis=2) == 0
        expected[empty] = (Ps[empty] > 0) / (Ps[empty] > 0).sum(axis=1, keepdims=True)
    np.testing.assert_allclose(kernels.to_dense(sparse), expected, rtol=0, atol=AGREE)


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**32 - 1), S=st.integers(2, 9), A=st.integers(1, 3), scale=st.sampled_from([0.2, 1.0, 3.0]))
def test_sparse_moment_agrees_with_dense_on_full_support(seed, S, A, scale):
    # with every state in the source's support the two programs are the same
    counts, Ps, Pt, phi = _problem(np.random.default_rng(seed), S, A, True)
    info = si.perturb(si.oracle("moment", Ps, Pt, features=phi), scale)
    dense = est.estimate(counts, Ps, info)
    sparse = kernels.to_dense(est.estimate(_sparse(counts), _sparse(Ps), info))
    np.testing.assert_allclose(sparse.sum(axis=2), 1.0, atol=1e-12)
    assert np.abs(sparse - dense).max(where=counts > 0, initial=0.0) <= MOMENT_OBSERVED


def test_sparse_moment_keeps_to_the_support_and_the_box():
    rng = np.random.default_rng(4)
    counts, Ps, Pt, phi = _problem(rng, 12, 2, False)
    info = si.oracle("moment", Ps, Pt, features=phi)
    P = est.estimate(_sparse(counts), _sparse(Ps), info)
    dense = kernels.to_dense(P)
    support = (Ps > 0) | (counts > 0)
    assert (dense[~support] == 0).all()
    sampled = counts.sum(axis=2) > 0
    assert (si.violation(info, Ps, dense)[sampled] <= 1e-9).all()
    np.testing.assert_allclose(dense.sum(axis=2), 1.0, atol=1e-12)


def test_sparse_needs_sparse_counts_and_the_fast_backend():
    counts, Ps, Pt, phi = _problem(np.random.default_rng(1), 4, 2, True)
    with pytest.raises(ValueError, match="counts is a dense"):
        est.estimate(counts, _sparse(Ps), None)
    with pytest.raises(ValueError, match="needs a dense kernel"):
        est.estimate(_sparse(counts), _sparse(Ps), si.oracle("distance", Ps, Pt), backend="cvxpy")


def _peak(fn) -> int:
    tracemalloc.start()
    try:
        fn()
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


@pytest.mark.parametrize("method", est.METHODS)
def test_peak_memory_is_a_few_kernels_dense(method):
    rng = np.random.default_rng(0)
    S, A = 120, 5
    Ps = rng.dirichlet(np.full(S, 0.3), size=(S, A))
    Pt = rng.dirichlet(np.full(S, 0.3), size=(S, A))
    counts = np.stack([[rng.multinomial(10, Pt[s, a]) for a in range(A)] for s in range(S)])
    phi = rng.normal(size=(S, 2))
    info = None if method.startswith("vanilla") else si.oracle(method, Ps, Pt, features=phi)
    prior = "source" if method == "vanilla_source" else None
    est.estimate(counts, Ps, info, prior=prior)  # (compiled code loaded outside the measurement)
    assert _peak(lambda: est.estimate(counts, Ps, info, prior=prior)) <= PEAK_KERNELS * Ps.nbytes


@pytest.mark.parametrize("method", est.METHODS)
def test_peak_memory_is_a_few_kernels_sparse(method):
    rng = np.random.default_rng(0)
    S, A, width = 3000, 4, 4
    rows = S * A
    cols = np.sort(rng.integers(0, S, size=(rows, width)), axis=1).ravel()

    def kernel():
        P = sp.coo_array((rng.dirichlet(np.ones(width), size=rows).ravel(), (np.repeat(np.arange(rows), width),
                                                                              cols)), shape=(rows, S))
        return P.tocsr()  # canonical: duplicates summed, indices sorted

    Ps, Pt = kernel(), kernel()
    counts = sampling.sample_counts(Pt, 3 * rows, rng)
    phi = rng.normal(size=(S, 2))
    info = None if method.startswith("vanilla") else si.oracle(method, Ps, Pt, features=phi)
    prior = "source" if method == "vanilla_source" else None
    est.estimate(counts, Ps, info, prior=prior)
    assert _peak(lambda: est.estimate(counts, Ps, info, prior=prior)) <= PEAK_KERNELS * kernels.kernel_bytes(Ps)


@functools.cache
def _garnet_problem(pairs: int, index: str):
    """The benchmark's problem with the kernels' index arrays in ``index`` (scipy builds int32 from dense arrays)."""
    Ps, Pt, phi = garnet_pair(pairs)
    Ps, Pt = (sp.csr_array((M.data, M.indices.astype(index), M.indptr.astype(index)), shape=M.shape) for M in (Ps, Pt))
    return sampling.sample_counts(Pt, PER_PAIR * pairs, np.random.default_rng(1)), Ps, Pt, phi


@pytest.mark.parametrize("index", ["int32", "int64"])
@pytest.mark.parametrize("method", est.METHODS)
def test_sparse_peak_memory_is_within_three_times_the_source_at_scale(method, index):
    # 10^4 pairs, 5 next states per row, 10 samples per pair; the unit is the source's stored bytes (values,
    # column indices and row pointers): the estimate itself, on the source's support, is about one of them
    counts, Ps, Pt, phi = _garnet_problem(10_000, index)
    info = None if method.startswith("vanilla") else si.oracle(method, Ps, Pt, features=phi)
    prior = "source" if method == "vanilla_source" else None
    est.estimate(counts, Ps, info, prior=prior)
    assert _peak(lambda: est.estimate(counts, Ps, info, prior=prior)) <= PEAK_KERNELS * kernels.kernel_bytes(Ps)


def _random_csr(rng, N, S, density, index, integers):
    """A canonical CSR (N, S) with some stored zeros and some empty rows, index arrays in ``index``."""
    dense = np.where(rng.random((N, S)) < density, rng.integers(0, 4, size=(N, S)), 0).astype(float)
    dense[rng.random(N) < 0.2] = 0.0
    M = sp.csr_array(dense)
    M.data[rng.random(M.nnz) < 0.2] = 0.0  # stored zeros (not support)
    if not integers:
        M.data *= rng.random(M.nnz) + 0.5
    data = M.data.astype(np.int64) if integers else M.data
    return sp.csr_array((data, M.indices.astype(index), M.indptr.astype(index)), shape=(N, S))


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), N=st.integers(1, 40), S=st.integers(1, 12),
       density=st.sampled_from([0.0, 0.1, 0.4, 1.0]), index=st.sampled_from(["int32", "int64"]),
       integers=st.booleans(), chunk=st.sampled_from([1, 7, 4096]))
def test_support_union_is_the_union_of_positive_entries(seed, N, S, density, index, integers, chunk):
    rng = np.random.default_rng(seed)
    P = _random_csr(rng, N, S, 0.3, index, False)
    Q = _random_csr(rng, N, S, density, index, integers)
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(rows, "_MIN_BLOCK", chunk)  # (many chunks of rows, down to one entry each)
        U = rows.support_union(P, Q)
    U.check_format(full_check=True)
    support = (P.toarray() > 0) | (Q.toarray() > 0)
    got = np.zeros((N, S), dtype=bool)
    got[np.repeat(np.arange(N), np.diff(U.indptr)), U.indices] = True
    assert U.nnz == support.sum() and (got == support).all()  # each entry once, exactly the union
    assert all((np.diff(U.indices[U.indptr[k]:U.indptr[k + 1]]) > 0).all() for k in range(N))
    np.testing.assert_array_equal(U.toarray(), np.where(P.toarray() > 0, P.toarray(), 0.0))  # P's values
    assert type(U) is type(P) and U.has_canonical_format and U.data.dtype == np.float64
