"""Extremely randomised regression trees, grown only where a prediction is asked for.

The trees are those of Geurts et al. (2006) as scikit-learn's
``ExtraTreesRegressor`` grows them by default (``max_features=1.0``, no
bootstrap, ``min_samples_split=2``): at a node, every feature that is not
constant over the node's rows gets one threshold drawn uniformly between its
minimum and maximum there (rows with ``x <= threshold`` go left), the
features are tried in a random order, and the candidate with the largest
weighted squared-error reduction wins (the proxy
``S_L^2 / W_L + S_R^2 / W_R`` of weighted target sums ``S`` and weights
``W``); a candidate leaving fewer than ``min_leaf`` rows on a side is
skipped.  A node is a leaf when it holds fewer than ``2 * min_leaf`` rows,
when its targets are all equal (scikit-learn stops at a weighted variance
below machine epsilon instead) or when no candidate is admissible; its value
is the weighted mean of its targets (the common target if all are equal).

Two things make :func:`forest_predict` cheap where fitted Q-iteration calls it.

* A prediction depends only on the nodes on the query's path, so a tree is
  grown only where some query point goes: a node no query reaches is never
  split.  For this to change nothing, every node draws its random numbers
  from a stream keyed by its *path* (root key per tree, child key from the
  parent's), not from one sequential generator, so skipping a subtree leaves
  every other node's draws as they were.  :func:`reference_predict` grows
  each tree in full and then routes the queries down it, with the same keyed
  draws: the obviously-correct twin, equal to the last bit (a test compares
  them on random instances).
* The whole forest is one compiled call (numba, ``cache=True``).

The draws are splitmix64 values of ``key + (i + 1) * golden`` for the
``i``-th draw of a node; the first ``F - 1`` shuffle the features
(Fisher-Yates), draw ``F - 1 + f`` is the threshold of feature ``f``.
These are not scikit-learn's random numbers, so a forest here and one there
agree in distribution, not draw by draw (a test compares their means).
"""
from __future__ import annotations

import numpy as np
from numba import njit

from ibe_core._numba import Kernels

#: A feature is constant over a node if its range there is at most this (scikit-learn's FEATURE_THRESHOLD).
FEATURE_THRESHOLD = 1e-7
_GOLDEN = 0x9E3779B97F4A7C15
_MIX1 = 0xBF58476D1CE4E5B9
_MIX2 = 0x94D049BB133111EB
_MASK = (1 << 64) - 1
_UNIT = 2.0 ** -53


# --------------------------------------------------------------------------- keyed random numbers


@njit(cache=True)
def _mix(x):
    x = (x ^ (x >> np.uint64(30))) * np.uint64(_MIX1)
    x = (x ^ (x >> np.uint64(27))) * np.uint64(_MIX2)
    return x ^ (x >> np.uint64(31))


@njit(cache=True)
def _draw(key, i):
    """The ``i``-th uniform number in [0, 1) of the node with ``key``."""
    return float(_mix(key + np.uint64(i + 1) * np.uint64(_GOLDEN)) >> np.uint64(11)) * _UNIT


@njit(cache=True)
def _root_key(seed, tree):
    return _mix(np.uint64(seed) + np.uint64(tree + 1) * np.uint64(_MIX1))


@njit(cache=True)
def _child_key(key, side):
    return _mix(key ^ (np.uint64(side + 1) * np.uint64(_GOLDEN)))


def _py_mix(x: int) -> int:
    x = ((x ^ (x >> 30)) * _MIX1) & _MASK
    x = ((x ^ (x >> 27)) * _MIX2) & _MASK
    return x ^ (x >> 31)


def _py_draw(key: int, i: int) -> float:
    return float(_py_mix((key + (i + 1) * _GOLDEN) & _MASK) >> 11) * _UNIT


def _py_root_key(seed: int, tree: int) -> int:
    return _py_mix((seed + (tree + 1) * _MIX1) & _MASK)


def _py_child_key(key: int, side: int) -> int:
    return _py_mix(key ^ (((side + 1) * _GOLDEN) & _MASK))


# --------------------------------------------------------------------------- compiled forest


@njit(cache=True)
def _best_split(XT, y, w, rows, lo, hi, key, min_leaf, order, vals):
    """``(feature, threshold)`` of the node holding ``rows[lo:hi]``; feature -1 if no split is admissible.

    ``XT`` is the transposed input ``(F, n)``; ``order`` (F,) and ``vals`` (n,) are scratch space.
    """
    F = XT.shape[0]
    for f in range(F):
        order[f] = f
    for j in range(F - 1, 0, -1):  # Fisher-Yates with the node's first F - 1 draws
        k = int(_draw(key, F - 1 - j) * (j + 1))
        order[j], order[k] = order[k], order[j]
    w_all = 0.0
    s_all = 0.0
    for i in range(lo, hi):
        w_all += w[rows[i]]
        s_all += w[rows[i]] * y[rows[i]]
    best_f, best_t, best = -1, 0.0, -np.inf
    m = hi - lo
    for t in range(F):
        f = order[t]
        mn, mx = np.inf, -np.inf
        for i in range(m):
            x = XT[f, rows[lo + i]]
            vals[i] = x
            mn = min(mn, x)
            mx = max(mx, x)
        if mx <= mn + FEATURE_THRESHOLD:
            continue
        thr = mn + _draw(key, F - 1 + f) * (mx - mn)
        if thr == mx:
            thr = mn
        n_left, w_left, s_left = 0, 0.0, 0.0
        for i in range(m):
            if vals[i] <= thr:
                r = rows[lo + i]
                n_left += 1
                w_left += w[r]
                s_left += w[r] * y[r]
        if n_left < min_leaf or m - n_left < min_leaf:
            continue
        w_right, s_right = w_all - w_left, s_all - s_left
        proxy = s_left * s_left / w_left + s_right * s_right / w_right
        if proxy > best:
            best_f, best_t, best = f, thr, proxy
    return best_f, best_t


@njit(cache=True)
def _leaf_value(y, w, rows, lo, hi):
    """``(all equal, value)``: whether the node's targets are all equal, and their (weighted) mean."""
    w_sum, s_sum, equal = 0.0, 0.0, True
    first = y[rows[lo]]
    for i in range(lo, hi):
        r = rows[i]
        w_sum += w[r]
        s_sum += w[r] * y[r]
        equal = equal and y[r] == first
    return equal, first if equal else s_sum / w_sum


@njit(cache=True)
def _partition(idx, lo, hi, col, thr, buf, MT):
    """Stable partition of ``idx[lo:hi]`` by ``MT[col, idx] <= thr``; returns the split point."""
    k = lo
    m = 0
    for i in range(lo, hi):
        if MT[col, idx[i]] <= thr:
            idx[k] = idx[i]
            k += 1
        else:
            buf[m] = idx[i]
            m += 1
    for i in range(m):
        idx[k + i] = buf[i]
    return k


@njit(cache=True)
def _forest(XT, y, w, XqT, n_trees, seed, min_leaf):
    F, n = XT.shape
    nq = XqT.shape[1]
    out = np.zeros(nq)
    rows = np.empty(n, np.int64)
    queries = np.empty(nq, np.int64)
    buf = np.empty(max(n, nq), np.int64)
    order = np.empty(F, np.int64)
    vals = np.empty(n)
    # depth-first stack of (row lo, row hi, query lo, query hi) and node keys
    stack = np.empty((n + 1, 4), np.int64)
    keys = np.empty(n + 1, np.uint64)
    for tree in range(n_trees):
        for i in range(n):
            rows[i] = i
        for i in range(nq):
            queries[i] = i
        top = 0
        stack[0, 0], stack[0, 1], stack[0, 2], stack[0, 3] = 0, n, 0, nq
        keys[0] = _root_key(seed, tree)
        while top >= 0:
            lo, hi, qlo, qhi = stack[top, 0], stack[top, 1], stack[top, 2], stack[top, 3]
            key = keys[top]
            top -= 1
            equal, value = _leaf_value(y, w, rows, lo, hi)
            f = -1
            if not equal and hi - lo >= 2 * min_leaf:
                f, thr = _best_split(XT, y, w, rows, lo, hi, key, min_leaf, order, vals)
            if f < 0:
                for i in range(qlo, qhi):
                    out[queries[i]] += value
                continue
            mid = _partition(rows, lo, hi, f, thr, buf, XT)
            qmid = _partition(queries, qlo, qhi, f, thr, buf, XqT)
            # only children that some query reaches are grown
            if qhi > qmid:
                top += 1
                stack[top, 0], stack[top, 1], stack[top, 2], stack[top, 3] = mid, hi, qmid, qhi
                keys[top] = _child_key(key, 1)
            if qmid > qlo:
                top += 1
                stack[top, 0], stack[top, 1], stack[top, 2], stack[top, 3] = lo, mid, qlo, qmid
                keys[top] = _child_key(key, 0)
    return out / n_trees


def _check_forest_inputs(X, y, w, Xq, n_trees, seed, min_leaf):
    X = np.ascontiguousarray(X, dtype=np.float64)
    Xq = np.ascontiguousarray(Xq, dtype=np.float64)
    y = np.ascontiguousarray(y, dtype=np.float64)
    w = np.ascontiguousarray(w, dtype=np.float64)
    n = X.shape[0]
    if X.ndim != 2 or Xq.ndim != 2 or X.shape[1] != Xq.shape[1] or y.shape != (n,) or w.shape != (n,):
        raise ValueError(f"forest inputs have shapes X {X.shape}, y {y.shape}, w {w.shape}, queries {Xq.shape}; "
                         "expected X (n, F), y (n,), w (n,), queries (q, F)")
    if n == 0 or not (w > 0).all():
        raise ValueError("a forest needs at least one row, every weight positive")
    if not (isinstance(n_trees, int | np.integer) and n_trees >= 1 and min_leaf >= 1):
        raise ValueError(f"n_trees = {n_trees}, min_leaf = {min_leaf}; both must be whole numbers >= 1")
    return X, y, w, Xq, int(n_trees), int(seed) & _MASK, int(min_leaf)


def forest_predict(X, y, w, Xq, n_trees: int, seed: int, min_leaf: int = 1) -> np.ndarray:
    """Mean prediction at ``Xq`` of ``n_trees`` extra trees fitted to ``(X, y, w)``.

    Parameters
    ----------
    X : ndarray of shape (n, F)
        Training inputs.
    y : ndarray of shape (n,)
        Targets.
    w : ndarray of shape (n,)
        Positive row weights.
    Xq : ndarray of shape (q, F)
        Where to predict.
    n_trees : int >= 1
    seed : int
        Keys the trees (the same seed gives the same forest).
    min_leaf : int >= 1
        Minimum rows per leaf.

    Returns
    -------
    ndarray of shape (q,)
    """
    X, y, w, Xq, n_trees, seed, min_leaf = _check_forest_inputs(X, y, w, Xq, n_trees, seed, min_leaf)
    if Xq.shape[0] == 0:
        return np.zeros(0)
    if _KERNELS.get() is None:  # compiling in the background: the twin's forest is the same to the last bit
        return reference_predict(X, y, w, Xq, n_trees, seed, min_leaf)
    return _forest(np.ascontiguousarray(X.T), y, w, np.ascontiguousarray(Xq.T), n_trees, np.uint64(seed), min_leaf)


def _build() -> bool:
    """Compile (or load) the forest on a two-row problem."""
    X = np.array([[0.0], [1.0]])
    _forest(np.ascontiguousarray(X.T), np.array([0.0, 1.0]), np.ones(2), np.ascontiguousarray(X.T), 1,
            np.uint64(0), 1)
    return True


_KERNELS = Kernels(_build)


def warm() -> None:
    """Load (or compile) the compiled forest now."""
    _KERNELS.warm()


# --------------------------------------------------------------------------- reference twin


def _reference_split(X, y, w, rows: list[int], key: int, min_leaf: int) -> tuple[int, float]:
    F = X.shape[1]
    order = list(range(F))
    for j in range(F - 1, 0, -1):
        k = int(_py_draw(key, F - 1 - j) * (j + 1))
        order[j], order[k] = order[k], order[j]
    w_all = s_all = 0.0
    for r in rows:
        w_all += w[r]
        s_all += w[r] * y[r]
    best_f, best_t, best = -1, 0.0, -np.inf
    for f in order:
        mn, mx = min(X[r, f] for r in rows), max(X[r, f] for r in rows)
        if mx <= mn + FEATURE_THRESHOLD:
            continue
        thr = mn + _py_draw(key, F - 1 + f) * (mx - mn)
        thr = mn if thr == mx else thr
        left = [r for r in rows if X[r, f] <= thr]
        if len(left) < min_leaf or len(rows) - len(left) < min_leaf:
            continue
        w_left = s_left = 0.0
        for r in left:
            w_left += w[r]
            s_left += w[r] * y[r]
        w_right, s_right = w_all - w_left, s_all - s_left
        proxy = s_left * s_left / w_left + s_right * s_right / w_right
        if proxy > best:
            best_f, best_t, best = f, thr, proxy
    return best_f, best_t


def _reference_tree(X, y, w, rows: list[int], key: int, min_leaf: int):
    """A fully grown tree: ``("leaf", value)`` or ``("split", f, threshold, left, right)``."""
    targets = [y[r] for r in rows]
    if all(t == targets[0] for t in targets):
        return ("leaf", targets[0])
    f = -1
    if len(rows) >= 2 * min_leaf:
        f, thr = _reference_split(X, y, w, rows, key, min_leaf)
    if f < 0:
        w_sum = s_sum = 0.0
        for r in rows:
            w_sum += w[r]
            s_sum += w[r] * y[r]
        return ("leaf", s_sum / w_sum)
    left = [r for r in rows if X[r, f] <= thr]
    right = [r for r in rows if X[r, f] > thr]
    return ("split", f, thr, _reference_tree(X, y, w, left, _py_child_key(key, 0), min_leaf),
            _reference_tree(X, y, w, right, _py_child_key(key, 1), min_leaf))


def _route(tree, x) -> float:
    while tree[0] == "split":
        _, f, thr, left, right = tree
        tree = left if x[f] <= thr else right
    return tree[1]


def reference_predict(X, y, w, Xq, n_trees: int, seed: int, min_leaf: int = 1) -> np.ndarray:
    """:func:`forest_predict` by growing every tree in full in plain Python (slow twin; same arguments)."""
    X, y, w, Xq, n_trees, seed, min_leaf = _check_forest_inputs(X, y, w, Xq, n_trees, seed, min_leaf)
    out = np.zeros(Xq.shape[0])
    for tree in range(n_trees):
        root = _reference_tree(X, y, w, list(range(X.shape[0])), _py_root_key(seed, tree), min_leaf)
        out += [_route(root, x) for x in Xq]
    return out / n_trees
