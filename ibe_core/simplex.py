r"""Side information and likelihood drawn on a three-outcome slice of one pair's simplex.

A row ``p = P[s, a]`` lives in a simplex of dimension ``S - 1``; to draw it,
keep every coordinate but three fixed and let those three move.  For a base
row ``b`` (shape ``(S,)``) and three distinct next states ``T = (i, j, k)``,
the *slice* is the triangle

.. math::

    p(x) = b \text{ off } T,\qquad p_T(x) = m\,x,\qquad
    x \in \Delta_3 = \{x \in \mathbb R^3_{\ge 0} : x_1 + x_2 + x_3 = 1\},

with ``m = b_i + b_j + b_k`` the mass the slice redistributes.  Points are
barycentric coordinates ``x`` (shape ``(3,)``).  With three next states in
all (a "teaching world") ``m = 1`` and the slice is the whole simplex.

Every kind of side information is linear in ``p`` (Table 1 of the paper), so
its trace on the slice is an intersection of half-planes ``G x <= h`` with the
triangle -- a convex polygon, computed exactly by clipping the triangle
(:func:`clip_polygon`):

- distance ``‖p − q‖₁ <= d``: the off-slice terms are a constant ``c``, and
  ``Σ_{t∈T} |m x_t − q_t| <= d − c`` is the eight half-planes
  ``σ · (m x − q_T) <= d − c`` for the sign vectors ``σ ∈ {±1}³``;
- moment ``|Φᵀ(p − q)| <= δ``: two half-planes per feature;
- density ``p_j <= c_j = B_j q_j``: ``m x_t <= c_t`` on the slice, and the
  region is empty if an off-slice coordinate of ``b`` already exceeds its cap.

The log-likelihood on the slice is ``Σ_{t∈T} n_t log(m x_t)`` plus a
constant; it is maximised at ``x* = n_T / Σ n_T`` and its level sets are
closed curves around ``x*`` (:func:`loglik_levels`).  With the constrained
estimate as base row, that estimate is the maximiser of the likelihood over
the drawn polygon (its off-slice coordinates are optimal already).

Glossary: ``T`` the three states of the slice, ``m`` its mass, ``x``
barycentric coordinates, ``(G, h)`` half-planes ``G x <= h``.
"""
from __future__ import annotations

import numbers
from dataclasses import dataclass

import numpy as np

from ibe_core import side_info as si
from ibe_core.checks import ROW_SUM_TOL, as_float_array, as_scalar, check_kernel, show

# Side information is checked to this tolerance elsewhere (side_info.contains).
_TOL = 1e-9
# Sign vectors of the L1 ball |u1| + |u2| + |u3| <= r.
_SIGNS = np.array([[a, b, c] for a in (1, -1) for b in (1, -1) for c in (1, -1)], dtype=np.float64)
TRIANGLE = np.eye(3)
# A drop of L in log-likelihood is a deviance 2L: the levels 1, 4, 9, 16 of a chi-square
# with two degrees of freedom (one, two, three and four "sigmas").
DEFAULT_DROPS = (0.5, 2.0, 4.5, 8.0)
_MAX_RAYS = 10_000


@dataclass(frozen=True, eq=False)
class Slice:
    """Three next states of one row, the others held at ``base``.

    Attributes
    ----------
    states : tuple of 3 int
        The next states ``T`` drawn as the corners of the triangle.
    base : ndarray of shape (S,)
        The row whose other coordinates stay fixed.
    mass : float
        ``base[T].sum()``, the mass the slice redistributes (> 0).
    """

    states: tuple[int, int, int]
    base: np.ndarray
    mass: float

    def rows(self, x) -> np.ndarray:
        """Full rows ``p(x)`` for barycentric points ``x`` of shape ``(..., 3)``; shape ``(..., S)``."""
        x = np.asarray(x, dtype=np.float64)
        out = np.broadcast_to(self.base, x.shape[:-1] + self.base.shape).copy()
        out[..., list(self.states)] = self.mass * x
        return out

    def point(self, row) -> np.ndarray | None:
        """A row's three slice coordinates, renormalised to barycentric ``(3,)``; None without mass there.

        The point is the row itself only when the row agrees with ``base``
        off the slice; otherwise it is the row's projection, restricted to
        the three states and renormalised.
        """
        part = np.asarray(row, dtype=np.float64)[list(self.states)]
        total = part.sum()
        return part / total if total > 0 else None


@dataclass(frozen=True, eq=False)
class Region:
    """The feasible set of one pair's side information on a slice.

    Attributes
    ----------
    vertices : ndarray of shape (k, 3)
        Polygon corners in barycentric coordinates, counter-clockwise when
        drawn with :func:`to_cartesian`; ``k = 0`` when the set misses the slice.
    slice : Slice
    G, h : ndarray of shape (r, 3) and (r,)
        The half-planes ``G x <= h`` whose intersection with the triangle it is.
    """

    vertices: np.ndarray
    slice: Slice
    G: np.ndarray
    h: np.ndarray

    @property
    def empty(self) -> bool:
        return len(self.vertices) == 0

    @property
    def whole(self) -> bool:
        """Whether no constraint cuts the triangle (the side information is loose here)."""
        return bool((TRIANGLE @ self.G.T <= self.h + _TOL).all())

    def contains(self, x, tol: float = _TOL) -> np.ndarray:
        """Whether barycentric points ``x`` ``(..., 3)`` (on the triangle) lie in the region; shape ``(...)``."""
        x = np.asarray(x, dtype=np.float64)
        return (x @ self.G.T <= self.h + tol).all(axis=-1) & (x >= -tol).all(axis=-1)


def _check_states(states, n_states: int) -> tuple[int, int, int]:
    try:
        items = list(states)
    except TypeError:
        raise ValueError(f"states must be three next-state indices, got {show(states)}") from None
    ok = len(items) == 3 and all(isinstance(t, numbers.Integral) and not isinstance(t, bool) for t in items)
    if not ok:
        raise ValueError(f"states must be three next-state indices, got {show(states)}")
    items = [int(t) for t in items]
    bad = [t for t in items if not 0 <= t < n_states]
    if bad:
        raise ValueError(f"next state {bad[0]} is out of range; states must lie in [0, {n_states})")
    if len(set(items)) < 3:
        raise ValueError(f"states {tuple(items)} repeat a next state; a slice needs three different ones")
    return items[0], items[1], items[2]


def make_slice(base, states) -> Slice:
    """The slice of ``base`` through three next states.

    Parameters
    ----------
    base : array_like of shape (S,)
        A probability vector (``S >= 3``); its coordinates off ``states`` stay fixed.
    states : sequence of 3 distinct ints in ``[0, S)``

    Raises
    ------
    ValueError
        A base that is not a probability vector, bad states, or a base with no
        mass on the three states (the slice would be a single point).
    """
    b = as_float_array(base, "base row", ndim=1)
    if b.size < 3:
        raise ValueError(f"base row has {b.size} entries; a slice needs at least three next states")
    if (b < 0).any() or abs(b.sum() - 1.0) > ROW_SUM_TOL:
        raise ValueError(f"base row sums to {b.sum():.10g} with minimum {b.min():.3g}; it must be a probability "
                         "vector")
    T = _check_states(states, b.size)
    mass = float(b[list(T)].sum())
    if mass <= 0:
        raise ValueError(f"the base row puts no mass on next states {T}, so the slice through them is a single "
                         "point; choose next states the row can reach")
    b = b.copy()
    b.setflags(write=False)
    return Slice(T, b, mass)


def half_planes(info: si.SideInfo, q: np.ndarray, bound, slc: Slice) -> tuple[np.ndarray, np.ndarray]:
    """The side information of one pair as half-planes ``G x <= h`` on the slice.

    Parameters
    ----------
    info : Distance, Moment or Density
        Only its kind (and features, for moment) is read.
    q : ndarray of shape (S,)
        The source row ``Ps[s, a]``.
    bound : float or ndarray
        The pair's bound: ``d`` (float), ``δ`` (M,), or the caps ``B · q`` (S,).
    slc : Slice

    Returns
    -------
    G : ndarray of shape (r, 3)
    h : ndarray of shape (r,)
        A constant constraint that fails appears as ``0 · x <= h`` with ``h < 0``.
    """
    T = list(slc.states)
    off = np.ones(q.size, dtype=bool)
    off[T] = False
    m, b = slc.mass, slc.base
    if isinstance(info, si.Distance):
        r = float(bound) - np.abs(b[off] - q[off]).sum()
        # sigma . (m x - q_T) <= r  for each sign vector sigma
        return m * _SIGNS, r + _SIGNS @ q[T]
    if isinstance(info, si.Moment):
        phi = info.features
        c = phi[off].T @ (b[off] - q[off]) - phi[T].T @ q[T]  # (M,): the moment gap at x = 0
        F = m * phi[T].T  # (M, 3)
        delta = np.asarray(bound, dtype=np.float64)
        return np.vstack([F, -F]), np.concatenate([delta - c, delta + c])
    caps = np.asarray(bound, dtype=np.float64)
    G = m * np.eye(3)
    h = caps[T].copy()
    worst_off = float((b[off] - caps[off]).max()) if off.any() else 0.0
    if worst_off > _TOL:
        G, h = np.vstack([G, np.zeros(3)]), np.append(h, -worst_off)
    return G, h


def clip_polygon(vertices: np.ndarray, G: np.ndarray, h: np.ndarray) -> np.ndarray:
    """Intersect a convex polygon with half-planes ``G x <= h`` (Sutherland--Hodgman).

    Parameters
    ----------
    vertices : ndarray of shape (k, d)
        Corners in order.
    G : ndarray of shape (r, d)
    h : ndarray of shape (r,)

    Returns
    -------
    ndarray of shape (k', d)
        The corners of the intersection, in the same orientation (``k' = 0``
        if it is empty; a single point or a segment when it is degenerate).
    """
    poly = np.asarray(vertices, dtype=np.float64)
    for g, hi in zip(G, h):
        if len(poly) == 0:
            break
        f = poly @ g - hi  # <= 0 inside
        inside = f <= 0
        if inside.all():
            continue
        out = []
        for k in range(len(poly)):
            nxt = (k + 1) % len(poly)
            if inside[k]:
                out.append(poly[k])
            if inside[k] != inside[nxt]:
                t = f[k] / (f[k] - f[nxt])
                out.append(poly[k] + t * (poly[nxt] - poly[k]))
        poly = _dedupe(np.array(out).reshape(-1, poly.shape[1]))
    return poly


def _dedupe(poly: np.ndarray) -> np.ndarray:
    """Drop corners equal (to rounding) to the one before, cyclically."""
    if len(poly) < 2:
        return poly
    keep = np.abs(poly - np.roll(poly, 1, axis=0)).max(axis=1) > 1e-14
    return poly[keep] if keep.any() else poly[:1]


def _pair_bound(info: si.SideInfo, Ps: np.ndarray, s: int, a: int):
    if isinstance(info, si.Distance):
        return float(info.d[s, a])
    if isinstance(info, si.Moment):
        return info.delta[s, a]
    return info.B[s, a] * Ps[s, a]  # the caps B·q (B one number, or one per next state)


def _check_pair(s, a, n_states: int, n_actions: int) -> tuple[int, int]:
    s, a = as_scalar(s), as_scalar(a)
    for value, name, size in ((s, "state s", n_states), (a, "action a", n_actions)):
        if isinstance(value, bool) or not isinstance(value, numbers.Integral) or not 0 <= value < size:
            raise ValueError(f"{name} = {show(value)}; it must be a whole number in [0, {size - 1}]")
    return int(s), int(a)


def region_on_simplex(info: si.SideInfo, Ps, s: int, a: int, states, base=None) -> Region:
    """The exact feasible set of pair ``(s, a)`` on a three-outcome slice.

    Parameters
    ----------
    info : Distance, Moment or Density
        Side information for kernels of shape ``(S, A, S)``.
    Ps : array_like of shape (S, A, S)
        Source kernel.
    s, a : int
        The pair.
    states : sequence of 3 distinct ints in ``[0, S)``
        The next states drawn as the triangle's corners.
    base : array_like of shape (S,), optional
        The row whose other coordinates stay fixed (typically the constrained
        estimate); default ``Ps[s, a]``.  With ``S = 3`` it only has to put
        mass on the three states.

    Returns
    -------
    Region
        ``vertices`` (k, 3) in barycentric coordinates of ``states``.

    Raises
    ------
    ValueError
        Mismatched shapes, a pair or states out of range, or a degenerate slice
        (see :func:`make_slice`).
    """
    Ps = check_kernel(Ps, "Ps")
    si.check_side_info(info, Ps.shape)
    s, a = _check_pair(s, a, Ps.shape[0], Ps.shape[1])
    slc = make_slice(Ps[s, a] if base is None else base, states)
    if slc.base.size != Ps.shape[2]:
        raise ValueError(f"base row has {slc.base.size} entries; expected S = {Ps.shape[2]}")
    G, h = half_planes(info, Ps[s, a], _pair_bound(info, Ps, s, a), slc)
    # Corners exactly on a cut would otherwise be split by rounding into two
    # almost equal ones: snap the tolerance into the right-hand side.
    vertices = clip_polygon(TRIANGLE, G, h + _TOL * np.maximum(1.0, np.abs(h)) * 1e-3)
    return Region(vertices, slc, G, h)


def to_cartesian(x) -> np.ndarray:
    """Barycentric points ``(..., 3)`` -> plane coordinates ``(..., 2)`` of an equilateral triangle.

    Corners: state 1 at (0, 0), state 2 at (1, 0), state 3 at (1/2, √3/2).
    """
    x = np.asarray(x, dtype=np.float64)
    return np.stack([x[..., 1] + 0.5 * x[..., 2], (np.sqrt(3) / 2) * x[..., 2]], axis=-1)


def polygon_area(vertices) -> float:
    """Area of a polygon given by barycentric corners, as a share of the triangle's (in [0, 1])."""
    v = np.asarray(vertices, dtype=np.float64)
    if len(v) < 3:
        return 0.0
    xy = to_cartesian(v)
    x, y = xy[:, 0], xy[:, 1]
    area = 0.5 * (x @ np.roll(y, -1) - y @ np.roll(x, -1))
    return float(area / (np.sqrt(3) / 4))


@dataclass(frozen=True, eq=False)
class LevelSets:
    """Level curves of the slice log-likelihood ``ℓ(x) = Σ_{t∈T} n_t log x_t`` (up to a constant).

    Attributes
    ----------
    maximiser : ndarray of shape (3,)
        ``x* = n_T / Σ n_T``.
    drops : ndarray of shape (L,)
        Each curve is ``{x : ℓ(x*) − ℓ(x) = drop}``.
    curves : ndarray of shape (L, K + 1, 3)
        Barycentric points along each curve, closed (the last equals the
        first); NaN rows where the curve lies outside the triangle.
    """

    maximiser: np.ndarray
    drops: np.ndarray
    curves: np.ndarray


def _loglik(n: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``Σ n_t log x_t`` with ``0 log 0 = 0``, over the last axis."""
    with np.errstate(divide="ignore", invalid="ignore"):
        terms = np.where(n > 0, n * np.log(np.where(n > 0, x, 1.0)), 0.0)
    return terms.sum(axis=-1)


def loglik_levels(counts_row, states, drops=DEFAULT_DROPS, n_rays: int = 180) -> LevelSets:
    """Level sets of the likelihood of one pair's counts on the slice through ``states``.

    Each curve is found along ``n_rays`` rays from the maximiser ``x*``: the
    log-likelihood is concave with its maximum at ``x*``, so along a ray it
    decreases and meets each level once, found by bisection (to rounding).
    A ray that leaves the triangle before reaching the level (possible only
    towards a state with no counts) gives a NaN point.

    Parameters
    ----------
    counts_row : array_like of shape (S,)
        Nonnegative counts ``n_j`` of the pair's next states.
    states : sequence of 3 distinct ints in ``[0, S)``
    drops : sequence of positive floats
        Drops below the maximum to draw (default: deviance 1, 4, 9, 16).
    n_rays : int in [8, 10000]

    Raises
    ------
    ValueError
        Bad counts, states or drops, or no counts on the three states (the
        likelihood is then flat on the slice).
    """
    n_all = as_float_array(counts_row, "counts", ndim=1)
    if (n_all < 0).any() or (n_all != np.round(n_all)).any():
        raise ValueError("counts must be nonnegative whole numbers")
    T = _check_states(states, n_all.size)
    n = n_all[list(T)]
    if n.sum() == 0:
        raise ValueError(f"no samples landed on next states {T}, so the likelihood is flat on this slice; "
                         "choose next states that were observed, or raise the sample budget")
    drops = as_float_array(drops, "drops", ndim=1)
    if drops.size == 0 or (drops <= 0).any():
        raise ValueError("drops must be one or more positive numbers (log-likelihood below the maximum)")
    n_rays = as_scalar(n_rays)
    if isinstance(n_rays, bool) or not isinstance(n_rays, numbers.Integral) or not 8 <= n_rays <= _MAX_RAYS:
        raise ValueError(f"n_rays = {show(n_rays)}; it must be a whole number in [8, {_MAX_RAYS}]")
    x_star = n / n.sum()
    angles = np.linspace(0.0, 2 * np.pi, n_rays, endpoint=False)
    xy = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    # A plane direction (dx, dy) in barycentric terms: the three corner weights' changes.
    d = np.stack([-xy[:, 0] - xy[:, 1] / np.sqrt(3), xy[:, 0] - xy[:, 1] / np.sqrt(3), 2 * xy[:, 1] / np.sqrt(3)],
                 axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        steps = np.where(d < 0, -x_star / d, np.inf)
    t_exit = steps.min(axis=1)  # where each ray leaves the triangle
    top = _loglik(n, x_star)
    curves = np.empty((drops.size, n_rays + 1, 3))
    for k, drop in enumerate(drops):
        level = top - drop
        reach = _loglik(n, np.clip(x_star + t_exit[:, None] * d, 0.0, None)) < level
        lo, hi = np.zeros(n_rays), np.where(reach, t_exit, 0.0)
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            below = _loglik(n, np.clip(x_star + mid[:, None] * d, 0.0, None)) < level
            hi, lo = np.where(below, mid, hi), np.where(below, lo, mid)
        pts = np.clip(x_star + hi[:, None] * d, 0.0, None)
        pts /= pts.sum(axis=1, keepdims=True)
        pts[~reach] = np.nan
        curves[k] = np.vstack([pts, pts[:1]])  # closed
    return LevelSets(x_star, drops, curves)
