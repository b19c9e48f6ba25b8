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
matrix is stable with the diagonal pivots (partial pivoting would choose them, and
the growth factor is at most 2: Higham 2002, Sec. 9.5), so they are kept
(``diag_pivot_thresh = 0``) and the natural order is used: the order fixes
the fill, and with no pivoting the fill lies inside the envelope of ``M^T``
(the first nonzero of each row and column to the diagonal), which
:func:`solve` measures before choosing.  The two solves agree to a few
units of rounding (``tests/test_policy_solve.py``).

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
    return _sparse_lu_solve(M, M != 0, r)


def _sparse_lu_solve(M: np.ndarray, mask: np.ndarray, r: np.ndarray) -> np.ndarray:
    """``M^{-1} r`` for ``M = I - gamma Q`` (S, S) by SuperLU on ``M^T``; ``mask`` is ``M != 0``."""
    S = M.shape[0]
    flat = np.flatnonzero(mask)  # row-major: the CSR arrays of M, i.e. the CSC arrays of M^T
    indptr = np.zeros(S + 1, dtype=np.int64)
    np.cumsum(np.count_nonzero(mask, axis=1), out=indptr[1:])
    transposed = sp.csc_array((M.ravel()[flat], flat % S, indptr), shape=(S, S))
    lu = splu(transposed, permc_spec="NATURAL", diag_pivot_thresh=0.0)
    return lu.solve(np.asarray(r, dtype=np.float64), trans="T")


def envelope(mask: np.ndarray) -> int:
    """Entries of the envelope of an (S, S) nonzero pattern with a full diagonal (bounds a pivot-free LU's fill)."""
    idx = np.arange(mask.shape[0])
    return int((idx - mask.argmax(axis=1)).sum() + (idx - mask.argmax(axis=0)).sum()) + mask.shape[0]


def sparse_pays(M: np.ndarray) -> np.ndarray | None:
    """The nonzero pattern of ``M = I - gamma Q`` when its sparse LU is the cheaper solve, else ``None``."""
    S = M.shape[0]
    if S < SPARSE_MIN_STATES:
        return None
    limit = SPARSE_MAX_DENSITY * S * S
    sample = M[:: max(1, S // _SAMPLED_ROWS)]
    if np.count_nonzero(sample) > 2.0 * SPARSE_MAX_DENSITY * sample.size:
        return None
    mask = M != 0
    if np.count_nonzero(mask) > limit or envelope(mask) > SPARSE_MAX_ENVELOPE * S * S:
        return None
    return mask


def solve(Q: np.ndarray, gamma: float, r: np.ndarray) -> np.ndarray:
    """``V`` of shape (S,) with ``(I - gamma Q) V = r``: the sparse LU where it pays, else the dense one.

    ``Q`` is a dense (S, S) row-stochastic kernel, ``0 <= gamma < 1``.  The
    choice depends on ``Q`` only (never on earlier calls).
    """
    M = system(Q, gamma)
    mask = sparse_pays(M)
    if mask is None:
        return np.linalg.solve(M, r)
    return _sparse_lu_solve(M, mask, r)
