r"""The TV worst case of every pair of a kernel, in the layout the planning sweeps want.

:class:`TVModel` holds a validated MDP flattened to ``(S*A, S)`` rows;
:class:`TVWorstCase` computes

.. math:: \sigma_{s,a}(V) = \min \{ q \cdot V : q \in \Delta,\ \tfrac12 \|q - P[s, a]\|_1 \le \rho[s, a] \}

for every pair at once: move up to ``rho`` of mass away from the
highest-valued next states, highest first, onto a lowest-valued one.  One
sort of ``V`` serves every pair, and only the top ``K`` next states in ``V``
order are visited, ``K`` being the depth at which every row's running mass
reaches its radius (found by doubling from the last depth and bisecting
down).  Ranks above the first one where some row is capped are folded into
the pass over the kernel (see :meth:`TVWorstCase.sweep`).

The worst kernel ``Q`` (all pairs) depends on ``V`` only through its
ranking, so iterations keep it (exact -- ties included -- by the argument in
:class:`TVWorstCase`): a sweep whose ranking has not changed is ``Q V`` plus
about ``2 S`` comparisons.  ``Q`` is built the second time in a row a
ranking is seen.  Measured costs are in ``docs/speed.md``.

Inputs are trusted: :mod:`ibe_core.planning` validates them.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from ibe_core._planning import dense_tv_jit
from ibe_core._planning.sparse_tv import SparseTVWorstCase, policy_rows, wide_indices
from ibe_core.kernels import is_sparse, rows_of, shape_of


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

    The conditions (i)-(iii) of :class:`TVWorstCase`: every top-``f`` rank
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


class TVWorstCase:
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

    def restricted(self, pairs: np.ndarray):
        """The same worst case on the rows ``pairs`` only (e.g. those a policy uses)."""
        return TVWorstCase(self.P2[pairs], self.rho[pairs])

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
        order = np.argsort(-V, kind="stable")
        k_start = min(self.S, max(self._k_hint, 1))
        if dense_tv_jit.worst_rows(Q, order, rho_rows, k_start) is not None:
            return Q  # the same rows, compiled
        return self._worst_rows_numpy(Q, order, rho_rows, k_start)

    def _worst_rows_numpy(self, Q: np.ndarray, order: np.ndarray, rho_rows: np.ndarray, K: int) -> np.ndarray:
        """:meth:`worst_rows` in numpy from the depth ``K`` on (the twin of :mod:`.dense_tv_jit`), ``Q`` in place."""
        rho = rho_rows[:, None]
        S = self.S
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


class TVModel:
    """A validated MDP in the layout the sweeps want; ``worst`` is its TV worst case (None if not robust).

    ``P`` is a dense ``(S, A, S)`` kernel or a CSR ``(S*A, S)`` one; ``P2``
    is its ``(S*A, S)`` row view either way, and every product below is an
    ndarray or CSR product accordingly.
    """

    def __init__(self, P, R: np.ndarray, gamma: float, rho: np.ndarray):
        S, A = shape_of(P)
        self.S, self.A = S, A
        self.sparse = is_sparse(P)
        self.P2 = wide_indices(rows_of(P)) if self.sparse else rows_of(P)
        self.R = R
        self.r_flat = R.reshape(S * A)
        self.gamma = gamma
        # A TV ball of radius >= 1 is the whole simplex.
        self.rho = np.minimum(rho.reshape(S * A), 1.0)
        self.robust = bool((self.rho > 0).any())
        engine = SparseTVWorstCase if self.sparse else TVWorstCase
        self.worst = engine(self.P2, self.rho) if self.robust else None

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

    def action_kernel(self, V: np.ndarray, actions: np.ndarray):
        """The adversary's reply to ``V`` under the deterministic policy ``actions`` (S,): (S, S), dense or CSR."""
        rows = np.arange(self.S) * self.A + actions
        if self.worst is not None:
            return self.worst.worst_rows(V, rows)
        return policy_rows(self.P2, rows) if self.sparse else self.P2[rows]

    def policy_kernel(self, V: np.ndarray, pi: np.ndarray):
        """The adversary's best reply to ``V`` under policy ``pi``: ``Q_pi`` of shape (S, S), dense or CSR.

        ``pi`` is (S, A) action probabilities; a one-hot policy needs only its
        ``S`` rows of the kernel.
        """
        S, A = self.S, self.A
        if bool(((pi == 1.0).sum(axis=1) == 1).all()):
            return self.action_kernel(V, pi.argmax(axis=1))
        rows = np.arange(S * A)
        Q_rows = self.P2 if self.worst is None else self.worst.worst_rows(V, rows)
        if self.sparse:  # sum_a pi(a|s) Q[s*A + a] as one product with the (S, S*A) policy matrix
            mix = sp.csr_array((pi.ravel(), np.arange(S * A), np.arange(0, S * A + 1, A)), shape=(S, S * A))
            return type(Q_rows)(mix @ Q_rows)
        return np.einsum("sa,sat->st", pi, Q_rows.reshape(S, A, S))
