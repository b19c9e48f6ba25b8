"""Moment IBE: ``max Σ_j n_j log p_j`` over the simplex subject to ``|Φᵀ(p − q)| <= δ``.

The Lagrangian gives ``p_j = n_j / (ν + φ_jᵀ y)`` on the observed states: a
dual with one multiplier per independent feature direction plus one for the
simplex.  We solve the primal–dual pair with a batched Mehrotra
predictor–corrector interior-point method; every Newton step reduces, through
the Schur complement of the diagonal Hessian, to one ``(ρ + 1) × (ρ + 1)``
system per pair (``ρ <= M`` the rank of the centred features), solved for
all pairs at once.

Program solved
--------------
Centre the features and factor them, ``Φ − 1 φ̄ᵀ = B Gᵀ`` with ``B`` of shape
``(S, ρ)`` (orthogonal columns, ``Bᵀ1 = 0``) and ``G`` of shape ``(M, ρ)``.
Because ``Σ p = Σ q = 1``, ``Φᵀ(p − q) = G Bᵀ(p − q)`` exactly, so with
``w = n / N`` and the moment deviation ``r = Bᵀ(x − q)``::

    min  −Σ_j w_j log x_j   s.t.  Σ_j x_j = 1,  Bᵀx − r = Bᵀq,  x >= 0,  −δ <= G r <= δ

(rows of ``G`` normalised, ``δ`` scaled alike; constant features drop out).
Dependent or duplicated features are therefore harmless.

Where the program leaves a choice
---------------------------------
- Pairs whose MLE ``n / N`` meets the box return it (the unique optimum).
- The observed coordinates of the optimum are unique.  The unobserved ones
  need mass only when the box cannot be met on the observed support; they may
  then be non-unique, and we return (to within ``1e-12``) the limit of the
  central path, i.e. the analytic centre of the optimal face (barrier weight
  ``τ`` on every coordinate and every box slack, ``τ → 0``).  States off that
  face keep a mass of order ``1e-12``.
- A bound ``δ_k = 0`` is solved as ``δ_k = DELTA_FLOOR`` (in units of the
  feature's spread), so the box is met to within ``1e-12`` of the spread and
  always has an interior.  An observed state an exact zero bound would make
  impossible then keeps a mass of that order (in the limit, its samples are
  ignored — the rule of the reference backend).

Speed: most pairs are first solved on their observed states plus one virtual
column holding the unobserved source mass ``q_U`` (the source row is then a
feasible interior point); the answer is accepted when every unobserved state
has a positive reduced cost ``ν + φ_jᵀ y`` (then no unobserved state carries
mass at the optimum).  The remaining pairs are solved on all states.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ibe_core._ibe.support import Support

DELTA_FLOOR = 1e-12
TOL_PRIMAL = 1e-12
TOL_DUAL = 1e-10
TOL_GAP = 1e-12
MAX_ITER = 200
REDUCED_COST_MARGIN = 1e-7
RANK_TOL = 1e-10
LOOSE_FACTOR = 100.0
_MAX_ROUNDS = 8
_ADD_PER_ROUND = 8
_PATIENCE = 12
_STEP_FRACTION = 0.99


# --------------------------------------------------------------------------- public entry


def solve_moment(n: np.ndarray, q: np.ndarray, features: np.ndarray, delta: np.ndarray) -> np.ndarray:
    """Exact moment-IBE rows.

    Parameters
    ----------
    n : ndarray of shape (P, S)
        Counts per row (each row with at least one count).
    q : ndarray of shape (P, S)
        Source rows.
    features : ndarray of shape (S, M)
        State features Φ, shared by all rows.
    delta : ndarray of shape (P, M)
        Nonnegative bounds on ``|Φᵀ(p − q)|``.

    Returns
    -------
    ndarray of shape (P, S)
        Stochastic rows meeting the box to about ``1e-12`` times the feature spread.

    Raises
    ------
    RuntimeError
        If the interior-point method fails to converge for some row.
    """
    basis = _Basis.of(features, delta)
    mle = n / n.sum(axis=1, keepdims=True)
    if basis.rank == 0:  # every feature constant: the box says nothing
        return mle
    m = q @ basis.B
    p = np.zeros_like(q)
    mle_ok = basis.inside(mle @ basis.B - m)
    p[mle_ok] = mle[mle_ok]

    todo = ~mle_ok
    if todo.any():
        idx = np.flatnonzero(todo)
        rows, ok = _column_generation(n[idx], q[idx], basis, m[idx], idx)
        p[idx[ok]] = rows[ok]
        todo[idx[ok]] = False
    if todo.any():
        idx = np.flatnonzero(todo)
        p[idx] = _solve_full(n[idx], q[idx], basis, m[idx], idx)
    return p


@dataclass(frozen=True)
class _Basis:
    """Reduced moment coordinates: ``Φᵀ(x − q) ∝ G Bᵀ(x − q)`` row by row.

    Attributes
    ----------
    B : ndarray of shape (S, ρ)
        Centred, orthogonal feature directions, scaled to entries of order 1.
    G : ndarray of shape (M', ρ)
        Unit-norm rows: the non-constant features in the ``B`` coordinates.
    delta : ndarray of shape (P, M')
        Bounds in the same units, floored at ``DELTA_FLOOR``.
    """

    B: np.ndarray
    G: np.ndarray
    delta: np.ndarray

    @classmethod
    def of(cls, features: np.ndarray, delta: np.ndarray) -> "_Basis":
        S = features.shape[0]
        centred = features - features.mean(axis=0)
        U, sigma, Vt = np.linalg.svd(centred, full_matrices=False)
        rank = int((sigma > RANK_TOL * max(sigma.max(initial=0.0), 1e-300)).sum()) if sigma.size else 0
        B = np.sqrt(S) * U[:, :rank]
        G = Vt[:rank].T * (sigma[:rank] / np.sqrt(S))  # Φcᵀ(x − q) = G Bᵀ(x − q)
        norms = np.linalg.norm(G, axis=1)
        keep = norms > RANK_TOL * max(norms.max(initial=0.0), 1e-300)
        return cls(B, G[keep] / norms[keep, None], np.maximum(delta[:, keep] / norms[keep], DELTA_FLOOR))

    @property
    def rank(self) -> int:
        return self.B.shape[1] if self.G.shape[0] else 0

    def inside(self, deviation: np.ndarray, rows=slice(None)) -> np.ndarray:
        """Whether ``|G r| <= δ`` for deviations ``r`` of shape (P, ρ)."""
        return (np.abs(deviation @ self.G.T) <= self.delta[rows]).all(axis=1)


# --------------------------------------------------------------------------- the two formulations


def _column_generation(n, q, basis: _Basis, m, rows) -> tuple[np.ndarray, np.ndarray]:
    """Solve on a working set of states, grown until no other state is wanted.

    The working set starts as the observed states; one virtual column holds
    the source mass of all the others (so the source row stays feasible and
    the restricted program has an interior).  After each solve, states
    outside the set with a reduced cost ``ν + b_jᵀy <= REDUCED_COST_MARGIN``
    (the ones the full program would want) join the set, at most
    ``_ADD_PER_ROUND`` per row and round, most negative first.  A row is
    accepted once every state outside its set has a positive reduced cost:
    then no such state carries mass at the optimum (nor on the central path's
    limit), and the answer is that of the full program.

    Returns
    -------
    p : ndarray of shape (P, S)
    ok : ndarray of shape (P,), bool
        Rows accepted (the others go to the full program).
    """
    in_set = n > 0
    p = np.zeros_like(q)
    ok = np.zeros(q.shape[0], dtype=bool)
    pending = np.arange(q.shape[0])
    for _ in range(_MAX_ROUNDS):
        x, reduced, converged = _solve_restricted(n[pending], q[pending], in_set[pending], basis, m[pending],
                                                  rows[pending])
        wanted = ~in_set[pending] & (reduced <= REDUCED_COST_MARGIN)
        done = converged & ~wanted.any(axis=1)
        p[pending[done]] = x[done]
        ok[pending[done]] = True
        grow = converged & ~done
        if not grow.any():
            break
        order = np.argsort(np.where(wanted[grow], reduced[grow], np.inf), axis=1)[:, :_ADD_PER_ROUND]
        chosen = np.take_along_axis(wanted[grow], order, axis=1)
        grown = in_set[pending[grow]]
        np.put_along_axis(grown, order, chosen | np.take_along_axis(grown, order, axis=1), axis=1)
        in_set[pending[grow]] = grown
        pending = pending[grow]
    return p, ok


def _solve_restricted(n, q, in_set, basis: _Basis, m, rows) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The program on the states ``in_set`` plus a virtual column ``q_rest / Σ q_rest``.

    Returns the rows (virtual mass spread over the other states in proportion
    to the source), the reduced cost of every state, and convergence flags.
    """
    sup = Support.of(in_set)
    q_rest_row = np.where(in_set, 0.0, q)
    q_rest = q_rest_row.sum(axis=1)
    has_virtual = q_rest > 0
    virtual = np.zeros((q.shape[0], basis.rank))
    np.divide(q_rest_row @ basis.B, q_rest[:, None], out=virtual, where=has_virtual[:, None])

    cols = np.concatenate([basis.B[sup.idx], virtual[:, None, :]], axis=1)
    mask = np.concatenate([sup.valid, has_virtual[:, None]], axis=1)
    counts = np.concatenate([sup.gather(n), np.zeros((q.shape[0], 1))], axis=1)
    wt = counts / counts.sum(axis=1, keepdims=True)
    source_point = np.concatenate([sup.gather(q), q_rest[:, None]], axis=1)
    x0 = _interior_start(source_point, cols, mask, m, basis, rows)

    sol = _interior_point(_Columns(cols), basis.G, wt, mask, m, basis.delta[rows], x0)
    reduced = sol.lam[:, :1] + sol.lam[:, 1:] @ basis.B.T  # ν + b_jᵀy for every state
    share = np.zeros_like(q_rest)
    np.divide(sol.x[:, -1], q_rest, out=share, where=has_virtual)
    p = sup.scatter(q_rest_row * share[:, None], sol.x[:, :-1])
    return p, reduced, sol.converged


def _interior_start(source_point, cols, mask, m, basis: _Basis, rows) -> np.ndarray:
    """``(1 − ε)·source + ε·uniform`` over the valid columns, strictly inside the box.

    The source has zero moment deviation; ``ε`` keeps the deviation of the mix
    below half of every bound, and positive entries on every column.
    """
    uniform = mask / mask.sum(axis=1, keepdims=True)
    deviation = np.einsum("bk,bki->bi", uniform - source_point, cols) @ basis.G.T
    with np.errstate(divide="ignore"):
        room = np.where(np.abs(deviation) > 0, 0.5 * basis.delta[rows] / np.abs(deviation), np.inf).min(axis=1)
    eps = np.minimum(0.5, room)[:, None]
    return np.where(mask, (1.0 - eps) * source_point + eps * uniform, 0.0)


def _solve_full(n, q, basis: _Basis, m, rows) -> np.ndarray:
    """All states as columns (shared features); the fallback of the working-set method."""
    mask = np.ones(q.shape, dtype=bool)
    x0 = _interior_start(q, np.broadcast_to(basis.B, q.shape + basis.B.shape[1:]), mask, m, basis, rows)
    sol = _interior_point(_Columns(basis.B), basis.G, n / n.sum(axis=1, keepdims=True), mask, m,
                          basis.delta[rows], x0)
    if not sol.converged.all():
        bad = np.flatnonzero(~sol.converged)
        raise RuntimeError(
            f"moment IBE: the interior-point method did not converge for {bad.size} row(s) "
            f"(first: {bad[:5].tolist()}); scaled residual {sol.residual[bad].max():.3g}"
        )
    return sol.x


# --------------------------------------------------------------------------- interior point
#
# KKT of the reduced program, with prices u_j = ν + b_jᵀy (the multiplier of
# x_j >= 0 is u_j − w_j / x_j) and slacks s± = δ ∓ G r:
#
#     x_j u_j = w_j + τ                         (every column; τ → 0)
#     Σ x = 1,   Bᵀx − r = Bᵀq
#     y = Gᵀ(z⁺ − z⁻),   s⁺ z⁺ = τ,   s⁻ z⁻ = τ
#
# Linearising the products (rather than w / x) keeps the system LP-like.
# Eliminating Δx (diagonal) leaves a small augmented system in (Δλ, Δr, Δz)
# per pair, see _newton_matrices.


class _Columns:
    """Column coordinates: shared ``(K, ρ)`` or one set per row ``(B, K, ρ)``."""

    def __init__(self, F: np.ndarray):
        self.F = F
        self.shared = F.ndim == 2
        self.A = np.concatenate([np.ones(F.shape[:-1] + (1,)), F], axis=-1)  # (.., K, ρ + 1)
        if self.shared:
            K, R1 = self.A.shape
            self.outer = (self.A[:, :, None] * self.A[:, None, :]).reshape(K, R1 * R1)

    def take(self, rows: np.ndarray) -> "_Columns":
        return self if self.shared else _Columns(self.F[rows])

    def price(self, lam: np.ndarray) -> np.ndarray:
        """``Ã λ`` per row, shape (B, K)."""
        return lam @ self.A.T if self.shared else np.einsum("bki,bi->bk", self.A, lam)

    def moments(self, x: np.ndarray) -> np.ndarray:
        """``Ãᵀ x`` per row (total mass, then ``Bᵀx``), shape (B, ρ + 1)."""
        return x @ self.A if self.shared else np.einsum("bk,bki->bi", x, self.A)

    def gram(self, h: np.ndarray) -> np.ndarray:
        """``Ãᵀ diag(h) Ã`` per row, shape (B, ρ + 1, ρ + 1)."""
        R1 = self.A.shape[-1]
        if self.shared:
            return (h @ self.outer).reshape(-1, R1, R1)
        return np.einsum("bk,bki,bkj->bij", h, self.A, self.A)


@dataclass
class _Batch:
    """The data of the rows still iterating."""

    cols: _Columns
    G: np.ndarray      # (M', ρ) constraint rows, shared
    wt: np.ndarray     # (B, K) objective weights
    mask: np.ndarray   # (B, K) valid columns
    m: np.ndarray      # (B, ρ) source moments Bᵀq
    delta: np.ndarray  # (B, M') half-widths of the box

    def take(self, rows) -> "_Batch":
        return _Batch(self.cols.take(rows), self.G, self.wt[rows], self.mask[rows], self.m[rows], self.delta[rows])


_STATE_FIELDS = ("x", "lam", "r", "sp", "sm", "zp", "zm")


@dataclass
class _State:
    """Primal–dual iterate (or step) for a batch of rows.

    The slacks are carried as variables (updated by their own increments)
    rather than recomputed as ``δ ∓ G r``: near an active bound that
    difference would lose every digit.  Columns off the mask hold ``x = 1``.
    """

    x: np.ndarray    # (B, K) primal, > 0 on the mask
    lam: np.ndarray  # (B, ρ + 1) multipliers (ν, y); prices u = Ã λ > 0 on the mask
    r: np.ndarray    # (B, ρ) moment deviation Bᵀx − Bᵀq
    sp: np.ndarray   # (B, M') slack δ − G r
    sm: np.ndarray   # (B, M') slack δ + G r
    zp: np.ndarray   # (B, M') dual of δ − G r >= 0
    zm: np.ndarray   # (B, M') dual of δ + G r >= 0

    def take(self, rows) -> "_State":
        return _State(*(getattr(self, f)[rows] for f in _STATE_FIELDS))

    def where(self, rows: np.ndarray, other: "_State") -> "_State":
        """This step on ``rows``, ``other`` elsewhere."""
        def pick(a, b):
            return np.where(rows.reshape((-1,) + (1,) * (a.ndim - 1)), a, b)
        return _State(*(pick(getattr(self, f), getattr(other, f)) for f in _STATE_FIELDS))

    def moved(self, d: "_State", alpha: np.ndarray, mask: np.ndarray) -> "_State":
        a = alpha[:, None]
        return _State(
            x=np.where(mask, self.x + a * d.x, 1.0),
            lam=self.lam + a * d.lam,
            r=self.r + a * d.r,
            sp=self.sp + a * d.sp,
            sm=self.sm + a * d.sm,
            zp=self.zp + a * d.zp,
            zm=self.zm + a * d.zm,
        )


@dataclass
class _Solution:
    x: np.ndarray          # (B, K)
    lam: np.ndarray        # (B, ρ + 1)
    converged: np.ndarray  # (B,) bool
    residual: np.ndarray   # (B,) largest residual relative to its tolerance


def _interior_point(cols: _Columns, G, wt, mask, m, delta, x0) -> _Solution:
    """Batched Mehrotra predictor–corrector from the strictly feasible point ``x0``.

    Rows that meet the stopping rule leave the batch, so the remaining work
    shrinks as rows converge.  On degenerate rows the last digits can stall
    (the Newton systems become singular to working precision); a row that has
    not improved for ``_PATIENCE`` iterations leaves with its best iterate,
    accepted if every residual is within ``LOOSE_FACTOR`` of its tolerance.
    """
    n_rows, K = wt.shape
    out = _Solution(np.zeros((n_rows, K)), np.zeros((n_rows, m.shape[1] + 1)), np.zeros(n_rows, bool),
                    np.full(n_rows, np.inf))
    bt = _Batch(cols, G, wt, mask, m, delta)
    st = _initial_state(bt, x0)
    active = np.arange(n_rows)
    stale = np.zeros(n_rows, dtype=int)
    for _ in range(MAX_ITER):
        res = _residuals(bt, st)
        better = res.size < out.residual[active]
        if better.any():
            _store(out, active[better], st.take(better), res.size[better])
        stale = np.where(better, 0, stale + 1)
        leave = res.converged | (stale > _PATIENCE)
        if leave.any():
            keep = ~leave
            if not keep.any():
                break
            active, st, res, bt, stale = active[keep], st.take(keep), res.take(keep), bt.take(keep), stale[keep]
        st = _newton_step(bt, st, res)
    out.converged[:] = out.residual <= LOOSE_FACTOR
    return out


def _store(out: _Solution, rows, st: _State, size) -> None:
    out.x[rows] = st.x
    out.lam[rows] = st.lam
    out.residual[rows] = size


def _initial_state(bt: _Batch, x0) -> _State:
    x = np.where(bt.mask, x0, 1.0)
    r = bt.cols.moments(np.where(bt.mask, x0, 0.0))[:, 1:] - bt.m
    Gr = r @ bt.G.T
    lam = np.zeros((x.shape[0], r.shape[1] + 1))
    lam[:, 0] = 1.0
    ones = np.ones_like(Gr)
    return _State(x=x, lam=lam, r=r, sp=bt.delta - Gr, sm=bt.delta + Gr, zp=ones, zm=ones.copy())


@dataclass
class _Residuals:
    u: np.ndarray    # (B, K) prices Ã λ
    rc: np.ndarray   # (B, K) x u − w
    req: np.ndarray  # (B, ρ + 1) (Σ x − 1, Bᵀx − r − m)
    rr: np.ndarray   # (B, ρ) −y + Gᵀ(z⁺ − z⁻)
    mu: np.ndarray   # (B,) mean complementarity
    converged: np.ndarray
    size: np.ndarray

    def take(self, rows) -> "_Residuals":
        return _Residuals(*(getattr(self, f)[rows] for f in ("u", "rc", "req", "rr", "mu", "converged", "size")))


def _residuals(bt: _Batch, st: _State) -> _Residuals:
    u = bt.cols.price(st.lam)
    rc = np.where(bt.mask, st.x * u - bt.wt, 0.0)
    mom = bt.cols.moments(np.where(bt.mask, st.x, 0.0))
    req = mom - np.concatenate([np.ones((mom.shape[0], 1)), st.r + bt.m], axis=1)
    rr = -st.lam[:, 1:] + (st.zp - st.zm) @ bt.G
    slack_gap = (st.sp * st.zp + st.sm * st.zm).sum(axis=1)
    mu = (rc.sum(axis=1) + slack_gap) / (bt.mask.sum(axis=1) + 2 * bt.G.shape[0])
    primal = np.abs(req).max(axis=1)
    comp = np.maximum(np.abs(rc).max(axis=1), np.maximum(st.sp * st.zp, st.sm * st.zm).max(axis=1))
    dual = np.abs(rr).max(axis=1)
    converged = (primal <= TOL_PRIMAL) & (dual <= TOL_DUAL) & (comp <= TOL_GAP)
    size = np.maximum(np.maximum(primal / TOL_PRIMAL, dual / TOL_DUAL), comp / TOL_GAP)
    return _Residuals(u, rc, req, rr, mu, converged, size)


@dataclass
class _Newton:
    """The factor-free linear algebra shared by the predictor and corrector of one iteration."""

    hx: np.ndarray     # (B, K) x / u
    scale: np.ndarray  # (B, M') sqrt(z⁺/s⁺ + z⁻/s⁻)
    KKT: np.ndarray    # (B, 2ρ + 1 + M', 2ρ + 1 + M') augmented system


def _newton_matrices(bt: _Batch, st: _State, res: _Residuals) -> _Newton:
    """Augmented system in ``(Δλ, Δr, Δv')`` with ``Δv = z⁺ − z⁻`` steps scaled by ``sqrt(D)``::

        [ Ãᵀ diag(x/u) Ã    E        0      ] [Δλ ]   [Ãᵀ g_x + r_eq]
        [ Eᵀ                0   −(√D G)ᵀ    ] [Δr ] = [r_r          ]
        [ 0            −√D G        I       ] [Δv'] = [c / √D       ]

    ``E = [0; I]`` picks ``y`` out of ``λ``.  Keeping ``Δr`` and the scaled
    duals in the system (instead of inverting ``Gᵀ D G``, whose entries span
    twenty orders of magnitude near the end) keeps the solve accurate.
    """
    hx = np.where(bt.mask, st.x / res.u, 0.0)
    scale = np.sqrt(st.zp / st.sp + st.zm / st.sm)
    n_rows, rho, n_cons = hx.shape[0], bt.G.shape[1], bt.G.shape[0]
    size = 2 * rho + 1 + n_cons
    KKT = np.zeros((n_rows, size, size))
    KKT[:, :rho + 1, :rho + 1] = bt.cols.gram(hx)
    eye_r = np.arange(rho)
    KKT[:, 1 + eye_r, rho + 1 + eye_r] = 1.0
    KKT[:, rho + 1 + eye_r, 1 + eye_r] = 1.0
    sG = scale[:, :, None] * bt.G[None]
    KKT[:, 2 * rho + 1:, rho + 1:2 * rho + 1] = -sG
    KKT[:, rho + 1:2 * rho + 1, 2 * rho + 1:] = -np.swapaxes(sG, 1, 2)
    eye_c = np.arange(n_cons)
    KKT[:, 2 * rho + 1 + eye_c, 2 * rho + 1 + eye_c] = 1.0
    return _Newton(hx, scale, KKT)


def _newton_step(bt: _Batch, st: _State, res: _Residuals) -> _State:
    """One predictor–corrector iteration with a common primal–dual step length."""
    nw = _newton_matrices(bt, st, res)
    zero_x, zero_s = np.zeros_like(st.x), np.zeros_like(st.sp)
    aff = _direction(bt, st, res, nw, zero_x, zero_s, zero_s)
    alpha_aff = _step_length(bt, st, res, aff)
    sigma = np.clip(_gap_after(bt, st, res, aff, alpha_aff) / np.maximum(res.mu, 1e-300), 0.0, 1.0) ** 3
    # the floor keeps the last steps well conditioned once the gap is below tolerance
    target = np.maximum(sigma * np.maximum(res.mu, 0.0), 0.1 * TOL_GAP)[:, None]
    du_aff = bt.cols.price(aff.lam)
    corrected = _direction(bt, st, res, nw, np.where(bt.mask, target - aff.x * du_aff, 0.0),
                           target - aff.sp * aff.zp, target - aff.sm * aff.zm)
    centred = _direction(bt, st, res, nw, np.where(bt.mask, target, 0.0),
                         np.broadcast_to(target, st.sp.shape), np.broadcast_to(target, st.sp.shape))
    alpha_corr = _step_length(bt, st, res, corrected)
    alpha_cent = _step_length(bt, st, res, centred)
    # Mehrotra's second-order term can point the wrong way far from the central
    # path; the plain centred Newton step is taken there instead
    use_corr = alpha_corr >= 0.5 * alpha_cent
    d = corrected.where(use_corr, centred)
    alpha_max = np.where(use_corr, alpha_corr, alpha_cent)
    # step to a fraction of the boundary that tends to 1 as the gap closes
    fraction = np.maximum(_STEP_FRACTION, 1.0 - np.abs(res.mu))
    return st.moved(d, np.minimum(1.0, fraction * alpha_max), bt.mask)


def _direction(bt: _Batch, st: _State, res: _Residuals, nw: _Newton, tx, tp, tm) -> _State:
    """Newton step for targets ``x u − w = tx``, ``s⁺z⁺ = tp``, ``s⁻z⁻ = tm``."""
    G, rho = bt.G, bt.G.shape[1]
    gx = np.where(bt.mask, (tx - res.rc) / res.u, 0.0)  # Δx = gx − hx ⊙ ÃΔλ
    c = (tp / st.sp - st.zp) - (tm / st.sm - st.zm)    # Δv = c + D G Δr
    rhs = np.concatenate([bt.cols.moments(gx) + res.req, res.rr, c / nw.scale], axis=1)
    sol = np.linalg.solve(nw.KKT, rhs[:, :, None])[:, :, 0]
    dlam, dr = sol[:, :rho + 1], sol[:, rho + 1:2 * rho + 1]
    dx = np.where(bt.mask, gx - nw.hx * bt.cols.price(dlam), 0.0)
    Gdr = dr @ G.T
    dzp = (tp - st.sp * st.zp + st.zp * Gdr) / st.sp
    dzm = (tm - st.sm * st.zm - st.zm * Gdr) / st.sm
    return _State(x=dx, lam=dlam, r=dr, sp=-Gdr, sm=Gdr, zp=dzp, zm=dzm)


def _max_step(v: np.ndarray, dv: np.ndarray, where=True) -> np.ndarray:
    """Largest ``α`` with ``v + α dv >= 0`` on ``where``, per row (inf if unbounded)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(where & (dv < 0), -v / dv, np.inf)
    return ratio.min(axis=1, initial=np.inf)


def _step_length(bt: _Batch, st: _State, res: _Residuals, d: _State) -> np.ndarray:
    alpha = np.minimum.reduce([
        _max_step(st.x, d.x, bt.mask),
        _max_step(res.u, bt.cols.price(d.lam), bt.mask),
        _max_step(st.sp, d.sp),
        _max_step(st.sm, d.sm),
        _max_step(st.zp, d.zp),
        _max_step(st.zm, d.zm),
    ])
    return np.minimum(1.0, alpha)


def _gap_after(bt: _Batch, st: _State, res: _Residuals, d: _State, alpha) -> np.ndarray:
    a = alpha[:, None]
    u = res.u + a * bt.cols.price(d.lam)
    gx = np.where(bt.mask, (st.x + a * d.x) * u - bt.wt, 0.0).sum(axis=1)
    gs = ((st.sp + a * d.sp) * (st.zp + a * d.zp) + (st.sm + a * d.sm) * (st.zm + a * d.zm)).sum(axis=1)
    return (gx + gs) / (bt.mask.sum(axis=1) + 2 * bt.G.shape[0])
