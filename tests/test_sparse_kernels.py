"""Sparse kernels: validation, conversions, MDPs holding them, sampling from them."""
from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import given
from hypothesis import strategies as st

from ibe_core import kernels, sampling
from ibe_core.mdp import ShiftProblem, TabularMDP


def random_kernel(rng: np.random.Generator, S: int, A: int, width: int | None = None) -> np.ndarray:
    """A dense (S, A, S) kernel; with ``width``, each row has at most ``width`` nonzeros (a Garnet-like row)."""
    P = rng.random((S, A, S))
    if width is not None:
        keep = np.zeros((S, A, S), dtype=bool)
        for s in range(S):
            for a in range(A):
                keep[s, a, rng.choice(S, size=min(width, S), replace=False)] = True
        P = np.where(keep, P + 0.05, 0.0)
    return P / P.sum(axis=2, keepdims=True)


@pytest.fixture
def pair():
    P = random_kernel(np.random.default_rng(0), 6, 5, width=3)
    return P, kernels.to_sparse(P)


# --------------------------------------------------------------------------- kinds, shapes, conversions


def test_shapes_and_round_trip(pair):
    P, Q = pair
    assert kernels.is_sparse(Q) and not kernels.is_sparse(P)
    assert kernels.shape_of(P) == kernels.shape_of(Q) == (6, 5)
    assert Q.shape == (30, 6) and Q.nnz == 90
    np.testing.assert_array_equal(kernels.to_dense(Q), P)
    assert kernels.to_sparse(Q) is Q and kernels.to_dense(P) is P
    np.testing.assert_array_equal(kernels.rows_of(P), Q.toarray())
    assert kernels.from_rows(kernels.rows_of(P), Q).shape == (30, 6)
    np.testing.assert_array_equal(kernels.from_rows(Q, P), P)
    assert isinstance(kernels.to_sparse(P, cls=sp.csr_matrix), sp.csr_matrix)


def test_a_canonical_kernel_is_used_as_it_is(pair):
    _, Q = pair
    for x in (Q.data, Q.indices, Q.indptr):
        x.setflags(write=False)
    assert kernels.check_kernel(Q) is Q


def test_duplicates_are_summed_and_indices_sorted():
    # row 0: columns (1, 0, 1) -> 0.5 at 0, 0.25 + 0.25 at 1; row 1: column 1
    Q = sp.csr_array((np.array([0.25, 0.5, 0.25, 1.0]), np.array([1, 0, 1, 1]), np.array([0, 3, 4, 4, 4])),
                     shape=(4, 2))
    with pytest.raises(ValueError, match=r"P row 2 \(s=1, a=0\) sums to 0"):
        kernels.check_kernel(Q)
    Q = sp.csr_array((np.array([0.25, 0.5, 0.25, 1.0, 1.0, 1.0]), np.array([1, 0, 1, 1, 0, 1]),
                      np.array([0, 3, 4, 5, 6])), shape=(4, 2))
    Q_in = Q.copy()
    out = kernels.check_kernel(Q)
    np.testing.assert_array_equal(out.toarray(), [[0.5, 0.5], [0, 1], [1, 0], [0, 1]])
    assert out.has_canonical_format
    np.testing.assert_array_equal(Q.indices, Q_in.indices)  # the input is left alone


def test_integer_entries_and_stored_zeros_are_accepted():
    Q = sp.csr_array((np.array([1, 0, 1]), np.array([0, 1, 1]), np.array([0, 2, 3])), shape=(2, 2))
    out = kernels.check_kernel(Q)
    assert out.dtype == np.float64 and out.nnz == 3


# --------------------------------------------------------------------------- bad input


def _row17_off(P: np.ndarray):
    """The kernel with row 17 (s=3, a=2) scaled to sum to 0.98."""
    P = P.copy()
    P[3, 2] *= 0.98
    return sp.csr_array(P.reshape(30, 6))


@pytest.mark.parametrize("make, message", [
    (lambda P, Q: _row17_off(P), r"^P row 17 \(s=3, a=2\) sums to 0\.98; each row must sum to 1$"),
    (lambda P, Q: sp.csr_array(Q[:29]), r"its 29 rows are not a multiple of its 6 columns"),
    (lambda P, Q: sp.csr_array(np.ones((1, 0))), r"needs at least one state and one action"),
    (lambda P, Q: sp.coo_array(Q), r"P is a scipy.sparse COO matrix; a sparse kernel must be CSR .*P.tocsr\(\)"),
    (lambda P, Q: sp.csc_array(Q), r"P is a scipy.sparse CSC matrix"),
    (lambda P, Q: _entry(Q, 7, np.nan), r"^P row 2 \(s=0, a=2\), column \d is nan; all entries must be finite$"),
    (lambda P, Q: _entry(Q, 7, -0.5), r"^P row 2 \(s=0, a=2\), column \d is -0.5; probabilities must be nonnegative$"),
    (lambda P, Q: _entry(Q, 7, 1j), r"entries must be real"),
])
def test_bad_sparse_kernels_are_refused(pair, make, message):
    P, Q = pair
    with pytest.raises(ValueError, match=message):
        kernels.check_kernel(make(P, Q))


def _entry(Q, i, value):
    Q = Q.astype(np.complex128) if isinstance(value, complex) else Q.copy()
    Q.data[i] = value
    return Q


def test_mixed_kinds_are_refused(pair):
    P, Q = pair
    with pytest.raises(ValueError, match=r"Ps is a dense \(S, A, S\) array but Pt is a scipy.sparse CSR"):
        kernels.check_kernel_pair(P, Q)
    with pytest.raises(ValueError, match="give both kernels in the same kind"):
        kernels.check_kernel_pair(Q, P)
    with pytest.raises(ValueError, match="must match"):
        kernels.check_kernel_pair(Q, kernels.to_sparse(random_kernel(np.random.default_rng(1), 5, 6)))


def test_sizes_are_refused_before_the_entries_are_read(pair, monkeypatch):
    _, Q = pair
    Q = Q.copy()
    Q.data[0] = np.nan  # never reached: the size comes first
    monkeypatch.setattr(kernels, "MAX_NONZEROS", 89)
    with pytest.raises(ValueError, match=r"P stores 90 entries .*; at most 89 are supported"):
        kernels.check_kernel(Q)
    monkeypatch.setattr(kernels, "MAX_SPARSE_STATES", 5)
    with pytest.raises(ValueError, match=r"at most 5 states and 100 actions are supported in a sparse kernel"):
        kernels.check_kernel(Q)


def test_dense_only_functions_name_the_sparse_kernel(pair):
    from ibe_core import checks

    with pytest.raises(ValueError, match=r"^Ps is a scipy.sparse matrix; this function needs a dense"):
        checks.check_kernel(pair[1], "Ps")


def test_to_dense_refuses_a_kernel_too_big_for_a_dense_array():
    S = 20_000  # dense: 20,000 x 1 x 20,000 entries = 3 GiB
    Q = sp.csr_array((np.ones(S), np.arange(S), np.arange(S + 1)), shape=(S, S))
    with pytest.raises(ValueError, match=r"the dense kernel would have 20,000 x 1 x 20,000"):
        kernels.to_dense(Q)


def test_counts_are_checked_in_the_kernel_kind(pair):
    P, Q = pair
    c = sampling.sample_counts(Q, 50, np.random.default_rng(0))
    assert kernels.check_counts(c, Q).dtype == np.float64
    with pytest.raises(ValueError, match="counts is a scipy.sparse CSR .* but the kernel is a dense"):
        kernels.check_counts(c, P)
    bad = c.astype(np.float64)
    bad.data[0] = 0.5
    with pytest.raises(ValueError, match=r"counts row \d+ \(s=\d, a=\d\), column \d is 0.5; counts must be whole"):
        kernels.check_counts(bad, Q)
    with pytest.raises(ValueError, match=r"counts has shape \(30, 5\); expected \(30, 6\)"):
        kernels.check_counts(sp.csr_array(np.ones((30, 5))), Q)


def test_integer_counts_can_be_kept_without_a_float_copy(pair):
    _, Q = pair
    c = sampling.sample_counts(Q, 50, np.random.default_rng(0))
    kept = kernels.check_counts(c, Q, keep_integers=True)
    assert kept.data.dtype == c.data.dtype and np.shares_memory(kept.data, c.data)
    np.testing.assert_array_equal(kept.toarray(), kernels.check_counts(c, Q).toarray())
    bad = c.copy()
    bad.data[1] = -2
    with pytest.raises(ValueError, match=r"counts row \d+ \(s=\d, a=\d\), column \d is -2; counts must be nonnegative"):
        kernels.check_counts(bad, Q, keep_integers=True)
    bad.data[1] = 2**53 + 2
    with pytest.raises(ValueError, match="counts must be at most 2"):
        kernels.check_counts(bad, Q, keep_integers=True)
    floats = c.astype(np.float64)
    floats.data[0] = 0.5  # float counts are checked as before, whatever keep_integers says
    with pytest.raises(ValueError, match="counts must be whole"):
        kernels.check_counts(floats, Q, keep_integers=True)


# --------------------------------------------------------------------------- MDPs


def test_mdps_hold_either_kind(pair):
    P, Q = pair
    R = np.arange(30.0).reshape(6, 5)
    m = TabularMDP(Q, R, 0.9)
    assert m.sparse and (m.n_states, m.n_actions) == (6, 5)
    assert not m.P.data.flags.writeable
    assert m.with_kernel(m.P).P is m.P  # a frozen kernel is shared, not copied
    Q.data[0] = 0.0  # the MDP kept its own copy of a writeable input
    assert m.P.data[0] != 0.0
    src = TabularMDP(P, R, 0.9)
    feats = np.ones((6, 1))
    with pytest.raises(ValueError, match="source kernel is a dense .* but target is a scipy.sparse"):
        ShiftProblem(src, m, feats)
    prob = ShiftProblem(m.with_kernel(kernels.to_sparse(P)), m, feats)
    assert prob.n_states == 6


# --------------------------------------------------------------------------- sampling


@given(st.integers(0, 2**32 - 1), st.integers(1, 9), st.integers(1, 4), st.integers(1, 9), st.booleans())
def test_sparse_sampling_draws_the_dense_transitions(seed, S, A, width, per_pair):
    rng = np.random.default_rng(seed)
    P = random_kernel(rng, S, A, width=width)
    Q = kernels.to_sparse(P)
    n = 3 if per_pair else 200
    t_dense = sampling.sample_transitions(P, n, np.random.default_rng(seed), per_pair)
    t_sparse = sampling.sample_transitions(Q, n, np.random.default_rng(seed), per_pair)
    np.testing.assert_array_equal(t_dense.s_next, t_sparse.s_next)
    assert (P[t_sparse.s, t_sparse.a, t_sparse.s_next] > 0).all()
    c = sampling.sample_counts(Q, n, np.random.default_rng(seed), per_pair)
    assert isinstance(c, sp.csr_array) and c.has_canonical_format
    np.testing.assert_array_equal(c.toarray().reshape(S, A, S),
                                  sampling.sample_counts(P, n, np.random.default_rng(seed), per_pair))


def test_sparse_counts_at_a_scale_dense_counts_cannot_reach():
    S, A = 100_000, 5
    rng = np.random.default_rng(0)
    cols = rng.integers(0, S, size=(S * A, 5))
    cols.sort(axis=1)
    Q = sp.csr_array((np.full(S * A * 5, 0.2), cols.ravel(), np.arange(0, S * A * 5 + 1, 5)), shape=(S * A, S))
    Q.sum_duplicates()
    c = sampling.sample_counts(Q, 10_000, rng)
    assert c.shape == (S * A, S) and c.sum() == 10_000
    with pytest.raises(ValueError, match="n_states must be a whole number in"):
        sampling.counts_from_transitions(sampling.sample_transitions(Q, 5, rng), S, A)


def test_cumulative_entries_match_the_dense_cdf(pair):
    P, Q = pair
    F = sampling.cumulative_rows(P)
    rows = np.repeat(np.arange(Q.shape[0]), np.diff(Q.indptr))
    np.testing.assert_array_equal(sampling.cumulative_entries(Q), F[rows, Q.indices])


# --------------------------------------------------------------------------- side information and bounds


def _shifted_pair(rng, S, A, width):
    Ps = random_kernel(rng, S, A, width=width)
    Pt = Ps * rng.random((S, A, S))  # support within the source's: density bounds exist
    Pt[Pt.sum(axis=2) == 0] = Ps[Pt.sum(axis=2) == 0]
    return Ps, Pt / Pt.sum(axis=2, keepdims=True)


def _as_dense_bound(B, Ps):
    """A sparse local bound as the dense one it stands for (equal wherever the cap B · Ps can be nonzero)."""
    S, A = kernels.shape_of(B)
    return np.where(Ps > 0, B.toarray().reshape(S, A, S), 0.0)


@given(st.integers(0, 2**32 - 1), st.integers(1, 8), st.integers(1, 3), st.integers(1, 8))
def test_side_information_and_bounds_agree_on_both_kinds(seed, S, A, width):
    from ibe_core import side_info, theory

    rng = np.random.default_rng(seed)
    Ps, Pt = _shifted_pair(rng, S, A, width)
    Qs, Qt = kernels.to_sparse(Ps), kernels.to_sparse(Pt)
    phi = rng.random((S, 2))
    P_other = random_kernel(rng, S, A)
    for kind in side_info.KINDS:
        dense = side_info.oracle(kind, Ps, Pt, features=phi, slack=0.1)
        sparse = side_info.oracle(kind, Qs, Qt, features=phi, slack=0.1)
        assert dense.kind == sparse.kind
        for name in ("d", "delta", "B"):
            if hasattr(dense, name):
                a, b = getattr(dense, name), getattr(sparse, name)
                if kernels.is_sparse(b):
                    a, b = np.where(Ps > 0, a, 0.0), _as_dense_bound(b, Ps)
                np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)
        for P in (Pt, P_other):
            np.testing.assert_allclose(side_info.violation(dense, Ps, P),
                                       side_info.violation(sparse, Qs, kernels.to_sparse(P)), atol=1e-12)
        if kind.startswith("density"):
            np.testing.assert_allclose(side_info.capacity(dense, Ps), side_info.capacity(sparse, Qs), atol=1e-12)
            side_info.check_feasible(sparse, Qs)
    np.testing.assert_allclose(theory.tv_per_pair(Ps, Pt), theory.tv_per_pair(Qs, Qt), atol=1e-15)
    R = rng.random((S, A))
    assert theory.training_bound(Ps, Pt, 0.9, R) == pytest.approx(theory.training_bound(Qs, Qt, 0.9, R), abs=1e-12)


def test_sparse_side_information_messages():
    from ibe_core import side_info

    Ps = kernels.to_sparse(random_kernel(np.random.default_rng(0), 4, 2, width=2))
    Pt = kernels.to_sparse(np.full((4, 2, 4), 0.25))
    with pytest.raises(ValueError, match=r"Pt\[0, 0, \d\] = 0.25 where Ps\[0, 0, \d\] = 0, so the density ratio"):
        side_info.oracle("density_local", Ps, Pt)
    dense_local = side_info.Density(np.ones((4, 2, 4)))
    with pytest.raises(ValueError, match="a local bound must be of the kernel's kind"):
        side_info.capacity(dense_local, Ps)
    bad = Ps.copy()
    bad.data[0] = -1.0
    with pytest.raises(ValueError, match=r"B row 0 \(s=0, a=0\), column \d is -1; bounds must be nonnegative"):
        side_info.Density(bad)


def test_a_read_only_dense_kernel_is_neither_copied_by_validation_nor_by_an_mdp():
    P = random_kernel(np.random.default_rng(3), 4, 2)
    P.setflags(write=False)
    assert kernels.check_kernel(P) is P
    assert TabularMDP(P, np.zeros((4, 2)), 0.9).P is P
    view = np.asarray(random_kernel(np.random.default_rng(4), 4, 2))
    mdp = TabularMDP(view, np.zeros((4, 2)), 0.9)  # writeable: the MDP keeps its own frozen copy
    assert mdp.P is not view and not mdp.P.flags.writeable
