"""Side information relating the target kernel to the source kernel (paper, Table 1).

Each kind of side information constrains every target row ``P[s, a]`` given the
source row ``Ps[s, a]``:

============== ===================================================== ==============
kind           constraint on ``p = P[s, a]``, ``q = Ps[s, a]``         bound shape
============== ===================================================== ==============
distance       ``‖p − q‖₁ ≤ d[s, a]``                                  ``(S, A)``
moment         ``|Φᵀp − Φᵀq| ≤ δ[s, a]`` elementwise, Φ ``(S, M)``      ``(S, A, M)``
density_global ``p_j ≤ B[s, a] · q_j`` for every ``j``                  ``(S, A)``
density_local  ``p_j ≤ B[s, a, j] · q_j``                               ``(S, A, S)``
============== ===================================================== ==============

The distance bound is an L1 bound (TV = ½ L1).  The oracle values of the
paper's experiments (Section 5) are built by :func:`oracle`; :func:`perturb`
scales them (a factor below 1 mis-specifies the side information, so the true
target may fall outside the set).

Density ratio where the source is zero
--------------------------------------
The paper assumes the target is absolutely continuous with respect to the
source.  For a next state ``j`` with ``Ps[s, a, j] = 0``:

- if ``Pt[s, a, j] > 0`` too, the ratio is infinite and no finite density bound
  exists: :func:`oracle` raises ``ValueError`` naming the pairs;
- if ``Pt[s, a, j] = 0``, the ratio is taken as 0 (so the local oracle bound
  is ``(0 + 1)(1 + slack)``); the cap ``B · Ps`` is 0 there whatever ``B`` is.

Feasibility
-----------
Distance and moment sets always contain the source row, so they are never
empty.  A density set is empty when the caps sum to less than one,
``Σ_j B[s, a, j] Ps[s, a, j] < 1`` (for global ``B``: ``B < 1``);
:func:`check_feasible` raises :class:`InfeasibleSideInformation` for such
pairs (a capacity within ``FEASIBILITY_TOL`` of 1 is accepted).

Sparse kernels
--------------
:func:`oracle`, :func:`violation`, :func:`contains`, :func:`capacity`,
:func:`check_feasible` and :func:`density_ratio` take sparse CSR
``(S·A, S)`` kernels too (:mod:`ibe_core.kernels`; source and target of the
same kind).  Per-pair bounds stay dense (``(S, A)``, ``(S, A, M)``); a local
density bound of a sparse source is a CSR ``(S·A, S)`` matrix on the
source's support -- off it the cap ``B · Ps`` is 0 whatever ``B`` is, so
nothing is lost -- and :func:`density_ratio` is sparse on the target's support.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ibe_core import kernels
from ibe_core.checks import (
    ROW_SUM_TOL,
    as_float_array,
    check_choice,
    check_magnitude,
    check_moment_size,
    check_real,
)
from ibe_core.kernels import check_kernel, check_kernel_pair, is_sparse, shape_of
from ibe_core.limits import MAX_MAGNITUDE

KINDS = ("distance", "moment", "density_global", "density_local")
FEASIBILITY_TOL = ROW_SUM_TOL
_MAX_LISTED = 5


class InfeasibleSideInformation(ValueError):
    """The side information admits no distribution for some pairs ``(s, a)``.

    Attributes
    ----------
    pairs : ndarray of shape (k, 2), int
        Every offending pair ``(s, a)``.
    """

    def __init__(self, message: str, pairs: np.ndarray):
        super().__init__(message)
        self.pairs = pairs


def _freeze(arr: np.ndarray) -> np.ndarray:
    arr = np.array(arr, dtype=np.float64, copy=True)
    arr.setflags(write=False)
    return arr


def _check_bound(x, name: str, ndim: int) -> np.ndarray:
    """A finite, nonnegative bound array with ``ndim`` dimensions."""
    arr = check_magnitude(as_float_array(x, name, ndim=ndim), name)
    if arr.size == 0:
        raise ValueError(f"{name} has shape {arr.shape}; it needs at least one state and one action")
    if (arr < 0).any():
        where = tuple(int(i) for i in np.argwhere(arr < 0)[0])
        raise ValueError(f"{name}{list(where)} = {arr[where]:.6g}; bounds must be nonnegative")
    return arr


def _list_pairs(pairs: np.ndarray) -> str:
    shown = ", ".join(f"({s}, {a})" for s, a in pairs[:_MAX_LISTED])
    more = f" and {len(pairs) - _MAX_LISTED} more" if len(pairs) > _MAX_LISTED else ""
    return shown + more


def _summary(values: np.ndarray) -> str:
    return f"min {values.min():.3g}, mean {values.mean():.3g}, max {values.max():.3g}"


class _Bounds:
    """Shared read-only accessors of the side-information types."""

    @property
    def n_states(self) -> int:
        return self.shape[0]

    @property
    def n_actions(self) -> int:
        return self.shape[1]


@dataclass(frozen=True, eq=False)
class Distance(_Bounds):
    """L1 distance side information: ``‖P[s, a] − Ps[s, a]‖₁ ≤ d[s, a]``.

    Parameters
    ----------
    d : array_like of shape (S, A)
        Finite, nonnegative L1 bounds (values of 2 or more leave a pair free).
    """

    d: np.ndarray

    def __post_init__(self) -> None:
        object.__setattr__(self, "d", _freeze(_check_bound(self.d, "d", 2)))

    @property
    def kind(self) -> str:
        return "distance"

    @property
    def shape(self) -> tuple[int, int]:
        return self.d.shape

    def scaled(self, factor: float) -> Distance:
        return Distance(self.d * factor)

    def describe(self) -> str:
        return f"distance: ‖P − Ps‖₁ ≤ d per pair; d {_summary(self.d)}"


@dataclass(frozen=True, eq=False)
class Moment(_Bounds):
    """Moment side information: ``|Φᵀ P[s, a] − Φᵀ Ps[s, a]| ≤ δ[s, a]`` elementwise.

    Parameters
    ----------
    features : array_like of shape (S, M)
        State features Φ (row ``j`` is φ(state j)), finite, ``M >= 1``.
    delta : array_like of shape (S, A, M)
        Finite, nonnegative bounds on the moment differences.
    """

    features: np.ndarray
    delta: np.ndarray

    def __post_init__(self) -> None:
        phi = as_float_array(self.features, "features", ndim=2)
        check_moment_size(phi.shape[0], 1, phi.shape[1])
        delta = _check_bound(self.delta, "delta", 3)
        if phi.shape[1] == 0:
            raise ValueError(f"features has shape {phi.shape}; it needs at least one feature (M >= 1)")
        if delta.shape[0] != phi.shape[0] or delta.shape[2] != phi.shape[1]:
            raise ValueError(
                f"delta has shape {delta.shape} but features has shape {phi.shape}; "
                f"delta must have shape (S, A, M) = ({phi.shape[0]}, A, {phi.shape[1]})"
            )
        check_moment_size(*delta.shape)
        object.__setattr__(self, "features", _freeze(phi))
        object.__setattr__(self, "delta", _freeze(delta))

    @property
    def kind(self) -> str:
        return "moment"

    @property
    def shape(self) -> tuple[int, int]:
        return self.delta.shape[:2]

    @property
    def n_features(self) -> int:
        return self.features.shape[1]

    def scaled(self, factor: float) -> Moment:
        return Moment(self.features, self.delta * factor)

    def describe(self) -> str:
        return (
            f"moment: |Φᵀ(P − Ps)| ≤ δ per pair and feature ({self.n_features} features); "
            f"δ {_summary(self.delta)}"
        )


@dataclass(frozen=True, eq=False)
class Density(_Bounds):
    """Density-ratio side information: ``P[s, a, j] ≤ B · Ps[s, a, j]``.

    Parameters
    ----------
    B : array_like of shape (S, A) or (S, A, S), or CSR of shape (S·A, S)
        Finite, nonnegative ratio bounds: one per pair (``kind ==
        "density_global"``) or one per entry (``kind == "density_local"``;
        for a sparse source, a CSR matrix on the source's support).
    """

    B: np.ndarray

    def __post_init__(self) -> None:
        if is_sparse(self.B):
            S, A = shape_of(self.B) if self.B.format == "csr" else (0, 0)
            B = kernels.check_sparse_bounds(self.B, "B", S, A)
            object.__setattr__(self, "B", kernels.freeze(B))
            return
        arr = as_float_array(self.B, "B")
        if arr.ndim not in (2, 3):
            raise ValueError(f"B has shape {arr.shape}; it must have shape (S, A) (global) or (S, A, S) (local)")
        if arr.ndim == 3 and arr.shape[2] != arr.shape[0]:
            raise ValueError(f"B has shape {arr.shape}; a local bound must have shape (S, A, S)")
        object.__setattr__(self, "B", _freeze(_check_bound(arr, "B", arr.ndim)))

    @property
    def kind(self) -> str:
        return "density_local" if self.local else "density_global"

    @property
    def local(self) -> bool:
        """One bound per next state (dense ``(S, A, S)`` or sparse), rather than one per pair."""
        return is_sparse(self.B) or self.B.ndim == 3

    @property
    def shape(self) -> tuple[int, int]:
        return shape_of(self.B) if is_sparse(self.B) else self.B.shape[:2]

    def scaled(self, factor: float) -> Density:
        return Density(self.B * factor)

    def caps(self, Ps):
        """Upper bounds ``c = B · Ps`` on every entry: shape ``(S, A, S)``, or CSR ``(S·A, S)`` for a sparse ``Ps``."""
        if is_sparse(Ps):
            if is_sparse(self.B):
                return type(Ps)(self.B.multiply(Ps))
            S, A = shape_of(Ps)
            return type(Ps)(Ps.multiply(self.B.reshape(S * A, -1)))
        B = self.B[:, :, None] if self.B.ndim == 2 else self.B
        return B * Ps

    def describe(self) -> str:
        scope = "one bound per next state" if self.local else "one bound per pair"
        values = self.B.data if is_sparse(self.B) else self.B
        return f"{self.kind}: P ≤ B · Ps ({scope}); B {_summary(values)}"


SideInfo = Distance | Moment | Density


def _check_type(info) -> None:
    if not isinstance(info, (Distance, Moment, Density)):
        raise ValueError(
            f"side information must be a side_info.Distance, Moment or Density, got {type(info).__name__}"
        )


def check_side_info(info, shape: tuple[int, ...]) -> SideInfo:
    """Check that ``info`` is side information for kernels of shape ``(S, A, S)`` (or sparse ``(S·A, S)``)."""
    _check_type(info)
    if len(shape) == 2:  # a sparse kernel's (S*A, S)
        shape = (shape[1], shape[0] // max(shape[1], 1), shape[1])
    if tuple(info.shape) != tuple(shape[:2]):
        raise ValueError(
            f"{info.kind} side information is for (S, A) = {tuple(info.shape)} but the kernel has "
            f"shape {tuple(shape)}; they must match"
        )
    if isinstance(info, Moment):  # a Moment whose arrays were swapped after construction
        check_moment_size(*info.delta.shape)
    return info


def _check_factor(value, name: str, allow_zero: bool) -> float:
    """A finite scale factor in ``[0, MAX_MAGNITUDE]`` (``(0, MAX_MAGNITUDE]`` unless ``allow_zero``)."""
    return check_real(value, name, 0.0, MAX_MAGNITUDE, low_open=not allow_zero)


def density_ratio(Ps, Pt):
    """Entrywise ``Pt / Ps`` with ``0 / 0 = 0``, shape ``(S, A, S)`` (CSR ``(S·A, S)`` for sparse kernels).

    Raises
    ------
    ValueError
        If ``Pt > 0`` where ``Ps = 0`` (the ratio is infinite, no finite bound exists).
    """
    Ps, Pt = check_kernel_pair(Ps, Pt)
    if is_sparse(Ps):
        return _sparse_ratio(Ps, Pt)
    infinite = (Ps == 0) & (Pt > 0)
    if infinite.any():
        pairs = np.argwhere(infinite.any(axis=2))
        s, a, j = (int(i) for i in np.argwhere(infinite)[0])
        raise ValueError(
            f"Pt[{s}, {a}, {j}] = {Pt[s, a, j]:.3g} where Ps[{s}, {a}, {j}] = 0, so the density ratio is "
            f"infinite and no finite density bound exists for {len(pairs)} pair(s): {_list_pairs(pairs)}; "
            "density side information needs Pt > 0 only where Ps > 0"
        )
    ratio = np.zeros_like(Ps)
    np.divide(Pt, Ps, out=ratio, where=Ps > 0)
    return ratio


def _sparse_ratio(Ps, Pt):
    """:func:`density_ratio` of checked CSR kernels: a CSR matrix on the target's support."""
    S, A = shape_of(Ps)
    inverse = Ps.copy()
    inverse.data = np.divide(1.0, Ps.data, out=np.zeros_like(Ps.data), where=Ps.data > 0)
    ratio = type(Ps)(Pt.multiply(inverse))
    covered = type(Ps)(Pt.multiply(Ps > 0))
    off = Pt - covered
    off.eliminate_zeros()
    if off.nnz:
        rows = np.flatnonzero(np.diff(off.indptr) > 0)
        pairs = np.column_stack(np.divmod(rows, A))
        k = int(rows[0])
        j = int(off.indices[off.indptr[k]])
        s, a = divmod(k, A)
        raise ValueError(
            f"Pt[{s}, {a}, {j}] = {off.data[off.indptr[k]]:.3g} where Ps[{s}, {a}, {j}] = 0, so the density ratio "
            f"is infinite and no finite density bound exists for {len(pairs)} pair(s): {_list_pairs(pairs)}; "
            "density side information needs Pt > 0 only where Ps > 0"
        )
    return ratio


def oracle(kind: str, Ps, Pt, features=None, slack: float = 0.0) -> SideInfo:
    """The paper's oracle side information, loosened by ``(1 + slack)``.

    Parameters
    ----------
    kind : {"distance", "moment", "density_global", "density_local"}
    Ps, Pt : array_like of shape (S, A, S)
        Source and target kernels.
    features : array_like of shape (S, M), optional
        Required for ``"moment"``; ignored otherwise.
    slack : float >= 0
        Relative loosening of every bound.

    Returns
    -------
    SideInfo
        ``d = ‖Ps − Pt‖₁``; ``δ = |ΦᵀPt − ΦᵀPs|``; global ``B = max_j Pt/Ps``;
        local ``B = Pt/Ps + 1`` — each times ``(1 + slack)``.  The target
        satisfies every one of them.
    """
    check_choice(kind, KINDS, "side-information kind")
    scale = 1.0 + _check_factor(slack, "slack", allow_zero=True)
    Ps, Pt = check_kernel_pair(Ps, Pt)
    if is_sparse(Ps):
        return _sparse_oracle(kind, Ps, Pt, features, scale)
    if kind == "distance":
        return Distance(scale * np.abs(Pt - Ps).sum(axis=2))
    if kind == "moment":
        return Moment(_check_features(features, Ps.shape[0]), scale * np.abs((Pt - Ps) @ features))
    ratio = density_ratio(Ps, Pt)
    if kind == "density_global":
        return Density(scale * ratio.max(axis=2))
    return Density(scale * (ratio + 1.0))


def _check_features(features, S: int) -> np.ndarray:
    if features is None:
        raise ValueError(f"moment side information needs features of shape (S, M) with S = {S}")
    phi = as_float_array(features, "features", ndim=2)
    if phi.shape[0] != S:
        raise ValueError(f"features has shape {phi.shape}; expected (S, M) with S = {S}")
    check_moment_size(S, 1, phi.shape[1])  # before the (S, A, M) moments are computed
    return phi


def _sparse_oracle(kind: str, Ps, Pt, features, scale: float) -> SideInfo:
    """:func:`oracle` for checked CSR kernels (bounds of the same values as for their dense twins)."""
    S, A = shape_of(Ps)
    if kind == "distance":
        return Distance(scale * kernels.row_sums(abs(Pt - Ps)).reshape(S, A))
    if kind == "moment":
        phi = _check_features(features, S)
        return Moment(phi, scale * np.abs((Pt - Ps) @ phi).reshape(S, A, -1))
    ratio = density_ratio(Ps, Pt)
    if kind == "density_global":
        return Density(scale * kernels.row_max(ratio).reshape(S, A))
    # local: B = ratio + 1 on the source's support (the caps B * Ps vanish off it)
    B = Ps.copy()
    B.data = np.ones_like(B.data)
    return Density(type(Ps)(B + ratio) * scale)


def perturb(info: SideInfo, factor: float) -> SideInfo:
    """Scale every bound of ``info`` by ``factor > 0``.

    A factor below 1 tightens the set: the side information may then be
    mis-specified (the true target may fall outside it, and a density set may
    become empty — see :func:`check_feasible`).
    """
    _check_type(info)
    return info.scaled(_check_factor(factor, "factor", allow_zero=False))


def violation(info: SideInfo, Ps, P) -> np.ndarray:
    """How far each row ``P[s, a]`` lies outside its constraint, shape ``(S, A)``.

    Distance: ``max(0, ‖p − q‖₁ − d)``; moment: ``max_m max(0, |Φᵀ(p − q)|_m − δ_m)``;
    density: ``max_j max(0, p_j − c_j)`` with caps ``c = B · q``.  Zero inside the set.
    """
    P, Ps = check_kernel_pair(P, Ps, ("P", "Ps"))
    check_side_info(info, Ps.shape)
    if isinstance(info, Density):
        _check_same_kind(info, Ps)
    return excess(info, Ps, P)


def excess(info: SideInfo, Ps, P) -> np.ndarray:
    """:func:`violation` for arrays already validated (no checks), shape ``(S, A)``."""
    if is_sparse(Ps):
        return _sparse_excess(info, Ps, P)
    if isinstance(info, Distance):
        amount = np.abs(P - Ps).sum(axis=2) - info.d
    elif isinstance(info, Moment):
        amount = (np.abs((P - Ps) @ info.features) - info.delta).max(axis=2)
    else:
        amount = (P - info.caps(Ps)).max(axis=2)
    return np.maximum(amount, 0.0)


def _sparse_excess(info: SideInfo, Ps, P) -> np.ndarray:
    S, A = shape_of(Ps)
    if isinstance(info, Distance):
        amount = kernels.row_sums(abs(P - Ps)).reshape(S, A) - info.d
    elif isinstance(info, Moment):
        amount = (np.abs((P - Ps) @ info.features).reshape(S, A, -1) - info.delta).max(axis=2)
    else:  # the largest stored excess p_j - c_j; entries stored in neither are 0 - 0
        amount = kernels.row_max(type(Ps)(P - info.caps(Ps))).reshape(S, A)
    return np.maximum(amount, 0.0)


def contains(info: SideInfo, Ps, P, tol: float = 1e-9) -> np.ndarray:
    """Whether each row ``P[s, a]`` satisfies the side information within ``tol``.

    Returns
    -------
    ndarray of shape (S, A), bool
    """
    tol = _check_factor(tol, "tol", allow_zero=True)
    return violation(info, Ps, P) <= tol


def capacity(info: Density, Ps) -> np.ndarray:
    """Total cap ``Σ_j B[s, a, j] Ps[s, a, j]`` per pair, shape ``(S, A)``."""
    Ps = check_kernel(Ps, "Ps")
    if not isinstance(check_side_info(info, Ps.shape), Density):
        raise ValueError(f"capacity needs density side information, got {info.kind}")
    _check_same_kind(info, Ps)
    if is_sparse(Ps):
        return kernels.row_sums(info.caps(Ps)).reshape(shape_of(Ps))
    return info.caps(Ps).sum(axis=2)


def _check_same_kind(info: Density, Ps) -> None:
    """A sparse local bound goes with a sparse source only (and a dense one with a dense source)."""
    if info.local and is_sparse(info.B) != is_sparse(Ps):
        raise ValueError(
            f"{info.kind} side information holds {kernels.describe_kind(info.B)} but Ps is "
            f"{kernels.describe_kind(Ps)}; a local bound must be of the kernel's kind"
        )


def check_feasible(info: SideInfo, Ps) -> None:
    """Raise unless every pair's constraint set contains a distribution.

    Distance and moment sets contain ``Ps[s, a]`` (bounds are nonnegative by
    construction).  A density set is empty where the caps sum below one.

    Raises
    ------
    InfeasibleSideInformation
        Listing the first few offending pairs, their capacity, and the count.
    ValueError
        If ``info`` or ``Ps`` is invalid or their shapes disagree.
    """
    Ps = check_kernel(Ps, "Ps")
    check_side_info(info, Ps.shape)
    if not isinstance(info, Density):
        return
    cap = capacity(info, Ps)  # checks the kinds agree
    bad = cap < 1.0 - FEASIBILITY_TOL
    if not bad.any():
        return
    pairs = np.argwhere(bad)
    caps = ", ".join(f"{cap[s, a]:.4g}" for s, a in pairs[:_MAX_LISTED])
    rule = "B[s, a] >= 1" if not info.local else "Σ_j B[s, a, j]·Ps[s, a, j] >= 1"
    raise InfeasibleSideInformation(
        f"{info.kind} side information is infeasible at {len(pairs)} pair(s) (s, a) = {_list_pairs(pairs)}: "
        f"the caps B·Ps sum to {caps} < 1, so no distribution satisfies P <= B·Ps; allowed: {rule}",
        pairs,
    )

