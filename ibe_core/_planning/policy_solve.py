"""The exact policy-evaluation solve ``(I - gamma Q) V = r`` of a dense ``(S, S)`` policy kernel ``Q``.

:func:`solve_dense` is the LAPACK solve (partial pivoting) that policy
iteration always used.  A physics world's policy kernel has a handful of
nonzeros per row (the TV adversary adds at most the lowest-valued state's
column), and there a sparse LU (SuperLU) of the same matrix is two to five
times faster than the dense ``O(S^3)`` one from a few hundred states on.
:func:`solve` picks between the two from the kernel alone, so a policy's
values never depend on what was evaluated before.

Why the sparse LU needs no pivoting.  ``M = I - gamma Q`` with ``Q``
row-stochastic and ``gamma < 1`` is strictly diagonally dominant by rows:
``|M_ii| - sum_{j != i} |M_ij| = 1 - gamma > 0``.  SuperLU factorises
``M^T`` (the CSR arrays of ``M`` read as CSC, no copy), which is then
strictly diagonally dominant by columns, and Gaussian elimination on such a
matrix is stable with the diagonal pivots (partial pivoting would choose
them, and the growth factor is at most 2: Higham 2002, Sec. 9.5), so they are kept
(``diag_pivot_thresh = 0``) and the natural order is used: the order fixes
the fill, and with no pivoting the fill lies inside the envelope of ``M^T``
(the first nonzero of each row and column to the diagonal), which
:func:`solve` measures before choosing.  A state whose row or column is
nearly full (the TV adversary's sink, the lowest-valued state, gets mass
from every row) would widen the envelope to half the matrix: such states
are ordered last, a symmetric permutation that keeps the diagonal
dominance and confines their fill to the last rows and columns of the
factors.  The two solves agree to a few units of rounding
(``tests/test_policy_solve.py``).

References
----------
Higham, N. J. (2002). *Accuracy and Stability of Numerical Algorithms*,
2nd ed., Sec. 9.5.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import splu

#: Below this many states the dense solve is as fast as the sparse one's overheads.
SPARSE_MIN_STATES = 256
#: The sparse LU only for at most this fraction of nonzeros in ``I - gamma Q``.
SPARSE_MAX_DENSITY = 0.10
#: ... and an envelope (the bound on the LU's fill) of at most this fraction of ``S^2``.
SPARSE_MAX_ENVELOPE = 0.30
#: A state whose row or column of ``I - gamma Q`` has more than this fraction of nonzeros is ordered last.
HEAVY_FRACTION = 0.125
#: Rows sampled to reject a dense kernel cheaply (an estimated kernel is dense).
_SAMPLED_ROWS = 32


def system(Q: np.ndarray, gamma: float) -> np.ndarray:
    """``I - gamma Q`` of an (S, S) kernel, shape (S, S), bit for bit ``np.eye(S) - gamma * Q``."""
    M = Q * (-gamma)
    M.flat[:: Q.shape[0] + 1] += 1.0
    return M


def solve_dense(Q: np.ndarray, gamma: float, r: np.ndarray) -> np.ndarray:
    """``V`` of shape (S,) with ``(I - gamma Q) V = r`` by a dense LU (LAPACK ``gesv``)."""
    return np.linalg.solve(system(Q, gamma), r)


def solve_sparse(Q: np.ndarray, gamma: float, r: np.ndarray) -> np.ndarray:
    """:func:`solve_dense` by a sparse LU of ``M^T`` (module docstring), whatever the density."""
    M = system(Q, gamma)
    return _sparse_lu_solve(_Pattern(M, M != 0), r)


class _Pattern:
    """The nonzeros of ``M = I - gamma Q`` (S, S) in row-major order, heavy states last (:func:`heavy_last`).

    ``data``, ``rows``, ``cols`` (nnz,) are the permuted matrix
    ``M[perm][:, perm]`` by rows, ``perm`` (S,) or ``None`` for the identity.
    """

    def __init__(self, M: np.ndarray, mask: np.ndarray) -> None:
        S = M.shape[0]
        flat = np.flatnonzero(mask)
        data, rows, cols = M.ravel()[flat], flat // S, flat % S
        row_counts = np.bincount(rows, minlength=S)
        self.perm = heavy_last(row_counts, np.bincount(cols, minlength=S))
        if self.perm is not None:
            new = np.empty(S, dtype=np.int64)
            new[self.perm] = np.arange(S)
            key = new[rows] * S + new[cols]
            by_row = np.argsort(key, kind="stable")
            key = key[by_row]
            data, rows, cols = data[by_row], key // S, key % S
            row_counts = row_counts[self.perm]
        self.S, self.data, self.rows, self.cols = S, data, rows, cols
        self.indptr = np.zeros(S + 1, dtype=np.int64)
        np.cumsum(row_counts, out=self.indptr[1:])

    def envelope(self) -> int:
        """Entries from the first nonzero of every row and column to the diagonal (the diagonal is nonzero)."""
        idx = np.arange(self.S)
        first_col = self.cols[self.indptr[:-1]]  # each row's columns are increasing
        first_row = idx.copy()
        np.minimum.at(first_row, self.cols, self.rows)
        return int((idx - first_col).sum() + (idx - first_row).sum()) + self.S


def _sparse_lu_solve(pattern: _Pattern, r: np.ndarray) -> np.ndarray:
    """``M^{-1} r`` by SuperLU on ``M^T`` in the pattern's order (module docstring), shape (S,)."""
    S, perm = pattern.S, pattern.perm
    # the CSR arrays of M are the CSC arrays of M^T
    transposed = sp.csc_array((pattern.data, pattern.cols, pattern.indptr), shape=(S, S))
    lu = splu(transposed, permc_spec="NATURAL", diag_pivot_thresh=0.0)
    r = np.asarray(r, dtype=np.float64)
    if perm is None:
        return lu.solve(r, trans="T")
    V = np.empty(S)
    V[perm] = lu.solve(r[perm], trans="T")
    return V


def heavy_last(row_counts: np.ndarray, col_counts: np.ndarray) -> np.ndarray | None:
    """The states in their order with the heavy ones last, or ``None`` if none is heavy.

    ``row_counts``, ``col_counts`` (S,) count the nonzeros of each row and
    column; a state is heavy when either is above ``S * HEAVY_FRACTION``.
    """
    most = HEAVY_FRACTION * len(row_counts)
    heavy = (row_counts > most) | (col_counts > most)
    if not heavy.any():
        return None
    return np.concatenate([np.flatnonzero(~heavy), np.flatnonzero(heavy)])


def sparse_plan(M: np.ndarray):
    """The nonzeros of ``M = I - gamma Q`` (a ``_Pattern``) when its sparse LU is the cheaper solve, else ``None``."""
    S = M.shape[0]
    if S < SPARSE_MIN_STATES:
        return None
    sample = M[:: max(1, S // _SAMPLED_ROWS)]
    if np.count_nonzero(sample) > 2.0 * SPARSE_MAX_DENSITY * sample.size:
        return None
    mask = M != 0
    if np.count_nonzero(mask) > SPARSE_MAX_DENSITY * S * S:
        return None
    pattern = _Pattern(M, mask)
    return pattern if pattern.envelope() <= SPARSE_MAX_ENVELOPE * S * S else None


def solve(Q: np.ndarray, gamma: float, r: np.ndarray) -> np.ndarray:
    """``V`` of shape (S,) with ``(I - gamma Q) V = r``: the sparse LU where it pays, else the dense one.

    ``Q`` is a dense (S, S) row-stochastic kernel, ``0 <= gamma < 1``.  The
    choice depends on ``Q`` only (never on earlier calls).
    """
    M = system(Q, gamma)
    pattern = sparse_plan(M)
    if pattern is None:
        return np.linalg.solve(M, r)
    return _sparse_lu_solve(pattern, r)
