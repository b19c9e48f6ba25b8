"""Compiled worst-case rows of a dense kernel: what ``TVWorstCase.worst_rows`` computes, bit for bit.

The numpy path (``TVWorstCase._worst_rows_numpy``, the twin) gathers the
top ``K`` next states of every row in ``V`` order, doubling ``K`` from the
last sweep's depth until every row's running mass reaches its radius, and
then caps the rows with array operations; for the few hundred rows of one
policy the passes over ``(rows, K)`` temporaries (cumulative sum, clip,
scatter) are most of an exact robust evaluation's time.  Here one compiled
pass finds each row's depth and a second caps the rows in place, with the
same floating-point operations in the same order (a sequential running
mass, ``rho - (C_k - p_k)`` clipped to ``[0, p_k]``), so the rows are
identical; the mass each row moves is summed by numpy over the same ``K``
columns, laid out as the twin lays them out (the rounding of that sum
depends on both).
``tests/test_dense_tv_jit.py`` compares the two.

Loading the compiled code takes about half a second in a new process (more
the first time, when numba compiles and caches it on disk), which a single
robust evaluation should not pay: the compiled path runs only once
:func:`warm` has loaded it (the dashboard's server does so in the
background when it starts), and the numpy path until then -- the rows are
the same either way.  Without numba, or with ``IBE_LAB_NO_JIT=1``, the
numpy path always runs.
"""
from __future__ import annotations

import functools

import numpy as np

from ibe_core._numba import numba_or_none


def _depth(Q, order, rho):  # pragma: no cover - compiled
    """The deepest first covering depth over the rows: max over rows of the first ``k + 1`` with ``C_k >= rho``."""
    n, S = Q.shape
    deepest = 0
    for i in range(n):
        c = 0.0
        d = S  # a row whose mass never reaches its radius needs every rank
        for k in range(S):
            c += Q[i, order[k]]
            if c >= rho[i]:
                d = k + 1
                break
        if d > deepest:
            deepest = d
            if deepest == S:
                break
    return deepest


def _cap(Q, order, rho, W):  # pragma: no cover - compiled
    """Take ``w_k = clip(rho - (C_k - p_k), 0, p_k)`` from the top ``K = W.shape[1]`` ranks of every row, in place."""
    n, K = W.shape
    for i in range(n):
        c = 0.0
        r = rho[i]
        for k in range(K):
            j = order[k]
            p = Q[i, j]
            c += p
            w = r - (c - p)
            if not w > 0.0:  # numpy's clip: max first, then min
                w = 0.0
            if not w < p:
                w = p
            W[i, k] = w
            Q[i, j] = p - w


@functools.cache
def compiled():
    """``(depth, cap)`` compiled (cached on disk), or ``None`` without numba or with ``IBE_LAB_NO_JIT=1``."""
    numba = numba_or_none()
    if numba is None:
        return None
    jit = numba.njit(cache=True, nogil=True)
    depth, cap = jit(_depth), jit(_cap)
    try:  # compile now, for the arrays worst_rows passes: a failure means numpy from here on
        rows, order, rho = np.full((2, 2), 0.5), np.arange(2), np.ones(2)
        depth(rows, order, rho)
        cap(rows, order, rho, np.empty((2, 2)).T)  # W is column-major (see worst_rows)
    except Exception:  # pragma: no cover - numba installed but unable to compile here
        return None
    return depth, cap


_ready = False


def warm() -> bool:
    """Load (or compile) the kernels; from then on :func:`worst_rows` uses them.  Whether it can."""
    global _ready
    _ready = compiled() is not None
    return _ready


def worst_rows(Q: np.ndarray, order: np.ndarray, rho: np.ndarray, k_start: int) -> np.ndarray | None:
    """Cap the rows ``Q`` (n, S), a copy of the kernel's rows, in place; ``None`` before :func:`warm`.

    ``order`` (S,) ranks the next states by decreasing value, ``rho`` (n,)
    the radii, ``k_start`` the first depth tried (the doubling search's
    start).  Returns ``Q``.
    """
    if not _ready:
        return None
    depth, cap = compiled()
    S = Q.shape[1]
    order = np.ascontiguousarray(order, dtype=np.int64)
    rho = np.ascontiguousarray(rho, dtype=np.float64)
    need = depth(Q, order, rho)
    K = k_start
    while K < need:  # the depth the doubling search stops at
        K = min(S, 2 * K)
    # column-major, as the twin's (a gather of columns is): numpy then sums each row rank by rank, as there
    W = np.empty((K, Q.shape[0])).T
    cap(Q, order, rho, W)
    Q[:, order[-1]] += W.sum(axis=1)
    return Q
