"""Information-Based Estimation of the target kernel (paper eq. 5, Table 1).

For every pair ``(s, a)`` with counts ``n_j`` of next states ``j``::

    maximise  Σ_j n_j log p_j   over the simplex,  subject to the side information

Vanilla (no side information) is the MLE ``n / N``.  With side information
the program is convex and its observed coordinates are unique; the rules for
the non-unique unobserved coordinates, and for samples the side information
declares impossible, are documented in the solver modules:
:mod:`ibe_core._ibe.density`, :mod:`ibe_core._ibe.distance`,
:mod:`ibe_core._ibe.moment`.

Pairs without samples get the prior: the source row ``Ps[s, a]`` for every
IBE method and for "vanilla + source prior", the uniform distribution for
vanilla.  The prior is returned as it is (it is not projected onto the
side-information set; the oracle sets always contain the source).

Backends: ``"fast"`` (exact, vectorised over all pairs, no cvxpy) and
``"cvxpy"`` (one conic program per pair, the reference; dense kernels only).

Kernels may be dense ``(S, A, S)`` arrays or scipy.sparse CSR ``(S·A, S)``
matrices (:mod:`ibe_core.kernels`); the estimate has the kind of the source.
A sparse estimate's row stores the support of the source row plus the
observed next states (:data:`SUPPORT_RULE` says what that means for moment
IBE's unobserved coordinates and for the uniform prior).  Rows are solved in
blocks written straight into the estimate, and read-only inputs are validated
without copies (integer counts are never converted to float), so the peak
traced memory of a fast estimate stays within 3× one kernel array (dense:
``8·S·A·S`` bytes) or 3× the source's stored bytes (sparse: values, column
indices and row pointers) -- about 2× and below at 10⁴ pairs and more.  A
sparse estimate needs about one source's worth itself (its indices are
32-bit where they fit); observed states outside the source's support add
entries to it, and so to the peak.  On tiny kernels the minimum block size
(a few thousand entries) dominates the ratio.
"""
from __future__ import annotations

import numpy as np

from ibe_core import kernels
from ibe_core import side_info as si
from ibe_core._ibe import solve_density, solve_distance, solve_moment
from ibe_core._ibe.moment import solve_moment_local
from ibe_core._ibe.rows import Dense, Sparse
from ibe_core.checks import ROW_SUM_TOL, check_choice, check_counts, check_kernel

METHODS = ("vanilla", "vanilla_source", "distance", "moment", "density_global", "density_local")
#: The methods without side information.
VANILLA = ("vanilla", "vanilla_source")
BACKENDS = ("fast", "cvxpy")
PRIORS = ("uniform", "source")
CONSTRAINT_TOL = 1e-9


def estimate(counts, Ps, info: si.SideInfo | None, prior: str | None = None, backend: str = "fast"):
    """Estimate the target kernel from transition counts.

    Parameters
    ----------
    counts : array_like of shape (S, A, S), or scipy.sparse CSR of shape (S·A, S)
        Nonnegative integer counts ``counts[s, a, j]`` of observed transitions,
        in the kind of ``Ps``.
    Ps : array_like of shape (S, A, S), or scipy.sparse CSR of shape (S·A, S)
        Source kernel (see :mod:`ibe_core.kernels`).
    info : Distance, Moment, Density or None
        Side information; ``None`` gives the vanilla MLE.
    prior : {"uniform", "source"}, optional
        Row used for pairs without samples.  Default: ``"uniform"`` for
        vanilla, ``"source"`` with side information.
    backend : {"fast", "cvxpy"}
        ``"cvxpy"`` needs a dense kernel.

    Returns
    -------
    ndarray of shape (S, A, S), or CSR of shape (S·A, S) (same class as ``Ps``)
        A stochastic kernel; every sampled row meets the side information.
        A sparse estimate stores, in each row, the support of the source row
        plus the observed next states (:data:`SUPPORT_RULE`).

    Raises
    ------
    ValueError
        Invalid counts, kernel, side information, prior or backend.
    side_info.InfeasibleSideInformation
        Density caps that sum below one for some pair.

    Examples
    --------
    >>> import numpy as np
    >>> from ibe_core import envs, estimation, sampling, side_info
    >>> prob = envs.make("frozen_lake")
    >>> counts = sampling.sample_counts(prob.target.P, n=200, rng=np.random.default_rng(0))
    >>> info = side_info.oracle("distance", prob.source.P, prob.target.P)
    >>> P_hat = estimation.estimate(counts, prob.source.P, info)
    >>> P_hat.shape, bool(np.allclose(P_hat.sum(axis=2), 1.0))
    ((16, 4, 16), True)
    >>> bool(side_info.contains(info, prob.source.P, P_hat).all())   # inside the constraint set
    True
    """
    Ps = kernels.check_kernel(Ps, "Ps")
    sparse = kernels.is_sparse(Ps)
    counts = kernels.check_counts(counts, Ps, keep_integers=True) if sparse else _lean_counts(counts, Ps.shape)
    check_choice(backend, BACKENDS, "backend")
    if prior is None:
        prior = "uniform" if info is None else "source"
    prior = check_choice(prior, PRIORS, "prior")
    if info is not None:
        si.check_feasible(info, Ps)
    return estimate_trusted(counts, Ps, info, prior, backend)


def estimate_trusted(counts, Ps, info: si.SideInfo | None, prior: str, backend: str = "fast"):
    """:func:`estimate` of inputs already validated, without validating them again.

    For callers that made the inputs themselves: a sweep estimates from
    counts it counted (``sampling.counts_from_transitions``), on a problem's
    validated source kernel, with the oracle side information of that
    problem (feasible: the target meets it).  ``prior`` must be given
    (``"uniform"`` or ``"source"``).  The answer is still checked: every row
    a distribution inside the side-information set.
    """
    sparse = kernels.is_sparse(Ps)
    if sparse and backend != "fast":
        raise ValueError("backend 'cvxpy' needs a dense kernel; convert with ibe_core.kernels.to_dense "
                         "(the reference solves one conic program per pair, for small problems)")
    rows = Sparse(counts, Ps) if sparse else Dense(counts, Ps)
    out = rows.with_prior(prior)
    for block in rows.blocks():
        if info is None:
            p = block.n / block.n.sum(axis=1, keepdims=True)
        else:
            p = _fast_rows(info, block) if backend == "fast" else _reference_rows(info, block)
        _check_distributions(p, block)
        if info is not None and backend == "fast":
            _check_block(p, info, block)
        rows.write(out, block, p)
        del block, p  # (before the next block is built: two blocks' tables alive at once would double the peak)
    return out


#: The support of a sparse estimate's rows, in words.
SUPPORT_RULE = (
    "A sparse estimate's row (s, a) stores the states in the support of the source row Ps[s, a] "
    "plus the next states observed from (s, a); every other state gets probability 0. "
    "Distance, density and vanilla answers never put mass elsewhere (their dense optimum lives there), "
    "so sparse and dense agree. Moment IBE is solved over that support: its unobserved coordinates "
    "may only take mass on states the source row reaches; the dense program may also move mass to "
    "unobserved states outside it (the extremes of a feature), so where it does the two differ "
    "(the sparse answer is the optimum of the program restricted to the support). "
    "Pairs without samples keep the source row; the uniform prior is uniform over the source row's support."
)


def estimate_method(
    method: str, counts, Ps, Pt, features=None, slack: float = 0.0, backend: str = "fast"
) -> np.ndarray:
    """Estimate with one of :data:`METHODS`, using the oracle side information.

    ``"vanilla"`` is the MLE with a uniform prior, ``"vanilla_source"`` the
    MLE with the source prior; the others build
    ``side_info.oracle(method, Ps, Pt, features, slack)`` and call :func:`estimate`.
    """
    check_choice(method, METHODS, "method")
    info = None if method in VANILLA else si.oracle(method, Ps, Pt, features=features, slack=slack)
    return estimate_with(method, counts, Ps, info, backend=backend)


def estimate_with(method: str, counts, Ps, info: si.SideInfo | None, backend: str = "fast"):
    """:func:`estimate_method` given the method's side information ``info`` (``None`` for :data:`VANILLA`).

    For callers that estimate many samples of one problem and build its
    oracle side information once (``ibe_core.experiments.shared``).
    """
    check_choice(method, METHODS, "method")
    if (info is None) != (method in VANILLA):
        raise ValueError(f"method {method!r} needs {'no' if method in VANILLA else 'its'} side information")
    return estimate(counts, Ps, info, prior=method_prior(method), backend=backend)


def method_prior(method: str) -> str:
    """The prior :func:`estimate_method` gives pairs without samples: uniform for vanilla, else the source."""
    return "uniform" if method == "vanilla" else "source"


def log_likelihood(counts, P) -> np.ndarray:
    """``Σ_j n_j log P[s, a, j]`` over the observed next states, shape ``(S, A)``.

    ``-inf`` where an observed next state has probability 0.
    """
    P = check_kernel(P, "P")
    n = check_counts(counts, P.shape)
    with np.errstate(divide="ignore"):
        logs = np.where(n > 0, np.log(np.where(n > 0, P, 1.0)), 0.0)
    return (n * logs).sum(axis=2)


def _lean_counts(counts, shape):
    """Dense counts validated without a float copy of an integer array (chunk by chunk; the full check on error)."""
    if not (isinstance(counts, np.ndarray) and counts.shape == tuple(shape) and counts.dtype.kind in "iuf"):
        return check_counts(counts, shape)
    per_state = max(1, shape[1] * shape[2])
    step = max(1, max(1 << 12, shape[0] * per_state // 16) // per_state)  # chunks of about 1/16 of the array
    for s0 in range(0, shape[0], step):
        try:
            check_counts(counts[s0:s0 + step], (min(step, shape[0] - s0),) + tuple(shape[1:]))
        except ValueError:
            check_counts(counts, shape)  # the message names the entry in the whole array
            raise
    return counts


def _fast_rows(info, block) -> np.ndarray:
    if isinstance(info, si.Distance):
        return solve_distance(block.n, block.q, block.bound(info.d))
    if isinstance(info, si.Moment):
        delta = block.bound(info.delta)
        if block.idx is None:
            return solve_moment(block.n, block.q, info.features, delta)
        return solve_moment_local(block.n, block.q, block.idx, block.width, info.features, delta)
    return solve_density(block.n, block.q, block.bound(info.B))


def _reference_rows(info, block) -> np.ndarray:
    from ibe_core._ibe import reference  # cvxpy loads only when asked for

    if isinstance(info, si.Distance):
        return reference.solve_rows("distance", block.n, block.q, d=block.bound(info.d))
    if isinstance(info, si.Moment):
        return reference.solve_rows("moment", block.n, block.q, features=info.features,
                                    delta=block.bound(info.delta))
    B = block.bound(info.B)
    return reference.solve_rows("density", block.n, block.q, caps=(B if B.ndim == 2 else B[:, None]) * block.q)


def _check_distributions(p, block) -> None:
    """Refuse to return rows that are not distributions."""
    sums = p.sum(axis=1)
    bad = ~np.isfinite(sums) | (p < 0).any(axis=1) | ~(np.abs(sums - 1.0) <= ROW_SUM_TOL)
    if bad.any():
        k = int(np.argmax(bad))
        raise RuntimeError(f"estimate {block.label(k)} is not a distribution (sum {sums[k]:.15g}); this is a bug")


def _check_block(p, info, block) -> None:
    """Refuse fast-backend rows outside the side-information set (row by row, in the block's columns)."""
    q = block.q
    if isinstance(info, si.Distance):
        amount = np.abs(p - q).sum(axis=1) - block.bound(info.d)
    elif isinstance(info, si.Moment):
        moved = np.einsum("bc,bcm->bm", p - q, info.features[block.idx]) if block.idx is not None else (
            (p - q) @ info.features)
        amount = (np.abs(moved) - block.bound(info.delta)).max(axis=1)
    else:
        B = block.bound(info.B)
        amount = (p - (B if B.ndim == 2 else B[:, None]) * q).max(axis=1)
    bad = ~(np.maximum(amount, 0.0) <= _tolerance(info))
    if bad.any():
        k = int(np.argmax(bad))
        raise RuntimeError(f"estimate {block.label(k)} violates the {info.kind} side information by "
                           f"{amount[k]:.3g}; this is a bug")


def _tolerance(info) -> float:
    """Constraint tolerance in the units of the bound (moment: scaled by the feature magnitude)."""
    if isinstance(info, si.Moment):
        return CONSTRAINT_TOL * max(1.0, float(np.abs(info.features).max()))
    return CONSTRAINT_TOL
