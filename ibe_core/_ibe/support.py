"""The observed next states of every row, packed into a short padded table.

Counts are sparse (``n = 10^4`` samples over ``1200`` pairs observe at most a
dozen next states per pair), so the solvers work on ``(P, K)`` tables of the
observed states, ``K`` the largest support, and touch the full ``(P, S)``
rows only to write the answer.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Support:
    """Observed states per row.

    Attributes
    ----------
    idx : ndarray of shape (P, K), int
        Column ``j`` of the ``k``-th observed state of each row (padding: 0).
    valid : ndarray of shape (P, K), bool
        Which entries of ``idx`` are real.
    """

    idx: np.ndarray
    valid: np.ndarray

    @classmethod
    def of(cls, observed: np.ndarray) -> Support:
        """From a boolean ``(P, S)`` mask of observed states."""
        rows, cols = np.nonzero(observed)
        size = np.bincount(rows, minlength=observed.shape[0])
        width = int(size.max(initial=0))
        pos = np.arange(rows.size) - (np.cumsum(size) - size)[rows]
        idx = np.zeros((observed.shape[0], width), dtype=np.int64)
        idx[rows, pos] = cols
        return cls(idx, np.arange(width)[None, :] < size[:, None])

    def gather(self, a: np.ndarray) -> np.ndarray:
        """``a[p, idx[p, k]]`` (0 on padding), shape (P, K)."""
        return np.where(self.valid, np.take_along_axis(a, self.idx, axis=1), 0.0)

    def scatter(self, out: np.ndarray, values: np.ndarray) -> np.ndarray:
        """Write ``values`` (P, K) into the observed entries of ``out`` (P, S), in place."""
        rows = np.broadcast_to(np.arange(out.shape[0])[:, None], self.idx.shape)
        out[rows[self.valid], self.idx[self.valid]] = values[self.valid]
        return out
