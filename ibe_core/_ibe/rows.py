"""The sampled rows of an estimation problem, in blocks, for dense and sparse kernels alike.

The solvers of :mod:`ibe_core._ibe` take rows as ``(P, C)`` tables (counts,
source masses).  A dense kernel's rows are its ``(S·A, S)`` view, every state
a column; a sparse kernel's row ``k`` is a table of its own *candidates* —
the support of the source row plus the observed next states, sorted — padded
to the widest row of the block.  Rows are handed out in blocks whose tables
hold about an eighth of the kernel's entries (dense) or a sixteenth of the
estimate's (sparse: a stored entry costs 12-16 bytes, a table entry 8, and
the solvers keep some twenty tables), so the solvers' working arrays stay a
fraction of one kernel, and every answer is written straight into the
estimate (no full-size copies of the inputs, no validation copies).  The
sparse estimate's structure is built by :func:`support_union` in chunks of
rows, never as a sum of two matrices.

Symbols: ``N = S·A`` rows, ``B`` rows in a block, ``C`` columns of its table.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ibe_core import kernels

_MIN_BLOCK = 1 << 12  # entries: below this a block is not worth splitting


@dataclass(frozen=True)
class Block:
    """Sampled rows, their counts and source masses as ``(B, C)`` tables.

    Attributes
    ----------
    rows : ndarray of shape (B,), int
        Flat row indices ``s·A + a``.
    n, q : ndarrays of shape (B, C), float
        Counts and source masses (0 on padding).
    idx : ndarray of shape (B, C), int, or None
        The state of every column (sparse rows; padding 0); ``None``: column ``j`` is state ``j``.
    width : ndarray of shape (B,), int, or None
        Columns in use per row (sparse rows).
    n_actions : int
    """

    rows: np.ndarray
    n: np.ndarray
    q: np.ndarray
    idx: np.ndarray | None
    width: np.ndarray | None
    n_actions: int

    def label(self, k: int) -> str:
        """``"row 17 (s=3, a=2)"`` for the block's ``k``-th row."""
        return kernels.row_label(int(self.rows[k]), self.n_actions)

    def bound(self, x):
        """A per-pair bound ``(S, A, ...)`` (or a sparse per-entry one) at the block's rows: (B, ...) or (B, C)."""
        if kernels.is_sparse(x):
            return _gather(x, self.rows, self.idx, self.width)
        x = np.asarray(x)
        return x.reshape((x.shape[0] * x.shape[1],) + x.shape[2:])[self.rows]


class Dense:
    """The rows of a dense ``(S, A, S)`` problem (read-only views of the inputs)."""

    def __init__(self, counts: np.ndarray, Ps: np.ndarray):
        S, A, _ = Ps.shape
        self.S, self.A = S, A
        self.n = counts.reshape(S * A, S)
        self.q = Ps.reshape(S * A, S)
        self.sampled = self.n.sum(axis=1) > 0
        self.shape = Ps.shape

    def with_prior(self, prior: str) -> np.ndarray:
        """The estimate's array, unsampled rows holding the prior (sampled rows are written by :meth:`write`)."""
        out = np.empty(self.shape)
        flat = out.reshape(self.q.shape)
        empty = ~self.sampled
        if prior == "source":
            np.copyto(flat, self.q, where=empty[:, None])
        else:
            flat[empty] = 1.0 / self.S
        return out

    def blocks(self):
        sampled = np.flatnonzero(self.sampled)
        step = max(1, max(_MIN_BLOCK, self.q.size // 8) // self.S)
        for start in range(0, sampled.size, step):
            rows = sampled[start:start + step]
            yield Block(rows, self.n[rows].astype(np.float64), self.q[rows], None, None, self.A)

    def write(self, out: np.ndarray, block: Block, p: np.ndarray) -> None:
        out.reshape(self.q.shape)[block.rows] = p


class Sparse:
    """The rows of a sparse ``(S·A, S)`` problem; the estimate stores each row's candidates."""

    def __init__(self, counts, Ps):
        self.S, self.A = kernels.shape_of(Ps)
        self.counts, self.Ps = counts, Ps
        # the estimate's structure: source support plus observed states; its values are the source's, which
        # unsampled rows keep (the prior) and sampled rows' answers overwrite
        self.union = support_union(Ps, counts)
        self.sampled = kernels.row_max(counts) > 0  # (counts are nonnegative: a row is sampled iff one is positive)

    def with_prior(self, prior: str):
        out = self.union
        if prior == "uniform":
            empty = np.flatnonzero(~self.sampled)
            lengths = out.indptr[empty + 1] - out.indptr[empty]
            out.data[_positions(out, empty)] = np.repeat(1.0 / np.maximum(lengths, 1), lengths)
        return out

    def blocks(self):
        sampled = np.flatnonzero(self.sampled)
        lengths = np.diff(self.union.indptr)[sampled]
        budget = max(_MIN_BLOCK, self.union.nnz // 16)
        # as many consecutive rows as keep their table (padded to the block's widest) within the budget, at
        # least one; a sampled row stores an entry at least, so a block has at most `budget` rows
        start = 0
        while start < sampled.size:
            window = lengths[start:start + budget]
            fits = np.maximum.accumulate(window) * np.arange(1, window.size + 1) <= budget
            end = start + max(1, int(np.count_nonzero(fits)))  # (fits is True, then False)
            rows = sampled[start:end]
            idx, width = _table(self.union, rows)
            yield Block(rows, _gather(self.counts, rows, idx, width), _gather(self.Ps, rows, idx, width), idx, width,
                        self.A)
            start = end

    def write(self, out, block: Block, p: np.ndarray) -> None:
        out.data[_positions(out, block.rows)] = p[np.arange(p.shape[1])[None, :] < block.width[:, None]]


def support_union(P, Q):
    """The positive entries of ``P`` and of ``Q`` (canonical CSR of one shape) as one canonical CSR of ``P``'s class.

    Its values are ``P``'s (0 where only ``Q`` is positive).  It is built in
    chunks of rows, in two passes (row lengths and the entries of ``Q`` that
    ``P`` lacks, then the entries), so that nothing the size of the
    matrices is allocated but the answer and those extra entries' keys --
    scipy's ``P + Q`` holds room for both matrices' entries, in 64-bit
    indices, and sorting its result copies again.  Indices are 32-bit when
    they fit (as scipy builds them).

    Returns
    -------
    CSR of shape ``P.shape``, float64, canonical
        Row ``k`` stores, in ascending order, the columns ``j`` with
        ``P[k, j] > 0`` or ``Q[k, j] > 0`` (stored zeros are not support).
    """
    N, S = P.shape
    chunks = _chunks(P.indptr, Q.indptr)
    lengths = np.empty(N, dtype=np.int64)
    extras = []  # per chunk: keys (k - r0)·S + j, ascending, of Q's positive entries that P lacks
    for r0, r1 in chunks:
        rows, cols, _ = _positive(P, r0, r1)
        keys = rows * S + cols
        q_rows, q_cols, _ = _positive(Q, r0, r1)
        extra = _not_in(q_rows * S + q_cols, keys)
        extras.append(extra)
        lengths[r0:r1] = np.bincount(rows, minlength=r1 - r0)
        if extra.size:
            lengths[r0:r1] += np.bincount(extra // S, minlength=r1 - r0)
    nnz = int(lengths.sum())
    index = np.int32 if max(nnz, S) <= np.iinfo(np.int32).max else np.int64
    indptr = np.zeros(N + 1, dtype=index)
    np.cumsum(lengths, out=indptr[1:])
    del lengths
    indices, data = np.empty(nnz, dtype=index), np.empty(nnz)
    for (r0, r1), extra in zip(chunks, extras):
        rows, cols, values = _positive(P, r0, r1)
        lo = int(indptr[r0])
        if not extra.size:  # (the common case: every observed state is in the source's support)
            indices[lo:lo + cols.size], data[lo:lo + cols.size] = cols, values
            continue
        both = np.concatenate([rows * S + cols, extra])
        order = np.argsort(both, kind="stable")  # the two ascending, disjoint key lists merged in one pass
        hi = lo + both.size
        np.remainder(both[order], S, out=indices[lo:hi], casting="unsafe")  # (columns fit the index type)
        data[lo:hi] = np.concatenate([values, np.zeros(extra.size)])[order]
    out = type(P)((data, indices, indptr), shape=P.shape, copy=False)
    out.has_canonical_format = True  # columns ascend in every row, none repeated
    return out


def _chunks(*indptrs) -> list[tuple[int, int]]:
    """Ranges of rows holding about a sixteenth of the matrices' entries together (at least ``_MIN_BLOCK``)."""
    ends = sum(p.astype(np.int64) for p in indptrs)  # entries of all matrices before each row, shape (N + 1,)
    total = int(ends[-1])
    step = max(_MIN_BLOCK, total // 16)
    cuts = np.unique(np.concatenate([[0], np.searchsorted(ends, np.arange(step, total, step)), [ends.size - 1]]))
    return [(int(a), int(b)) for a, b in zip(cuts[:-1], cuts[1:])]


def _not_in(other: np.ndarray, keys: np.ndarray) -> np.ndarray:
    """The keys of ``other`` missing from ``keys`` (both ascending, no repeats), ascending."""
    both = np.concatenate([keys, other])
    order = np.argsort(both, kind="stable")  # timsort: one linear merge of the two runs, keys first on a tie
    ranked = both[order]
    tie = ranked[1:] == ranked[:-1]
    if np.count_nonzero(tie) == other.size:  # the common case: all of them are there
        return other[:0]
    found = np.zeros(both.size, dtype=bool)
    found[order[1:][tie]] = True  # the second of a tie is other's
    return other[~found[keys.size:]]


def _positive(M, r0: int, r1: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rows ``k - r0`` (int64), columns and values of the positive stored entries of rows ``r0:r1`` (storage order)."""
    lo, hi = int(M.indptr[r0]), int(M.indptr[r1])
    rows = np.repeat(np.arange(r1 - r0), np.diff(M.indptr[r0:r1 + 1]))
    cols, values = M.indices[lo:hi], M.data[lo:hi]
    positive = values > 0
    if positive.all():
        return rows, cols, values
    return rows[positive], cols[positive], values[positive]


def _positions(M, rows: np.ndarray) -> np.ndarray:
    """Positions in ``M.data`` of the entries of ``rows`` (in order), shape (Σ lengths,)."""
    starts = M.indptr[rows]
    lengths = M.indptr[rows + 1] - starts
    offsets = np.repeat(starts - (np.cumsum(lengths) - lengths), lengths)
    return offsets + np.arange(int(lengths.sum()))


def _table(M, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The column indices of ``rows`` of a canonical CSR ``M``, padded with 0: (B, C) and the widths (B,)."""
    width = (M.indptr[rows + 1] - M.indptr[rows]).astype(np.int64)
    idx = np.zeros((rows.size, int(width.max(initial=0))), dtype=np.int64)
    idx[np.arange(idx.shape[1])[None, :] < width[:, None]] = M.indices[_positions(M, rows)]
    return idx, width


def _gather(M, rows: np.ndarray, idx: np.ndarray, width: np.ndarray) -> np.ndarray:
    """``M[rows[b], idx[b, c]]`` for a canonical CSR ``M`` (0 where not stored, and on padding), shape (B, C)."""
    S = M.shape[1]
    pos = _positions(M, rows)
    local = np.repeat(np.arange(rows.size), M.indptr[rows + 1] - M.indptr[rows])
    keys = local * S + M.indices[pos]  # sorted: rows ascend, columns ascend within a row
    valid = np.arange(idx.shape[1])[None, :] < width[:, None]
    query = (np.arange(rows.size)[:, None] * S + idx)[valid]
    at = np.minimum(np.searchsorted(keys, query), max(keys.size - 1, 0))
    out = np.zeros(idx.shape)
    if keys.size:
        out[valid] = np.where(keys[at] == query, M.data[pos][at], 0.0)
    return out
