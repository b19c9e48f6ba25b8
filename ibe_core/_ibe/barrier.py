"""Points of a weighted central path by a primal barrier method in relative coordinates.

For a batch of rows, each with positive variables ``v`` (shape ``(rows, n)``)
and the linear equations ``E v = E v₀`` of a strictly feasible start ``v₀``,
this follows the minimisers of::

    φ_τ(v) = −Σ_i (w_i + τ) log v_i   subject to   E v = E v₀

from ``τ = 1`` down to ``τ_end`` (``w >= 0`` the objective weights: counts on
the observed states, zero on the others and on slacks).

Why a second method: the primal–dual interior point of :mod:`.moment`
works with prices ``u = ν + b_jᵀy`` built from the multipliers.  When the
equations squeeze an observed state to a tiny probability (a zero bound
that pins a feature at a source with entries of ``1e-18``, a very thin
box), its price is huge while the others are of order one, so the others
are differences of huge numbers and lose every digit.  Here no multiplier is
formed: a Newton step is computed in the relative coordinates
``d = Δv / v`` (each variable in its own units), as the projection of
``C^{1/2} 1`` onto the null space of ``E V C^{-1/2}`` (``C = diag(w + τ)``,
``V = diag(v)``), by a Householder QR — backward stable column by column,
so an equation that involves only tiny entries is kept as exactly as the
others.  Steps stay in that null space, so the equations hold to rounding
throughout.  It is slower than the primal–dual method (about four Newton
steps per decade of ``τ``) and serves the rows that method cannot certify.
"""
from __future__ import annotations

import numpy as np

TAU_START = 1.0
TAU_FACTOR = 0.1     # τ shrinks tenfold once the current point is centred
CENTRED = 0.25       # centred: a full Newton step moves no variable by more than this, relatively
MAX_ITER = 400
_ARMIJO = 0.25
_BOUNDARY = 0.99     # never step further than this fraction of the way to v_i = 0
_RESTORE_STEPS = 8
_RESTORED = 1e-15    # equations met to this, relative to the sizes involved


def central_point(E: np.ndarray, target: np.ndarray, v0: np.ndarray, w: np.ndarray,
                  tau_end: float) -> tuple[np.ndarray, np.ndarray]:
    """The point of the weighted central path at ``τ_end``, for every row.

    Parameters
    ----------
    E : ndarray of shape (m, n)
        Equations shared by all rows (full row rank).
    target : ndarray of shape (rows, m)
        Their right-hand sides.
    v0 : ndarray of shape (rows, n)
        Strictly positive starts, meeting the equations to about ``1e-6``
        (they are first restored by a few relative least-change steps).
    w : ndarray of shape (rows, n)
        Nonnegative weights.
    tau_end : float
        Barrier weight at which to stop.

    Returns
    -------
    v : ndarray of shape (rows, n)
        Positive, ``E v = target`` to rounding; centred at ``τ_end`` where converged.
    converged : ndarray of shape (rows,), bool
    """
    v = _restore(E, target, v0)
    tau = np.full(v.shape[0], TAU_START)
    done = np.zeros(v.shape[0], dtype=bool)
    for _ in range(MAX_ITER):
        rows = np.flatnonzero(~done)
        if rows.size == 0:
            break
        c = w[rows] + tau[rows, None]
        d = _newton(E, v[rows], c)
        alpha = _step(d, c)
        v[rows] *= 1.0 + alpha[:, None] * d
        centred = (alpha == 1.0) & (np.abs(d).max(axis=1) <= CENTRED)
        finished = centred & (tau[rows] <= tau_end)
        done[rows[finished]] = True
        shrink = rows[centred & ~finished]
        tau[shrink] = np.maximum(TAU_FACTOR * tau[shrink], tau_end)
    return v, done


def _restore(E: np.ndarray, target: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Meet ``E v = target`` by least relative change: ``Δv = V d`` with ``‖d‖`` minimal, a few times."""
    v = v.copy()
    for _ in range(_RESTORE_STEPS):
        residual = target - v @ E.T
        scale = 1.0 + np.abs(target).max(axis=1) + np.abs(v).max(axis=1)
        rows = np.flatnonzero(np.abs(residual).max(axis=1) > _RESTORED * scale)
        if rows.size == 0:
            break
        order, Q, R = _sorted_qr(v[rows, :, None] * E.T[None])
        # d = Q R⁻ᵀ residual, the least-norm solution of (E V) d = residual
        coef = np.linalg.solve(np.swapaxes(R, 1, 2), residual[rows][:, :, None])[:, :, 0]
        d = _unsort(order, np.einsum("pnm,pm->pn", Q, coef))
        v[rows] *= 1.0 + np.minimum(1.0, _BOUNDARY / np.maximum(-d.min(axis=1), 1e-300))[:, None] * d
    return v


def _sorted_qr(M: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Reduced QR of each ``M`` (rows, n, m) with its rows sorted by decreasing size.

    Sorted so, Householder QR is accurate row by row on graded matrices: a
    tiny variable's entries are not swamped by the rounding of the large ones.
    """
    order = np.argsort(-np.abs(M).max(axis=2), axis=1)
    Q, R = np.linalg.qr(np.take_along_axis(M, order[:, :, None], axis=1))
    return order, Q, R


def _unsort(order: np.ndarray, sorted_values: np.ndarray) -> np.ndarray:
    out = np.empty_like(sorted_values)
    np.put_along_axis(out, order, sorted_values, axis=1)
    return out


def _newton(E: np.ndarray, v: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Newton step of ``φ_τ`` in relative coordinates ``d = Δv / v``, shape (rows, n).

    Minimising ``−cᵀd + ½ dᵀ C d`` subject to ``E V d = 0`` gives
    ``C^{1/2} d = (I − Q Qᵀ) C^{1/2} 1`` with ``Q`` an orthonormal basis of
    the columns of ``V C^{-1/2} Eᵀ``.
    """
    root = np.sqrt(c)
    order, Q, _ = _sorted_qr((v / root)[:, :, None] * E.T[None])
    g = np.take_along_axis(root, order, axis=1)
    y = _unsort(order, g - np.einsum("pnm,pm->pn", Q, np.einsum("pnm,pn->pm", Q, g)))
    return y / root


def _step(d: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Step length per row: full if possible, else backtracking (Armijo) inside ``v > 0``."""
    decrement = (c * d).sum(axis=1)  # = ‖C^{1/2} d‖², the predicted decrease of a full step
    with np.errstate(divide="ignore"):
        limit = _BOUNDARY / np.maximum(-d.min(axis=1), 0.0)  # +inf when no variable decreases
    # a step that moves no variable by more than CENTRED is in Newton's region: taken in full
    newton_region = np.abs(d).max(axis=1) <= CENTRED
    alpha = np.where(newton_region, 1.0, np.minimum(1.0, limit))
    for _ in range(60):
        change = -(c * np.log1p(alpha[:, None] * d)).sum(axis=1)
        bad = ~newton_region & ~(change <= -_ARMIJO * alpha * decrement)
        if not bad.any():
            break
        alpha = np.where(bad, 0.5 * alpha, alpha)
    return alpha
