r"""Transition kernels, dense or sparse: the one kernel type of :mod:`ibe_core`.

A kernel is either

- **dense**: an ndarray ``P`` of shape ``(S, A, S)``, row ``P[s, a]``; or
- **sparse**: a ``scipy.sparse`` CSR matrix (``csr_matrix`` or ``csr_array``)
  of shape ``(S*A, S)`` whose row ``k = s*A + a`` is ``P[s, a]``.

Both are validated by the same rules (:func:`check_kernel`): entries finite
and nonnegative, every row summing to 1 within
:data:`~ibe_core.checks.ROW_SUM_TOL`, sizes within :mod:`ibe_core.limits`
(dense: ``MAX_STATES``, ``MAX_ACTIONS``, ``MAX_ARRAY_ENTRIES``; sparse:
``MAX_SPARSE_STATES``, ``MAX_ACTIONS``, ``MAX_NONZEROS``), sizes checked
before anything is copied.  A sparse row is named by its flat index and its
pair: ``"P row 17 (s=3, a=2) sums to 0.98"``.  A function that takes a kernel
returns kernels of the kind it was given.

Sparse rules
------------
- Only CSR is accepted.  COO, CSC and the other formats are refused with the
  conversion to use (``P.tocsr()``): every sweep reads CSR rows, and a
  silent conversion would copy a large input.
- The canonical form (sorted column indices, no duplicates) is what the
  engines read.  A non-canonical matrix is copied into it, duplicates summed
  -- the value scipy itself gives such an entry; a canonical one is used as
  it is, never copied (integer data is converted to float64, which copies
  the values only).
- Stored zeros are allowed and mean probability 0: they are not support.
- Kinds never mix: a dense source with a sparse target is refused
  (:func:`check_kernel_pair`); :func:`to_dense` and :func:`to_sparse`
  convert.

Glossary: ``S`` states, ``A`` actions, ``N = S*A`` rows, ``nnz`` stored
entries; :func:`rows_of` is the ``(N, S)`` row view both kinds share.
"""
from __future__ import annotations

import math

import numpy as np
import scipy.sparse as sp

from ibe_core.checks import MAX_COUNT, ROW_SUM_TOL, check_entries
from ibe_core.checks import check_counts as check_dense_counts
from ibe_core.checks import check_kernel as check_dense_kernel
from ibe_core.limits import MAX_ACTIONS, MAX_MAGNITUDE, MAX_NONZEROS, MAX_SPARSE_STATES, array_bytes

__all__ = [
    "check_counts", "check_kernel", "check_kernel_pair", "check_sparse_bounds", "describe_kind", "freeze",
    "from_rows", "is_sparse", "kernel_bytes", "row_ids", "row_label", "row_max", "row_sums", "rows_of",
    "segment_cumsum", "shape_of",
    "to_dense", "to_sparse",
]


def is_sparse(P) -> bool:
    """Whether ``P`` is a ``scipy.sparse`` matrix or array (of any format)."""
    return sp.issparse(P)


def describe_kind(P) -> str:
    """``"a dense (S, A, S) array"`` or ``"a scipy.sparse CSR (S·A, S) matrix"``, for messages."""
    if is_sparse(P):
        return f"a scipy.sparse {P.format.upper()} (S·A, S) matrix"
    return "a dense (S, A, S) array"


def row_label(k: int, n_actions: int) -> str:
    """``"row 17 (s=3, a=2)"``: flat row ``k = s*A + a`` of a sparse kernel, named by its pair."""
    s, a = divmod(int(k), int(n_actions))
    return f"row {int(k)} (s={s}, a={a})"


def shape_of(P) -> tuple[int, int]:
    """``(S, A)`` of a dense ``(S, A, S)`` or sparse ``(S*A, S)`` kernel (shape only, entries unchecked).

    Raises
    ------
    ValueError
        If the shape is not a kernel's.
    """
    if is_sparse(P):
        return _sparse_shape(P, "P")
    shape = np.shape(P)
    if len(shape) != 3 or shape[2] != shape[0]:
        raise ValueError(f"P has shape {shape}; a kernel must have shape (S, A, S) or be a sparse (S·A, S) matrix")
    return int(shape[0]), int(shape[1])


def _sparse_shape(P, name: str) -> tuple[int, int]:
    """``(S, A)`` of a CSR ``(S*A, S)`` matrix, its size refused past the limits (nothing allocated)."""
    if P.format != "csr":
        raise ValueError(
            f"{name} is a scipy.sparse {P.format.upper()} matrix; a sparse kernel must be CSR of shape (S·A, S) "
            f"(convert with {name}.tocsr())"
        )
    if P.ndim != 2:
        raise ValueError(f"{name} has shape {P.shape}; a sparse kernel must have shape (S·A, S)")
    N, S = (int(d) for d in P.shape)
    if N == 0 or S == 0:
        raise ValueError(f"{name} has shape {P.shape}; it needs at least one state and one action")
    if N % S:
        raise ValueError(
            f"{name} has shape {P.shape}; a sparse kernel must have shape (S·A, S): "
            f"its {N:,} rows are not a multiple of its {S:,} columns"
        )
    A = N // S
    if S > MAX_SPARSE_STATES or A > MAX_ACTIONS:
        raise ValueError(
            f"{name} has shape {P.shape} (S = {S:,}, A = {A:,}); at most {MAX_SPARSE_STATES:,} states and "
            f"{MAX_ACTIONS} actions are supported in a sparse kernel"
        )
    if P.nnz > MAX_NONZEROS:
        raise ValueError(
            f"{name} stores {P.nnz:,} entries ({array_bytes(2 * P.nnz)}); at most {MAX_NONZEROS:,} "
            "are supported (see ibe_core.limits)"
        )
    return S, A


# --------------------------------------------------------------------------- validation


def check_kernel(P, name: str = "P"):
    """Validate a dense or sparse kernel (see the module docstring); returns it in the same kind.

    Parameters
    ----------
    P : array_like of shape (S, A, S), or scipy.sparse CSR of shape (S*A, S)
    name : str
        The argument's name in messages.

    Returns
    -------
    ndarray of shape (S, A, S), float64, or CSR of shape (S*A, S), float64, canonical
        The input itself whenever it already meets the rules.
    """
    if not is_sparse(P):
        return check_dense_kernel(P, name)
    S, A = _sparse_shape(P, name)
    P = _canonical(P, name)
    bad = ~np.isfinite(P.data)
    if bad.any():
        raise ValueError(f"{_locate(P, bad, A, name)} is {P.data[np.argmax(bad)]}; all entries must be finite")
    bad = P.data < 0
    if bad.any():
        raise ValueError(
            f"{_locate(P, bad, A, name)} is {P.data[np.argmax(bad)]:.6g}; probabilities must be nonnegative"
        )
    sums = P @ np.ones(S)
    bad = np.abs(sums - 1.0) > ROW_SUM_TOL
    if bad.any():
        k = int(np.argmax(bad))
        raise ValueError(f"{name} {row_label(k, A)} sums to {sums[k]:.10g}; each row must sum to 1")
    return P


def _locate(P, bad: np.ndarray, A: int, name: str) -> str:
    """``"P row 17 (s=3, a=2), column 4"``: where the first flagged stored entry is."""
    i = int(np.argmax(bad))
    k = int(np.searchsorted(P.indptr, i, side="right")) - 1
    return f"{name} {row_label(k, A)}, column {int(P.indices[i])}"


def _canonical(P, name: str, floats: bool = True):
    """``P`` with float64 values, valid structure and sorted, unique column indices (a copy only if needed).

    ``floats=False`` keeps integer values as they are (no float copy).
    """
    data = P.data
    kind = data.dtype.kind
    if kind == "c":
        if np.any(data.imag != 0):
            i = int(np.argmax(data.imag != 0))
            raise ValueError(f"{_locate(P, data.imag != 0, P.shape[0] // P.shape[1], name)} is {data[i]}; "
                             "entries must be real (no imaginary part)")
        data = data.real
    elif kind not in "biuf":
        raise ValueError(f"{name} must hold numbers, got a sparse matrix of dtype {data.dtype}")
    indptr, indices = P.indptr, P.indices
    N, S = P.shape
    if indptr.shape != (N + 1,) or indptr[0] != 0 or indptr[-1] != indices.shape[0] or np.any(np.diff(indptr) < 0):
        raise ValueError(f"{name} has an invalid CSR structure (indptr); build it with scipy.sparse.csr_array")
    if indices.size and (indices.min() < 0 or indices.max() >= S):
        raise ValueError(f"{name} has a column index outside [0, {S}); build it with scipy.sparse.csr_array")
    if data is not P.data or (data.dtype != np.float64 and (floats or data.dtype.kind not in "iu")):
        P = type(P)((np.asarray(data, dtype=np.float64), indices, indptr), shape=P.shape, copy=False)
    # (scipy's has_canonical_format is a flag anyone may set: it is checked on the indices, not trusted)
    if not P.has_canonical_format or not _sorted_unique(indptr, indices):
        P = P.copy()
        P.has_sorted_indices = False
        P.has_canonical_format = False
        P.sum_duplicates()  # sorts the indices of every row, summing repeated ones
    return P


def _sorted_unique(indptr: np.ndarray, indices: np.ndarray, chunk: int = 2**22) -> bool:
    """Whether the column indices of every row strictly increase (sorted, no repeats).

    Checked in chunks of ``chunk`` entries, so the temporaries stay a few MB whatever the matrix.
    """
    n = indices.size
    for lo in range(0, n - 1, chunk):
        hi = min(lo + chunk, n - 1)  # compares entries lo..hi
        rising = indices[lo + 1:hi + 1] > indices[lo:hi]
        # an entry that starts a row (position k = indptr[r] in lo+1..hi) may be below the one before it
        first = indptr[np.searchsorted(indptr, lo + 1):np.searchsorted(indptr, hi, side="right")]
        rising[first - lo - 1] = True
        if not rising.all():
            return False
    return True


def check_kernel_pair(P, Q, names: tuple[str, str] = ("Ps", "Pt")):
    """Validate two kernels of the same kind and shape (e.g. source and target); returns both."""
    if is_sparse(P) != is_sparse(Q):
        raise ValueError(
            f"{names[0]} is {describe_kind(P)} but {names[1]} is {describe_kind(Q)}; give both kernels in the "
            "same kind (ibe_core.kernels.to_sparse or to_dense converts)"
        )
    P = check_kernel(P, names[0])
    Q = check_kernel(Q, names[1])
    if P.shape != Q.shape:
        raise ValueError(f"{names[0]} has shape {P.shape} but {names[1]} has shape {Q.shape}; they must match")
    return P, Q


def check_counts(counts, like, keep_integers: bool = False):
    """Validate counts for the checked kernel ``like``: same kind, whole numbers in ``[0, 2**53]``.

    Parameters
    ----------
    counts : array_like of shape (S, A, S), or CSR of shape (S*A, S)
    like : checked kernel (dense or sparse)
    keep_integers : bool
        Sparse counts with integer values keep them (no float64 copy of the
        values; a reader gathering them into float tables needs none).

    Returns
    -------
    ndarray of shape (S, A, S), float64, or canonical CSR of shape (S*A, S), float64
    (or of the input's integer dtype with ``keep_integers``)
    """
    if is_sparse(counts) != is_sparse(like):
        raise ValueError(
            f"counts is {describe_kind(counts)} but the kernel is {describe_kind(like)}; give counts in the "
            "kernel's kind (sampling returns sparse counts for a sparse kernel)"
        )
    if not is_sparse(like):
        return check_dense_counts(counts, like.shape)
    _sparse_shape(counts, "counts")
    if counts.shape != like.shape:
        raise ValueError(f"counts has shape {counts.shape}; expected {like.shape} to match the kernel")
    c = _canonical(counts, "counts", floats=not keep_integers)
    rules = (
        (lambda x: ~np.isfinite(x), "counts must be finite"), (lambda x: x < 0, "counts must be nonnegative"),
        (lambda x: x != np.round(x), "counts must be whole numbers"),
        (lambda x: x > MAX_COUNT, "counts must be at most 2^53 (exact in float64)"))
    if c.data.dtype.kind in "iu":  # finite whole numbers already: no rounded copy of the values
        rules = rules[1:2] + rules[3:]
    _check_stored(c, "counts", rules)
    return c


def check_sparse_bounds(B, name: str, n_states: int, n_actions: int):
    """A sparse per-entry bound (CSR ``(S*A, S)``, e.g. a local density bound): finite, in ``[0, MAX_MAGNITUDE]``.

    Returns
    -------
    canonical CSR of shape (S*A, S), float64
    """
    _sparse_shape(B, name)
    if B.shape != (n_states * n_actions, n_states):
        raise ValueError(f"{name} has shape {B.shape}; expected (S·A, S) = ({n_states * n_actions}, {n_states})")
    B = _canonical(B, name)
    _check_stored(B, name, (
        (lambda x: ~np.isfinite(x), "entries must be finite"), (lambda x: x < 0, "bounds must be nonnegative"),
        (lambda x: x > MAX_MAGNITUDE, f"entries must lie in [0, {MAX_MAGNITUDE:g}]")))
    return B


def _check_stored(M, name: str, rules) -> None:
    """Raise at the first stored entry of ``M`` breaking one of ``rules`` (``(predicate on data, rule)`` pairs)."""
    A = M.shape[0] // M.shape[1]
    for predicate, rule in rules:
        bad = predicate(M.data)
        if bad.any():
            raise ValueError(f"{_locate(M, bad, A, name)} is {M.data[np.argmax(bad)]:g}; {rule}")


# --------------------------------------------------------------------------- conversions and views


def to_dense(P) -> np.ndarray:
    """A checked kernel as a dense ``(S, A, S)`` array (refused past the dense size limits, before allocating)."""
    P = check_kernel(P, "P")
    if not is_sparse(P):
        return P
    S, A = shape_of(P)
    check_entries((S, A, S), "the dense kernel")
    return check_dense_kernel(P.toarray().reshape(S, A, S), "P")


def to_sparse(P, cls=sp.csr_array):
    """A checked kernel as a canonical CSR ``(S*A, S)`` matrix (``cls``: ``csr_array`` or ``csr_matrix``)."""
    P = check_kernel(P, "P")
    if is_sparse(P):
        return P
    S, A, _ = P.shape
    out = cls(P.reshape(S * A, S))
    out.has_canonical_format = True  # built from a dense array: sorted, no duplicates
    return out


def rows_of(P):
    """The ``(S*A, S)`` row view of a checked kernel: a reshape of a dense one, a sparse one itself."""
    if is_sparse(P):
        return P
    S, A, _ = P.shape
    return P.reshape(S * A, S)


def row_sums(M) -> np.ndarray:
    """Sum of each row of an ``(N, S)`` array or CSR matrix, shape (N,), summed left to right."""
    return M @ np.ones(M.shape[1])


def row_max(M) -> np.ndarray:
    """Largest *stored* entry of each row of a CSR matrix (0 for a row storing none), shape (N,).

    For nonnegative entries (ratios) and for amounts clipped at 0 afterwards,
    this is the row maximum: an entry not stored is 0.
    """
    out = np.zeros(M.shape[0])
    lengths = np.diff(M.indptr)
    full = lengths > 0
    if M.nnz:
        out[full] = np.maximum.reduceat(M.data, M.indptr[:-1][full])
    return out


def row_ids(indptr: np.ndarray) -> np.ndarray:
    """The row of every stored entry of a CSR matrix with row pointers ``indptr``, shape (nnz,) int64."""
    return np.repeat(np.arange(indptr.shape[0] - 1), np.diff(indptr))


def segment_cumsum(values: np.ndarray, indptr: np.ndarray) -> np.ndarray:
    """Cumulative sums of ``values`` within each row segment ``indptr[k]:indptr[k+1]``, shape (nnz,).

    Summed left to right within each row, as ``np.cumsum`` sums a dense row
    (so the result agrees with the dense row's cumulative sums bit for bit),
    never through a running total over all rows (which would lose digits).
    Rows are processed longest first, one vectorised step per position:
    ``O(nnz)`` in all whatever the row lengths.
    """
    out = np.array(values, dtype=np.float64, copy=True)
    lengths = np.diff(indptr)
    if not lengths.size:
        return out
    by_length = np.argsort(-lengths, kind="stable")
    sorted_lengths = lengths[by_length]
    starts = indptr[:-1][by_length]
    for j in range(1, int(sorted_lengths[0])):
        live = starts[: int(np.searchsorted(-sorted_lengths, -j, side="left"))] + j
        out[live] += out[live - 1]
    return out


def from_rows(rows, like):
    """``rows`` (``(S*A, S)``, dense or CSR) in the kind of the checked kernel ``like``.

    A dense ``like`` gets an ``(S, A, S)`` array; a sparse one a CSR of ``like``'s class.
    """
    S, A = shape_of(like)
    if is_sparse(like):
        return rows if type(rows) is type(like) else type(like)(rows)
    dense = rows.toarray() if is_sparse(rows) else np.asarray(rows)
    return dense.reshape(S, A, S)


def _immutable(x) -> bool:
    """Whether no writeable array shares ``x``'s memory: ``x`` and every array it views are read-only."""
    while isinstance(x, np.ndarray):
        if x.flags.writeable:
            return False
        x = x.base
    return True


def freeze(P):
    """A read-only version of a checked kernel: the input itself if nothing writeable shares its memory, else a copy."""
    if not is_sparse(P):
        if _immutable(P):
            return P
        out = np.array(P, dtype=np.float64, copy=True)
        out.setflags(write=False)
        return out
    parts = (P.data, P.indices, P.indptr)
    if all(_immutable(x) for x in parts):
        return P
    data, indices, indptr = (np.array(x, copy=True) for x in parts)
    for x in (data, indices, indptr):
        x.setflags(write=False)
    out = type(P)((data, indices, indptr), shape=P.shape, copy=False)
    out.has_canonical_format = True  # a copy of a checked (canonical) kernel
    return out


def kernel_bytes(P) -> int:
    """Memory of a kernel's entries: ``8 S A S`` bytes dense, values plus indices sparse."""
    if is_sparse(P):
        return int(P.data.nbytes + P.indices.nbytes + P.indptr.nbytes)
    return int(math.prod(np.shape(P))) * 8
