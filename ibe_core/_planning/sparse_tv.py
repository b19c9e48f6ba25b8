r"""The TV worst case of every row of a sparse (CSR) kernel, in ``O(nnz)`` per sweep.

For a row ``p`` with support ``J`` and values ``V`` the worst case over the
TV ball of radius ``rho``

.. math:: \sigma = \min \{ q \cdot V : q \in \Delta,\ \tfrac12 \|q - p\|_1 \le \rho \}

moves up to ``rho`` of mass away from the highest-valued states of ``J``,
highest first, onto a lowest-valued state *of the whole space*
(:mod:`ibe_core._planning.tv` has the argument).  So a sparse row needs only
its own support plus ``argmin V``: its worst row has support ``J ∪ {argmin
V}``, and nothing of size ``S`` is formed per row.

How the mass is found without sorting.  The compiled kernel
(:func:`removed_mass`, numba, ``cache=True``; ``IBE_LAB_NO_JIT=1`` turns it
off) walks each row: it picks
the highest-valued entry not yet emptied, takes ``min(p_j, rho left)`` from
it and stops once ``rho`` is moved -- a couple of picks for a Garnet row, a
sort of the row when more than :data:`MAX_PICKS` are needed.  Its numpy
twin (:func:`removed_mass_numpy`, the reference, and the path without
numba) *peels* the rows instead: at each depth,
every row still short of its radius finds the highest value among its
entries not yet emptied (a segmented maximum), empties that group of equal
values as far as its remaining radius allows (sharing the amount in
proportion to the entries' masses -- they have one value, so any split
gives the same ``q . V``), and drops out once it has moved ``rho`` or has
nothing left above ``min V``.  Depth ``d`` works on the rows still active
only; a Garnet row of five entries at ``rho = 0.1`` is done after one or two
peels.  Rows still active after :data:`MAX_PEELS` depths (long rows of tiny
masses) are finished by sorting their remaining entries once.  With ``w``
the mass taken from each entry,

``sigma = (P - W) V + (sum_j w_j) min V``

-- one CSR product.  Entries valued ``min V`` are never peeled (moving
their mass changes nothing), and stored zeros hold no mass.

Why no cached ranking here.  Checking that a cached worst case still holds
(the emptied entries above the partly emptied one, above the rest) costs the
same few passes over the entries as peeling afresh, so a sweep always peels.
The cache of the dense engine survives in the solvers' partial evaluations,
which apply one fixed worst policy kernel ``Q_pi`` as a CSR product.

Inputs are trusted: :mod:`ibe_core.planning` validates them.
"""
from __future__ import annotations

import numpy as np

from ibe_core._numba import Kernels, numba_or_none
from ibe_core.kernels import row_ids, segment_cumsum

#: Peeling depths before the rows still short of their radius are sorted.
MAX_PEELS = 8
#: Picks of the compiled kernel in one row before it sorts the rest of the row.
MAX_PICKS = 16


def removed_mass(P2, V: np.ndarray, rho: np.ndarray) -> np.ndarray:
    """Mass ``w`` the adversary takes from each stored entry of ``P2``, shape (nnz,) (compiled when possible).

    Same contract as :func:`removed_mass_numpy`; among entries of equal value
    it empties the first (lowest column) first, where the twin shares.
    """
    compiled = _compiled()
    if compiled is None:
        return removed_mass_numpy(P2, V, rho)
    P2 = wide_indices(P2)
    w = np.zeros(P2.data.shape[0])
    compiled["walk"](P2.data, P2.indices, P2.indptr, rho, V, float(V.min()), w)
    return w


def sigma_rows(P2, V: np.ndarray, rho: np.ndarray) -> np.ndarray:
    """``sigma`` of every row of ``P2``, shape (N,): ``P V`` minus what the adversary's moves cost."""
    compiled = _compiled()
    if compiled is None:
        w = removed_mass_numpy(P2, V, rho)
        moved = np.bincount(row_ids(P2.indptr), weights=w, minlength=P2.shape[0])
        kept = P2.__class__((P2.data - w, P2.indices, P2.indptr), shape=P2.shape, copy=False)
        kept.has_canonical_format = True  # the structure of P2
        return kept @ V + moved * V.min()
    P2 = wide_indices(P2)
    out = np.empty(P2.shape[0])
    longest = int(np.diff(P2.indptr).max(initial=0))
    compiled["sigma"](P2.data, P2.indices, P2.indptr, rho, V, float(V.min()), np.zeros(longest), out)
    return out


# The compiled kernels (numba, nopython).  ``_greedy_row`` writes the mass taken
# from entry ``e`` of the row ``start:stop`` to ``w[base + e - start]`` (zero on
# entry) and returns ``sum w (V - vmin)``, what the moves cost.


def _greedy_row(data, indices, start, stop, left, V, vmin, w, base):  # pragma: no cover - compiled
    gain = 0.0
    picks = 0
    while left > 0.0:
        if picks == MAX_PICKS:
            return gain + _sort_rest(data, indices, start, stop, left, V, vmin, w, base)
        best, pick = vmin, -1
        for e in range(start, stop):
            if w[base + e - start] == 0.0 and data[e] > 0.0 and V[indices[e]] > best:
                best, pick = V[indices[e]], e
        if pick < 0:
            break
        take = data[pick] if data[pick] < left else left
        w[base + pick - start] = take
        gain += take * (best - vmin)
        left -= take
        picks += 1
    return gain


def _sort_rest(data, indices, start, stop, left, V, vmin, w, base):  # pragma: no cover - compiled
    """Finish a long row: its entries not yet taken, by decreasing value."""
    n = stop - start
    keys = np.empty(n)
    for i in range(n):
        v = V[indices[start + i]]
        free = w[base + i] == 0.0 and data[start + i] > 0.0 and v > vmin
        keys[i] = -v if free else np.inf
    gain = 0.0
    for i in np.argsort(keys, kind="mergesort"):
        if left <= 0.0 or keys[i] == np.inf:
            break
        take = data[start + i] if data[start + i] < left else left
        w[base + i] = take
        gain += take * (-keys[i] - vmin)
        left -= take
    return gain


def _top_entry(data, indices, start, stop, V, vmin, skip):  # pragma: no cover - compiled
    """``(p . V, value, entry)``: a row's expected value and its first highest-valued entry above ``vmin``.

    The entry ``skip`` is passed over (-1: none); the selects are branch-free, which
    matters here: which entry wins is data, and a mispredicted branch costs more than the entry.
    """
    total, best, pick = 0.0, vmin, -1
    for e in range(start, stop):
        v = V[indices[e]]
        p = data[e]
        total += p * v
        better = (p > 0.0) & (v > best) & (e != skip)
        pick = e if better else pick
        best = v if better else best
    return total, best, pick


def _row_moves(data, indices, start, stop, left, V, vmin, w, base):  # pragma: no cover - compiled
    """The greedy of one row; returns ``(p . V, cost)`` and writes the taken masses to ``w`` (see :func:`_greedy_row`).

    The top entry alone covers the radius in most rows, the top two in most of
    the others; :func:`_after_two` goes on for the rest.
    """
    total, best, pick = _top_entry(data, indices, start, stop, V, vmin, -1)
    if left <= 0.0 or pick < 0:
        return total, 0.0
    p = data[pick]
    w[base + pick - start] = min(p, left)
    if p >= left:
        return total, left * (best - vmin)
    cost, left = p * (best - vmin), left - p
    _, best2, pick2 = _top_entry(data, indices, start, stop, V, vmin, pick)
    if pick2 < 0:
        return total, cost
    p2 = data[pick2]
    w[base + pick2 - start] = min(p2, left)
    if p2 >= left:
        return total, cost + left * (best2 - vmin)
    return total, cost + p2 * (best2 - vmin) + _greedy_row(data, indices, start, stop, left - p2, V, vmin, w, base)


def _walk_rows(data, indices, indptr, rho, V, vmin, w):  # pragma: no cover - compiled
    for r in range(indptr.shape[0] - 1):
        _row_moves(data, indices, indptr[r], indptr[r + 1], rho[r], V, vmin, w, indptr[r])


def _after_two(data, indices, start, stop, left, V, vmin, scratch, pick, pick2):  # pragma: no cover - compiled
    """Cost of the greedy beyond a row's two top entries ``pick``, ``pick2`` (both emptied), ``left`` to move."""
    for i in range(stop - start):
        scratch[i] = 0.0
    scratch[pick - start] = data[pick]
    scratch[pick2 - start] = data[pick2]
    return _greedy_row(data, indices, start, stop, left, V, vmin, scratch, 0)


def _sigma_rows(data, indices, indptr, rho, V, vmin, scratch, out):  # pragma: no cover - compiled
    # _row_moves without its writes, spelled out: it is the hot loop, and measured several
    # times faster than calling _row_moves (whose stores and calls keep it from compiling tight)
    for r in range(indptr.shape[0] - 1):
        start, stop, left = indptr[r], indptr[r + 1], rho[r]
        total, best, pick = _top_entry(data, indices, start, stop, V, vmin, -1)
        if left > 0.0 and pick >= 0:
            p = data[pick]
            total -= min(p, left) * (best - vmin)
            if p < left:
                left -= p
                _, best2, pick2 = _top_entry(data, indices, start, stop, V, vmin, pick)
                if pick2 >= 0:
                    p2 = data[pick2]
                    total -= min(p2, left) * (best2 - vmin)
                    if p2 < left:
                        total -= _after_two(data, indices, start, stop, left - p2, V, vmin, scratch, pick, pick2)
        out[r] = total


def _worst_rows(data, indices, indptr, rows, rho, V, vmin, low, scratch,
                out_ptr, out_data, out_cols):  # pragma: no cover - compiled
    """Rows ``rows`` of the worst kernel: each row's kept mass, and the moved mass at column ``low``."""
    pos = 0
    for i in range(rows.shape[0]):
        r = rows[i]
        start, stop = indptr[r], indptr[r + 1]
        for j in range(stop - start):
            scratch[j] = 0.0
        _row_moves(data, indices, start, stop, rho[r], V, vmin, scratch, 0)
        moved, has_low = 0.0, False
        for j in range(stop - start):
            moved += scratch[j]
            has_low = has_low or indices[start + j] == low
        pending = moved > 0.0 and not has_low
        out_ptr[i] = pos
        for j in range(stop - start):
            col = indices[start + j]
            if pending and col > low:
                out_data[pos], out_cols[pos] = moved, low
                pos += 1
                pending = False
            kept = data[start + j] - scratch[j]
            out_data[pos], out_cols[pos] = kept + moved if col == low else kept, col
            pos += 1
        if pending:
            out_data[pos], out_cols[pos] = moved, low
            pos += 1
    out_ptr[rows.shape[0]] = pos


def _policy_sweep(data, indices, indptr, r, gamma, V, out):  # pragma: no cover - compiled
    """``out = r + gamma Q V`` for a CSR ``Q``; returns ``span(out - V)``."""
    lo, hi = np.inf, -np.inf
    for i in range(indptr.shape[0] - 1):
        total = 0.0
        for e in range(indptr[i], indptr[i + 1]):
            total += data[e] * V[indices[e]]
        out[i] = r[i] + gamma * total
        change = out[i] - V[i]
        lo = min(lo, change)
        hi = max(hi, change)
    return hi - lo


def policy_sweep(Q, r: np.ndarray, gamma: float, V: np.ndarray) -> tuple[np.ndarray, float]:
    """One partial-evaluation sweep on a CSR policy kernel: ``(r + gamma Q V, span of its change)``.

    Compiled when possible: these sweeps are short, and scipy's per-product
    overhead (about 20 µs) would otherwise cost more than the product on a
    few thousand states.
    """
    compiled = _compiled()
    if compiled is None:
        out = Q @ V
        out *= gamma
        out += r
        change = out - V
        return out, float(change.max() - change.min())
    Q = wide_indices(Q)
    out = np.empty(Q.shape[0])
    return out, float(compiled["policy"](Q.data, Q.indices, Q.indptr, r, gamma, V, out))


def _compile():
    """The numba kernels (cached on disk), or None without numba or with ``IBE_LAB_NO_JIT=1``."""
    numba = numba_or_none()
    if numba is None:
        return None
    jit = numba.njit(cache=True, nogil=True)
    inline = numba.njit(inline="always")  # the per-row scan: a call per row would cost more than the row
    global _greedy_row, _sort_rest, _top_entry, _row_moves, _after_two
    _sort_rest = jit(_sort_rest)
    _greedy_row = jit(_greedy_row)
    _after_two = jit(_after_two)
    _top_entry = inline(_top_entry)
    _row_moves = jit(_row_moves)
    kernels = {"walk": jit(_walk_rows), "sigma": jit(_sigma_rows), "worst": jit(_worst_rows),
               "policy": jit(_policy_sweep)}
    try:  # compile now, on a one-state kernel: a failure means numpy from here on
        one, ptr, index = np.ones(1), np.array([0, 1]), np.zeros(1, dtype=np.int64)
        frozen = np.ones(1)
        frozen.flags.writeable = False  # (kernels are often read-only: numba types them apart)
        for data in (one, frozen):
            kernels["walk"](data, index, ptr, one, one, 0.0, np.zeros(1))
            kernels["sigma"](data, index, ptr, one, one, 0.0, np.zeros(1), np.zeros(1))
            kernels["worst"](data, index, ptr, index, one, one, 0.0, 0, np.zeros(1), np.zeros(2, dtype=np.int64),
                             np.zeros(2), np.zeros(2, dtype=np.int64))
            kernels["policy"](data, index, ptr, one, 0.5, one, np.zeros(1))
    except Exception:  # pragma: no cover - numba installed but unable to compile here
        return None
    return kernels


def removed_mass_numpy(P2, V: np.ndarray, rho: np.ndarray) -> np.ndarray:
    """Mass ``w`` the adversary takes from each stored entry of ``P2``, shape (nnz,).

    Parameters
    ----------
    P2 : CSR of shape (N, S), canonical, rows summing to 1
    V : ndarray of shape (S,)
    rho : ndarray of shape (N,), in [0, 1]

    Returns
    -------
    ndarray of shape (nnz,)
        ``0 <= w <= p`` entrywise; each row's ``w`` sums to ``min(rho, mass above min V)``.
    """
    data, indptr = P2.data, P2.indptr
    vals = V[P2.indices]
    w = np.zeros(data.shape[0])
    # entries worth emptying: mass valued above the minimum
    avail = (data > 0) & (vals > V.min())
    remaining = rho.astype(np.float64, copy=True)
    rows = np.flatnonzero((remaining > 0) & (np.diff(indptr) > 0))
    for _ in range(MAX_PEELS):
        if not rows.size:
            return w
        entries, starts, seg = _segments(indptr, rows)
        live = avail[entries]
        masked = np.where(live, vals[entries], -np.inf)
        top_value = np.maximum.reduceat(masked, starts)
        top = live & (masked == top_value[seg])
        group_mass = np.add.reduceat(np.where(top, data[entries], 0.0), starts)
        take = np.minimum(group_mass, remaining[rows])
        with np.errstate(invalid="ignore", divide="ignore"):
            share = np.where(group_mass > 0, take / group_mass, 0.0)  # exactly 1 for an emptied group
        hit = entries[top]
        w[hit] = data[hit] * share[seg[top]]
        avail[hit] = False
        remaining[rows] -= take
        rows = rows[(remaining[rows] > 0) & (group_mass > 0)]
    if rows.size:
        _finish_by_sorting(P2, vals, avail, remaining, rows, w)
    return w


def _segments(indptr: np.ndarray, rows: np.ndarray):
    """The stored entries of ``rows`` (in row order), where each row's run starts, and each entry's run."""
    lengths = indptr[rows + 1] - indptr[rows]
    starts = np.zeros(rows.size, dtype=np.int64)
    np.cumsum(lengths[:-1], out=starts[1:])
    seg = np.repeat(np.arange(rows.size), lengths)
    entries = np.arange(int(lengths.sum())) - starts[seg] + indptr[rows][seg]
    return entries, starts, seg


def _finish_by_sorting(P2, vals, avail, remaining, rows, w) -> None:
    """The greedy on the available entries of ``rows``, sorted by decreasing value (writes ``w``)."""
    entries, _, seg = _segments(P2.indptr, rows)
    keep = avail[entries]
    entries, seg = entries[keep], seg[keep]
    order = np.lexsort((-vals[entries], seg))
    entries, seg = entries[order], seg[order]
    sub_ptr = np.zeros(rows.size + 1, dtype=np.int64)
    np.cumsum(np.bincount(seg, minlength=rows.size), out=sub_ptr[1:])
    p = P2.data[entries]
    before = segment_cumsum(p, sub_ptr) - p
    w[entries] = np.clip(remaining[rows][seg] - before, 0.0, p)


def wide_indices(P2):
    """A CSR matrix with 64-bit indices (the compiled sweeps are built for those; 32-bit ones are copied once)."""
    if P2.indices.dtype == np.int64 and P2.indptr.dtype == np.int64:
        return P2
    out = P2.__class__((P2.data, P2.indices, P2.indptr), shape=P2.shape, copy=False)  # shares the values
    # set, not passed to the constructor: scipy narrows the index arrays it is given back to 32 bits
    out.indices, out.indptr = P2.indices.astype(np.int64), P2.indptr.astype(np.int64)
    out.has_canonical_format = True  # the same (checked, canonical) structure
    return out


class SparseTVWorstCase:
    """The TV worst case of every row of one CSR kernel (the sparse twin of :class:`~ibe_core._planning.TVWorstCase`).

    ``P2`` (N, S) canonical CSR rows, ``rho`` (N,) radii in [0, 1], some > 0.
    """

    def __init__(self, P2, rho: np.ndarray):
        self.P2, self.rho, self.S = wide_indices(P2), rho, P2.shape[1]
        self.builds = 0  # worst kernels built (a benchmark figure, as for the dense engine)

    def restricted(self, pairs: np.ndarray):
        """The same worst case on the rows ``pairs`` only (e.g. those a policy uses)."""
        return SparseTVWorstCase(self.P2[pairs], self.rho[pairs])

    def sweep(self, V: np.ndarray, build: bool = False) -> np.ndarray:
        """``sigma`` of every row, shape (N,) (``build`` is accepted for the dense engine's interface)."""
        return sigma_rows(self.P2, V, self.rho)

    def sigma(self, V: np.ndarray) -> np.ndarray:
        """``sigma`` of every row, shape (N,): a sweep (see the module docstring on caching)."""
        return self.sweep(V)

    def worst_rows(self, V: np.ndarray, rows: np.ndarray):
        """Worst-case rows of the pairs ``rows``, CSR of shape (len(rows), S), support ``J ∪ {argmin V}``.

        Each row keeps its entries (emptied ones as stored zeros) and gains
        ``argmin V`` at its place in column order, unless it holds it already.
        """
        self.builds += 1
        compiled = _compiled()
        if compiled is None:
            return _worst_rows_numpy(self.P2, self.rho, V, rows)
        P2, n = self.P2, rows.size
        size = int((P2.indptr[rows + 1] - P2.indptr[rows]).sum()) + n
        out_ptr, out_data, out_cols = np.empty(n + 1, dtype=np.int64), np.empty(size), np.empty(size, dtype=np.int64)
        longest = int(np.diff(P2.indptr).max(initial=0))
        compiled["worst"](P2.data, P2.indices, P2.indptr, rows.astype(np.int64), self.rho, V, float(V.min()),
                           int(np.argmin(V)), np.zeros(longest), out_ptr, out_data, out_cols)
        end = int(out_ptr[-1])
        Q = P2.__class__((out_data[:end], out_cols[:end], out_ptr), shape=(n, self.S), copy=False)
        Q.has_canonical_format = True  # columns ascend in every row, none repeated
        return Q


def policy_rows(P2, rows: np.ndarray):
    """Rows ``rows`` of a CSR matrix, CSR of shape (len(rows), S) (scipy's row gather is as fast as a compiled one)."""
    return wide_indices(P2[rows])


def _worst_rows_numpy(P2, rho_all, V: np.ndarray, rows: np.ndarray):
    """:meth:`SparseTVWorstCase.worst_rows` without numba (the same rows, built by vectorised scatters)."""
    sub = P2[rows]
    w = removed_mass_numpy(sub, V, rho_all[rows])
    n, low = rows.size, int(np.argmin(V))
    row_of = row_ids(sub.indptr)
    moved = np.bincount(row_of, weights=w, minlength=n)
    kept = sub.data - w
    has_low = sub.indices == low
    kept[has_low] += moved[row_of[has_low]]
    add = moved > 0
    add[row_of[has_low]] = False
    lengths = np.diff(sub.indptr) + add
    indptr = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(lengths, out=indptr[1:])
    # old entries move by their row's offset, one more if the new entry goes before them
    pos = np.arange(sub.nnz) + (indptr[:-1] - sub.indptr[:-1])[row_of] + (add[row_of] & (sub.indices > low))
    data = np.empty(int(indptr[-1]))
    cols = np.empty(int(indptr[-1]), dtype=np.int64)
    data[pos], cols[pos] = kept, sub.indices
    new = np.flatnonzero(add)
    before = np.bincount(row_of[sub.indices < low], minlength=n)[new]
    data[indptr[new] + before], cols[indptr[new] + before] = moved[new], low
    Q = P2.__class__((data, cols, indptr), shape=(n, P2.shape[1]), copy=False)
    Q.has_canonical_format = True  # columns ascend in every row, none repeated
    return Q


_KERNELS = Kernels(_compile)


def _compiled():
    """The compiled kernels, built on first use (numba loads only when a sparse robust sweep needs it)."""
    return _KERNELS.get()


def warm() -> bool:
    """Load (or compile) the kernels now; whether they run here."""
    return _KERNELS.warm() is not None
