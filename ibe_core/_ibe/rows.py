"""The sampled rows of an estimation problem, in blocks, for dense and sparse kernels alike.

The solvers of :mod:`ibe_core._ibe` take rows as ``(P, C)`` tables (counts,
source masses).  A dense kernel's rows are its ``(S·A, S)`` view, every state
a column; a sparse kernel's row ``k`` is a table of its own *candidates* —
the support of the source row plus the observed next states, sorted — padded
to the widest row of the block.  Rows are handed out in blocks whose tables
hold about an eighth of the kernel's entries, so the solvers' working arrays
stay a fraction of one kernel, and every answer is written straight into the
estimate (no full-size copies of the inputs, no validation copies).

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
        # the estimate's structure: source support plus observed states (stored zeros dropped); on
        # unsampled rows its values are the source row's (the counts there are 0)
        union = type(Ps)(Ps + counts)
        union.eliminate_zeros()
        union.sort_indices()
        self.union = union
        self.sampled = kernels.row_sums(counts) > 0

    def with_prior(self, prior: str):
        out = self.union
        if prior == "uniform":
            lengths = np.diff(out.indptr)
            for_row = np.repeat(np.where(self.sampled, 0.0, 1.0 / np.maximum(lengths, 1)), lengths)
            np.copyto(out.data, for_row, where=for_row > 0)
        return out

    def blocks(self):
        sampled = np.flatnonzero(self.sampled)
        lengths = np.diff(self.union.indptr)[sampled]
        budget = max(_MIN_BLOCK, self.union.nnz // 8)
        # consecutive rows whose tables (padded to the block's widest) stay within the budget
        start = 0
        while start < sampled.size:
            end = start + 1
            widest = lengths[start]
            while end < sampled.size and max(widest, lengths[end]) * (end + 1 - start) <= budget:
                widest = max(widest, lengths[end])
                end += 1
            rows = sampled[start:end]
            idx, width = _table(self.union, rows)
            yield Block(rows, _gather(self.counts, rows, idx, width), _gather(self.Ps, rows, idx, width), idx, width,
                        self.A)
            start = end

    def write(self, out, block: Block, p: np.ndarray) -> None:
        out.data[_positions(out, block.rows)] = p[np.arange(p.shape[1])[None, :] < block.width[:, None]]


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
