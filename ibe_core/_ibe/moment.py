"""Moment IBE: ``max Σ_j n_j log p_j`` over the simplex subject to ``|Φᵀ(p − q)| <= δ``.

The Lagrangian gives ``p_j = n_j / (ν + φ_jᵀ y)`` on the observed states: a
dual with one multiplier per independent feature direction plus one for the
simplex.  We solve the primal–dual pair with a batched Mehrotra
predictor–corrector interior-point method; every Newton step reduces, through
the Schur complement of the diagonal Hessian, to one ``(ρ + 1) × (ρ + 1)``
system per pair (``ρ <= M`` the rank of the centred features), solved for
all pairs at once.

Symbols
-------
- ``S`` states, ``M`` features (``M'`` of them not constant), ``ρ`` rank of the
  centred features; ``rows`` the pairs ``(s, a)`` being solved (arrays
  ``(rows, S)``), ``batch`` the rows still iterating inside the interior
  point (arrays there are pair-major, ``(entries, batch)``).
- ``n`` counts, ``w = n / N`` their weights, ``q`` source rows, ``x`` (or ``p``)
  the estimate, ``δ`` (``delta``) the bounds.
- ``Ψ`` (``basis``, shape ``(S, ρ)``) orthogonal feature directions, ``ψ_j``
  its row for state ``j``; ``G`` maps coordinates ``Ψᵀx`` to bounded
  features; ``m = Ψᵀq`` the source moments; ``r`` the deviation of the free
  coordinates; ``K`` the columns per row (a working set plus one virtual
  column, or all ``S`` states); ``Ã = [1, Ψ]`` the columns' coordinates.
- ``ν``, ``y`` (together ``λ``) the multipliers, ``u_j = ν + ψ_jᵀy`` the prices,
  ``s±`` the box slacks and ``z±`` their duals, ``τ`` the barrier weight.

Program solved
--------------
Centre the features and factor them, ``Φ − 1 φ̄ᵀ = Ψ Gᵀ`` with ``Ψ`` (``basis``) of shape
``(S, ρ)`` (``Ψᵀ1 = 0``) and ``G`` of shape ``(M, ρ)``.  Because
``Σ p = Σ q = 1``, ``Φᵀ(p − q) = G Ψᵀ(p − q)`` exactly, so with ``w = n / N``
and the moment deviation ``r = Ψᵀ(x − q)``::

    min  −Σ_j w_j log x_j   s.t.  Σ_j x_j = 1,  Ψᵀx − r = Ψᵀq,  x >= 0,  −δ <= G r <= δ

(rows of ``G`` normalised, ``δ`` scaled alike; constant features drop out,
dependent or duplicated features are harmless).  A bound ``δ_k = 0`` is an
equality: the coordinates it pins are fixed (``r = 0`` there) and carry no
slack, so the central path stays well scaled.  (A bound just above 0 stays
a box, however thin: treating it as an equality would refuse samples the
side information allows.  Only a bound below a moment's rounding, about
``1e-15`` of the feature's largest magnitude, is taken as 0: see
:func:`_standardised`.)  Rows are solved in groups that share the same
set of equalities.

Where the program leaves a choice
---------------------------------
- Pairs whose MLE ``n / N`` meets the box return it (the unique optimum).
- The observed coordinates of the optimum are unique.  The unobserved ones
  need mass only when the box cannot be met on the observed support; they may
  then be non-unique, and we return the end of the central path (barrier
  weight ``τ`` on every coordinate and every box slack; we stop at
  ``τ ≈ 1e-13`` with all products centred to 25 %).  This is a tie-break,
  not a centre in any simple sense: the barrier that defines the path counts
  the box slacks too, so its limit is the analytic centre of the optimal face
  *in that barrier*, which sits wherever the slacks pull it — not the even
  split of the unobserved mass, and not the centre of the face in the
  coordinates alone (with one-hot features, say, each unobserved state's own
  box draws its mass toward its interval's middle, and the answer can lie far
  from the face's geometric centre).  And because the last steps resolve
  prices of order ``τ`` only to their own rounding, it is reached only
  approximately: states off the face keep a mass of order ``1e-12``; states
  interchangeable on the face (equal features and bounds) get equal masses to
  about ``1e-3`` relative; the compiled and the numpy paths, which stop at
  different points near that limit, agree there to about ``1e-6`` on
  Pendulum and within ``1e-2`` on the random test instances.
- With equalities and a source with zeros, some states may be forced to 0
  on the whole feasible set (found by one LP per affected pair); they
  get 0, and observed ones among them have their samples left out of the
  likelihood (they contradict the side information).

Accuracy: every answer is finally made exactly feasible (the linear
equations restored by a minimal ``diag(x²)``-weighted correction, see
:func:`_repair`).  Degenerate rows (huge multipliers, e.g. an observed state
the box pins to a tiny probability) may stall in the last digits; they are
accepted within looser tolerances (``LOOSE_*``).  Rows where the prices span
more orders of magnitude than the multipliers can resolve (a zero bound that
squeezes an observed state to ``1e-9 .. 1e-18``) do not converge at all;
they, and every row whose answer gives an observed state less than
``TINY_OBSERVED`` (its likelihood term needs relative accuracy the absolute
tolerances above do not give), are solved again by the primal barrier of
:mod:`.barrier`, which never forms the multipliers (same central path, steps
in relative coordinates, equations written in the features themselves).

Magnitudes: none is limited.  Counts enter only through ``n / max n`` (the
maximiser is scale-free), so counts up to the largest float are fine; each
feature and its bound are divided by the feature's largest magnitude (the
box is unchanged; a bound then above 2 cannot bind and is clipped), so any
finite features, from ``1e-300`` to ``1e300``, are solved in units of order 1.

Speed: most pairs are first solved on a working set of states (the observed
ones, and the extreme states of every feature the MLE overshoots) plus one
virtual column holding the source mass of all the others (the source row is
then a feasible interior point); the answer is accepted when every state
outside the set has a positive reduced cost ``ν + ψ_jᵀ y`` (then none carries
mass at the optimum).  Otherwise the most wanted states join and the set is
solved again; the few pairs left after that are solved on all states.
Pairs whose box acts on the coordinates themselves (as many independent
bounded features as directions, the common case; a zero bound then pins its
coordinate) run this working-set method row by row in compiled code
(:mod:`.moment_jit`, the same method and stopping test); the rows it does
not certify, and every other pair, take the batched numpy path below, which
is the compiled code's reference twin.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from ibe_core._ibe import moment_jit
from ibe_core._ibe.barrier import central_point
from ibe_core._ibe.support import Support

TOL_PRIMAL = 1e-12
TOL_DUAL = 1e-10
TOL_GAP = 1e-12
MAX_ITER = 200
REDUCED_COST_MARGIN = 1e-7
TINY_OBSERVED = 1e-7  # an observed state below this is re-solved in relative coordinates
RANK_TOL = 1e-10
LOOSE_PRIMAL = 1e-6   # a stalled row is accepted within these (the repair then fixes feasibility)
LOOSE_DUAL = 1e-7
LOOSE_GAP = 1e-9
_MAX_ROUNDS = 8
_ADD_PER_ROUND = 32
_MAX_SEED = 64
_MAX_UNION = 32
_PATIENCE = 12
_CAREFUL_AFTER = 3
_CENTRALITY = 0.25
_COMPACT_AT = 0.3
_STEP_FRACTION = 0.99
_HX_CAP = 1e13
_NEVER_BINDS = 4.0  # a standardised bound this large is never reached (moments move by at most 2)
_ROUNDING_WIDTH = 1e-15  # a standardised bound below this is a moment's rounding: an equality
_REPAIR_TOL = 1e-10  # equations met after the repair (scaled units; the contract is 1e-9)


# --------------------------------------------------------------------------- public entry


def solve_moment(n: np.ndarray, q: np.ndarray, features: np.ndarray, delta: np.ndarray) -> np.ndarray:
    """Exact moment-IBE rows.

    Parameters
    ----------
    n : ndarray of shape (rows, S)
        Counts per row (each row with at least one count).
    q : ndarray of shape (rows, S)
        Source rows.
    features : ndarray of shape (S, M)
        State features Φ, shared by all rows.
    delta : ndarray of shape (rows, M)
        Nonnegative bounds on ``|Φᵀ(p − q)|``.

    Returns
    -------
    ndarray of shape (rows, S)
        Stochastic rows meeting the box to about ``1e-12`` times the feature spread.

    Raises
    ------
    RuntimeError
        If neither the primal–dual method nor the barrier converges for some row
        (not seen in a soak of ``10^4`` random instances; it would be a bug).
    """
    n = _unit_counts(n)
    features, delta = _standardised(features, delta)
    frame, open_coords, far = _setup(features)
    N = n.sum(axis=1, keepdims=True)
    mle = np.divide(n, N, out=np.zeros_like(n), where=N > 0)
    if frame.rank == 0:  # every feature constant: the box says nothing (no usable count: the simplex's centre)
        return np.where(N > 0, mle, 1.0 / n.shape[1])
    scaled = delta[:, frame.keep] / frame.norms
    closed = scaled <= 0.0
    excess = ((mle - q) @ frame.basis) @ frame.G.T
    mle_ok = (N[:, 0] > 0) & (np.abs(excess) <= scaled).all(axis=1)
    p = np.where(mle_ok[:, None], mle, 0.0)
    todo = np.flatnonzero(~mle_ok)
    if todo.size == 0:
        return p
    seeds = _extreme_candidates(far, excess[todo], np.where(closed[todo], 0.0, scaled[todo]))
    if moment_jit.ready():  # most rows, compiled; the others (and any it leaves) below
        done = _solve_compiled(open_coords, n, q, todo, seeds, scaled, p)
        todo, seeds = todo[~done], seeds[~done]
        if todo.size:  # equalities that force states to 0: the rows on the states they leave
            done = _solve_on_supports(n, q, todo, features, delta, frame, closed, p)
            todo, seeds = todo[~done], seeds[~done]
        if todo.size == 0:
            return p
    n, q, delta, scaled, closed = n[todo], q[todo], delta[todo], scaled[todo], closed[todo]
    # a feasible point positive everywhere, for the full program's start: the uniform row mixed
    # with the source meets open bounds; with equalities, the source (or the support LP's point)
    anchor = np.where(closed.any(axis=1)[:, None], q, 1.0 / q.shape[1])

    solved = np.zeros(todo.size, dtype=bool)
    for b in np.flatnonzero(closed.any(axis=1) & (q <= 0).any(axis=1)):
        allowed, anchor[b] = _reachable_states(frame, closed[b], q[b])
        if not allowed.all():  # states forced to 0: solve on the others (their own frame)
            p[todo[b], allowed] = solve_moment(n[b:b + 1, allowed], q[b:b + 1, allowed], features[allowed],
                                               delta[b:b + 1])[0]
            solved[b] = True
    rest = np.flatnonzero(~solved)
    patterns, group = np.unique(closed[rest], axis=0, return_inverse=True)
    for g, pattern in enumerate(patterns):
        rows = rest[group.ravel() == g]
        coords = _Coords.of(frame, pattern)
        grp = _Group(n[rows], q[rows], coords, coords.bounds(scaled[rows]), q[rows] @ coords.basis, anchor[rows],
                     _Plain(frame.phi, pattern, delta[rows][:, frame.keep]))
        p[todo[rows]] = _solve_group(grp, seeds[rows])
    return p


def solve_moment_local(n: np.ndarray, q: np.ndarray, idx: np.ndarray, width: np.ndarray, features: np.ndarray,
                       delta: np.ndarray) -> np.ndarray:
    """Moment-IBE rows, each over its own candidate states (a sparse row's support).

    The program of :func:`solve_moment` with the states of row ``b`` limited
    to ``idx[b, :width[b]]``: mass may go only there.  Every candidate starts
    in the working set (sparse rows are short), so the compiled loop needs a
    single round; rows it leaves (rows it cannot certify, features it cannot
    take) are solved one by one by :func:`solve_moment` on their candidates.

    Parameters
    ----------
    n, q : ndarrays of shape (rows, C)
        Counts (each row with at least one) and source masses per candidate; 0 on padding.
    idx : ndarray of shape (rows, C), int
        State of each candidate.
    width : ndarray of shape (rows,), int
        Candidates per row.
    features : ndarray of shape (S, M)
    delta : ndarray of shape (rows, M)

    Returns
    -------
    ndarray of shape (rows, C)
        Stochastic rows (0 on padding).
    """
    out, done = _solve_local_compiled(n, q, idx, width, features, delta)
    for b in np.flatnonzero(~done):
        k = int(width[b])
        out[b, :k] = solve_moment(n[b:b + 1, :k], q[b:b + 1, :k], features[idx[b, :k]], delta[b:b + 1])[0]
    return out


def _solve_local_compiled(n, q, idx, width, features, delta) -> tuple[np.ndarray, np.ndarray]:
    """The rows of :func:`solve_moment_local` the compiled loop solves: the rows (0 elsewhere) and which."""
    out = np.zeros(q.shape)
    done = np.zeros(q.shape[0], dtype=bool)
    std, scaled_delta = _standardised(features, delta)
    frame, coords, _ = _setup(std)
    if moment_jit.ready() and frame.rank and coords.G is None:
        scaled = scaled_delta[:, frame.keep] / frame.norms
        part = np.zeros(q.shape)
        done = moment_jit.solve_local(_unit_counts(n), q, idx, width, np.arange(q.shape[1])[None, :] < width[:, None],
                                      coords.basis, coords.bounds(scaled), part)
        out[done] = part[done]
    return out, done


def _setup(features: np.ndarray, _last: list = []) -> tuple[_Frame, _Coords, np.ndarray]:  # noqa: B006
    """The frame, the coordinates without equalities and the far sides of standardised ``features``.

    They depend on the features only, and estimation solves its rows in blocks
    with the same features: the last answer is kept (one entry, compared by
    value, replaced whole so that threads never see a key with another's value).
    """
    key = (features.shape, features.tobytes())
    last = _last[0] if _last else None  # (read once: another thread may replace it meanwhile)
    if last is not None and last[0] == key:
        return last[1]
    frame = _Frame.of(features)
    coords = _Coords.of(frame, np.zeros(frame.G.shape[0], dtype=bool)) if frame.rank else None
    value = (frame, coords, _far_sides(frame) if frame.rank else None)
    _last[:] = [(key, value)]
    return value


def _solve_compiled(coords: _Coords, n, q, todo, seeds, scaled, out) -> np.ndarray:
    """Rows ``todo`` by :func:`.moment_jit.solve_open`, written into ``out``.

    Applies when the bounds box the coordinates themselves (as many
    independent bounded features as directions); a zero bound pins its
    coordinate.  Returns which of ``todo`` are done.
    """
    if coords.G is None:
        return moment_jit.solve_open(n, q, todo, seeds, coords.basis, coords.bounds(scaled[todo]), out)
    return np.zeros(todo.size, dtype=bool)


def _solve_on_supports(n, q, todo, features, delta, frame: _Frame, closed, out) -> np.ndarray:
    """Rows ``todo`` with equalities over a source with zeros, solved on the states they leave; which are done.

    Equalities may force states to 0; the program then has no interior, and
    the compiled loop can neither start it nor fall back to the full program:
    with those states removed it can.  :func:`_face_states` finds the common
    kind without an LP; for the other rows the support LP decides
    (:func:`_reachable_states`).  The rows are then solved together over their
    states by :func:`solve_moment_local` (samples on forced states are left
    out, as on the numpy path).  A row with no sample left is left to the
    numpy path.
    """
    done = np.zeros(todo.size, dtype=bool)
    degenerate = closed[todo].any(axis=1) & (q[todo] <= 0).any(axis=1)
    on_face = _face_states(frame.phi, closed[todo], q[todo])
    for b in np.flatnonzero(on_face.all(axis=1) & degenerate):
        on_face[b] = _reachable_states(frame, closed[todo[b]], q[todo[b]])[0]
    sampled = ((n[todo] > 0) & on_face).any(axis=1)
    shrunk = np.flatnonzero(~on_face.all(axis=1) & sampled)
    if shrunk.size:
        done[shrunk] = _solve_on_states(n, q, todo[shrunk], on_face[shrunk], features, delta, out, fallback=True)
    whole = np.flatnonzero(on_face.all(axis=1) & degenerate & sampled)
    if whole.size:  # nothing forced: the full program has an interior (the fallback would solve this row again)
        done[whole] = _solve_on_states(n, q, todo[whole], on_face[whole], features, delta, out, fallback=False)
    return done


def _solve_on_states(n, q, rows, allowed, features, delta, out, fallback: bool) -> np.ndarray:
    """Rows ``rows`` on their ``allowed`` states (rows, S) bool, written into ``out``; which are done.

    By :func:`solve_moment_local` (every row done) with ``fallback``, by its
    compiled loop alone without.
    """
    width = allowed.sum(axis=1)
    order = np.argsort(~allowed, axis=1, kind="stable")[:, :width.max()]  # each row's allowed states first
    valid = np.arange(order.shape[1])[None, :] < width[:, None]
    idx = np.where(valid, order, 0)
    local = np.take_along_axis
    args = (np.where(valid, local(n[rows], idx, axis=1), 0.0), np.where(valid, local(q[rows], idx, axis=1), 0.0),
            idx, width, features, delta[rows])
    if fallback:
        x, done = solve_moment_local(*args), np.ones(rows.size, dtype=bool)
    else:
        x, done = _solve_local_compiled(*args)
    rows_out = np.zeros((rows.size, q.shape[1]))
    rows_out[np.nonzero(valid)[0], idx[valid]] = x[valid]
    out[rows[done]] = rows_out[done]
    return done


def _face_states(phi: np.ndarray, closed: np.ndarray, q: np.ndarray) -> np.ndarray:
    """States not forced to 0 by a face of the simplex, shape (rows, S) bool.

    If the source puts all its mass where a pinned feature ``φ_k`` takes its
    least value among the states still allowed, then ``φ_kᵀx = φ_kᵀq`` holds
    only for points with all their mass there (every other state has a larger
    ``φ_k``): the others are forced to 0; likewise for the largest value.  A
    pinned indicator of one state (an absorbing cell's flag) fixes that
    state's mass at the source's, so the faces are taken among the other
    states (and when the fixed states hold all the source's mass, every
    other state is 0).  Feature values are compared exactly (they are data: cell
    centres, indicators), so the rule is exact.  Repeated until nothing
    changes, since one face can make another feature's extreme value a face.
    It finds the forced zeros of single features; other combinations need
    the support LP.

    Parameters
    ----------
    phi : ndarray of shape (S, M')
    closed : ndarray of shape (rows, M'), bool
        The zero bounds.
    q : ndarray of shape (rows, S)
    """
    support = q > 0
    fixed = np.zeros(q.shape, dtype=bool)  # states whose mass an indicator equality fixes
    for k, state in _indicators(phi):
        fixed[closed[:, k], state] = True
    allowed = ~fixed | support
    allowed &= fixed | (support & ~fixed).any(axis=1, keepdims=True)  # (the fixed states hold all the mass)
    changed = True
    while changed:
        changed = False
        for k in np.flatnonzero(closed.any(axis=0)):
            f = phi[:, k]
            free = allowed & ~fixed
            for extreme in (np.min, np.max):
                end = extreme(np.where(free, f, -extreme(-f)), axis=1, keepdims=True)  # per row
                on = f[None, :] == end
                face = closed[:, k] & ~(support & ~fixed & ~on).any(axis=1)
                shrink = face[:, None] & free & ~on
                if shrink.any():
                    allowed &= ~shrink
                    free &= ~shrink
                    changed = True
    return allowed


def _indicators(phi: np.ndarray) -> list[tuple[int, int]]:
    """``(feature, state)`` for each feature that sets one state apart (one value there, another everywhere else)."""
    out = []
    for k in range(phi.shape[1]):
        values, counts = np.unique(phi[:, k], return_counts=True)
        if values.size == 2 and counts.min() == 1:
            out.append((k, int(np.flatnonzero(phi[:, k] == values[np.argmin(counts)])[0])))
    return out


def _unit_counts(n: np.ndarray) -> np.ndarray:
    """Each row divided by its largest count, shape (rows, S).

    The maximiser depends on the counts only through their ratios; this keeps
    every sum finite for counts up to the largest float.
    """
    top = n.max(axis=1, keepdims=True, initial=0.0)
    return np.divide(n, top, out=np.zeros_like(n), where=top > 0)


def _standardised(features: np.ndarray, delta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Features divided by their largest magnitude and bounds alike: shapes (S, M) and (rows, M).

    The box ``|φ_kᵀ(p − q)| <= δ_k`` is unchanged by dividing both sides by
    ``c_k = max_j |φ_jk|``; afterwards ``|φ_kᵀ(p − q)| <= ‖p − q‖₁ <= 2``, so a
    bound above 2 never binds and is clipped to 4 (finite even when ``δ_k / c_k``
    overflows).  Any finite features and bounds are thus handled in units of order 1.
    A bound below ``_ROUNDING_WIDTH`` is narrower than the rounding of a moment
    ``φ_kᵀp`` of entries at most 1 (a few ulps): no computation could tell such
    a box from its centre, and it is taken as the equality ``δ_k = 0`` (an oracle
    computed in floats gives such widths where the two kernels' moments agree).
    """
    scale = np.abs(features).max(axis=0)
    scale = np.where(scale > 0, scale, 1.0)
    with np.errstate(over="ignore"):
        delta = np.minimum(delta / scale, _NEVER_BINDS)
    return features / scale, np.where(delta < _ROUNDING_WIDTH, 0.0, delta)


@dataclass(frozen=True)
class _Frame:
    """Centred feature directions: ``Φᵀ(x − q) = diag(norms) G Ψᵀ(x − q)`` on the kept features.

    Attributes
    ----------
    basis : ndarray of shape (S, ρ)
        Orthogonal directions with ``Ψᵀ1 = 0``, scaled to entries of order 1.
    G : ndarray of shape (M', ρ)
        Unit-norm rows, one per non-constant feature.
    keep : ndarray of shape (M,), bool
        The non-constant features.
    norms : ndarray of shape (M',)
        Scale of each kept feature (divide ``δ`` by it).
    phi : ndarray of shape (S, M')
        The kept features themselves (not centred: exact where they are indicators).
    """

    basis: np.ndarray
    G: np.ndarray
    keep: np.ndarray
    norms: np.ndarray
    phi: np.ndarray

    @classmethod
    def of(cls, features: np.ndarray) -> _Frame:
        S = features.shape[0]
        U, sigma, Vt = np.linalg.svd(features - features.mean(axis=0), full_matrices=False)
        rank = int((sigma > RANK_TOL * max(sigma.max(initial=0.0), 1e-300)).sum())
        G = Vt[:rank].T * (sigma[:rank] / np.sqrt(S))
        norms = np.linalg.norm(G, axis=1)
        keep = norms > RANK_TOL * max(norms.max(initial=0.0), 1e-300)
        return cls(np.sqrt(S) * U[:, :rank], G[keep] / norms[keep, None], keep, norms[keep], features[:, keep])

    @property
    def rank(self) -> int:
        return self.basis.shape[1] if self.G.shape[0] else 0


@dataclass(frozen=True)
class _Coords:
    """Coordinates of one group of rows (same equalities).

    The columns of ``basis`` are the fixed coordinates (pinned by equalities, the
    first ``n_fixed``) and then the free ones ``r``, boxed by ``|G r| <= δ``.
    ``G is None`` means the box is on the free coordinates themselves.
    """

    basis: np.ndarray
    n_fixed: int
    G: np.ndarray | None
    box_rows: np.ndarray  # (n_box,) indices into the frame's features
    scale: np.ndarray     # (n_box,) divide those bounds by this

    @classmethod
    def of(cls, frame: _Frame, closed: np.ndarray) -> _Coords:
        basis, G = frame.basis, frame.G
        n_fixed = 0
        if closed.any():  # rotate so the equalities pin the first coordinates
            _, sigma, Vt = np.linalg.svd(G[closed])
            n_fixed = int((sigma > RANK_TOL * sigma.max()).sum())
            basis, G = basis @ Vt.T, G @ Vt.T
        G_open = G[~closed][:, n_fixed:]
        open_rows = np.flatnonzero(~closed)
        # free directions no open bound constrains impose nothing: drop them
        _, sigma, Vt = np.linalg.svd(G_open, full_matrices=False)
        n_free = int((sigma > RANK_TOL * max(sigma.max(initial=0.0), 1e-300)).sum())
        W = Vt[:n_free].T
        basis = np.concatenate([basis[:, :n_fixed], basis[:, n_fixed:] @ W], axis=1)
        G_open = G_open @ W
        norms = np.linalg.norm(G_open, axis=1)
        live = norms > RANK_TOL
        G_box, box_rows, scale = G_open[live] / norms[live, None], open_rows[live], norms[live]
        if G_box.shape[0] == n_free:  # as many bounds as free directions: box the bounded features directly
            basis = np.concatenate([basis[:, :n_fixed], basis[:, n_fixed:] @ G_box.T], axis=1)
            G_box = None
        return cls(basis, n_fixed, G_box, box_rows, scale)

    def bounds(self, delta: np.ndarray) -> np.ndarray:
        """Half-widths of the group's box rows, shape (rows, n_box)."""
        return delta[:, self.box_rows] / self.scale

    def box(self, r: np.ndarray) -> np.ndarray:
        """``G r``, shape (rows, n_box)."""
        return r if self.G is None else r @ self.G.T

    def box_transpose(self, z: np.ndarray) -> np.ndarray:
        """``Gᵀ z``, shape (rows, n_free)."""
        return z if self.G is None else z @ self.G


def _extreme_candidates(far: np.ndarray, excess: np.ndarray, delta: np.ndarray) -> np.ndarray:
    """States at the far end of each feature the MLE's moment overshoots, shape (rows, S) bool.

    If the MLE's moment exceeds the box in feature ``k``, mass must move to
    states with low feature ``k``; when the observed states cannot supply it,
    the optimum uses the unobserved states where that feature is smallest
    (all of them, on a grid).  Seeding the working set with these saves a
    round of column generation in the common case; the rule is only a guess,
    the reduced-cost test still decides.  ``far`` (S, 2 M') is :func:`_far_sides`.
    """
    over = np.concatenate([excess > delta, excess < -delta], axis=1)  # (rows, 2 M')
    # the whole far side of every overshot feature: when one bound ends slack at the optimum,
    # the states along the other's far side tie (all wanted), and the corner is among them;
    # only if that is many states, just the corner (where all the bounds bind)
    if over.shape[1] > 62:
        return _seeds_of(over, far)
    # few distinct overshoot patterns: build each one's seeds once
    codes, inverse = np.unique(over @ (1 << np.arange(over.shape[1], dtype=np.int64)), return_inverse=True)
    return _seeds_of((codes[:, None] >> np.arange(over.shape[1])) & 1 > 0, far)[inverse.ravel()]


def _far_sides(frame: _Frame) -> np.ndarray:
    """The far side of each bounded feature, low then high, shape (S, 2 M') bool."""
    phi = frame.basis @ frame.G.T  # (S, M') the bounded features, centred and scaled
    spread = np.ptp(phi, axis=0)
    lo = phi <= phi.min(axis=0) + 1e-9 * spread
    hi = phi >= phi.max(axis=0) - 1e-9 * spread
    return np.concatenate([lo, hi], axis=1)


def _seeds_of(over: np.ndarray, far: np.ndarray) -> np.ndarray:
    """Seeds for overshoot patterns ``over`` (rows, 2 M') given the far sides ``far`` (S, 2 M'): (rows, S) bool.

    The union of the far sides when it is small (``<= _MAX_UNION`` states),
    else the corner where they meet (or, if they do not meet, their union);
    none for a row with more than ``_MAX_SEED``.
    """
    hits = over.astype(float) @ far.T  # (rows, S) how many overshot far sides hold each state
    n_over = over.sum(axis=1, keepdims=True)
    union = hits > 0
    corner = hits >= n_over
    wanted = np.where((union.sum(axis=1, keepdims=True) <= _MAX_UNION) | ~corner.any(axis=1, keepdims=True),
                      union, corner)
    return wanted & (wanted.sum(axis=1, keepdims=True) <= _MAX_SEED)


# --------------------------------------------------------------------------- one group of rows


@dataclass(frozen=True)
class _Group:
    """The data of the rows of one group, in its coordinates."""

    n: np.ndarray       # (rows, S) counts
    q: np.ndarray       # (rows, S)
    coords: _Coords
    delta: np.ndarray   # (rows, n_box)
    m: np.ndarray       # (rows, ρ) source moments Ψᵀq
    anchor: np.ndarray  # (rows, S) meets the equalities, positive everywhere (with the source)
    plain: _Plain       # the same program in the kept features themselves

    def take(self, rows) -> _Group:
        return _Group(self.n[rows], self.q[rows], self.coords, self.delta[rows], self.m[rows], self.anchor[rows],
                      _Plain(self.plain.phi, self.plain.closed, self.plain.delta[rows]))


@dataclass(frozen=True)
class _Plain:
    """The box in the kept (standardised) features, for the barrier method."""

    phi: np.ndarray     # (S, M')
    closed: np.ndarray  # (M',) bool, the group's equalities
    delta: np.ndarray   # (rows, M')


def _solve_group(grp: _Group, seeds) -> np.ndarray:
    if grp.coords.n_fixed + 1 >= grp.q.shape[1]:  # the equalities pin every coordinate: the source is the only point
        return grp.q.copy()
    p, ok = _column_generation(grp, seeds)
    rest = np.flatnonzero(~ok)
    if rest.size:
        p[rest], ok[rest] = _solve_full(grp.take(rest))
    # the primal–dual answer is exact to absolute tolerances (about 1e-12): rows where an observed
    # state gets less than TINY_OBSERVED (its likelihood term then needs relative accuracy), and
    # the rows it does not converge on, are solved by the barrier in relative coordinates
    redo = np.flatnonzero(~ok | ((grp.n > 0) & (p < TINY_OBSERVED)).any(axis=1))
    if redo.size:
        sub = grp.take(redo)
        p[redo] = _solve_barrier(sub, _full_start(sub))
    return p


def _reachable_states(frame: _Frame, closed: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """States positive somewhere on the equality slice, and a feasible point positive on them.

    Only equalities can force a state to zero: mixing the source with a point
    of maximal support on the equality slice meets every open bound strictly.
    So this is needed only for rows with equalities and a source with zeros
    (a rare, degenerate case).  One LP finds the maximal support, on the cone
    over the slice: ``max Σ_j y_j`` over ``A x = b t``, ``0 <= y_j <= x_j``,
    ``y_j <= 1`` (``j`` where the source is 0), ``x >= 0``, ``t >= 1``.  A state
    with mass somewhere on the slice can be scaled up to ``y_j = 1``; any other
    has ``y_j = 0``.  The mean of the source and of ``x / t`` is positive on
    every reachable state.
    """
    S = q.size
    A = np.concatenate([np.ones((1, S)), (frame.basis @ frame.G[closed].T).T])
    b = A @ q
    empty = np.flatnonzero(q <= 0)
    E = empty.size
    # variables (x, t, y): equations [A, -b, 0]; inequalities y_j − x_j <= 0
    A_eq = np.concatenate([A, -b[:, None], np.zeros((A.shape[0], E))], axis=1)
    A_ub = np.zeros((E, S + 1 + E))
    A_ub[np.arange(E), empty] = -1.0
    A_ub[np.arange(E), S + 1 + np.arange(E)] = 1.0
    cost = np.concatenate([np.zeros(S + 1), -np.ones(E)])
    bounds = [(0, None)] * S + [(1, None)] + [(0, 1)] * E
    from scipy.optimize import linprog  # (a support LP is rare; scipy.optimize is slow to import)

    for method, options in (("highs", {}), ("highs-ds", {"presolve": False}), ("highs-ipm", {"presolve": False})):
        res = linprog(cost, A_ub=A_ub, b_ub=np.zeros(E), A_eq=A_eq, b_eq=np.zeros(A.shape[0]), bounds=bounds,
                      method=method, options=options)
        if res.status == 0:  # (q itself is feasible: "infeasible" is presolve's rounding)
            break
    else:
        raise RuntimeError(f"moment IBE: support LP failed ({res.message})")
    reachable = q > 0
    reachable[empty] = res.x[S + 1:] > 0.5
    slice_point = np.maximum(res.x[:S], 0.0) / res.x[S]
    point = np.where(reachable, 0.5 * (q + slice_point), 0.0)
    return reachable, point / point.sum()


def _column_generation(grp: _Group, seeds) -> tuple[np.ndarray, np.ndarray]:
    """Solve on a working set of states, grown until no other state is wanted.

    The working set starts as the observed states and the seeds; one virtual
    column holds the source mass of all the others (so the source row stays
    feasible and the restricted program has an interior).  After each solve,
    states outside the set with a reduced cost ``ν + ψ_jᵀy <= REDUCED_COST_MARGIN``
    (the ones the full program would want) join the set, at most
    ``max(_ADD_PER_ROUND, size of the set)`` per row and round, most negative
    first (so a degenerate row, whose optimum ties over most states, needs
    only a logarithmic number of rounds).  A row is
    accepted once every allowed state outside its set has a positive reduced
    cost: then no such state carries mass at the optimum (nor on the central
    path's limit), and the answer is that of the full program.

    With equalities the restricted program starts from the source itself, so
    a row whose set holds a state without source mass goes to the full program.

    Returns
    -------
    p : ndarray of shape (rows, S)
    ok : ndarray of shape (rows,), bool
        Rows accepted (the others go to the full program).
    """
    in_set = (grp.n > 0) | (seeds & (grp.q > 0) if grp.coords.n_fixed else seeds)
    p = np.zeros_like(grp.q)
    ok = np.zeros(grp.q.shape[0], dtype=bool)
    pending = np.arange(grp.q.shape[0])
    for _ in range(_MAX_ROUNDS):
        if grp.coords.n_fixed:
            pending = pending[~(in_set[pending] & (grp.q[pending] <= 0)).any(axis=1)]
        if pending.size == 0:
            break
        x, reduced, converged = _solve_restricted(grp.take(pending), in_set[pending])
        wanted = ~in_set[pending] & (reduced <= REDUCED_COST_MARGIN)
        done = converged & ~wanted.any(axis=1)
        p[pending[done]] = x[done]
        ok[pending[done]] = True
        grow = converged & ~done
        if not grow.any():
            break
        grown = in_set[pending[grow]]
        limit = np.maximum(_ADD_PER_ROUND, grown.sum(axis=1, keepdims=True))
        order = np.argsort(np.where(wanted[grow], reduced[grow], np.inf), axis=1)[:, :int(limit.max())]
        joins = np.take_along_axis(wanted[grow], order, axis=1) & (np.arange(order.shape[1]) < limit)
        np.put_along_axis(grown, order, np.take_along_axis(grown, order, axis=1) | joins, axis=1)
        in_set[pending[grow]] = grown
        pending = pending[grow]
    return p, ok


def _solve_restricted(grp: _Group, in_set) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The program on the states ``in_set`` plus a virtual column ``q_rest / Σ q_rest``.

    Returns the rows (virtual mass spread over the other states in proportion
    to the source), the reduced cost of every state, and convergence flags.
    """
    basis = grp.coords.basis
    sup = Support.of(in_set)
    q_rest_row = np.where(in_set, 0.0, grp.q)
    q_rest = q_rest_row.sum(axis=1)
    has_virtual = q_rest > 0
    virtual = np.zeros((q_rest.size, basis.shape[1]))
    np.divide(q_rest_row @ basis, q_rest[:, None], out=virtual, where=has_virtual[:, None])

    cols = np.concatenate([basis[sup.idx], virtual[:, None, :]], axis=1)
    mask = np.concatenate([sup.valid, has_virtual[:, None]], axis=1)
    counts = np.concatenate([sup.gather(grp.n), np.zeros((q_rest.size, 1))], axis=1)
    source_point = np.concatenate([sup.gather(grp.q), q_rest[:, None]], axis=1)
    uniform = mask / mask.sum(axis=1, keepdims=True)
    x0 = _interior_start(grp, source_point, uniform, np.einsum("bk,bki->bi", uniform - source_point, cols))

    sol = _interior_point(_Columns(cols, mask), grp.coords, _weights(counts), mask, grp.m, grp.delta,
                          np.where(mask, x0, 0.0))
    reduced = sol.lam[:, :1] + sol.lam[:, 1:] @ basis.T  # ν + ψ_jᵀy for every state
    share = np.zeros_like(q_rest)
    np.divide(sol.x[:, -1], q_rest, out=share, where=has_virtual)
    p = sup.scatter(q_rest_row * share[:, None], sol.x[:, :-1])
    return p, reduced, sol.converged


def _solve_full(grp: _Group) -> tuple[np.ndarray, np.ndarray]:
    """All states as columns (shared features); the fallback of the working-set method.

    Returns the rows (rows, S) and which converged (rows,).
    """
    mask = np.ones(grp.q.shape, dtype=bool)
    cols, wt = _Columns(grp.coords.basis, mask), _weights(grp.n)
    sol = _interior_point(cols, grp.coords, wt, mask, grp.m, grp.delta, _full_start(grp))
    return sol.x, sol.converged


def _full_start(grp: _Group) -> np.ndarray:
    """A strictly feasible start on all states, shape (rows, S)."""
    return _interior_start(grp, grp.q, grp.anchor, (grp.anchor - grp.q) @ grp.coords.basis)


def _solve_barrier(grp: _Group, x0: np.ndarray) -> np.ndarray:
    """The full program by the primal barrier of :mod:`.barrier` (rows the primal–dual method leaves).

    Variables ``[x | s⁺ | s⁻]`` and equations ``Σx = 1``, ``φ_kᵀx = φ_kᵀq`` for
    the closed features (an independent subset), ``±φ_kᵀx + s± = δ_k ± φ_kᵀq`` for
    the open ones, written in the features themselves rather than the centred
    basis: an indicator feature pinning a state to ``1e-18`` is then an exact
    equation on that state alone, which no rotation could keep.
    """
    plain, S = grp.plain, grp.q.shape[1]
    pinned = plain.phi[:, plain.closed]
    eq = np.concatenate([np.ones((S, 1)), pinned], axis=1)
    _, R, order = scipy.linalg.qr(eq, mode="economic", pivoting=True)
    diag = np.abs(np.diag(R))
    eq = eq[:, np.sort(order[diag > RANK_TOL * diag[0]])]  # independent equations (the ones column first)
    box, delta = plain.phi[:, ~plain.closed], plain.delta[:, ~plain.closed]
    n_eq, n_box = eq.shape[1], box.shape[1]
    E = np.block([[eq.T, np.zeros((n_eq, 2 * n_box))],
                  [box.T, np.eye(n_box), np.zeros((n_box, n_box))],
                  [-box.T, np.zeros((n_box, n_box)), np.eye(n_box)]])
    source = grp.q @ box
    target = np.concatenate([grp.q @ eq, delta + source, delta - source], axis=1)
    moved = x0 @ box - source
    # slacks of bounds implied by the equations may start a rounding below δ/2: the start is restored
    v0 = np.concatenate([x0, np.maximum(delta - moved, 0.5 * delta), np.maximum(delta + moved, 0.5 * delta)], axis=1)
    w = np.concatenate([_weights(grp.n), np.zeros((x0.shape[0], 2 * n_box))], axis=1)
    v, converged = central_point(E, target, v0, w, 0.1 * TOL_GAP)
    if not converged.all():
        bad = np.flatnonzero(~converged)
        raise RuntimeError(f"moment IBE: the barrier method did not converge for {bad.size} row(s) "
                           f"(first: {bad[:5].tolist()}); this is a bug")
    return v[:, :S]


def _weights(counts: np.ndarray) -> np.ndarray:
    """``n / N`` (rows without usable counts get zero weights: the analytic centre)."""
    N = counts.sum(axis=1, keepdims=True)
    return np.divide(counts, N, out=np.zeros_like(counts), where=N > 0)


def _interior_start(grp: _Group, source, anchor, moves) -> np.ndarray:
    """``(1 − ε)·source + ε·anchor``, strictly inside every open bound.

    ``moves`` (rows, ρ) is ``Ψᵀ(anchor − source)``.  The source has zero moment
    deviation; ``ε`` keeps the mix below half of every bound.  With equalities
    the anchor must meet them too, so the restricted program passes the
    source itself as its anchor.
    """
    if grp.coords.n_fixed:
        anchor_ok = np.abs(moves[:, :grp.coords.n_fixed]).max(axis=1) <= 1e-6  # the LP's anchor is exact to ~1e-9
        anchor = np.where(anchor_ok[:, None], anchor, source)
        moves = np.where(anchor_ok[:, None], moves, 0.0)
    deviation = np.abs(grp.coords.box(moves[:, grp.coords.n_fixed:]))
    with np.errstate(divide="ignore", invalid="ignore"):
        room = np.where(deviation > 0, 0.5 * grp.delta / deviation, np.inf).min(axis=1, initial=np.inf)
    eps = np.minimum(0.5, room)[:, None]
    return (1.0 - eps) * source + eps * anchor


# --------------------------------------------------------------------------- interior point
#
# KKT of the reduced program, with prices u_j = ν + ψ_jᵀy (the multiplier of
# x_j >= 0 is u_j − w_j / x_j) and slacks s± = δ ∓ G r:
#
#     x_j u_j = w_j + τ                         (every column; τ → 0)
#     Σ x = 1,   Ψᵀx − r = Ψᵀq
#     y = Gᵀ(z⁺ − z⁻),   s⁺ z⁺ = τ,   s⁻ z⁻ = τ
#
# Linearising the products (rather than w / x) keeps the system LP-like.  The
# positive variables are kept side by side, v = [x | s⁺ | s⁻] with partners
# c = [u | z⁺ | z⁻], so each complementarity pair is one column.  Eliminating
# Δx (diagonal) leaves a small system per pair, see _Newton.


class _Columns:
    """Column coordinates ``Ã = [1, F]``, stored pair-major: ``(K, ρ+1)`` shared or ``(ρ+1, K, batch)`` per row.

    The interior point keeps every array as ``(entries, rows)`` so that sums
    and maxima over a row's entries run along the leading axis, across all
    rows at once (numpy is several times slower along a short trailing axis).
    Rows of ``Ã`` off the mask are zero, so padding never enters a sum.
    """

    def __init__(self, F: np.ndarray, mask: np.ndarray | None = None, A=None, outer=None):
        if A is not None:
            self.shared, self.A, self.outer = A.ndim == 2, A, outer
            return
        if F.ndim == 2 and mask is not None and not mask.all():  # some states excluded: per-row copies
            F = np.broadcast_to(F, mask.shape + F.shape[1:])
        self.shared = F.ndim == 2
        A = np.concatenate([np.ones(F.shape[:-1] + (1,)), F], axis=-1)
        if self.shared:  # (K, R1)
            self.A = A
            self.outer = (A[:, :, None] * A[:, None, :]).reshape(A.shape[0], -1).T.copy()  # (R1², K)
        else:  # (R1, K, batch)
            A = np.ascontiguousarray(np.transpose(A * mask[:, :, None], (2, 1, 0)))
            self.A = A
            self.outer = (A[:, None] * A[None, :]).reshape((-1,) + A.shape[1:])  # (R1², K, batch)

    def take(self, rows: np.ndarray) -> _Columns:
        return self if self.shared else _Columns(None, A=self.A[:, :, rows], outer=self.outer[:, :, rows])

    def price(self, lam: np.ndarray) -> np.ndarray:
        """``Ã λ``, shape (K, batch) for ``λ`` of shape (R1, batch)."""
        if self.shared:
            return self.A @ lam
        out = self.A[0] * lam[0]
        for i in range(1, lam.shape[0]):
            out += self.A[i] * lam[i]
        return out

    def moments(self, x: np.ndarray) -> np.ndarray:
        """``Ãᵀ x`` (total mass, then ``Fᵀx``), shape (R1, batch) for ``x`` of shape (K, batch)."""
        return self.A.T @ x if self.shared else np.einsum("rkb,kb->rb", self.A, x)

    def gram(self, h: np.ndarray) -> np.ndarray:
        """``Ãᵀ diag(h) Ã`` per row, shape (batch, R1, R1) for ``h`` of shape (K, batch)."""
        # einsum contracts without the (R1², K, batch) temporary of a broadcast product
        flat = self.outer @ h if self.shared else np.einsum("pkb,kb->pb", self.outer, h)  # (R1², batch)
        R1 = self.A.shape[1] if self.shared else self.A.shape[0]
        return np.ascontiguousarray(flat.T).reshape(-1, R1, R1)


@dataclass
class _Batch:
    """The data of the rows still iterating (pair-major: ``(entries, rows)``)."""

    cols: _Columns
    coords: _Coords     # fixed / free coordinates and the box, shared
    wt: np.ndarray      # (K, batch) objective weights
    mask: np.ndarray    # (K, batch) valid columns, as 0/1 floats
    m: np.ndarray       # (ρ, batch) source moments Ψᵀq
    delta: np.ndarray   # (n_box, batch) half-widths of the box

    def __post_init__(self) -> None:
        # complementarity pairs per row: valid columns and two slacks per box row
        self.n_pairs = self.mask.sum(axis=0) + 2 * self.delta.shape[0]
        self.padding = self.mask == 0

    def take(self, rows) -> _Batch:
        return _Batch(self.cols.take(rows), self.coords, self.wt[:, rows], self.mask[:, rows], self.m[:, rows],
                      self.delta[:, rows])

    @property
    def K(self) -> int:
        return self.wt.shape[0]

    @property
    def free(self) -> int:
        """Index in ``λ`` (and in ``Ãᵀx``) of the first free coordinate."""
        return 1 + self.coords.n_fixed

    def box(self, r: np.ndarray) -> np.ndarray:
        """``G r``, shape (n_box, batch)."""
        return r if self.coords.G is None else self.coords.G @ r

    def box_transpose(self, z: np.ndarray) -> np.ndarray:
        """``Gᵀ z``, shape (n_free, batch)."""
        return z if self.coords.G is None else self.coords.G.T @ z


@dataclass
class _State:
    """Primal–dual iterate for a batch of rows (pair-major).

    The slacks are carried as variables (updated by their own increments)
    rather than recomputed as ``δ ∓ G r``: near an active bound that
    difference would lose every digit.  Columns off the mask hold ``x = 1``
    (and price ``+inf``, see _residuals), which keeps them out of every step.
    """

    v: np.ndarray    # (K + 2 n_box, batch) positive variables [x | s⁺ | s⁻]
    z: np.ndarray    # (2 n_box, batch) box duals [z⁺ | z⁻]
    lam: np.ndarray  # (ρ + 1, batch) multipliers (ν, y); prices u = Ã λ > 0 on the mask
    r: np.ndarray    # (n_free, batch) deviation of the free coordinates, Ψᵀx − Ψᵀq

    def take(self, rows) -> _State:
        return _State(self.v[:, rows], self.z[:, rows], self.lam[:, rows], self.r[:, rows])

    def moved(self, d: _Step, alpha: np.ndarray, frozen: np.ndarray | None = None) -> _State:
        """``self + alpha d``; rows in ``frozen`` stay as they are (their step may not be finite)."""
        K = self.v.shape[0] - self.z.shape[0]
        out = _State(self.v + alpha * d.dv, self.z + alpha * d.dc[K:], self.lam + alpha * d.dlam,
                     self.r + alpha * d.dr)
        if frozen is not None and frozen.any():
            for name in ("v", "z", "lam", "r"):
                getattr(out, name)[:, frozen] = getattr(self, name)[:, frozen]
        return out


@dataclass
class _Step:
    """A Newton direction: steps of ``v``, of its partners ``c = [u | z]``, of ``λ`` and ``r``."""

    dv: np.ndarray
    dc: np.ndarray
    dlam: np.ndarray
    dr: np.ndarray

    def take(self, rows) -> _Step:
        return _Step(self.dv[:, rows], self.dc[:, rows], self.dlam[:, rows], self.dr[:, rows])

    def where(self, rows: np.ndarray, other: _Step) -> _Step:
        """``other`` on ``rows`` (indices; ``other`` has one entry per index), this step elsewhere."""
        out = _Step(self.dv.copy(), self.dc.copy(), self.dlam.copy(), self.dr.copy())
        out.dv[:, rows], out.dc[:, rows], out.dlam[:, rows], out.dr[:, rows] = (
            other.dv, other.dc, other.dlam, other.dr)
        return out


@dataclass
class _Solution:
    x: np.ndarray          # (batch, K)
    lam: np.ndarray        # (batch, ρ + 1)
    r: np.ndarray          # (batch, n_free)
    converged: np.ndarray  # (batch,) bool
    residual: np.ndarray   # (batch,) largest residual relative to its tolerance


def _interior_point(cols: _Columns, coords: _Coords, wt, mask, m, delta, x0) -> _Solution:
    """Batched Mehrotra predictor–corrector from the strictly feasible point ``x0``.

    Inputs and the returned solution are row-major (``(batch, K)`` etc.); inside,
    everything is pair-major.  Rows that meet the stopping rule are frozen
    (and dropped from the batch now and then).  On degenerate rows (huge
    multipliers, prices that must resolve far below their own rounding) the
    last digits can stall; a row that has not improved for ``_PATIENCE``
    iterations leaves with its best iterate, accepted if its residuals meet
    the loose tolerances.  Every answer is then made exactly feasible by
    :func:`_repair`.
    """
    n_rows, K = wt.shape
    n_free = m.shape[1] - coords.n_fixed
    best_x, best_lam, best_r = np.zeros((K, n_rows)), np.zeros((m.shape[1] + 1, n_rows)), np.zeros((n_free, n_rows))
    best_loose, best_size = np.zeros(n_rows, dtype=bool), np.full(n_rows, np.inf)
    best_iter = np.zeros(n_rows, dtype=int)
    mask_t = np.ascontiguousarray(np.asarray(mask, dtype=float).T)
    bt = _Batch(cols, coords, np.ascontiguousarray(wt.T), mask_t, np.ascontiguousarray(m.T),
                np.ascontiguousarray(delta.T))
    st = _initial_state(bt, np.ascontiguousarray(x0.T))
    active = np.arange(n_rows)
    stale = np.zeros(n_rows, dtype=int)
    frozen = np.zeros(n_rows, dtype=bool)  # finished rows, kept in the batch with zero steps
    # recent iterates by reference (no copies): a row's best is fetched once, when it freezes
    recent: dict[int, tuple[np.ndarray, _State]] = {}
    for it in range(MAX_ITER):
        res = _residuals(bt, st)
        recent[it] = (active, st)
        recent.pop(it - _PATIENCE - 2, None)
        # best so far: loose-acceptable iterates first, then the smallest residual
        better = ~frozen & ((res.loose & ~best_loose[active]) | (
            (res.loose == best_loose[active]) & (res.size < best_size[active])))
        rows = active[better]
        best_iter[rows], best_size[rows], best_loose[rows] = it, res.size[better], res.loose[better]
        stale = np.where(better, 0, stale + 1)
        newly = ~frozen & (res.converged | (stale > _PATIENCE) | (it == MAX_ITER - 1))
        if newly.any():
            _fetch_best(recent, active[newly], best_iter, K, best_x, best_lam, best_r)
        frozen |= newly
        if frozen.all():
            break
        if frozen.mean() > _COMPACT_AT:  # drop finished rows only now and then: copying costs too
            keep = ~frozen
            active, st, res, bt, stale, frozen = (active[keep], st.take(keep), res.take(keep), bt.take(keep),
                                                  stale[keep], frozen[keep])
        st = _newton_step(bt, st, res, stale, frozen)
    x, repaired = _repair(cols, coords, mask_t, np.ascontiguousarray(m.T), best_x * mask_t, best_r)
    return _Solution(np.ascontiguousarray(x.T), np.ascontiguousarray(best_lam.T), np.ascontiguousarray(best_r.T),
                     best_loose & repaired, best_size)


def _fetch_best(recent, rows, best_iter, K, best_x, best_lam, best_r) -> None:
    """Copy each row's best iterate (within the recent ones kept by reference) into the ``best_*`` arrays."""
    for it in np.unique(best_iter[rows]):
        group = rows[best_iter[rows] == it]
        active, st = recent[it]
        pos = np.searchsorted(active, group)  # ``active`` stays sorted as rows leave
        best_x[:, group], best_lam[:, group], best_r[:, group] = st.v[:K, pos], st.lam[:, pos], st.r[:, pos]


def _repair(cols: _Columns, coords: _Coords, mask, m, x, r) -> tuple[np.ndarray, np.ndarray]:
    """Restore the linear equations exactly: the smallest change in a metric ``diag(h)``.

    ``x' = x − h ⊙ Ã (Ãᵀ diag(h) Ã)⁻¹ (Ãᵀx − b)`` with ``b = (1, m + [0 | r])``
    (``r`` inside the box).  ``h = x²`` keeps small entries small, so for the
    tiny residuals left by the interior point ``x'`` stays positive; stalled
    degenerate rows may need their near-zero entries to move, so ``h = x`` and
    ``h = x + |residual|`` are tried next.  A row no metric repairs (within
    ``_REPAIR_TOL``, keeping ``x' >= 0``) is left as it is and reported.
    (Pair-major arrays.)
    """
    target = np.concatenate([np.ones((1, x.shape[1])), m], axis=0)
    target[1 + coords.n_fixed:] += r
    out, ok = x.copy(), np.zeros(x.shape[1], dtype=bool)
    residual = cols.moments(x) - target
    size = np.abs(residual).max(axis=0)
    # x² keeps small entries small; then x, then x + |residual| give small entries more room
    for h in (x * x, x, (x + size) * mask):
        # minimum norm: equalities that are redundant on these columns are simply met
        correction = (np.linalg.pinv(cols.gram(h), rcond=1e-12, hermitian=True) @ residual.T[:, :, None])[:, :, 0]
        fixed = (x - h * cols.price(np.ascontiguousarray(correction.T))) * mask
        after = np.abs(cols.moments(fixed) - target).max(axis=0)
        good = ~ok & np.isfinite(fixed).all(axis=0) & (fixed >= 0).all(axis=0) & (after <= _REPAIR_TOL)
        out[:, good], ok = fixed[:, good], ok | good
        if ok.all():
            break
    return out, ok


def _initial_state(bt: _Batch, x0) -> _State:
    valid = bt.mask > 0
    x = np.where(valid, x0, 1.0)
    r = bt.cols.moments(np.where(valid, x0, 0.0))[bt.free:] - bt.m[bt.free - 1:]
    Gr = bt.box(r)
    lam = np.zeros((bt.m.shape[0] + 1, x.shape[1]))
    lam[0] = 1.0
    v = np.concatenate([x, bt.delta - Gr, bt.delta + Gr], axis=0)
    return _State(v, np.ones((2 * Gr.shape[0], x.shape[1])), lam, r)


@dataclass
class _Residuals:
    c: np.ndarray    # (K + 2 n_box, batch) partners [u | z⁺ | z⁻] of v (u = +inf off the mask)
    rc: np.ndarray   # (K + 2 n_box, batch) v c − [w | 0 | 0] (0 off the mask)
    req: np.ndarray  # (ρ + 1, batch) (Σ x − 1, Ψᵀx − [0 | r] − m)
    rr: np.ndarray   # (n_free, batch) −y_free + Gᵀ(z⁺ − z⁻)
    mu: np.ndarray   # (batch,) mean complementarity
    converged: np.ndarray  # (batch,) every residual within its tolerance
    loose: np.ndarray      # (batch,) within the loose tolerances (accepted if nothing better comes)
    size: np.ndarray       # (batch,) largest residual relative to its tolerance

    def take(self, rows) -> _Residuals:
        return _Residuals(self.c[:, rows], self.rc[:, rows], self.req[:, rows], self.rr[:, rows], self.mu[rows],
                          self.converged[rows], self.loose[rows], self.size[rows])


def _residuals(bt: _Batch, st: _State) -> _Residuals:
    K, n_box = bt.K, st.z.shape[0] // 2
    # a price that underflows to 0 is floored, so that no division below meets 0
    u = np.maximum(bt.cols.price(st.lam), 1e-300)  # padding rows of Ã are zero: u = 1e-300 there
    rc = np.concatenate([(st.v[:K] * u - bt.wt) * bt.mask, st.v[K:] * st.z], axis=0)
    u[bt.padding] = np.inf  # keeps padding out of every step (Δx = 0, −Δu/u = 0)
    c = np.concatenate([u, st.z], axis=0)
    req = bt.cols.moments(st.v[:K] * bt.mask)
    req[0] -= 1.0
    req[1:] -= bt.m
    req[bt.free:] -= st.r
    rr = bt.box_transpose(st.z[:n_box] - st.z[n_box:]) - st.lam[bt.free:]
    abs_rc = np.abs(rc)
    # |x u − w| rather than x u − w: far from the path the latter can cancel to 0
    mu = abs_rc.sum(axis=0) / bt.n_pairs
    primal = np.abs(req).max(axis=0)
    comp = abs_rc.max(axis=0)
    dual = np.abs(rr).max(axis=0, initial=0.0)
    converged = (primal <= TOL_PRIMAL) & (dual <= TOL_DUAL) & (comp <= TOL_GAP)
    if converged.any():
        # on the central path every product equals τ: insisting on it at the end makes
        # the answer the path's limit (the tie-break), not just some optimal point
        rows = np.flatnonzero(converged)
        sub = rc[:, rows]
        valid = np.concatenate([bt.mask[:, rows] > 0, np.ones((st.z.shape[0], rows.size), dtype=bool)], axis=0)
        spread = np.where(valid, sub, -np.inf).max(axis=0) - np.where(valid, sub, np.inf).min(axis=0)
        converged[rows] = spread <= _CENTRALITY * np.maximum(mu[rows], 1e-300)
    loose = (primal <= LOOSE_PRIMAL) & (dual <= LOOSE_DUAL) & (comp <= LOOSE_GAP)
    size = np.maximum(np.maximum(primal / TOL_PRIMAL, dual / TOL_DUAL), comp / TOL_GAP)
    return _Residuals(c, rc, req, rr, mu, converged, loose, size)


@dataclass
class _Newton:
    """The matrices shared by the predictor and corrector of one iteration.

    With ``G = I`` (independent features) ``Δr = (g_r + Δy) / D`` is eliminated
    too and ``K = Ãᵀ diag(x/u) Ã + diag(0, 1/D)`` is ``(ρ+1) × (ρ+1)``, with
    ``D = z⁺/s⁺ + z⁻/s⁻``.  Otherwise inverting ``Gᵀ D G`` (entries spanning
    twenty orders of magnitude near the end) would lose the step, so ``Δr``
    and the scaled box duals ``Δv' = (Δz⁺ − Δz⁻)/√D`` stay in an augmented system::

        [ Ãᵀ diag(x/u) Ã    E        0      ] [Δλ ]   [Ãᵀ g_x + r_eq]
        [ Eᵀ                0   −(√D G)ᵀ    ] [Δr ] = [r_r          ]
        [ 0            −√D G        I       ] [Δv'] = [c / √D       ]

    ``E = [0; I]`` picks ``y_free`` out of ``λ``.  Matrices are row-major (batch, n, n).
    """

    hx: np.ndarray      # (K, batch) x / u (0 off the mask)
    D: np.ndarray       # (n_box, batch)
    matrix: np.ndarray  # (batch, n, n)

    def take(self, rows) -> _Newton:
        return _Newton(self.hx[:, rows], self.D[:, rows], self.matrix[rows])


def _newton_matrices(bt: _Batch, st: _State, res: _Residuals) -> _Newton:
    K, n_box = bt.K, st.z.shape[0] // 2
    # the cap (a tiny primal regularisation) keeps K nonsingular when a price
    # underflows at the very end; it only slows the last digits of that column
    hx = np.minimum(st.v[:K] / res.c[:K], _HX_CAP)
    D = st.z[:n_box] / st.v[K:K + n_box] + st.z[n_box:] / st.v[K + n_box:]
    gram = bt.cols.gram(hx)
    n_lam = gram.shape[1]
    if bt.coords.n_fixed:
        # equalities can be redundant on few columns (their rows vanish there): a
        # tiny ridge picks the minimum-norm multipliers instead of a singular solve
        idx = np.arange(1, bt.free)
        gram[:, idx, idx] += (1e-13 * np.trace(gram, axis1=1, axis2=2) / n_lam)[:, None]
    n_free = n_box if bt.coords.G is None else bt.coords.G.shape[1]
    if bt.coords.G is None:
        idx = bt.free + np.arange(n_box)
        gram[:, idx, idx] += (1.0 / D).T
        return _Newton(hx, D, gram)
    size = n_lam + n_free + n_box
    kkt = np.zeros((hx.shape[1], size, size))
    kkt[:, :n_lam, :n_lam] = gram
    eye_r = np.arange(n_free)
    kkt[:, bt.free + eye_r, n_lam + eye_r] = 1.0
    kkt[:, n_lam + eye_r, bt.free + eye_r] = 1.0
    sG = np.sqrt(D.T)[:, :, None] * bt.coords.G[None]
    kkt[:, n_lam + n_free:, n_lam:n_lam + n_free] = -sG
    kkt[:, n_lam:n_lam + n_free, n_lam + n_free:] = -np.swapaxes(sG, 1, 2)
    eye_c = np.arange(n_box)
    kkt[:, n_lam + n_free + eye_c, n_lam + n_free + eye_c] = 1.0
    return _Newton(hx, D, kkt)


def _newton_step(bt: _Batch, st: _State, res: _Residuals, stale: np.ndarray, frozen: np.ndarray) -> _State:
    """One predictor–corrector iteration with a common primal–dual step length.

    Rows that have stopped improving (``stale``) take a damped centred step
    instead: target ``τ = μ / 4`` and a backtracking search on the norm of the
    perturbed KKT residual, for which the Newton step is a descent direction
    (plain Mehrotra steps can cycle on this nonlinear program).
    """
    nw = _newton_matrices(bt, st, res)
    aff = _direction(bt, st, res, nw, 0.0)
    alpha_aff = _step_length(st, res, aff)
    sigma = np.clip(_gap_after(bt, res, aff, alpha_aff) / np.maximum(res.mu, 1e-300), 0.0, 1.0) ** 3
    # the floor keeps the last steps well conditioned once the gap is below tolerance
    target = np.maximum(sigma * np.maximum(res.mu, 0.0), 0.1 * TOL_GAP)
    d = _direction(bt, st, res, nw, target - aff.dv * aff.dc)
    alpha = _step_length(st, res, d)
    # Mehrotra's second-order term can point the wrong way far from the central
    # path; the plain centred Newton step is tried there instead
    weak = np.flatnonzero((alpha < 0.5 * alpha_aff) & ~frozen)
    if weak.size:
        sub = (bt.take(weak), st.take(weak), res.take(weak))
        centred = _direction(*sub, nw.take(weak), target[weak])
        alpha_cent = _step_length(sub[1], sub[2], centred)
        better = alpha_cent > alpha[weak]
        if better.any():
            d = d.where(weak[better], centred.take(better))
            alpha[weak[better]] = alpha_cent[better]
    # step to a fraction of the boundary that tends to 1 as the gap closes
    fraction = np.maximum(_STEP_FRACTION, 1.0 - 10.0 * np.abs(res.rc).max(axis=0))
    alpha = np.minimum(1.0, fraction * alpha)
    careful = np.flatnonzero((stale >= _CAREFUL_AFTER) & ~frozen)
    if careful.size:
        sub = (bt.take(careful), st.take(careful), res.take(careful))
        tau = np.maximum(0.25 * sub[2].mu, 0.1 * TOL_GAP)
        damped = _direction(*sub, nw.take(careful), tau)
        step = _backtrack(*sub, damped, tau, _STEP_FRACTION * _step_length(sub[1], sub[2], damped))
        d = d.where(careful, damped)
        alpha[careful] = step
    return st.moved(d, alpha, frozen)


def _backtrack(bt: _Batch, st: _State, res: _Residuals, d: _Step, tau, alpha) -> np.ndarray:
    """Halve ``alpha`` until ``‖F_τ‖`` (perturbed KKT residual) decreases enough, at most 30 times."""
    start = _merit(bt, res, tau)
    for _ in range(30):
        trial = _merit(bt, _residuals(bt, st.moved(d, alpha)), tau)
        bad = ~(trial <= (1.0 - 1e-4 * alpha) * start)
        if not bad.any():
            break
        alpha = np.where(bad, 0.5 * alpha, alpha)
    return alpha


def _merit(bt: _Batch, res: _Residuals, tau) -> np.ndarray:
    """``‖v c − w − τ‖² + ‖r_eq‖² + ‖r_r‖²`` per row (the complementarity target is 0 off the mask)."""
    shift = np.broadcast_to(tau, res.rc.shape).copy()
    shift[:bt.K] *= bt.mask
    return ((res.rc - shift) ** 2).sum(axis=0) + (res.req ** 2).sum(axis=0) + (res.rr ** 2).sum(axis=0)


def _direction(bt: _Batch, st: _State, res: _Residuals, nw: _Newton, target) -> _Step:
    """Newton step towards ``v c − [w | 0 | 0] = target``, with the linear equations.

    ``target`` is a scalar, a per-row (batch,) value, or a full (K + 2 n_box, batch) array.
    """
    K, n_box = bt.K, st.z.shape[0] // 2
    target = np.broadcast_to(target, st.v.shape)
    sp, sm = st.v[K:K + n_box], st.v[K + n_box:]
    zp, zm = st.z[:n_box], st.z[n_box:]
    tp, tm = target[K:K + n_box], target[K + n_box:]
    gx = (target[:K] - res.rc[:K]) / res.c[:K]  # Δx = gx − hx ⊙ ÃΔλ; 0 off the mask (u = inf)
    c = (tp / sp - zp) - (tm / sm - zm)  # Δz⁺ − Δz⁻ = c + D G Δr
    rhs_x = bt.cols.moments(gx) + res.req  # (R1, batch)
    n_lam = rhs_x.shape[0]
    if bt.coords.G is None:
        gr = -res.rr - c  # D Δr = gr + Δy_free
        rhs_x[bt.free:] -= gr / nw.D
        dlam = _solve(nw.matrix, rhs_x)
        dr = (gr + dlam[bt.free:]) / nw.D
    else:
        sol = _solve(nw.matrix, np.concatenate([rhs_x, res.rr, c / np.sqrt(nw.D)], axis=0))
        dlam, dr = sol[:n_lam], sol[n_lam:n_lam + res.rr.shape[0]]
    du = bt.cols.price(dlam)  # 0 off the mask (those rows of Ã are zero)
    dx = gx - nw.hx * du
    Gdr = bt.box(dr)
    dzp = tp / sp - zp + zp * Gdr / sp
    dzm = tm / sm - zm - zm * Gdr / sm
    return _Step(np.concatenate([dx, -Gdr, Gdr], axis=0), np.concatenate([du, dzp, dzm], axis=0), dlam, dr)


def _solve(matrix: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """Batched ``matrix⁻¹ rhs`` for ``rhs`` of shape (n, batch); a singular system falls back to least squares."""
    b = np.ascontiguousarray(rhs.T)[:, :, None]
    try:
        sol = np.linalg.solve(matrix, b)
    except np.linalg.LinAlgError:
        # redundant equations (few columns, or equalities already implied by the
        # excluded states): the minimum-norm solution is the consistent one; a row whose
        # system is not finite gets a NaN step (it then stalls and leaves with its best iterate)
        finite = np.isfinite(matrix).all(axis=(1, 2)) & np.isfinite(b).all(axis=(1, 2))
        sol = np.full(b.shape, np.nan)
        if finite.any():
            sol[finite] = np.linalg.pinv(matrix[finite], rcond=1e-11) @ b[finite]
    return np.ascontiguousarray(sol[:, :, 0].T)


def _step_length(st: _State, res: _Residuals, d: _Step) -> np.ndarray:
    """Largest ``α <= 1`` keeping ``v`` and its partners ``c`` nonnegative, per row."""
    # α = 1 / max(1, max_j −Δv_j / v_j): no division by the steps, so no masks and no infinities
    # (off the mask Δx = 0 and u = inf give 0)
    # a vanishing v overflows the ratio to +inf, which correctly gives a zero step for that row
    with np.errstate(over="ignore"):
        worst = np.maximum((-d.dv / st.v).max(axis=0), (-d.dc / res.c).max(axis=0))
    return 1.0 / np.maximum(worst, 1.0)


def _gap_after(bt: _Batch, res: _Residuals, d: _Step, alpha) -> np.ndarray:
    """Mean ``|v c − w|`` after a predictor step of length ``alpha``.

    The predictor solves ``c Δv + v Δc = −rc``, so the products become
    ``(1 − α) rc + α² Δv Δc`` exactly.
    """
    with np.errstate(invalid="ignore", over="ignore"):
        gap = np.abs((1.0 - alpha) * res.rc + alpha * alpha * (d.dv * d.dc)).sum(axis=0)
    bad = ~np.isfinite(gap)
    if bad.any():  # rare non-finite products (a vanishing v): as if NaN were 0 and ±inf the largest float
        gap[bad] = np.abs((1.0 - alpha[bad]) * res.rc[:, bad] + alpha[bad] ** 2 * np.nan_to_num(
            d.dv[:, bad] * d.dc[:, bad])).sum(axis=0)
    return gap / bt.n_pairs
