r"""Worst cases over (s, a)-rectangular KL and chi-square balls, vectorised over pairs.

For a nominal row ``p`` (one pair ``(s, a)``), values ``V`` and radius ``r``
the adversary solves

.. math::

    \sigma(p, V) = \min \{ q \cdot V : q \in \Delta,\ q \ll p,\ D(q \| p) \le r \},

with ``D`` one of

- KL: ``KL(q || p) = sum_j q_j log(q_j / p_j)``;
- chi-square: ``chi2(q || p) = sum_j (q_j - p_j)^2 / p_j``.

Both sets keep ``q`` on the support of ``p`` (``q_j = 0`` wherever
``p_j = 0``): the divergence is infinite otherwise.  Rows sum to one only up
to rounding (and the validation tolerance); the KL divergence is taken from
the row divided by its computed sum, since ``log sum(p)`` -- about ``1e-16``
-- would otherwise swamp tiny radii.  Write ``m`` for the
smallest value on the support and ``p(A)`` for the nominal mass of the states
attaining it; the point mass ``p|_A / p(A)`` is in the ball exactly when
``r >= -log p(A)`` (KL) or ``r >= 1 / p(A) - 1`` (chi-square), and then
``sigma = m``.

KL: the one-dimensional dual
----------------------------
With ``w = V - m >= 0`` on the support, the minimiser is the exponential tilt
``q_t ∝ p exp(-t w)`` whose divergence equals the radius,
``KL(q_t || p) = r``.  ``KL(q_t || p) = -t E_{q_t}[w] - log E_p[exp(-t w)]``
rises from 0 at ``t = 0`` to ``-log p(A)`` as ``t -> inf`` (its derivative
is ``t Var_{q_t}(w) > 0``), so the root ``t*`` is unique.  The dual function
``g(t) = m - (log E_p[exp(-t w)] + r) / t`` is a lower bound for every
``t > 0`` and equals ``E_{q_t}[V] + (KL(q_t || p) - r) / t``: the primal value
of ``q_t`` and the dual bound differ by ``|KL(q_t || p) - r| / t``.
:func:`kl_tilts` finds ``t*`` by Newton's method in ``(log t, log KL)``
(exact for small radii, where ``KL ≈ t^2 Var_p(w) / 2``), safeguarded by a
bracket with geometric bisection, and stops when that gap is at most
``KL_TOL`` times the row's value span.  ``log E_p[exp(-t w)]`` is computed with
``expm1`` / ``log1p`` so tiny radii keep their digits.

Chi-square: the closed form on sorted values
--------------------------------------------
The dual is ``sigma = max_eta { eta - sqrt((1 + r) E_p[(eta - V)_+^2]) }``,
concave in ``eta``; the minimiser is ``q ∝ p (eta* - V)_+``, so states with
values above ``eta*`` are emptied (the support shrinks).  With ``V`` sorted,
the dual's derivative at a breakpoint has the sign of
``E_p[(b - V)_+^2] - (1 + r) E_p[(b - V)_+]^2`` (cumulative sums over the
sorted values), positive up to the active set and not after; on the active
set ``K`` (mass ``P_K``, mean ``mu_K``, variance ``var_K`` of ``V`` under
``p`` restricted there)

.. math:: \sigma = \mu_K - \sqrt{\mathrm{var}_K\,((1 + r) P_K - 1)},\qquad
          q_j = \frac{p_j}{P_K}\,\Bigl(1 + \frac{\mu_K - V_j}{\eta^* - \mu_K}\Bigr)_+ .

Ties are decided once per group of equal values, so a group is active or
emptied as a whole.  The active set comes from the cumulative sums; its mean
and variance are then recomputed in two passes (no cancellation), so the
answer is exact up to rounding.  The case ``var_K = 0`` is the point mass on
the minimisers above.

References
----------
Nilim, A. and El Ghaoui, L. (2005). Robust control of Markov decision
processes with uncertain transition matrices. *Oper. Res.* 53(5), Sec. 6.
Iyengar, G. N. (2005). Robust dynamic programming. *Math. Oper. Res.* 30(2).
Duchi, J. and Namkoong, H. (2019). Variance-based regularization with convex
objectives. *JMLR* 20 (the chi-square dual).

All functions here trust their inputs: rows of ``P2`` (shape ``(N, S)``) are
probability vectors, ``V`` is finite of shape ``(S,)``, radii ``rho`` are
nonnegative and finite of shape ``(N,)``.

Sparse kernels.  Both balls keep ``q`` on the support of ``p``, so a sparse
row is solved on its support alone.  The closed forms and the tilt solver
also take *per-row* values: ``P2`` of shape ``(N, L)`` holding each row's
stored entries (zero-padded) and ``V`` of shape ``(N, L)`` their values
(:class:`SupportWorstCase` gathers them, rows grouped by length so the
padding stays below the number of stored entries).
"""
from __future__ import annotations

import numpy as np

from ibe_core._planning import TVModel

#: The KL solve stops when the gap between the tilt's value and the dual bound
#: is at most this times the row's value span on the support.
KL_TOL = 1e-14
_KL_MAX_STEPS = 200
#: Below this fraction of E_p[y^2], a variance computed from shared-offset sums is mostly rounding.
_CANCELLATION = 1e-8
#: A tilt that keeps less than this fraction of the row's mass is summed directly (see _Tilt.moments):
#: above it, the shortcut sums lose at most 1e-16 / _FAR of the span, within KL_TOL.
_FAR = 0.01
#: Names of the divergence balls implemented here.
DIVERGENCES = ("kl", "chi2")
#: Value spans outside this range are solved on ``V`` mapped to [0, 1] (see :func:`_unit_values`).
_SPAN_RANGE = (1e-50, 1e50)


def _unit_values(V: np.ndarray) -> tuple[np.ndarray, float, float]:
    """``(U, v0, span)`` with ``V = v0 + span * U``; ``U = V`` unless ``V``'s span is extreme.

    Both worst cases are affine-equivariant in ``V``: for ``span > 0`` the
    minimiser ``q`` is the same for ``v0 + span * U`` as for ``U``, and
    ``sigma`` maps as ``v0 + span * sigma(U)``.  Squares and tilts of values
    near the accepted 1e200 overflow (and of values near 1e-200 underflow),
    so such a ``V`` is solved on ``U = (V - min V) / span``, which lies in
    [0, 1]; other values are used as they are, bit for bit.
    """
    v0 = float(V.min())
    span = float(V.max()) - v0
    if span == 0.0 or _SPAN_RANGE[0] <= span <= _SPAN_RANGE[1]:
        return V, 0.0, 1.0
    return (V - v0) / span, v0, span


def _rowdot(X: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``X @ v`` for shared values ``v`` (S,), row by row for per-row values (N, S)."""
    return X @ v if v.ndim == 1 else np.einsum("ij,ij->i", X, v)


def _outer(t: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``t[i] * v[j]`` (shared ``v``) or ``t[i] * v[i, j]`` (per-row ``v``), shape (N, S)."""
    return np.multiply.outer(t, v) if v.ndim == 1 else t[:, None] * v


def _per_row(V: np.ndarray) -> np.ndarray:
    """``V`` as a 2-D array that broadcasts against the rows."""
    return V[None, :] if V.ndim == 1 else V


def _support_min(P2: np.ndarray, V: np.ndarray, full: np.ndarray | None = None) -> np.ndarray:
    """Smallest value on each row's support, shape (N,); ``full`` (N,) marks rows known to have full support."""
    if full is None or V.ndim == 2:
        return np.where(P2 > 0, V, np.inf).min(axis=1)
    m = np.full(P2.shape[0], V.min())
    if not full.all():
        m[~full] = np.where(P2[~full] > 0, V, np.inf).min(axis=1)
    return m


def _support_spread(P2: np.ndarray, V: np.ndarray, m: np.ndarray, rows: np.ndarray,
                    full: np.ndarray | None = None) -> np.ndarray:
    """``max V - min V`` on the support of each row in ``rows``, shape (len(rows),); ``m`` (N,) the minima."""
    if V.ndim == 1 and full is not None and full[rows].all():
        return V.max() - m[rows]
    values = V if V.ndim == 1 else V[rows]
    return np.where(P2[rows] > 0, values, -np.inf).max(axis=1) - m[rows]


def kl_limit(P2: np.ndarray, V: np.ndarray, m: np.ndarray) -> np.ndarray:
    """``-log p(A)``, the divergence of the point mass on each row's minimisers ``A = {V = m}``, shape (N,)."""
    if V.ndim == 1 and (m == m[0]).all():  # one minimum for all rows (e.g. full supports): a few columns
        mass = P2[:, V == m[0]].sum(axis=1)
    else:
        mass = np.where(_per_row(V) == m[:, None], P2, 0.0).sum(axis=1)
    return -np.log(mass)


class _Tilt:
    """Rows ``p`` (n, S) with values ``y = V - min V`` (S,) and support minima ``m`` (n,) in the same units.

    :meth:`moments` returns ``KL(q_t || p)`` and ``E_{q_t}[w]``, ``Var_{q_t}(w)``
    with ``w = y - m``, for the tilts ``q_t ∝ p exp(-t w)``: three passes over
    ``p`` (an outer product, ``expm1``, a product) and two matrix-vector products.
    """

    def __init__(self, p: np.ndarray, y: np.ndarray, m: np.ndarray):
        self.p, self.y, self.y2, self.m = p, y, y * y, m
        self.total = p.sum(axis=1)
        py, py2 = _rowdot(p, y), _rowdot(p, self.y2)
        self.py2 = py2
        self.pw = py - m * self.total  # sum_j p_j w_j
        self.pw2 = py2 - 2.0 * m * py + m * m * self.total
        self.shifted = bool(m.any())  # rows whose support minimum is not min V

    def take(self, keep: np.ndarray) -> _Tilt:
        sub = object.__new__(_Tilt)
        sub.p, sub.m = self.p[keep], self.m[keep]
        sub.y, sub.y2 = (self.y, self.y2) if self.y.ndim == 1 else (self.y[keep], self.y2[keep])
        for name in ("total", "pw", "pw2", "py2"):
            setattr(sub, name, getattr(self, name)[keep])
        sub.shifted = bool(sub.m.any())
        return sub

    def variance(self) -> np.ndarray:
        """``Var_p(w)`` of every row, shape (n,).

        From the stored sums where they keep their digits; directly (a pass over
        the row) where ``V``'s spread on the support is tiny beside its size and
        the shared-offset sums cancel.
        """
        mean = self.pw / self.total
        var = self.pw2 / self.total - mean * mean
        lost = ~(var > _CANCELLATION * (self.py2 / self.total))
        if lost.any():
            y = self.y if self.y.ndim == 1 else self.y[lost]
            w = _per_row(y) - self.m[lost, None]
            p = self.p[lost]
            mu = (p * w).sum(axis=1) / self.total[lost]
            var[lost] = (p * (w - mu[:, None]) ** 2).sum(axis=1) / self.total[lost]
        return var

    def moments(self, t: np.ndarray):
        X = _outer(-t, self.y)
        if self.shifted:
            X += (t * self.m)[:, None]
            np.minimum(X, 0.0, out=X)  # off the support (p = 0): keep exp finite
        np.expm1(X, out=X)
        X *= self.p  # p (exp(-t w) - 1)
        zs = X.sum(axis=1)
        Xy = _rowdot(X, self.y)
        s1 = Xy - self.m * zs
        s2 = _rowdot(X, self.y2) - 2.0 * self.m * Xy + self.m * self.m * zs
        Z = self.total + zs
        mean = (self.pw + s1) / Z
        var = np.maximum((self.pw2 + s2) / Z - mean * mean, 0.0)
        kl = -t * mean - np.log1p(zs / self.total)  # KL(q_t || p / sum(p)), see the module docstring
        # Once the tilt has moved most of the mass, total + zs cancels (badly so when the minimisers
        # hold a mass near rounding, as unobserved states of an estimate do): sum those rows directly.
        far = ~(Z > _FAR * self.total)
        if far.any():
            kl[far], mean[far], var[far] = self._direct(t[far], far)
        return kl, mean, var

    def _direct(self, t: np.ndarray, rows: np.ndarray):
        """:meth:`moments` of ``rows`` (mask) from ``p exp(-t w)`` itself, for tilts far from ``p``."""
        y = self.y if self.y.ndim == 1 else self.y[rows]
        W = _per_row(y) - self.m[rows, None]  # w; negative only off the support, where p = 0
        E = np.minimum(-t[:, None] * W, 0.0)
        np.exp(E, out=E)
        E *= self.p[rows]
        Z = E.sum(axis=1)
        mean = (E * W).sum(axis=1) / Z
        W -= mean[:, None]
        var = (E * W * W).sum(axis=1) / Z
        kl = -t * mean - np.log(Z / self.total[rows])
        return kl, mean, var


def kl_tilts(P2: np.ndarray, V: np.ndarray, rho: np.ndarray, u0: np.ndarray | None = None,
             full: np.ndarray | None = None):
    """The adversary's tilt ``t*`` of every row, and its worst-case value.

    Parameters
    ----------
    P2 : ndarray of shape (N, S)
    V : ndarray of shape (S,)
    rho : ndarray of shape (N,)
        KL radii.
    u0 : ndarray of shape (N,), optional
        Starting tilts in units of the small-radius tilt ``sqrt(2 r /
        Var_p(w))`` (e.g. ``u`` of the last sweep: the unit absorbs changes
        in the scale of ``V``).  Any guess is safe (a nonpositive or
        non-finite one becomes 1), the bracket does the rest.
    full : ndarray of shape (N,) bool, optional
        Rows known to have no zeros (saves a pass to find their support minimum).

    Returns
    -------
    sigma : ndarray of shape (N,)
        ``E_{q_t}[V]``, within ``KL_TOL * span`` of the exact worst case.
    t : ndarray of shape (N,)
        ``0`` where ``q = p`` (radius 0 or ``V`` constant on the support),
        ``inf`` where the worst case is the point mass on the minimisers.
    u : ndarray of shape (N,)
        ``t`` in units of the small-radius tilt (NaN where ``t`` is 0 or inf).
    """
    m = _support_min(P2, V, full)
    limit = kl_limit(P2, V, m)
    t = np.zeros(P2.shape[0])
    u = np.full(P2.shape[0], np.nan)
    sigma = _rowdot(P2, V)
    at_min = (rho >= limit) & (rho > 0)
    t[at_min] = np.inf
    sigma[at_min] = m[at_min]
    active = np.flatnonzero((rho > 0) & ~at_min)
    if active.size:
        # V equal on a row's support up to rounding: every q on the support is worth p V within
        # the tolerance, and the tilt equation has no well-conditioned root; q = p.
        flat = _support_spread(P2, V, m, active, full) <= KL_TOL * (V.max() - m[active])
        t[active[flat]] = 0.0
        active = active[~flat]
    if active.size:
        v0 = V.min()
        full = active.size == P2.shape[0]
        y = V - v0
        tilt = _Tilt(P2 if full else P2[active], y if V.ndim == 1 or full else y[active], m[active] - v0)
        span = V.max() - m[active]
        guess = None if u0 is None else u0[active]
        t_act, mean, u[active] = _kl_newton(tilt, rho[active], span, guess)
        t[active] = t_act
        sigma[active] = m[active] + mean
    return sigma, t, u


def _kl_newton(tilt: _Tilt, r: np.ndarray, span: np.ndarray, u0: np.ndarray | None):
    """Safeguarded Newton for ``KL(q_t || p) = r`` on rows with ``0 < r < -log p(A)``.

    Returns ``(t, E_{q_t}[w], t / t_small)``; ``u0`` are starting tilts in
    units of the small-radius tilt ``t_small`` (see :func:`kl_tilts`).

    Certificate.  Every tilt gives the dual lower bound
    ``E_{q_t}[w] + (KL(q_t || p) - r) / t`` on the worst case (in ``w``
    units); a feasible tilt (``KL <= r``) gives the upper bound
    ``E_{q_t}[w]``.  A row stops when the best feasible tilt and the best
    dual bound seen are within ``KL_TOL span`` (``span`` (n,) bounds ``w``
    on its row), or when its bracket has shrunk to rounding; the feasible
    tilt is returned.

    Steps.  Newton in ``(log t, log KL)``, exact for small radii where
    ``KL ≈ t^2 Var_p(w) / 2``; from the infeasible side the step is
    lengthened by half the tolerated width in ``t`` (``dKL/dt = t
    Var_{q_t}(w)``), so that the next tilt is feasible.  A step that leaves the bracket ``[lo, hi]`` or does not halve
    the last one is replaced by bisection (geometric while ``hi > 2 lo``).
    """
    n = r.shape[0]
    # exact as r -> 0: KL(q_t || p) = t^2 Var_p(w) / 2 + O(t^3)
    var_p = tilt.variance()
    t_small = np.sqrt(2.0 * r / np.maximum(var_p, 1e-300))
    u = np.ones(n) if u0 is None else np.array(u0, dtype=np.float64)
    u[~(np.isfinite(u) & (u > 0))] = 1.0
    t = u * t_small
    # per row: bracket, value of the feasible end, best dual bound, last step (log t)
    st = {"lo": np.zeros(n), "hi": np.full(n, np.inf), "upper": tilt.pw / tilt.total,
          "lower": np.full(n, -np.inf), "last": np.full(n, np.inf)}
    t_out, mean_out = np.empty(n), np.empty(n)
    todo = np.arange(n)
    live = np.ones(n, dtype=bool)  # rows of todo still iterating (finished ones are dropped in batches)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        for _ in range(_KL_MAX_STEPS):
            kl, mean, var = tilt.moments(t)
            rr = r[todo]
            feasible = kl <= rr
            lo = np.where(feasible, t, st["lo"][todo])
            hi = np.where(feasible, st["hi"][todo], t)
            upper = np.where(feasible, mean, st["upper"][todo])
            lower = np.maximum(st["lower"][todo], mean + (kl - rr) / t)
            done = live & ((upper - lower <= KL_TOL * span[todo]) | (np.isfinite(hi) & (hi - lo <= 4e-16 * hi)))
            t_out[todo[done]], mean_out[todo[done]] = lo[done], upper[done]
            live &= ~done
            if not live.any():
                return t_out, mean_out, t_out / t_small
            last = st["last"][todo]
            if live.sum() < 0.5 * live.size:  # drop finished rows once they are the majority
                keep = live
                tilt, todo = tilt.take(keep), todo[keep]
                t, kl, var, rr, lo, hi, upper, lower, feasible, last = (
                    x[keep] for x in (t, kl, var, rr, lo, hi, upper, lower, feasible, last))
                live = np.ones(todo.size, dtype=bool)
            # Newton in (log t, log KL); KL <= 0 (rounding at tiny t) means "far below".
            step = np.where(kl > 0, (np.log(kl) - np.log(rr)) * kl / (t * t * var), -np.log(4.0))
            # From the infeasible side, half the tolerated width further (dKL/dt = t Var): Newton's
            # own error there is second order, so the next tilt is feasible and within tolerance.
            step = np.where(feasible, step, step + 0.5 * KL_TOL * span[todo] / (t * var))
            t_new = t * np.exp(-np.clip(step, -50.0, 50.0))
            newton = (t_new > lo) & (t_new < hi) & (np.abs(step) <= 0.5 * last)
            geometric = np.where(lo == 0, 0.25 * hi, np.sqrt(lo * hi))
            bisect = np.where(np.isinf(hi), 4.0 * lo, np.where(hi > 2.0 * lo, geometric, 0.5 * (lo + hi)))
            t_next = np.where(live, np.where(newton, t_new, bisect), t)
            for name, value in (("lo", lo), ("hi", hi), ("upper", upper), ("lower", lower)):
                st[name][todo] = value
            st["last"][todo] = np.abs(np.log(t_next / t))
            t = t_next
    raise RuntimeError("the KL worst case did not converge")  # pragma: no cover - a bracket halves in log space


def kl_kernel(P2: np.ndarray, V: np.ndarray, t: np.ndarray, full: np.ndarray | None = None) -> np.ndarray:
    """The worst-case rows ``q ∝ p exp(-t w)`` for tilts from :func:`kl_tilts`, shape (N, S).

    ``t = 0`` gives ``p``; ``t = inf`` the nominal mass on the minimisers,
    renormalised.  ``full`` as in :func:`kl_tilts`.
    """
    m = _support_min(P2, V, full)
    finite = np.isfinite(t)
    X = _outer(-np.where(finite, t, 0.0), V)
    X += (np.where(finite, t, 0.0) * m)[:, None]
    np.minimum(X, 0.0, out=X)  # off the support (p = 0) only
    np.exp(X, out=X)
    X *= P2
    if not finite.all():
        Vr = _per_row(V)
        X[~finite] = np.where((Vr if V.ndim == 1 else Vr[~finite]) == m[~finite, None], P2[~finite], 0.0)
    return X / X.sum(axis=1, keepdims=True)


# --------------------------------------------------------------------------
# Chi-square
# --------------------------------------------------------------------------


def _chi2_active(p: np.ndarray, v: np.ndarray, rho: np.ndarray, V_sorted: np.ndarray) -> np.ndarray:
    """Index ``c`` (N,) of the last active entry in sorted order: entries ``0..c`` keep mass.

    ``p`` (N, S) and ``v`` (N, S) are in ascending order ``V_sorted`` (S,) of
    ``V`` (or (N, S), each row's values in its own order); ``v`` is shifted
    by each row's support minimum.
    """
    N, S = p.shape
    Pc = np.cumsum(p, axis=1)[:, :-1]
    M1 = np.cumsum(p * v, axis=1)[:, :-1]
    M2 = np.cumsum(p * v * v, axis=1)[:, :-1]
    b = v[:, 1:]  # breakpoints; the cumulative sums stop just below each
    A = Pc * b - M1
    B = M2 - 2.0 * b * M1 + b * b * Pc
    rising = np.ones((N, S), dtype=bool)  # the dual's slope at v[0] is 1
    rising[:, 1:] = (A <= 0) | ((1.0 + rho)[:, None] * A * A < B)
    # One decision per group of equal values (taken where the group starts).
    if V_sorted.ndim == 2:
        starts = np.ones((N, S), dtype=bool)
        starts[:, 1:] = V_sorted[:, 1:] != V_sorted[:, :-1]
        first = np.maximum.accumulate(np.where(starts, np.arange(S), 0), axis=1)
        return np.take_along_axis(rising, first, axis=1).sum(axis=1) - 1
    starts = np.ones(S, dtype=bool)
    starts[1:] = V_sorted[1:] != V_sorted[:-1]
    first = np.maximum.accumulate(np.where(starts, np.arange(S), 0))
    return rising[:, first].sum(axis=1) - 1


def _chi2_solution(P2: np.ndarray, V: np.ndarray, rho: np.ndarray):
    """Sorted order and the parameters of every row's minimiser: ``(order, p, v, c, mu, kappa, var, m)``."""
    m = _support_min(P2, V)
    if V.ndim == 2:
        order = np.argsort(V, axis=1, kind="stable")
        p = np.take_along_axis(P2, order, axis=1)
        V_sorted = np.take_along_axis(V, order, axis=1)
    else:
        order = np.argsort(V, kind="stable")
        p = P2[:, order]
        V_sorted = V[order]
    v = _per_row(V_sorted) - m[:, None]
    c = _chi2_active(p, v, rho, V_sorted)
    act = np.arange(p.shape[1])[None, :] <= c[:, None]
    pa = np.where(act, p, 0.0)
    Pk = pa.sum(axis=1)
    tail = np.where(act, 0.0, p).sum(axis=1)  # emptied mass, exactly 0 when nothing is emptied
    mu = (pa * v).sum(axis=1) / Pk
    var = (pa * (v - mu[:, None]) ** 2).sum(axis=1) / Pk
    # (1 + r') P_K - 1 with r' = r + 1 - sum(p): the ball in terms of sum q^2 / p.
    slack = np.maximum(rho * Pk - (1.0 - Pk) ** 2 - tail * Pk, 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        kappa = np.where(var > 0, np.sqrt(slack / var), 0.0)
    return order, p, v, act, mu, kappa, var, m


def chi2_sigma(P2: np.ndarray, V: np.ndarray, rho: np.ndarray) -> np.ndarray:
    """Exact chi-square worst-case values ``sigma`` of every row, shape (N,)."""
    _, _, _, _, mu, kappa, var, m = _chi2_solution(P2, V, rho)
    return np.where(rho > 0, m + mu - kappa * var, _rowdot(P2, V))


def chi2_kernel(P2: np.ndarray, V: np.ndarray, rho: np.ndarray) -> np.ndarray:
    """The chi-square worst-case rows ``q ∝ p (eta* - V)_+``, shape (N, S)."""
    order, p, v, act, mu, kappa, _, _ = _chi2_solution(P2, V, rho)
    q_sorted = np.where(act, p * np.maximum(1.0 + kappa[:, None] * (mu[:, None] - v), 0.0), 0.0)
    Q = np.empty_like(q_sorted)
    if order.ndim == 2:
        np.put_along_axis(Q, order, q_sorted / q_sorted.sum(axis=1, keepdims=True), axis=1)
    else:
        Q[:, order] = q_sorted / q_sorted.sum(axis=1, keepdims=True)
    return np.where(rho[:, None] > 0, Q, P2)


# --------------------------------------------------------------------------
# Divergences, for checks
# --------------------------------------------------------------------------


def kl_divergence(Q: np.ndarray, P2: np.ndarray) -> np.ndarray:
    """``KL(q || p)`` of every row pair, shape (N,); ``inf`` where ``q`` leaves the support of ``p``."""
    with np.errstate(divide="ignore", invalid="ignore"):
        terms = np.where(Q > 0, Q * np.log(Q / P2), 0.0)
    return terms.sum(axis=1)


def chi2_divergence(Q: np.ndarray, P2: np.ndarray) -> np.ndarray:
    """``sum_j (q_j - p_j)^2 / p_j`` of every row pair, shape (N,); ``inf`` off the support of ``p``."""
    with np.errstate(divide="ignore", invalid="ignore"):
        terms = np.where(P2 > 0, (Q - P2) ** 2 / P2, np.where(Q > 0, np.inf, 0.0))
    return terms.sum(axis=1)


# --------------------------------------------------------------------------
# Sweepers: every pair of one kernel, as the planning loops call them
# --------------------------------------------------------------------------


class KLWorstCase:
    """KL worst case of every pair of one kernel; each call starts Newton from the last tilts.

    ``P2`` (N, S) rows, ``rho`` (N,) radii.  Iterates of a solver move ``V``
    a little at a time, so the last tilts (relative to the small-radius
    tilt, which follows the scale of ``V``) are good guesses.
    """

    def __init__(self, P2: np.ndarray, rho: np.ndarray):
        self.P2, self.rho = P2, rho
        self.full = (P2 > 0).all(axis=1)
        self._u: np.ndarray | None = None  # last tilts, in units of the small-radius tilt

    def restricted(self, pairs: np.ndarray):
        """The same worst case on the rows ``pairs`` only (e.g. those a policy uses)."""
        return KLWorstCase(self.P2[pairs], self.rho[pairs])

    def sweep(self, V: np.ndarray) -> np.ndarray:
        """``sigma`` of every pair, shape (N,)."""
        V, v0, span = _unit_values(V)
        sigma, _, self._u = kl_tilts(self.P2, V, self.rho, self._u, self.full)
        return sigma if span == 1.0 else v0 + span * sigma

    sigma = sweep

    def worst_rows(self, V: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """The worst-case rows ``q`` (len(rows), S) for ``V``."""
        V = _unit_values(V)[0]
        P2 = self.P2[rows]
        if self._u is None:
            self._u = np.full(self.P2.shape[0], np.nan)  # nan: no guess yet
        _, t, self._u[rows] = kl_tilts(P2, V, self.rho[rows], self._u[rows], self.full[rows])
        return kl_kernel(P2, V, t, self.full[rows])


class Chi2WorstCase:
    """Chi-square worst case of every pair of one kernel, with a windowed fast path.

    The emptied next states are the highest valued, so the sweep works on
    the top ``K`` next states in ``V`` order only (``K`` starts from the last
    depth and doubles until every row has found its first active rank), with
    the moments of the active set as totals (matrix-vector products) minus
    the window's cumulative sums.  Rows whose window is not conclusive,
    whose active set has almost no mass, or whose variance would lose more
    than three digits to that subtraction are solved by the two-pass closed
    form (:func:`chi2_sigma`, :func:`chi2_kernel`).
    """

    def __init__(self, P2: np.ndarray, rho: np.ndarray):
        self.P2, self.rho = P2, rho
        self.PT = np.ascontiguousarray(P2.T)
        self.total = P2.sum(axis=1)
        self._k_hint = min(P2.shape[1], 16)

    def restricted(self, pairs: np.ndarray):
        """The same worst case on the rows ``pairs`` only (e.g. those a policy uses)."""
        return Chi2WorstCase(self.P2[pairs], self.rho[pairs])

    def sweep(self, V: np.ndarray) -> np.ndarray:
        """``sigma`` of every pair, shape (N,)."""
        U, v0, span = _unit_values(V)
        if U is not V:
            return v0 + span * self.sweep(U)
        w = self._window(V, np.arange(self.P2.shape[0]))
        if w is None:  # V constant: every ball gives V's value
            return self.P2 @ V
        sigma = w["v0"] + w["mu"] - np.sqrt(w["var"] * w["slack"])
        sigma[w["zero"]] = self.P2[w["zero"]] @ V
        bad = w["bad"]
        if bad.size:
            sigma[bad] = chi2_sigma(self.P2[bad], V, self.rho[bad])
        return sigma

    sigma = sweep

    def worst_rows(self, V: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """The worst-case rows ``q`` (len(rows), S) for ``V``: ``q ∝ p (1 + kappa (mu - y))_+`` on the active set."""
        V = _unit_values(V)[0]
        P2 = self.P2[rows]
        w = self._window(V, rows)
        if w is None:
            return P2.copy()
        y = V - w["v0"]
        with np.errstate(divide="ignore", invalid="ignore"):
            kappa = np.where(w["var"] > 0, np.sqrt(w["slack"] / w["var"]), 0.0)
        weight = np.maximum(1.0 + kappa[:, None] * (w["mu"][:, None] - y), 0.0)
        Q = np.where(y <= w["threshold"][:, None], P2 * weight, 0.0)
        Q /= Q.sum(axis=1, keepdims=True)
        Q[w["zero"]] = P2[w["zero"]]
        bad = w["bad"]
        if bad.size:
            Q[bad] = chi2_kernel(P2[bad], V, self.rho[rows[bad]])
        return Q

    def _window(self, V: np.ndarray, rows: np.ndarray):
        """Active-set moments of ``rows`` from the top-``K`` window (None if ``V`` is constant)."""
        S = V.shape[0]
        v0 = V.min()
        y = V - v0
        if not y.any():
            return None
        order = np.argsort(-y, kind="stable")
        ys = y[order]
        ends = _group_ends(ys)
        full = rows.size == self.P2.shape[0]
        PT = self.PT if full else self.PT[:, rows]
        T0 = self.total[rows]
        T1, T2 = y @ PT, (y * y) @ PT
        rho = self.rho[rows]
        K = self._k_hint
        while True:
            G = PT[order[:K]]
            C = np.zeros((3, K + 1, G.shape[1]))
            np.cumsum(G, axis=0, out=C[0, 1:])
            np.cumsum(G * ys[:K, None], axis=0, out=C[1, 1:])
            np.cumsum(G * (ys[:K] ** 2)[:, None], axis=0, out=C[2, 1:])
            e, found = _first_active(C, ys, ends, K, T0, T1, T2, 1.0 + rho)
            if found.all() or K == S:
                break
            K = min(S, 2 * K)
        if full:
            self._k_hint = int(min(S, max(int(e[found].max(initial=0)) + 2, 2)))
        cols = np.arange(G.shape[1])
        e_c = np.where(found, e, 0)
        tail = C[0, e_c, cols]  # emptied mass
        Pa = T0 - tail
        with np.errstate(divide="ignore", invalid="ignore"):
            mu = (T1 - C[1, e_c, cols]) / Pa
            var = np.maximum((T2 - C[2, e_c, cols]) / Pa - mu * mu, 0.0)
            good = found & (Pa > 1e-9 * T0) & (var >= 1e-3 * ((T2 - C[2, e_c, cols]) / Pa))
        slack = np.maximum(rho * Pa - (1.0 - Pa) ** 2 - tail * Pa, 0.0)
        zero = rho == 0
        return {"v0": v0, "mu": mu, "var": var, "slack": slack, "threshold": ys[np.minimum(e_c, S - 1)],
                "zero": zero, "bad": np.flatnonzero(~good & ~zero)}


def _group_ends(ys: np.ndarray) -> np.ndarray:
    """For each rank of the sorted values ``ys`` (S,), the last rank holding the same value."""
    S = ys.shape[0]
    ends = np.arange(S)
    same_next = np.zeros(S, dtype=bool)
    same_next[:-1] = ys[:-1] == ys[1:]
    ends = np.where(same_next, S, ends)
    return np.minimum.accumulate(ends[::-1])[::-1]


def _first_active(C, ys, ends, K, T0, T1, T2, r1):
    """First active rank ``e`` (n,) within the top ``K`` and whether the window decided it.

    ``C[m, k]`` (3, K + 1, n) are the cumulative ``p y^m`` over the top
    ``k`` ranks.  Rank ``k`` is active when the dual's slope at its value
    ``b`` is positive: ``(1 + r) A^2 < B`` with ``A = sum (b - y)_+ p``,
    ``B = sum (b - y)_+^2 p`` over the states below ``b`` (everything past
    ``b``'s group of equal values).
    """
    last = ends[:K]
    inside = last < K
    below = np.where(inside, last + 1, 0)
    b = ys[:K, None]
    Pb = T0 - C[0, below]
    M1 = T1 - C[1, below]
    M2 = T2 - C[2, below]
    A = Pb * b - M1
    B = M2 - 2.0 * b * M1 + b * b * Pb
    rising = (r1 * A * A < B) & (Pb > 1e-9 * T0) & inside[:, None]
    return rising.argmax(axis=0), rising.any(axis=0)


# --------------------------------------------------------------------------
# Sparse kernels: every row on its own support
# --------------------------------------------------------------------------


def _length_groups(indptr: np.ndarray):
    """Rows grouped by length (up to the next power of two), each as ``(rows, entries)``.

    ``entries`` (n, L) holds the stored-entry indices of each row, ``-1``
    past its end; grouping keeps the padding below the number of entries.
    """
    lengths = np.diff(indptr)
    classes = np.ceil(np.log2(np.maximum(lengths, 1))).astype(np.int64)
    groups = []
    for c in np.unique(classes):
        rows = np.flatnonzero(classes == c)
        L = int(lengths[rows].max())
        j = np.arange(L)
        entries = np.where(j < lengths[rows, None], indptr[rows, None] + j, -1)
        groups.append((rows, entries))
    return groups


class SupportWorstCase:
    """KL or chi-square worst case of every row of a CSR kernel, solved on each row's support.

    ``P2`` (N, S) canonical CSR rows, ``rho`` (N,) radii.  Each length group
    is a dense ``(n, L)`` block of stored masses (zero-padded) whose values
    ``V[columns]`` are gathered per call; the per-row closed form (chi-square)
    or tilt solve (KL) runs on it.  Worst rows keep the structure of ``P2``.
    """

    def __init__(self, P2, rho: np.ndarray, uncertainty: str):
        self.P2, self.rho, self.kl = P2, rho, uncertainty == "kl"
        self.groups = []
        for rows, entries in _length_groups(P2.indptr):
            pad = entries < 0
            safe = np.where(pad, entries.max(axis=1, keepdims=True), entries)  # a stored column of the row
            self.groups.append((rows, entries, np.where(pad, 0.0, P2.data[safe]), P2.indices[safe]))
        self._u = np.full(P2.shape[0], np.nan)  # last KL tilts, in units of the small-radius tilt

    def restricted(self, pairs: np.ndarray):
        """The same worst case on the rows ``pairs`` only (e.g. those a policy uses)."""
        return SupportWorstCase(self.P2[pairs], self.rho[pairs], "kl" if self.kl else "chi2")

    def _solve(self, V: np.ndarray, rows, p, cols, want_kernel: bool):
        values, rho = V[cols], self.rho[rows]
        if self.kl:
            sigma, t, self._u[rows] = kl_tilts(p, values, rho, self._u[rows])
            return sigma, (kl_kernel(p, values, t) if want_kernel else None)
        return chi2_sigma(p, values, rho), (chi2_kernel(p, values, rho) if want_kernel else None)

    def sweep(self, V: np.ndarray) -> np.ndarray:
        """``sigma`` of every row, shape (N,)."""
        V, v0, span = _unit_values(V)
        out = np.empty(self.P2.shape[0])
        for rows, _, p, cols in self.groups:
            out[rows] = self._solve(V, rows, p, cols, False)[0]
        return out if span == 1.0 else v0 + span * out

    sigma = sweep

    def worst_rows(self, V: np.ndarray, rows: np.ndarray):
        """The worst-case rows ``q`` of the pairs ``rows``: CSR (len(rows), S) on their supports."""
        V = _unit_values(V)[0]
        wanted = np.zeros(self.P2.shape[0], dtype=bool)
        wanted[rows] = True
        data = np.zeros(self.P2.nnz)
        for group_rows, entries, p, cols in self.groups:
            keep = wanted[group_rows]
            if keep.any():
                _, Q = self._solve(V, group_rows[keep], p[keep], cols[keep], True)
                inside = entries[keep] >= 0
                data[entries[keep][inside]] = Q[inside]
        full = self.P2.__class__((data, self.P2.indices, self.P2.indptr), shape=self.P2.shape, copy=False)
        full.has_canonical_format = True
        return full[rows]


# --------------------------------------------------------------------------
# The planning model
# --------------------------------------------------------------------------

#: Uncertainty sets of :func:`ibe_core.planning.solve`.
UNCERTAINTIES = ("tv", *DIVERGENCES)


class DivergenceModel(TVModel):
    """:class:`~ibe_core._planning.TVModel`'s layout and interface over KL or chi-square balls.

    The radius is not capped (a divergence ball grows without bound; past
    the point-mass radius of a row its worst case is that row's minimum).
    """

    def __init__(self, P: np.ndarray, R: np.ndarray, gamma: float, rho: np.ndarray, uncertainty: str):
        super().__init__(P, R, gamma, np.zeros_like(rho))  # the layout, without a TV worst case
        self.rho = rho.reshape(self.S * self.A)
        self.robust = bool((self.rho > 0).any())
        if not self.robust:
            self.worst = None
        elif self.sparse:
            self.worst = SupportWorstCase(self.P2, self.rho, uncertainty)
        else:
            self.worst = (KLWorstCase if uncertainty == "kl" else Chi2WorstCase)(self.P2, self.rho)


def make_model(P: np.ndarray, R: np.ndarray, gamma: float, rho: np.ndarray, uncertainty: str) -> TVModel:
    """The planning model of a checked MDP for one of :data:`UNCERTAINTIES`."""
    if uncertainty == "tv":
        return TVModel(P, R, gamma, rho)
    return DivergenceModel(P, R, gamma, rho, uncertainty)
