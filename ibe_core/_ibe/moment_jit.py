"""A compiled per-row twin of the moment interior point, for the common case.

The batched numpy interior point of :mod:`.moment` makes about a hundred
passes over its ``(entries, rows)`` arrays per iteration; on a few thousand
short rows the passes, not the arithmetic, are the cost.  This module runs the
same primal–dual Mehrotra method one row at a time in a loop compiled by numba,
every pass over the row's columns fused, for the programs whose box acts on
the coordinates themselves (``G = I``) — independent features, the common
case.  A zero bound is an equality: its coordinate is fixed (``r_i = 0``),
has no slacks, and its multiplier is free; the start need not meet it (the
method already starts off the box when the box is thinner than rounding).

It is a fast path, not a second rule: same central path, same stopping test
(the tolerances and the centrality test of :mod:`.moment`), the same exact
repair of the equations (the metrics ``x²``, ``x``, ``x + |residual|``) and
the same fallback from the working set to the full program, so a row it
accepts is a row the numpy method would accept.  A row it cannot certify
(a Cholesky pivot that vanishes, no progress for a while, the iteration cap,
a non-finite value) is reported, and :mod:`.moment` solves it again with the
numpy method and all its safeguards (stall handling, careful steps, the
barrier fallback).  The numpy method stays the reference twin: the tests
compare both on many random instances.

numba is imported and compiles on first use (:func:`ready`; about two minutes
of CPU on a fresh install, with ``cache=True`` later processes load the
machine code from disk in about half a second); ``python -m ibe_core warm``
does it ahead, and a server defers it (see :mod:`ibe_core._numba`).
Without numba, with ``IBE_LAB_NO_JIT=1`` in the environment, or if the
compilation fails, :data:`ENABLED` is false and :mod:`.moment` uses numpy
alone.
"""
from __future__ import annotations

import importlib.util

import numpy as np

from ibe_core._numba import Kernels, disabled

TOL_PRIMAL = 1e-12   # (the values of .moment; repeated here so the compiled code sees constants)
TOL_DUAL = 1e-10
TOL_GAP = 1e-12
CENTRALITY = 0.25
STEP_FRACTION = 0.99
HX_CAP = 1e13
MAX_ITER = 120
PATIENCE = 12
REPAIR_TOL = 1e-10
RIDGE = 1e-13
CAREFUL_AFTER = 3
THIN_START = 1e-6
LOOSE_PRIMAL = 1e-6
LOOSE_DUAL = 1e-7
LOOSE_GAP = 1e-9
REDUCED_COST_MARGIN = 1e-7
TINY_OBSERVED = 1e-7
MAX_ROUNDS = 8
ADD_PER_ROUND = 32

ENABLED = importlib.util.find_spec("numba") is not None and not disabled()
_OPTIONS = {"nogil": True, "error_model": "numpy",
            "fastmath": {"contract", "arcp", "reassoc", "nsz"}}  # (not nnan/ninf: the checks need them)
#: The functions to compile, in definition order: numba is imported by :func:`_build`, not with the module.
_PENDING: list[tuple[object, str]] = []


def _jit(fn=None, inline="never"):
    """Mark ``fn`` for compilation by :func:`_build` (until then it is the plain Python function)."""
    if fn is None:
        return lambda f: _jit(f, inline)
    _PENDING.append((fn, inline))
    return fn


def _compiled(fn, inline="never"):
    """``fn`` compiled with the module's options, its machine code cached on disk where numba can."""
    from numba import njit

    try:
        return njit(cache=True, inline=inline, **_OPTIONS)(fn)
    except RuntimeError:  # no writable cache location: compile in memory, once per process
        return njit(inline=inline, **_OPTIONS)(fn)


def _compile_all() -> None:
    # every marked name is rebound before the first call compiles, so numba resolves callees to dispatchers
    for fn, inline in _PENDING:
        globals()[fn.__name__] = _compiled(fn, inline)


@_jit(inline="always")
def _step_length(ix, iu, dx, du, sp, sm, zp, zm, dr, dzp, dzm, fixed):
    """Largest ``α <= 1`` keeping every positive variable and partner positive (``ix = 1/x``, ``iu = 1/u``).

    A ``fixed`` coordinate (an equality) has no slacks.
    """
    worst = 1.0
    for j in range(ix.size):
        worst = max(worst, -dx[j] * ix[j], -du[j] * iu[j])
    for i in range(sp.size):
        if not fixed[i]:
            worst = max(worst, dr[i] / sp[i], -dr[i] / sm[i], -dzp[i] / zp[i], -dzm[i] / zm[i])
    return 1.0 / worst


@_jit(inline="always")
def _cholesky(a, n):
    """In-place lower Cholesky factor of the leading ``n × n`` block; False if a pivot is not positive."""
    for k in range(n):
        d = a[k, k]
        for p in range(k):
            d -= a[k, p] * a[k, p]
        if not d > 0.0:
            return False
        d = np.sqrt(d)
        a[k, k] = d
        for i in range(k + 1, n):
            s = a[i, k]
            for p in range(k):
                s -= a[i, p] * a[k, p]
            a[i, k] = s / d
    return True


@_jit(inline="always")
def _cho_solve(L, b, out, n):
    for i in range(n):
        s = b[i]
        for p in range(i):
            s -= L[i, p] * out[p]
        out[i] = s / L[i, i]
    for i in range(n - 1, -1, -1):
        s = out[i]
        for p in range(i + 1, n):
            s -= L[p, i] * out[p]
        out[i] = s / L[i, i]


@_jit(inline="always")
def _direction(F, iu, rc, hx, req, rr, sp, sm, zp, zm, D, L, tgt, tgp, tgm, fixed,
               dx, du, dr, dzp, dzm, dlam, rhs, gx):
    """Newton step towards ``x u − w = tgt`` and ``s± z± = tg±`` with the linear equations.

    The box acts on the free coordinates themselves, so ``Δr`` is eliminated
    and the system is the ``(ρ+1) × (ρ+1)`` matrix ``Ãᵀ diag(x/u) Ã + diag(0, 1/D)``
    (factored in ``L``), as in :class:`ibe_core._ibe.moment._Newton`.  A
    ``fixed`` coordinate (``r_i = 0``, an equality) has ``Δr_i = 0`` and no
    slacks: its ``1/D`` is 0.
    """
    K, rho = F.shape
    R1 = rho + 1
    for i in range(R1):
        rhs[i] = req[i]
    for j in range(K):
        g = (tgt[j] - rc[j]) * iu[j]
        gx[j] = g
        rhs[0] += g
        for i in range(rho):
            rhs[1 + i] += F[j, i] * g
    for i in range(rho):
        if fixed[i]:
            continue
        c = (tgp[i] / sp[i] - zp[i]) - (tgm[i] / sm[i] - zm[i])
        gr = -rr[i] - c
        rhs[1 + i] -= gr / D[i]
        dr[i] = gr  # completed below, once Δy is known
    _cho_solve(L, rhs, dlam, R1)
    for i in range(rho):
        if fixed[i]:
            dr[i] = dzp[i] = dzm[i] = 0.0
            continue
        dr[i] = (dr[i] + dlam[1 + i]) / D[i]
        dzp[i] = tgp[i] / sp[i] - zp[i] + zp[i] * dr[i] / sp[i]
        dzm[i] = tgm[i] / sm[i] - zm[i] - zm[i] * dr[i] / sm[i]
    for j in range(K):
        d = dlam[0]
        for i in range(rho):
            d += F[j, i] * dlam[1 + i]
        du[j] = d
        dx[j] = gx[j] - hx[j] * d


@_jit(inline="always")
def _centred_targets(tgt, tgp, tgm, tau, K, rho):
    """Every complementarity target ``τ``: the first ``K`` of ``tgt``, the first ``rho`` of ``tgp``, ``tgm``."""
    for j in range(K):
        tgt[j] = tau
    for i in range(rho):
        tgp[i] = tau
        tgm[i] = tau


@_jit(inline="always")
def _merit(F, w, m, x, lam, r, sp, sm, zp, zm, dx, dlam, dr, dzp, dzm, alpha, tau, fixed):
    """``‖v c − w − τ‖² + ‖r_eq‖² + ‖r_r‖²`` at the point moved by ``alpha`` along the step."""
    K, rho = F.shape
    total = 0.0
    eq0 = -1.0
    for j in range(K):
        xj = x[j] + alpha * dx[j]
        u = lam[0] + alpha * dlam[0]
        for i in range(rho):
            u += F[j, i] * (lam[1 + i] + alpha * dlam[1 + i])
        c = xj * max(u, 1e-300) - w[j] - tau
        total += c * c
        eq0 += xj
    total += eq0 * eq0
    for i in range(rho):
        e = -m[i] - (r[i] + alpha * dr[i])
        for j in range(K):
            e += F[j, i] * (x[j] + alpha * dx[j])
        total += e * e
        if not fixed[i]:
            a = (sp[i] - alpha * dr[i]) * (zp[i] + alpha * dzp[i]) - tau
            b = (sm[i] + alpha * dr[i]) * (zm[i] + alpha * dzm[i]) - tau
            d = (zp[i] + alpha * dzp[i]) - (zm[i] + alpha * dzm[i]) - (lam[1 + i] + alpha * dlam[1 + i])
            total += a * a + b * b + d * d
    return total


@_jit
def _solve_row(F, w, x0, m, delta, x, lam, r, wk, wr, L, fixed):
    """One row's program from the start ``x0``; writes ``x``, ``lam``, ``r``; True if certified.

    A coordinate with ``delta[i] == 0`` is an equality (``fixed[i]`` is set
    here): ``r_i = 0``, no slacks, its multiplier free.  The start need not
    meet the equations (the residual is carried and removed by the steps).
    ``wk`` (14, K), ``wr`` (29, ρ + 1), ``L`` (ρ + 1, ρ + 1) and ``fixed``
    (ρ,) are scratch space.
    """
    K, rho = F.shape
    R1 = rho + 1
    n_fixed = 0
    for i in range(rho):
        fixed[i] = not delta[i] > 0.0
        n_fixed += fixed[i]
    n_pairs = K + 2 * (rho - n_fixed)
    u, iu, ix, rc, hx, gx, dxa, dua, dx, du, dx2, du2, tgt = (wk[0], wk[1], wk[2], wk[3], wk[4], wk[5], wk[6],
                                                             wk[7], wk[8], wk[9], wk[10], wk[11], wk[12])
    sp, sm, zp, zm, D, rr, dra, dzpa, dzma = (wr[0, :rho], wr[1, :rho], wr[2, :rho], wr[3, :rho], wr[4, :rho],
                                             wr[5, :rho], wr[6, :rho], wr[7, :rho], wr[8, :rho])
    dr, dzp, dzm, tgp, tgm, dr2, dzp2, dzm2 = (wr[9, :rho], wr[10, :rho], wr[11, :rho], wr[12, :rho],
                                              wr[13, :rho], wr[14, :rho], wr[15, :rho], wr[16, :rho])
    req, rhs, dlama, dlam, dlam2 = wr[17, :R1], wr[18, :R1], wr[19, :R1], wr[20, :R1], wr[21, :R1]
    zp[:] = 1.0
    zm[:] = 1.0
    M = np.empty((R1, R1))

    for i in range(rho):
        r[i] = -m[i]
    for j in range(K):
        x[j] = x0[j]
        for i in range(rho):
            r[i] += F[j, i] * x0[j]
    for i in range(rho):
        # (an infeasible start, outside the box, keeps its slacks at half width; the equations'
        # residual then carries the difference, which the steps remove)
        r[i] = min(max(r[i], -0.5 * delta[i]), 0.5 * delta[i])
        sp[i] = delta[i] - r[i]
        sm[i] = delta[i] + r[i]
        if fixed[i]:  # (placeholders: never read for a fixed coordinate)
            sp[i] = sm[i] = 1.0
            zp[i] = zm[i] = 0.0
    lam[:] = 0.0
    lam[0] = 1.0
    best = np.inf
    best_loose = False
    stale = 0
    bx, blam, br = wk[13], wr[27, :R1], wr[28, :rho]
    for _ in range(MAX_ITER):
        # residuals
        req[0] = -1.0
        for i in range(rho):
            req[1 + i] = -m[i] - r[i]
        total = 0.0
        comp = 0.0
        hi = -np.inf
        lo = np.inf
        for j in range(K):
            p = lam[0]
            for i in range(rho):
                p += F[j, i] * lam[1 + i]
            p = max(p, 1e-300)
            u[j] = p
            iu[j] = 1.0 / p
            ix[j] = 1.0 / x[j]
            c = x[j] * p - w[j]
            rc[j] = c
            total += abs(c)
            comp = max(comp, abs(c))
            hi = max(hi, c)
            lo = min(lo, c)
            req[0] += x[j]
            for i in range(rho):
                req[1 + i] += F[j, i] * x[j]
        dual = 0.0
        for i in range(rho):
            if fixed[i]:
                rr[i] = 0.0
                continue
            for c in (sp[i] * zp[i], sm[i] * zm[i]):
                total += abs(c)
                comp = max(comp, abs(c))
                hi = max(hi, c)
                lo = min(lo, c)
            rr[i] = zp[i] - zm[i] - lam[1 + i]
            dual = max(dual, abs(rr[i]))
        primal = 0.0
        for i in range(R1):
            primal = max(primal, abs(req[i]))
        mu = total / n_pairs
        if not (np.isfinite(mu) and np.isfinite(primal) and np.isfinite(dual)):
            return False
        if primal <= TOL_PRIMAL and dual <= TOL_DUAL and comp <= TOL_GAP and hi - lo <= CENTRALITY * max(mu, 1e-300):
            return True
        size = max(primal / TOL_PRIMAL, dual / TOL_DUAL, comp / TOL_GAP)
        loose = primal <= LOOSE_PRIMAL and dual <= LOOSE_DUAL and comp <= LOOSE_GAP
        # best so far: loose-acceptable iterates first, then the smallest residual (as the numpy method)
        if (loose and not best_loose) or (loose == best_loose and size < best):
            best, best_loose, stale = size, loose, 0
            bx[:] = x
            blam[:] = lam
            br[:] = r
        else:
            stale += 1
            if stale > PATIENCE:
                break

        # Newton matrix Ãᵀ diag(x/u) Ã + diag(0, 1/D), factored once for both directions
        L[:, :] = 0.0
        for j in range(K):
            h = min(x[j] * iu[j], HX_CAP)
            hx[j] = h
            L[0, 0] += h
            for a in range(rho):
                fa = F[j, a] * h
                L[1 + a, 0] += fa
                for b in range(a + 1):
                    L[1 + a, 1 + b] += fa * F[j, b]
        for i in range(rho):
            if not fixed[i]:
                D[i] = zp[i] / sp[i] + zm[i] / sm[i]
                L[1 + i, 1 + i] += 1.0 / D[i]
        M[:, :] = L
        if not _cholesky(L, R1):
            # columns spanning fewer directions than the multipliers: a ridge of rounding size picks
            # the minimum-norm step (as the numpy method's least-squares fallback does)
            ridge = 0.0
            for i in range(R1):
                ridge = max(ridge, M[i, i])
            L[:, :] = M
            for i in range(R1):
                L[i, i] += RIDGE * ridge
            if not _cholesky(L, R1):
                return False

        # predictor
        for j in range(K):
            tgt[j] = 0.0
        for i in range(rho):
            tgp[i] = 0.0
            tgm[i] = 0.0
        _direction(F, iu, rc, hx, req, rr, sp, sm, zp, zm, D, L, tgt, tgp, tgm, fixed,
                   dxa, dua, dra, dzpa, dzma, dlama, rhs, gx)
        alpha_aff = _step_length(ix, iu, dxa, dua, sp, sm, zp, zm, dra, dzpa, dzma, fixed)
        a2 = alpha_aff * alpha_aff
        gap = 0.0
        for j in range(K):
            gap += abs((1.0 - alpha_aff) * rc[j] + a2 * dxa[j] * dua[j])
        for i in range(rho):
            if not fixed[i]:
                gap += abs((1.0 - alpha_aff) * sp[i] * zp[i] - a2 * dra[i] * dzpa[i])
                gap += abs((1.0 - alpha_aff) * sm[i] * zm[i] + a2 * dra[i] * dzma[i])
        if not np.isfinite(gap):
            return False
        sigma = min(max((gap / n_pairs) / max(mu, 1e-300), 0.0), 1.0) ** 3
        tau = max(sigma * max(mu, 0.0), 0.1 * TOL_GAP)

        # corrector (Mehrotra's second-order term)
        for j in range(K):
            tgt[j] = tau - dxa[j] * dua[j]
        for i in range(rho):
            tgp[i] = tau + dra[i] * dzpa[i]
            tgm[i] = tau - dra[i] * dzma[i]
        _direction(F, iu, rc, hx, req, rr, sp, sm, zp, zm, D, L, tgt, tgp, tgm, fixed,
                   dx, du, dr, dzp, dzm, dlam, rhs, gx)
        alpha = _step_length(ix, iu, dx, du, sp, sm, zp, zm, dr, dzp, dzm, fixed)
        if alpha < 0.5 * alpha_aff:  # the second-order term can point the wrong way: try the centred step
            _centred_targets(tgt, tgp, tgm, tau, K, rho)
            _direction(F, iu, rc, hx, req, rr, sp, sm, zp, zm, D, L, tgt, tgp, tgm, fixed,
                       dx2, du2, dr2, dzp2, dzm2, dlam2, rhs, gx)
            alpha2 = _step_length(ix, iu, dx2, du2, sp, sm, zp, zm, dr2, dzp2, dzm2, fixed)
            if alpha2 > alpha:
                alpha = alpha2
                dx[:] = dx2
                du[:] = du2
                dr[:] = dr2
                dzp[:] = dzp2
                dzm[:] = dzm2
                dlam[:] = dlam2
        alpha = min(1.0, max(STEP_FRACTION, 1.0 - 10.0 * comp) * alpha)
        if stale >= CAREFUL_AFTER:
            # no progress lately: a damped centred step (target τ = μ/4) with a backtracking search on
            # the perturbed KKT residual, as the numpy method does (plain Mehrotra steps can cycle)
            tau = max(0.25 * mu, 0.1 * TOL_GAP)
            _centred_targets(tgt, tgp, tgm, tau, K, rho)
            _direction(F, iu, rc, hx, req, rr, sp, sm, zp, zm, D, L, tgt, tgp, tgm, fixed,
                       dx, du, dr, dzp, dzm, dlam, rhs, gx)
            alpha = STEP_FRACTION * _step_length(ix, iu, dx, du, sp, sm, zp, zm, dr, dzp, dzm, fixed)
            start = _merit(F, w, m, x, lam, r, sp, sm, zp, zm, dx, dlam, dr, dzp, dzm, 0.0, tau, fixed)
            for _ in range(30):
                if _merit(F, w, m, x, lam, r, sp, sm, zp, zm, dx, dlam, dr, dzp, dzm, alpha, tau, fixed) <= (
                        1.0 - 1e-4 * alpha) * start:
                    break
                alpha *= 0.5

        for j in range(K):
            x[j] += alpha * dx[j]
        for i in range(rho):
            sp[i] -= alpha * dr[i]
            sm[i] += alpha * dr[i]
            zp[i] += alpha * dzp[i]
            zm[i] += alpha * dzm[i]
            r[i] += alpha * dr[i]
        for i in range(R1):
            lam[i] += alpha * dlam[i]
    # stalled (degenerate rows stall in the last digits) or out of iterations: the best iterate,
    # accepted within the loose tolerances (the repair then restores the equations)
    x[:] = bx
    lam[:] = blam
    r[:] = br
    return best_loose


@_jit
def _repair_row(F, x, m, r, G, res, corr, after, trial):
    """Restore ``Σx = 1``, ``Fᵀx = m + r`` exactly (to ``REPAIR_TOL``), keeping ``x >= 0``; True if it holds after.

    The compiled twin of :func:`ibe_core._ibe.moment._repair`: the least change
    in the metric ``diag(x²)`` (which keeps small entries small) by a Cholesky
    solve; where that fails (a singular Gram matrix: mass on fewer columns than
    equations) the metrics ``x²``, ``x`` and ``x + |residual|`` with the
    minimum-norm solve, as the numpy method tries them.  ``G`` (ρ + 1, ρ + 1),
    ``res``, ``corr``, ``after`` (ρ + 1,) and ``trial`` (K,) are scratch space.
    A row no metric repairs goes to the numpy method.
    """
    for attempt in range(4):
        if _repair_once(F, x, m, r, max(attempt - 1, 0), attempt == 0, G, res, corr, after, trial):
            return True
    return False


@_jit(inline="always")
def _metric(xj, metric, size):
    """Entry ``h_j`` of the repair's metric: ``x²`` (0), ``x`` (1) or ``x + |residual|`` (2)."""
    if metric == 0:
        return xj * xj
    return xj if metric == 1 else xj + size


@_jit
def _repair_once(F, x, m, r, metric, cholesky, G, res, corr, after, trial):
    """One repair: ``x' = x − h ⊙ Ã G⁻¹ (Ãᵀx − b)`` with ``G = Ãᵀ diag(h) Ã``; writes ``x'`` into ``x`` if good.

    ``G⁻¹`` by a Cholesky solve with ``cholesky`` (a singular ``G`` then
    accepts ``x`` only if it meets the equations already), else the
    pseudo-inverse cut at ``1e-12`` of the largest singular value (equations
    redundant on the columns with mass are simply met).  ``x'`` is good if
    it is nonnegative and meets the equations.
    """
    K, rho = F.shape
    R1 = rho + 1
    size = _equation_residual(F, x, m, r, res)
    G[:, :] = 0.0
    for j in range(K):
        h = _metric(x[j], metric, size)
        G[0, 0] += h
        for a in range(rho):
            fa = F[j, a] * h
            G[1 + a, 0] += fa
            G[0, 1 + a] += fa
            for c in range(rho):
                G[1 + a, 1 + c] += fa * F[j, c]
    if cholesky:
        if not _cholesky(G, R1):  # mass on fewer columns than equations: met already, or another metric
            return size <= REPAIR_TOL
        _cho_solve(G, res, corr, R1)
    else:
        corr[:] = np.linalg.pinv(G, 1e-12) @ res
    good = True
    for j in range(K):
        d = corr[0]
        for a in range(rho):
            d += F[j, a] * corr[1 + a]
        trial[j] = x[j] - _metric(x[j], metric, size) * d
        good = good and trial[j] >= 0.0 and np.isfinite(trial[j])
    if good and _equation_residual(F, trial, m, r, after) <= REPAIR_TOL:
        x[:] = trial
        return True
    return False


@_jit(inline="always")
def _equation_residual(F, x, m, r, res):
    """``res = (Σx − 1, Fᵀx − m − r)``; returns its largest magnitude."""
    K, rho = F.shape
    res[0] = -1.0
    for i in range(rho):
        res[1 + i] = -m[i] - r[i]
    for j in range(K):
        res[0] += x[j]
        for a in range(rho):
            res[1 + a] += F[j, a] * x[j]
    worst = 0.0
    for i in range(rho + 1):
        worst = max(worst, abs(res[i]))
    return worst


@_jit
def _restricted_row(n, q, idx, in_set, basis, m, delta, F, w, x0, x, cols, lam, r, moves, virtual, wk, wr, L,
                    fixed):
    """The program on the candidates ``in_set`` plus the virtual column; returns (certified, k, share).

    Candidate ``c`` is state ``idx[c]`` with count ``n[c]`` and source mass ``q[c]``.
    """
    rho = basis.shape[1]
    k = 0
    total = 0.0
    q_rest = 0.0
    virtual[:] = 0.0
    for c in range(idx.size):
        if in_set[c]:
            cols[k] = c
            F[k] = basis[idx[c]]
            w[k] = n[c]
            x0[k] = q[c]  # the source point first; mixed with the uniform row below
            total += n[c]
            k += 1
        elif q[c] > 0.0:
            q_rest += q[c]
            for i in range(rho):
                virtual[i] += q[c] * basis[idx[c], i]
    has_virtual = q_rest > 0.0
    if has_virtual:
        for i in range(rho):
            F[k, i] = virtual[i] / q_rest
        w[k] = 0.0
        x0[k] = q_rest
        k += 1
    for j in range(k):
        w[j] = w[j] / total
    # start: (1 − ε) source + ε uniform, ε keeping the mix within half of every bound
    moves[:] = 0.0
    for j in range(k):
        for i in range(rho):
            moves[i] += (1.0 / k - x0[j]) * F[j, i]
    eps = 0.5
    for i in range(rho):
        if abs(moves[i]) > 0.0 and delta[i] > 0.0:  # (an equality's residual is removed by the steps)
            eps = min(eps, 0.5 * delta[i] / abs(moves[i]))
    if eps < THIN_START:
        # a box thinner than the rounding of the moments would pin the start to the source and every
        # step to zero length: start off the box instead (its slacks at half width, see _solve_row)
        eps = 0.5
    for j in range(k):
        x0[j] = (1.0 - eps) * x0[j] + eps / k
    Fk, xk = F[:k], x[:k]
    good = _solve_row(Fk, w[:k], x0[:k], m, delta, xk, lam, r, wk[:, :k], wr, L, fixed)
    good = good and _repair_row(Fk, xk, m, r, L, wr[0], wr[1], wr[2], wk[0, :k])
    share = x[k - 1] / q_rest if has_virtual else 0.0
    return good, k - 1 if has_virtual else k, share


@_jit
def _column_generation_row(n, q, idx, seeds, basis, delta, out, F, ws, wi, in_set, reduced, wk, wr, L, fixed):
    """One row's working-set method over its candidates ``idx``; writes ``out`` (per candidate), True if solved.

    If a restricted program is not certified, or the set is still growing
    after ``MAX_ROUNDS``, the full program (every candidate a column) is
    solved instead, as the numpy method does, when it has an interior: without
    equalities, or with a source positive on every candidate.  (Otherwise an
    equality may force a state to 0, which the interior point would only
    approach; :mod:`.moment` removes such states first.)
    """
    C = idx.size
    rho = basis.shape[1]
    w, x0, x = ws[0], ws[1], ws[2]
    lam, r, m, moves, virtual = wr[22], wr[23, :rho], wr[24, :rho], wr[25, :rho], wr[26, :rho]
    cols, wanted = wi[0], wi[1]
    m[:] = 0.0
    for c in range(C):
        in_set[c] = n[c] > 0.0 or seeds[c]
        for i in range(rho):
            m[i] += q[c] * basis[idx[c], i]
    for _ in range(MAX_ROUNDS):
        good, k, share = _restricted_row(n, q, idx, in_set[:C], basis, m, delta, F, w, x0, x, cols, lam, r, moves,
                                         virtual, wk, wr, L, fixed)
        if not good:
            break
        n_wanted = 0
        for c in range(C):
            if not in_set[c]:
                d = lam[0]
                for i in range(rho):
                    d += basis[idx[c], i] * lam[1 + i]
                if d <= REDUCED_COST_MARGIN:
                    reduced[n_wanted] = d
                    wanted[n_wanted] = c
                    n_wanted += 1
        if n_wanted == 0:
            return _write_row(n, q, in_set[:C], cols, x, k, share, out)
        order = np.argsort(reduced[:n_wanted], kind="mergesort")
        size = 0
        for c in range(C):
            size += in_set[c]
        for j in range(min(n_wanted, max(ADD_PER_ROUND, size))):  # (the set at most doubles: see .moment)
            in_set[wanted[order[j]]] = True
    full, positive, open_box = True, True, True
    for c in range(C):
        full = full and in_set[c]
        positive = positive and q[c] > 0.0
    for i in range(rho):
        open_box = open_box and delta[i] > 0.0
    if full or not (positive or open_box):  # (the full program failed already, or it may have no interior)
        return False
    in_set[:C] = True
    good, k, share = _restricted_row(n, q, idx, in_set[:C], basis, m, delta, F, w, x0, x, cols, lam, r, moves,
                                     virtual, wk, wr, L, fixed)
    return good and _write_row(n, q, in_set[:C], cols, x, k, share, out)


@_jit(inline="always")
def _write_row(n, q, in_set, cols, x, k, share, out):
    """The row per candidate: the set's masses, the virtual column's spread as the source.

    Writes nothing and returns False if an observed state got less than
    ``TINY_OBSERVED`` (its likelihood term then needs the barrier's relative
    accuracy, and the numpy method may write only some of the row).
    """
    for j in range(k):
        if n[cols[j]] > 0.0 and x[j] < TINY_OBSERVED:
            return False
    for c in range(in_set.size):
        out[c] = 0.0 if in_set[c] else q[c] * share
    for j in range(k):
        out[cols[j]] = x[j]
    return True


@_jit
def _solve_open(n, q, rows, seeds, basis, delta, out, ok):
    """Dense rows: every state a candidate (see :func:`solve_open`)."""
    S, rho = basis.shape
    idx = np.arange(S)
    F, ws, wi = np.empty((S + 1, rho)), np.empty((3, S + 1)), np.empty((2, S + 1), dtype=np.int64)
    in_set, reduced = np.empty(S, dtype=np.bool_), np.empty(S)
    wk, wr, L = np.empty((14, S + 1)), np.empty((29, rho + 1)), np.empty((rho + 1, rho + 1))
    fixed = np.empty(rho, dtype=np.bool_)
    for b in range(rows.size):
        ok[b] = _column_generation_row(n[rows[b]], q[rows[b]], idx, seeds[b], basis, delta[b], out[rows[b]], F, ws,
                                       wi, in_set, reduced, wk, wr, L, fixed)


@_jit
def _solve_local(n, q, idx, width, seeds, basis, delta, out, ok):
    """Rows on their own candidates ``idx[b, :width[b]]`` (see :func:`solve_local`)."""
    C, rho = idx.shape[1], basis.shape[1]
    F, ws, wi = np.empty((C + 1, rho)), np.empty((3, C + 1)), np.empty((2, C + 1), dtype=np.int64)
    in_set, reduced = np.empty(C, dtype=np.bool_), np.empty(C)
    wk, wr, L = np.empty((14, C + 1)), np.empty((29, rho + 1)), np.empty((rho + 1, rho + 1))
    fixed = np.empty(rho, dtype=np.bool_)
    for b in range(idx.shape[0]):
        k = width[b]
        ok[b] = _column_generation_row(n[b, :k], q[b, :k], idx[b, :k], seeds[b, :k], basis, delta[b], out[b, :k],
                                       F, ws, wi, in_set, reduced, wk, wr, L, fixed)


def solve_open(n: np.ndarray, q: np.ndarray, rows: np.ndarray, seeds: np.ndarray, basis: np.ndarray,
               delta: np.ndarray, out: np.ndarray) -> np.ndarray:
    """Moment-IBE rows whose box is on the coordinates, compiled row by row (a zero half-width is an equality).

    The working-set method of :func:`ibe_core._ibe.moment._column_generation`
    for each row in turn: solve on the set plus a virtual column, add the
    states with a non-positive reduced cost (at most ``max(ADD_PER_ROUND, set size)``, most
    negative first), until none is wanted.

    Parameters
    ----------
    n, q : ndarrays of shape (P, S)
        Counts and source rows of all rows (read only).
    rows : ndarray of shape (B,), int
        The rows to solve.
    seeds : ndarray of shape (B, S), bool
        States starting in each row's set besides the observed ones.
    basis : ndarray of shape (S, ρ)
        The group's coordinates, boxed directly.
    delta : ndarray of shape (B, ρ)
        Half-widths of the box (nonnegative; 0 pins the coordinate to the source's).
    out : ndarray of shape (P, S)
        Receives the answer in the rows solved.

    Returns
    -------
    ndarray of shape (B,), bool
        Rows solved; the others (not certified, a tiny observed state, too
        many rounds) are left to the numpy method and its barrier fallback.
    """
    ok = np.zeros(rows.size, dtype=np.bool_)
    _solve_open(_c(n), _c(q), _c(rows, np.int64), _c(seeds, np.bool_), _c(basis), _c(delta), out, ok)
    return ok


def solve_local(n: np.ndarray, q: np.ndarray, idx: np.ndarray, width: np.ndarray, seeds: np.ndarray,
                basis: np.ndarray, delta: np.ndarray, out: np.ndarray) -> np.ndarray:
    """As :func:`solve_open`, each row restricted to its own candidate states (a sparse row's support).

    Parameters
    ----------
    n, q : ndarrays of shape (B, C)
        Counts and source masses of each row's candidates (padding after ``width``).
    idx : ndarray of shape (B, C), int
        The state of each candidate.
    width : ndarray of shape (B,), int
        Candidates per row.
    seeds : ndarray of shape (B, C), bool
    basis, delta, out
        As for :func:`solve_open`; ``out`` has shape (B, C).
    """
    ok = np.zeros(idx.shape[0], dtype=np.bool_)
    _solve_local(_c(n), _c(q), _c(idx, np.int64), _c(width, np.int64), _c(seeds, np.bool_), _c(basis), _c(delta),
                 out, ok)
    return ok


def _c(a, dtype=np.float64):
    return np.ascontiguousarray(a, dtype=dtype)


def _build() -> bool:
    """Compile (or load) both entry points on a three-state row; False if the compiler fails here."""
    if not ENABLED:
        return False
    basis, delta = np.array([[-1.0], [0.0], [1.0]]), np.full((1, 1), 0.1)
    n, q, seeds = np.array([[0.0, 0.0, 1.0]]), np.full((1, 3), 1.0 / 3.0), np.zeros((1, 3), dtype=bool)
    try:
        _compile_all()
        solve_open(n, q, np.zeros(1, dtype=np.int64), seeds, basis, delta, np.zeros((1, 3)))
        solve_local(n, q, np.arange(3)[None, :], np.array([3]), seeds, basis, delta, np.zeros((1, 3)))
    except Exception:  # pragma: no cover - numba installed but unable to compile here
        return False
    return True


_KERNELS = Kernels(_build)


def ready() -> bool:
    """Whether the compiled rows run now (compiling on first use unless the process defers; see ``_numba``)."""
    return ENABLED and bool(_KERNELS.get())


def warm() -> None:
    """Load (or compile) the compiled code now: numba's first use in a process costs about a second."""
    _KERNELS.warm()
