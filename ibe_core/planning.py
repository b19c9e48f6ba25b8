r"""Planning in (TV-robust) tabular MDPs: Bellman operators, solvers, evaluation.

The robust Bellman optimality equation (paper, Appendix C) is

.. math::

    V(s) = \max_a \{ R[s, a] + \gamma\, \sigma_{s,a}(V) \},\qquad
    \sigma_{s,a}(V) = \min \{ q \cdot V : q \in \Delta(\mathcal S),\
    \tfrac12 \|q - P[s, a]\|_1 \le \rho[s, a] \},

with the non-robust case ``rho = 0`` giving ``sigma = P[s, a] . V``.  The
set is (s, a)-rectangular, so the minimum is taken per pair.  The worst case
has a closed form: move up to ``rho`` of probability mass away from the
highest-valued next states, highest first, onto a lowest-valued one.  One
sort of ``V`` serves every pair (:func:`worst_case_tv`).

Solver (:func:`solve`).  Robust policy iteration (Iyengar 2005, Sec. 4;
the Hoffman--Karp scheme for the max--min game):

1. *Evaluate* the current policy robustly.  For a fixed ``V`` the adversary's
   worst kernel is fixed by the order of ``V`` and the radius, so the robust
   evaluation is itself policy iteration on the adversary: solve the linear
   system ``(I - gamma Q_pi) V = r_pi`` for the current worst kernel
   ``Q_pi``, recompute the worst kernel at the new ``V``, repeat until the
   robust evaluation residual vanishes.  Each step lowers ``V`` and there are
   finitely many worst kernels, so this ends after a few exact solves.
2. *Improve*: ``pi <- argmax_a q(V)``, keeping the current action unless
   another is better by more than a small tie margin (so rounding cannot make
   the loop cycle between equally good actions).

The non-robust problem is the same loop with ``Q_pi = P_pi`` (plain policy
iteration, Howard 1960).

The robust sweep.  ``sigma`` for all pairs costs one pass over the kernel
(as a plain sweep ``P V``) plus work on the top ``K`` next states in ``V``
order only, ``K`` being the depth at which every row's running mass reaches
its radius (about ``rho S`` for dense rows; found by doubling from the last
depth and bisecting down).  Ranks above the first one where some row is
capped are folded into the pass over the kernel (see ``_TVWorstCase.sweep``).
For 240 x 5 random dense kernels and ``rho = 0.1`` this is 2.5-3 plain
sweeps; kernels whose rows are mostly thin uniform mass need a deeper ``K``
(Pendulum: 80 of 240, about 5 plain sweeps).

The worst kernel ``Q`` (all pairs) depends on ``V`` only through its
ranking, so iterations keep it (``_TVWorstCase``, exact -- ties included --
by the argument given there): a sweep whose ranking has not changed is
``Q V`` plus about ``2 S`` comparisons, 1.0-1.2 plain sweeps on both kinds
of kernel.  ``Q`` is built the second time in a row a ranking is seen.  The
ranking of value-iteration iterates settles within a few sweeps (one kernel
built per run on the benchmark MDPs), so value iteration -- and the fallback
of robust evaluation -- costs 1.4-2 plain sweeps per sweep all in, 1.8-2.7
times less than without the cache.  Policy iteration gains nothing from it:
each exact evaluation moves ``V`` to a new ranking, so its sweeps and policy
kernels are computed from scratch.

Stopping rule.  Whatever the path, the answer is certified by the Bellman
residual: the Bellman operator ``T`` is a ``gamma``-contraction in the sup
norm, so for any ``V``

.. math::

    \|V - V^*\|_\infty \le \frac{\|T V - V\|_\infty}{1 - \gamma}.

:func:`solve` returns only when ``||T V - V||_inf <= tol (1 - gamma)``,
which guarantees ``||values - V*||_inf <= tol``.  If policy iteration stalls
(a cycle, a value that does not improve, an evaluation that does not settle)
the solver falls back to plain (robust) value iteration from the current
iterate -- Algorithm 1 of the paper -- under the same certificate.  If
``max_iter`` is exhausted first, it warns (``RuntimeWarning``) and returns
``converged=False``.

References
----------
Puterman, M. L. (1994). *Markov Decision Processes*, Sec. 6.2-6.5.
Iyengar, G. N. (2005). Robust dynamic programming. *Math. Oper. Res.* 30(2).
Nilim, A. and El Ghaoui, L. (2005). Robust control of Markov decision
processes with uncertain transition matrices. *Oper. Res.* 53(5).
"""
from __future__ import annotations

import contextlib
import functools
import sys
import warnings
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from ibe_core.checks import (
    as_float_array,
    check_gamma,
    check_kernel,
    check_policy,
    check_radius,
    check_rewards,
    check_stopping,
    check_values,
)

# Policy iteration factorises an S x S system per evaluation; past this size
# value iteration (S*A*S per sweep, no factorisation) is the better deal.
_MAX_STATES_FOR_SOLVES = 2000
# An evaluation that has not settled after this many adversary steps is
# treated as stalled (typically 2-4 are needed).
_MAX_ADVERSARY_STEPS = 50


@dataclass(frozen=True, eq=False)
class PlanResult:
    """Result of :func:`solve` or :func:`value_iteration`; unpacks as ``V, pi``.

    Attributes
    ----------
    values : ndarray of shape (S,)
        Optimal (robust) values, within ``tol`` of the true ones when
        ``converged``.
    policy : ndarray of shape (S,), int
        A policy greedy with respect to ``values`` (first maximiser, or the
        policy-iteration incumbent among actions tied within rounding).
    iterations : int
        Policy-improvement steps (each with an exact evaluation) plus any
        value-iteration sweeps.
    converged : bool
        Whether the residual certificate ``residual <= tol (1 - gamma)`` was met.
    residual : float
        ``||T V - V||_inf`` for the returned values; ``residual / (1 - gamma)``
        bounds the error ``||values - V*||_inf``.
    sweeps : int
        Full Bellman sweeps over all ``(s, a)`` pairs.
    solves : int
        Linear solves ``(I - gamma Q_pi) V = r_pi``.
    """

    values: np.ndarray
    policy: np.ndarray
    iterations: int
    converged: bool
    residual: float = float("nan")
    sweeps: int = 0
    solves: int = 0

    def __iter__(self) -> Iterator[np.ndarray]:
        yield self.values
        yield self.policy


@functools.cache
def _blas_controller():
    """Read-only handle on the loaded BLAS libraries (None without threadpoolctl)."""
    try:
        from threadpoolctl import ThreadpoolController
    except ImportError:  # pragma: no cover - threadpoolctl ships with scikit-learn
        return None
    return ThreadpoolController()


def _single_threaded_blas(n_states: int):
    """Run small dense algebra on one BLAS thread.

    The systems here are at most a few thousand wide: threading them gains
    little, and on a busy machine an oversubscribed BLAS makes a 100 x 100
    solve 100 times slower (measured: 13 ms instead of 0.1 ms).
    """
    controller = _blas_controller()
    if controller is None or n_states > _MAX_STATES_FOR_SOLVES:
        return contextlib.nullcontext()
    return controller.limit(limits=1, user_api="blas")


# --------------------------------------------------------------------------
# Validation
# --------------------------------------------------------------------------


def _check_mdp(P, R, gamma, radius):
    P = check_kernel(P, "P")
    S, A, _ = P.shape
    R = check_rewards(R, S, A, "R")
    gamma = check_gamma(gamma)
    rho = check_radius(radius, S, A)
    return P, R, gamma, rho


_check_values = check_values
_check_stopping = check_stopping


def _uniform(rho: np.ndarray):
    """``rho`` as one float when all radii are equal (cheaper tests and caps), else the array."""
    return float(rho[0]) if rho.size and rho.min() == rho.max() else rho


def _depth_tests(buf: np.ndarray, rho):
    """Predicates on running masses ``buf[k - 1]`` (depth ``k``): every row reached / none exceeded its radius.

    ``rho`` is an ``(n,)`` array or, for one common radius, a float.
    """
    if isinstance(rho, float):  # a reduction instead of a compare + all
        return (lambda k: buf[k - 1].min() >= rho), (lambda k: buf[k - 1].max() <= rho)
    return (lambda k: bool((buf[k - 1] >= rho).all())), (lambda k: bool((buf[k - 1] <= rho).all()))


def _covers(C_k: np.ndarray, rho) -> bool:
    return bool(C_k.min() >= rho) if isinstance(rho, float) else bool((C_k >= rho).all())


def _exceeds(C_k: np.ndarray, rho) -> bool:
    return bool(C_k.max() > rho) if isinstance(rho, float) else bool((C_k > rho).any())


def _bisect(pred, lo: int, hi: int) -> int:
    """Smallest ``k`` in ``[lo, hi]`` with ``pred(k)``, for ``pred`` monotone (False...True) and ``pred(hi)``."""
    while lo < hi:
        mid = (lo + hi) // 2
        if pred(mid):
            hi = mid
        else:
            lo = mid + 1
    return hi


# --------------------------------------------------------------------------
# The TV worst case, in solver layout
# --------------------------------------------------------------------------


def _ranking_comparisons(S: int, f: int, K: int) -> tuple[np.ndarray, np.ndarray]:
    """Ranks ``(hi, lo)``, about ``2 S`` pairs: an order's kernel holds for ``V`` if ``V[order[hi]] >= V[order[lo]]``.

    The conditions (i)-(iii) of :class:`_TVWorstCase`: every top-``f`` rank
    is no lower than rank ``f``; ranks ``f..K-1`` are in order; rank ``K-1``
    is no lower, and the last rank no higher, than every rank from ``K`` on.
    ``f`` is lowered to at most ``K - 1`` first: a smaller ``f`` asks for
    more order, never less, and keeps (i) a comparison with a single rank.
    """
    f = min(f, K - 1)
    tail = S - K
    hi = np.concatenate([np.arange(K - 1), np.full(tail, K - 1), np.arange(K, S - 1)])
    lo = np.concatenate([np.full(f, f), np.arange(f + 1, K), np.arange(K, S), np.full(max(tail - 1, 0), S - 1)])
    return hi, lo


class _TVWorstCase:
    r"""The TV worst case of every pair of one kernel, with the worst kernel of the last ranking of ``V`` cached.

    ``PT`` holds the kernel next-state-major, ``PT[s', s*A + a] = P[s, a, s']``,
    so that "the next states in V order" is a gather of contiguous rows and the
    running mass over them is a sum of contiguous rows.

    Why the cache is exact.  Take any order of the next states and the greedy
    kernel it builds: strip mass from the first ranks, first rank first, until
    ``rho`` is moved, and put it on the last rank.  Whenever the order is
    *some* nonincreasing arrangement of ``V``, that kernel minimises
    ``q . V`` over the TV ball, however ties are broken: by parts (see
    :meth:`sweep`) the value it removes is ``sum_{k < S-1} min(C_k, rho)
    (u_k - u_{k+1})``, the sorted values ``u`` are shared by all arrangements,
    and the running masses ``C_k`` differ between two arrangements only inside
    runs of equal values, where ``u_k - u_{k+1} = 0``.  The kernel depends on
    the order only through

    (i) the *set* of the first ``f`` ranks, which every row empties (its
        running mass there is at most its radius);
    (ii) the sequence of ranks ``f .. K-1``, which rows empty in part;
    (iii) the last rank, which receives the mass; ranks ``K .. S-2`` keep
          theirs (within ``K`` ranks every row has moved its full radius).

    So if a new ``V`` admits a nonincreasing arrangement that agrees with the
    cached order on (i)-(iii), the cached kernel ``Q`` minimises for it too
    and ``sigma(V) = Q V``: one plain matrix-vector product.  That is what
    :meth:`same_ranking` tests -- about ``2 S`` exact comparisons between
    values of ``V`` (nothing is "close enough"), so a cached sweep equals an
    uncached one up to the rounding of the two products.
    """

    def __init__(self, P2: np.ndarray, rho: np.ndarray):
        self.S = P2.shape[1]
        self.P2 = P2
        self.rho = rho  # (S*A,), each in [0, 1], some > 0
        self._rho_cap = _uniform(rho)  # what the sweep compares and caps with
        self.PT = np.ascontiguousarray(P2.T)
        # Running masses of the top ranks (and a row of radii): grown on
        # demand, rarely past a few dozen rows.
        self._buf = np.empty((min(self.S, 64) + 1, P2.shape[0]))
        self._coef = np.empty(self.S + 1)
        self._w = np.empty((2, self.S))
        # Ranks needed last time: the next sweep starts there (V's order and
        # hence the needed depth change little between iterates).
        self._k_hint = min(self.S, 16)
        self._k0_hint = 0
        # The cache: a worst kernel QT (next-state-major, like PT), and which
        # of its rows differ from PT.
        self._QT: np.ndarray | None = None
        self._touched = np.zeros(self.S, dtype=bool)
        # The last ranking a sweep saw, and the comparisons that test a V
        # against it; _built says QT is its kernel.
        self._order: np.ndarray | None = None
        self._f = self._K = 0
        self._hi = self._lo = None
        self._ranks_key, self._ranks = None, None  # _ranking_comparisons of the last (f, K)
        self._built = False
        self.builds = 0  # kernels built so far (a benchmark figure)

    # -- cached sweep ----------------------------------------------------------------

    def same_ranking(self, V: np.ndarray) -> bool:
        """Whether the cached kernel is a worst case for ``V`` (conditions (i)-(iii) above)."""
        if self._order is None:
            return False
        if self._hi is None:  # the states to compare, for the ranking last recorded
            if self._ranks_key != (self._f, self._K):
                self._ranks_key = (self._f, self._K)
                self._ranks = _ranking_comparisons(self.S, self._f, self._K)
            self._hi, self._lo = self._order[self._ranks[0]], self._order[self._ranks[1]]
        return bool((V[self._hi] >= V[self._lo]).all())

    def sigma(self, V: np.ndarray) -> np.ndarray:
        """``sigma[s*A + a]`` for every pair, shape (S*A,): ``Q V`` while the ranking holds.

        The kernel is built the second time in a row a ranking is seen, so
        iterates whose ranking changes every time (the first sweeps of value
        iteration) pay nothing for the cache.
        """
        if not self.same_ranking(V):
            return self.sweep(V)
        if self._built:
            return V @ self._QT
        return self.sweep(V, build=True)

    def _build(self, order: np.ndarray, f: int, K: int, buf: np.ndarray) -> None:
        """Cache the greedy kernel of ``order``: top ``f`` ranks emptied, ranks ``f..K-1`` capped.

        ``buf[f:K]`` holds the running masses ``C_k`` of those ranks, shape (K - f, S*A).
        """
        S, PT, rho = self.S, self.PT, self._rho_cap
        if self._QT is None:
            self._QT = PT.copy()
        QT, last = self._QT, order[-1]
        touched = np.zeros(S, dtype=bool)
        touched[order[:K]] = True
        touched[last] = True
        stale = np.flatnonzero(self._touched & ~touched)
        QT[stale] = PT[stale]  # rows the previous ranking changed and this one does not
        QT[order[:f]] = 0.0
        capped = order[f:K]
        # A rank keeps clip(C_k - rho, 0, p_k): p_k - w_k, never negative, and
        # exactly p_k (untouched) or 0 (emptied) where the clip binds.
        kept = np.subtract(buf[f:K], rho)
        np.maximum(kept, 0.0, out=kept)  # np.clip with array bounds is 2.5x slower than the pair
        np.minimum(kept, PT[capped], out=kept)
        QT[capped] = kept
        moved = np.minimum(buf[K - 1], rho)  # sum_k w_k = min(C_{K-1}, rho)
        if K < S:
            QT[last] = PT[last]
        QT[last] += moved
        self._touched = touched
        self._built = True
        self.builds += 1

    # -- uncached sweep --------------------------------------------------------------

    def _top_mass(self, order, PT_rows, rho, buf, k_start, k_free=0, head=None):
        """Running masses ``buf[k, i] = C_k`` of row ``i`` over its ``k + 1`` highest-valued next states.

        Only as many ranks ``K`` are summed as it takes for every row's
        running mass to reach its radius (or all ``S``): the worst case never
        looks deeper.  The sum first runs to ``k_start`` ranks and then
        doubles until the rows are covered.  With ``k_free > 0`` the caller
        passes ``head = C_{k_free - 1}`` and only ``buf[k_free - 1:K]`` is
        filled.

        Parameters
        ----------
        order : (S,) int, next states by decreasing value
        PT_rows : (S, n) masses, next-state-major
        rho : (n,) radii
        buf : (m, n) buffer; replaced by a larger one if ``K + 1 > m``

        Returns
        -------
        buf : the buffer used
        K : int, the shallowest covering depth (``C_{K-1} >= rho`` for every
            row) or ``S``
        k0 : int, the deepest uncapped depth (``C_k <= rho`` for all ``k < k0``)
        """
        S = self.S
        if k_free > 0:
            buf[k_free - 1] = head
        else:
            buf[0] = PT_rows[order[0]]
        K = max(k_free, 1)
        target = min(S, max(k_start, K + 1))
        while True:
            if target + 1 > buf.shape[0]:
                grown = np.empty((min(S, 2 * target) + 1, buf.shape[1]))
                grown[:K] = buf[:K]
                buf = grown
            # Summing row by row straight from the kernel beats a gather plus
            # np.cumsum (which has no SIMD path) by about 3x here.
            for k in range(K, target):
                np.add(buf[k - 1], PT_rows[order[k]], out=buf[k])
            K = target
            if K == S or _covers(buf[K - 1], rho):
                break
            target = min(S, 2 * K)
        covered, uncapped = _depth_tests(buf, rho)
        # Running mass is nondecreasing in k, so the covering depths form an
        # interval [K*, K] and the uncapped ones an interval [1, k0]: bisect,
        # after one test at the boundary (enough when the hints were right).
        lo = max(k_free, 1)
        if K > lo and covered(K - 1):
            K = _bisect(covered, lo, K - 1)
        if k_free == 0 and not uncapped(1):
            k0 = 0
        elif lo >= K or not uncapped(lo + 1):
            k0 = min(lo, K)
        else:
            k0 = _bisect(lambda k: not uncapped(k), lo + 2, K + 1) - 1
        return buf, K, k0

    def sweep(self, V: np.ndarray, build: bool = False) -> np.ndarray:
        r"""``sigma[s*A + a]`` from scratch, shape (S*A,); records the ranking (with ``build``, caches its kernel).

        With ranks ``k = 0..K-1`` in decreasing value ``u_k`` and running mass
        ``C_k``, the adversary removes ``w_k = min(C_k, rho) - min(C_{k-1}, rho)``
        from rank ``k`` and puts ``sum_k w_k`` on the lowest value ``u_min``.
        Summation by parts turns the value it removes into

        ``sum_{k<K} min(C_k, rho) (u_k - u_{k+1}) + rho (u_K - u_min)``

        (the last term only if ``K < S``, and then every row has
        ``C_{K-1} >= rho``; for ``K = S`` the last difference is 0).  On
        leading ranks ``k < f`` where no row is capped, ``min(C_k, rho) = C_k``
        and their part telescopes to ``sum_{i<f} p_i (u_i - u_f)``: the top
        ``f`` states simply count at value ``u_f``.  So
        ``sigma = P V' - (short product over the capped ranks)``, ``V'`` being
        ``V`` with its top ``f`` values lowered to ``u_f``; ``P V'`` and
        ``C_{f-1}`` come from one pass over the kernel.  ``f`` is guessed from
        the previous call and checked (``C_{f-1} <= rho``).
        """
        S, PT, rho = self.S, self.PT, self._rho_cap
        coef, W = self._coef, self._w
        order = np.argsort(-V, kind="stable")
        u = V[order]
        f = min(self._k0_hint, S - 1)
        base = head = None
        if f > 1:
            top = order[:f]
            W[0] = V
            W[0, top] = u[f]
            W[1] = 0.0
            W[1, top] = 1.0
            both = W @ PT
            base, head = both[0], both[1]
            if _exceeds(head, rho):
                f = 0
        if f <= 1:
            f = 0
            base = V @ PT
        buf, K, k0 = self._top_mass(order, PT, rho, self._buf, self._k_hint, f, head)
        self._buf, self._k_hint, self._k0_hint = buf, K, k0
        self._order, self._f, self._K, self._built = order, f, K, False
        self._hi = self._lo = None
        if build:
            self._build(order, f, K, buf)
        # coefficients u_k - u_{k+1} of the capped ranks f..K-1, then the tail
        np.subtract(u[f : K - 1], u[f + 1 : K], out=coef[f : K - 1])
        coef[K - 1] = u[K - 1] - u[K] if K < S else 0.0  # rank S is the lowest value itself
        n, tail = K, 0.0
        if K < S:
            if isinstance(rho, float):
                tail = rho * (u[K] - u[-1])
            else:
                buf[K] = rho
                coef[K] = u[K] - u[-1]
                n = K + 1
        np.minimum(buf[f:K], rho, out=buf[f:K])
        base -= coef[f:n] @ buf[f:n]
        if tail:
            base -= tail
        return base

    def worst_rows(self, V: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """Worst-case next-state distributions of the pairs ``rows``, shape (len(rows), S).

        Always from scratch: policy kernels are wanted by policy iteration,
        whose every exact evaluation moves ``V`` to a new ranking.
        """
        Q = self.P2[rows]
        rho_rows = self.rho[rows]
        if not (rho_rows > 0).any():
            return Q
        rho = rho_rows[:, None]
        S = self.S
        order = np.argsort(-V, kind="stable")
        K = min(S, max(self._k_hint, 1))
        while True:
            # For the few rows of one policy a gather plus cumsum over the top
            # K columns is cheapest; K starts at the last full sweep's depth.
            G = Q[:, order[:K]]  # (n, K) masses in V order
            C = np.cumsum(G, axis=1)
            if K == S or (C[:, -1:] >= rho).all():
                break
            K = min(S, 2 * K)
        # w_k = min(p_k, max(0, rho - C_{k-1})): the clipped form is exact
        # (w_k == p_k when a rank is emptied), so rows stay nonnegative.
        W = np.clip(rho - (C - G), 0.0, G)
        Q[:, order[:K]] = G - W
        Q[:, order[-1]] += W.sum(axis=1)
        return Q


class _TVModel:
    """A validated MDP in the layout the sweeps want; ``worst`` is its TV worst case (None if not robust)."""

    def __init__(self, P: np.ndarray, R: np.ndarray, gamma: float, rho: np.ndarray):
        S, A, _ = P.shape
        self.S, self.A = S, A
        self.P2 = P.reshape(S * A, S)
        self.R = R
        self.r_flat = R.reshape(S * A)
        self.gamma = gamma
        # A TV ball of radius >= 1 is the whole simplex.
        self.rho = np.minimum(rho.reshape(S * A), 1.0)
        self.robust = bool((self.rho > 0).any())
        self.worst = _TVWorstCase(self.P2, self.rho) if self.robust else None

    def sigma(self, V: np.ndarray, cached: bool = True) -> np.ndarray:
        """Worst-case expected next value of every pair, shape (S*A,).

        ``cached`` reuses the worst kernel while ``V``'s ranking holds (for
        iterations); a one-off call is cheaper without it.
        """
        if self.worst is None:
            return self.P2 @ V
        return self.worst.sigma(V) if cached else self.worst.sweep(V)

    def q(self, V: np.ndarray, cached: bool = True) -> np.ndarray:
        """Robust action values ``R + gamma sigma(V)``, shape (S, A)."""
        return (self.r_flat + self.gamma * self.sigma(V, cached)).reshape(self.S, self.A)

    def policy_kernel(self, V: np.ndarray, pi: np.ndarray) -> np.ndarray:
        """The adversary's best reply to ``V`` under policy ``pi``: ``Q_pi`` of shape (S, S).

        ``pi`` is (S, A) action probabilities; a one-hot policy needs only its
        ``S`` rows of the kernel.
        """
        S, A = self.S, self.A
        det = (pi == 1.0).sum(axis=1) == 1
        rows = np.arange(S) * A + pi.argmax(axis=1) if det.all() else np.arange(S * A)
        Q_rows = self.P2[rows] if self.worst is None else self.worst.worst_rows(V, rows)
        if det.all():
            return Q_rows
        return np.einsum("sa,sat->st", pi, Q_rows.reshape(S, A, S))


# --------------------------------------------------------------------------
# Public operators
# --------------------------------------------------------------------------


def worst_case_tv(P, V, radius) -> np.ndarray:
    r"""Worst-case expected value over a TV ball around every row of ``P``.

    .. math:: \sigma[s, a] = \min\{q \cdot V : q \in \Delta,\ \tfrac12\|q - P[s,a]\|_1 \le \rho[s,a]\}

    Parameters
    ----------
    P : array_like of shape (S, A, S)
    V : array_like of shape (S,)
    radius : float or array_like of shape (S, A)
        TV radius; 0 gives ``P[s, a] . V``, ``>= 1`` gives ``min V``.

    Returns
    -------
    ndarray of shape (S, A)
    """
    P = check_kernel(P, "P")
    S, A, _ = P.shape
    V = _check_values(V, S)
    rho = check_radius(radius, S, A)
    model = _TVModel(P, np.zeros((S, A)), 0.0, rho)
    return model.sigma(V, cached=False).reshape(S, A)


def q_values(P, R, gamma, V, radius=0.0) -> np.ndarray:
    """Robust action values ``R[s, a] + gamma * sigma[s, a](V)``, shape (S, A)."""
    P, R, gamma, rho = _check_mdp(P, R, gamma, radius)
    V = _check_values(V, P.shape[0])
    return _TVModel(P, R, gamma, rho).q(V, cached=False)


def bellman_operator(P, R, gamma, V, radius=0.0) -> np.ndarray:
    """The (robust) Bellman optimality operator ``(T V)(s) = max_a q(V)[s, a]``, shape (S,)."""
    return q_values(P, R, gamma, V, radius).max(axis=1)


def greedy_policy(P, R, gamma, V, radius=0.0) -> np.ndarray:
    """A policy greedy for ``V`` (first maximising action), shape (S,) int."""
    return q_values(P, R, gamma, V, radius).argmax(axis=1)


def performance(V) -> float:
    """State-average value ``(1/S) sum_s V(s)``, the paper's target performance."""
    V = as_float_array(V, "V", ndim=1)
    if V.size == 0:
        raise ValueError("V is empty; it needs one value per state")
    return float(V.mean())


# --------------------------------------------------------------------------
# Solvers
# --------------------------------------------------------------------------


def _best_value(q: np.ndarray) -> np.ndarray:
    """``q.max(axis=1)`` of an (S, A) array, shape (S,).

    A reduction along a short contiguous axis is slow in numpy (10 us for
    240 x 5, a fifth of a sweep); a running maximum over the few action
    columns takes 3.
    """
    if q.shape[1] > 8:
        return q.max(axis=1)
    best = q[:, 0].copy()
    for a in range(1, q.shape[1]):
        np.maximum(best, q[:, a], out=best)
    return best


def _residual(q: np.ndarray, V: np.ndarray) -> float:
    return float(np.abs(_best_value(q) - V).max())


def _improve(q: np.ndarray, pi: np.ndarray, margin: float) -> np.ndarray:
    """Greedy policy that keeps the incumbent action unless beaten by more than ``margin``."""
    best = q.argmax(axis=1)
    idx = np.arange(q.shape[0])
    keep = q[idx, pi] >= q[idx, best] - margin
    return np.where(keep, pi, best)


def _evaluate_exact(model: _TVModel, pi: np.ndarray, V0: np.ndarray, eps: float):
    """Robust value of policy ``pi`` ((S, A) probabilities) by adversary policy iteration.

    Starts from the adversary's best reply to ``V0``.  Returns
    ``(V, residual, solves, settled)`` with ``residual = ||T_pi V - V||_inf``;
    ``settled`` says the residual met ``eps`` or the adversary's reply stopped
    changing (then ``V`` is exact up to rounding).  Without robustness a
    single exact solve is the answer.
    """
    r_pi = (pi * model.R).sum(axis=1)
    eye = np.eye(model.S)
    Q = model.policy_kernel(V0, pi)
    for solves in range(1, _MAX_ADVERSARY_STEPS + 1):
        V = np.linalg.solve(eye - model.gamma * Q, r_pi)
        if not model.robust:
            return V, 0.0, solves, True
        Q_next = model.policy_kernel(V, pi)
        residual = float(np.abs(r_pi + model.gamma * (Q_next @ V) - V).max())
        # Settled, or the adversary's reply no longer changes (rounding floor).
        if residual <= eps or np.array_equal(Q_next, Q):
            return V, residual, solves, True
        Q = Q_next
    return V, residual, solves, False


# In exact arithmetic the value-iteration residual shrinks by gamma every
# sweep; this many sweeps without a new low mean rounding has taken over.
_STALL_SWEEPS = 20


def _value_iteration(model: _TVModel, V: np.ndarray, eps: float, budget: int):
    """Algorithm 1 from ``V``: sweep until ``||T V - V|| <= eps``, ``budget`` sweeps, or a stall.

    Returns ``(V, q(V), residual, sweeps)``.
    """
    q = model.q(V)
    TV = _best_value(q)
    residual = best = float(np.abs(TV - V).max())
    sweeps = since_best = 1
    while residual > eps and sweeps < budget and since_best <= _STALL_SWEEPS:
        V = TV
        q = model.q(V)
        TV = _best_value(q)
        residual = float(np.abs(TV - V).max())
        sweeps += 1
        since_best = 0 if residual < best else since_best + 1
        best = min(best, residual)
    return V, q, residual, sweeps


def _warn_not_converged(residual: float, tol: float, gamma: float, max_iter: int, exhausted: bool = True) -> None:
    bound = residual / (1 - gamma)
    if exhausted:
        why = f"stopped after max_iter = {max_iter} iterations"
        hint = "increase max_iter (or tol)"
    else:
        why = "stalled at the floating-point rounding level of these values"
        hint = f"a tol below about {bound:.1g} cannot be certified in double precision; raise tol"
    warnings.warn(
        f"planning {why} with Bellman residual {residual:.3g} > tol (1 - gamma) = {tol * (1 - gamma):.3g}; "
        f"the values are certified only to {bound:.3g} -- {hint}",
        RuntimeWarning,
        stacklevel=_caller_level(),
    )


def _caller_level() -> int:
    """``stacklevel`` that points a warning at the first frame outside this module."""
    frame, level = sys._getframe(1), 1
    while frame is not None and frame.f_code.co_filename == __file__:
        frame, level = frame.f_back, level + 1
    return level


def solve(P, R, gamma, radius=0.0, tol: float = 1e-8, max_iter: int = 10_000) -> PlanResult:
    """Optimal (TV-robust) values and a greedy policy, certified to ``tol``.

    Parameters
    ----------
    P : array_like of shape (S, A, S)
    R : array_like of shape (S, A)
    gamma : float in [0, 1)
    radius : float or array_like of shape (S, A)
        TV radius of the uncertainty set around each ``P[s, a]``; 0 is the
        ordinary MDP.
    tol : float > 0
        When ``converged``, ``||values - V*||_inf <= tol`` is guaranteed
        (``residual <= tol (1 - gamma)``).
    max_iter : int >= 1
        Budget of policy-improvement steps plus fallback sweeps.

    Returns
    -------
    PlanResult
        ``values`` (S,), ``policy`` (S,) int, ``iterations``, ``converged``,
        ``residual``, ``sweeps``, ``solves``.
    """
    P, R, gamma, rho = _check_mdp(P, R, gamma, radius)
    tol, max_iter = _check_stopping(tol, max_iter)
    model = _TVModel(P, R, gamma, rho)
    eps = tol * (1.0 - gamma)
    V = np.zeros(model.S)
    with _single_threaded_blas(model.S):
        if model.S > _MAX_STATES_FOR_SOLVES:
            V, q, residual, sweeps = _value_iteration(model, V, eps, max_iter)
            return _finish(V, q.argmax(axis=1), residual, sweeps, sweeps, 0, eps, tol, gamma, max_iter)
        return _policy_iteration(model, V, eps, tol, max_iter)


def _policy_iteration(model: _TVModel, V: np.ndarray, eps: float, tol: float, max_iter: int) -> PlanResult:
    """Robust (Hoffman--Karp) policy iteration from ``V``, value iteration if it stalls."""
    gamma, eye_A = model.gamma, np.eye(model.A)
    # Switch actions only for a gain that cannot be rounding, yet small enough
    # that "no switch" already implies the certificate.
    margin = eps / 4.0
    # Each exact evaluation moves V to a new ranking, so a cached worst kernel
    # would serve one policy kernel at most and cost more to build than that
    # saves: these sweeps go without the cache (value iteration below uses it).
    q = model.q(V, cached=False)
    pi = q.argmax(axis=1)
    seen = {pi.tobytes()}
    sweeps, solves, iterations = 1, 0, 0
    while iterations < max_iter:
        iterations += 1
        V_next, _, n, settled = _evaluate_exact(model, eye_A[pi], V, margin)
        solves += n
        q = model.q(V_next, cached=False)
        sweeps += 1
        residual = _residual(q, V_next)
        # Robust PI never lowers the value; if it does, rounding or an
        # unsettled evaluation has taken over.
        slack = max(eps, 1e-12 * float(np.abs(V).max()))
        regressed = iterations > 1 and bool((V_next < V - slack).any())
        V = V_next
        if residual <= eps:
            return _finish(V, _improve(q, pi, margin), residual, iterations, sweeps, solves,
                           eps, tol, gamma, max_iter)
        pi = _improve(q, pi, margin)
        if regressed or not settled or pi.tobytes() in seen:
            break  # stalled: let value iteration finish from the current iterate
        seen.add(pi.tobytes())
    budget = max_iter - iterations
    if budget > 0:
        V, q, residual, n = _value_iteration(model, V, eps, budget)
        iterations += n
        sweeps += n
        pi = q.argmax(axis=1)
    return _finish(V, pi, residual, iterations, sweeps, solves, eps, tol, gamma, max_iter)


def _finish(V, pi, residual, iterations, sweeps, solves, eps, tol, gamma, max_iter) -> PlanResult:
    converged = residual <= eps
    if not converged:
        _warn_not_converged(residual, tol, gamma, max_iter, exhausted=iterations >= max_iter)
    return PlanResult(np.array(V, dtype=np.float64), np.asarray(pi, dtype=np.int64), int(iterations),
                      bool(converged), float(residual), int(sweeps), int(solves))


def value_iteration(P, R, gamma, radius=0.0, tol: float = 1e-8, max_iter: int = 10_000) -> PlanResult:
    """Plain (robust) value iteration from ``V = 0`` -- the paper's Algorithm 1.

    Same inputs, certificate and result as :func:`solve`; kept as the simple
    reference solver (one sweep per iteration, about
    ``log(tol (1 - gamma) / span) / log(gamma)`` sweeps).
    """
    P, R, gamma, rho = _check_mdp(P, R, gamma, radius)
    tol, max_iter = _check_stopping(tol, max_iter)
    model = _TVModel(P, R, gamma, rho)
    eps = tol * (1.0 - gamma)
    with _single_threaded_blas(model.S):
        V, q, residual, sweeps = _value_iteration(model, np.zeros(model.S), eps, max_iter)
    return _finish(V, q.argmax(axis=1), residual, sweeps, sweeps, 0, eps, tol, gamma, max_iter)


def evaluate(policy, P, R, gamma, radius=0.0, tol: float = 1e-10, max_iter: int = 100_000) -> np.ndarray:
    """Value of a policy: exact linear solve, or its robust value over the TV ball.

    Parameters
    ----------
    policy : array_like of shape (S,) int, or (S, A) action probabilities
    P : array_like of shape (S, A, S)
    R : array_like of shape (S, A)
    gamma : float in [0, 1)
    radius : float or array_like of shape (S, A)
        0: ``V = (I - gamma P_pi)^{-1} r_pi``.  Otherwise the robust value
        ``V = r_pi + gamma sum_a pi(a|s) sigma[s, a](V)`` (the paper's
        Algorithm 2), computed by adversary policy iteration and certified by
        ``||T_pi V - V||_inf <= tol (1 - gamma)``; value iteration takes over
        if that stalls.
    tol : float > 0
        Bound on the error of the robust value (the linear solve is exact).
    max_iter : int >= 1
        Sweep budget of the fallback iteration.

    Returns
    -------
    ndarray of shape (S,)
    """
    P, R, gamma, rho = _check_mdp(P, R, gamma, radius)
    tol, max_iter = _check_stopping(tol, max_iter)
    S, A = P.shape[:2]
    pi = check_policy(policy, S, A)
    model = _TVModel(P, R, gamma, rho)
    with _single_threaded_blas(S):
        return _evaluate(model, pi, tol, max_iter)


def _evaluate(model: _TVModel, pi: np.ndarray, tol: float, max_iter: int) -> np.ndarray:
    S, A, gamma = model.S, model.A, model.gamma
    eps = tol * (1.0 - gamma)
    if S <= _MAX_STATES_FOR_SOLVES:
        V, residual, _, _ = _evaluate_exact(model, pi, np.zeros(S), eps)
        if residual <= eps:
            return V
    else:
        V, residual = np.zeros(S), np.inf
    r_pi = (pi * model.R).sum(axis=1)
    best, since_best = np.inf, 0
    for sweep in range(1, max_iter + 1):  # noqa: B007 (read after the loop)
        V_next = r_pi + gamma * (pi * model.sigma(V).reshape(S, A)).sum(axis=1)
        residual = float(np.abs(V_next - V).max())
        V = V_next
        if residual <= eps:
            return V
        since_best = 0 if residual < best else since_best + 1
        best = min(best, residual)
        if since_best > _STALL_SWEEPS:
            break
    _warn_not_converged(residual, tol, gamma, max_iter, exhausted=sweep >= max_iter)
    return V


_EXTRAS = {"trace": "ibe_core._trace", "Trace": "ibe_core._trace", "adversary": "ibe_core._adversary",
           "Adversary": "ibe_core._adversary"}


def __getattr__(name: str):
    # The step-by-step views build on the solvers above, so they load on first use (PEP 562, no import cycle).
    if name in _EXTRAS:
        import importlib

        return getattr(importlib.import_module(_EXTRAS[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
