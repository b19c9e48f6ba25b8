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
``"cvxpy"`` (one conic program per pair, the reference).
"""
from __future__ import annotations

import numpy as np

from ibe_core import side_info as si
from ibe_core._ibe import solve_density, solve_distance, solve_moment
from ibe_core.checks import ROW_SUM_TOL, check_choice, check_counts, check_kernel

METHODS = ("vanilla", "vanilla_source", "distance", "moment", "density_global", "density_local")
BACKENDS = ("fast", "cvxpy")
PRIORS = ("uniform", "source")
CONSTRAINT_TOL = 1e-9


def estimate(counts, Ps, info: si.SideInfo | None, prior: str | None = None, backend: str = "fast") -> np.ndarray:
    """Estimate the target kernel from transition counts.

    Parameters
    ----------
    counts : array_like of shape (S, A, S)
        Nonnegative integer counts ``counts[s, a, j]`` of observed transitions.
    Ps : array_like of shape (S, A, S)
        Source kernel.
    info : Distance, Moment, Density or None
        Side information; ``None`` gives the vanilla MLE.
    prior : {"uniform", "source"}, optional
        Row used for pairs without samples.  Default: ``"uniform"`` for
        vanilla, ``"source"`` with side information.
    backend : {"fast", "cvxpy"}

    Returns
    -------
    ndarray of shape (S, A, S)
        A stochastic kernel; every sampled row meets the side information.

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
    Ps = check_kernel(Ps, "Ps")
    n = check_counts(counts, Ps.shape)
    check_choice(backend, BACKENDS, "backend")
    if prior is None:
        prior = "uniform" if info is None else "source"
    prior = check_choice(prior, PRIORS, "prior")
    if info is not None:
        si.check_feasible(info, Ps)

    S = Ps.shape[0]
    P_hat = Ps.copy() if prior == "source" else np.full(Ps.shape, 1.0 / S)
    N = n.sum(axis=2)
    sampled = N > 0
    if not sampled.any():
        return P_hat
    rows_n, rows_q = n[sampled], Ps[sampled]
    if info is None:
        P_hat[sampled] = rows_n / N[sampled][:, None]
    elif backend == "fast":
        P_hat[sampled] = _fast_rows(info, rows_n, rows_q, Ps, sampled)
    else:
        P_hat[sampled] = _reference_rows(info, rows_n, rows_q, Ps, sampled)
    _check_result(P_hat, info, Ps, sampled, backend)
    return P_hat


def estimate_method(
    method: str, counts, Ps, Pt, features=None, slack: float = 0.0, backend: str = "fast"
) -> np.ndarray:
    """Estimate with one of :data:`METHODS`, using the oracle side information.

    ``"vanilla"`` is the MLE with a uniform prior, ``"vanilla_source"`` the
    MLE with the source prior; the others build
    ``side_info.oracle(method, Ps, Pt, features, slack)`` and call :func:`estimate`.
    """
    check_choice(method, METHODS, "method")
    if method == "vanilla":
        return estimate(counts, Ps, None, backend=backend)
    if method == "vanilla_source":
        return estimate(counts, Ps, None, prior="source", backend=backend)
    info = si.oracle(method, Ps, Pt, features=features, slack=slack)
    return estimate(counts, Ps, info, backend=backend)


def log_likelihood(counts, P) -> np.ndarray:
    """``Σ_j n_j log P[s, a, j]`` over the observed next states, shape ``(S, A)``.

    ``-inf`` where an observed next state has probability 0.
    """
    P = check_kernel(P, "P")
    n = check_counts(counts, P.shape)
    with np.errstate(divide="ignore"):
        logs = np.where(n > 0, np.log(np.where(n > 0, P, 1.0)), 0.0)
    return (n * logs).sum(axis=2)


def _fast_rows(info, n, q, Ps, sampled) -> np.ndarray:
    if isinstance(info, si.Distance):
        return solve_distance(n, q, info.d[sampled])
    if isinstance(info, si.Moment):
        return solve_moment(n, q, info.features, info.delta[sampled])
    return solve_density(n, q, info.B[sampled])


def _reference_rows(info, n, q, Ps, sampled) -> np.ndarray:
    from ibe_core._ibe import reference  # cvxpy loads only when asked for

    if isinstance(info, si.Distance):
        return reference.solve_rows("distance", n, q, d=info.d[sampled])
    if isinstance(info, si.Moment):
        return reference.solve_rows("moment", n, q, features=info.features, delta=info.delta[sampled])
    return reference.solve_rows("density", n, q, caps=info.caps(Ps)[sampled])


def _check_result(P_hat, info, Ps, sampled, backend) -> None:
    """Refuse to return a kernel that is not stochastic or, for the fast backend, outside the set."""
    sums = P_hat.sum(axis=2)
    bad = ~np.isfinite(sums) | (P_hat < 0).any(axis=2) | ~(np.abs(sums - 1.0) <= ROW_SUM_TOL)
    if bad.any():
        s, a = np.argwhere(bad)[0]
        raise RuntimeError(f"estimate row ({s}, {a}) is not a distribution (sum {sums[s, a]:.15g}); this is a bug")
    if info is None or backend != "fast":
        return
    excess = np.where(sampled, si.excess(info, Ps, P_hat), 0.0)
    if not (excess <= _tolerance(info)).all():
        s, a = np.argwhere(~(excess <= _tolerance(info)))[0]
        raise RuntimeError(
            f"estimate row ({s}, {a}) violates the {info.kind} side information by {excess[s, a]:.3g}; this is a bug"
        )


def _tolerance(info) -> float:
    """Constraint tolerance in the units of the bound (moment: scaled by the feature magnitude)."""
    if isinstance(info, si.Moment):
        return CONSTRAINT_TOL * max(1.0, float(np.abs(info.features).max()))
    return CONSTRAINT_TOL
