"""The readable reference: one cvxpy program per pair (paper eq. 5, Table 1).

Slow (a few ms per pair, mostly cvxpy's own overhead) and accurate only to
the conic solver's tolerance; it exists to check the fast solvers.  The
objective is written over the observed support,
``Σ_{j: n_j > 0} n_j log p_j`` (the full-vector form is slower and meets
``0 · log 0``).  CLARABEL with tight tolerances first, SCS if it fails.

Observed states the side information forces to probability 0 are left out of
the likelihood, as in the fast backend (see :mod:`ibe_core._ibe.moment`).
The conic answer is returned after clipping its tiny negative entries and
rescaling the row (a projection within the solver's tolerance).  A solver
whose answer is further than ``1e-6`` from the simplex is retried with
default settings, then with SCS; if all fail, ``RuntimeError``.
"""
from __future__ import annotations

import warnings

import cvxpy as cp
import numpy as np

_CLARABEL = {"tol_gap_abs": 1e-12, "tol_gap_rel": 1e-12, "tol_feas": 1e-12, "tol_ktratio": 1e-10, "max_iter": 500}
_SCS = {"eps_abs": 1e-9, "eps_rel": 1e-9, "max_iters": 200_000}
_SIMPLEX_TOL = 1e-6


def solve_rows(kind: str, n: np.ndarray, q: np.ndarray, **params) -> np.ndarray:
    """Reference rows for one kind of side information.

    Parameters
    ----------
    kind : {"distance", "moment", "density"}
    n, q : ndarray of shape (P, S)
        Counts (each row with a count) and source rows.
    params
        ``d`` (P,) for distance; ``features`` (S, M) and ``delta`` (P, M) for
        moment; ``caps`` (P, S) for density.

    Returns
    -------
    ndarray of shape (P, S)
    """
    out = np.empty_like(q)
    for i in range(n.shape[0]):
        if kind == "distance":
            out[i] = _distance_row(n[i], q[i], params["d"][i])
        elif kind == "moment":
            out[i] = _moment_row(n[i], q[i], params["features"], params["delta"][i])
        else:
            out[i] = _density_row(n[i], params["caps"][i])
    return out


def _distance_row(n, q, d) -> np.ndarray:
    if d == 0:  # the ball is the single point q (conic solvers struggle with it)
        return q.copy()
    p = cp.Variable(q.size, nonneg=True)
    allowed = (q > 0) | (d > 0)
    return _solve(p, n, allowed, [cp.sum(p) == 1, cp.norm1(p - q) <= d])


def _density_row(n, caps) -> np.ndarray:
    if caps.sum() <= 1.0:  # caps that just hold the mass: the set is (at most) the point caps / Σ caps
        return caps / caps.sum()
    p = cp.Variable(caps.size, nonneg=True)
    # caps above 1 never bind; huge ones (tiny source entries) only hurt the solver
    return _solve(p, n, caps > 0, [cp.sum(p) == 1, p <= np.minimum(caps, 1.0)])


def _moment_row(n, q, features, delta) -> np.ndarray:
    features, delta = _in_units(features, delta)
    pinned = np.concatenate([np.ones((q.size, 1)), features[:, delta == 0]], axis=1)
    if np.linalg.matrix_rank(pinned) == q.size:  # zero bounds fix every coordinate: the set is the point q
        return q.copy()
    allowed = _reachable(q, features, delta) if ((delta == 0).any() and (q <= 0).any()) else np.ones(q.size, bool)
    try:
        return _moment_program(n, q, features, delta, allowed, np.ones(q.size))
    except RuntimeError:
        # bounds that pin states at tiny source entries defeat the conic solvers' absolute
        # tolerances: the same program with each state in units of its source mass
        return _moment_program(n, q, features, delta, allowed, np.where(q > 0, q, 1.0))


def _moment_program(n, q, features, delta, allowed, unit) -> np.ndarray:
    """The moment program in the variables ``t = p / unit``."""
    t = cp.Variable(q.size, nonneg=True)
    p = cp.multiply(unit, t)
    # log p_j = log t_j + log unit_j: the same maximiser with the objective on t
    # zero bounds as equations: a box of width 0 has no interior for the conic solver
    closed = delta == 0
    constraints = [cp.sum(p) == 1, features[:, closed].T @ (p - q) == 0,
                   cp.abs(features[:, ~closed].T @ (p - q)) <= delta[~closed]]
    return _solve(p, n, allowed, constraints, logs_of=t)


def _in_units(features, delta) -> tuple[np.ndarray, np.ndarray]:
    """Each feature and its bound divided by the feature's largest magnitude (the set is unchanged).

    Keeps the solver's data of order 1 whatever the scale of the features;
    afterwards a bound above 2 cannot bind (moments move by at most ``‖p − q‖₁ <= 2``)
    and is clipped to 4, which stays finite.
    """
    scale = np.abs(features).max(axis=0)
    scale = np.where(scale > 0, scale, 1.0)
    with np.errstate(over="ignore"):
        return features / scale, np.minimum(delta / scale, 4.0)


def _reachable(q, features, delta) -> np.ndarray:
    """States some feasible point gives positive mass: one homogenised LP."""
    features, delta = _in_units(features, delta)
    x, t, theta = cp.Variable(q.size, nonneg=True), cp.Variable(q.size), cp.Variable(nonneg=True)
    cons = [cp.sum(x) == theta, cp.abs(features.T @ x - (features.T @ q) * theta) <= delta * theta,
            t <= x, t <= 1]
    problem = cp.Problem(cp.Maximize(cp.sum(t)), cons)
    try:
        problem.solve(solver=cp.CLARABEL)
    except cp.SolverError:
        problem.solve(solver=cp.SCS)
    return t.value > 0.5


def _solve(p: cp.Expression, n: np.ndarray, allowed: np.ndarray, constraints, logs_of=None) -> np.ndarray:
    """Maximise ``Σ w_j log p_j`` subject to ``constraints``.

    ``logs_of`` (default ``p``) is what the logarithms are taken of: ``p`` divided by
    positive constants, which changes the objective by a constant only.
    """
    obs = np.flatnonzero((n > 0) & allowed)
    forced = np.flatnonzero(~allowed)
    if forced.size:
        constraints = constraints + [p[forced] == 0]
    # weights n / N (same maximiser) keep the objective of order 1 for the solver's tolerances
    # (divided by the largest count first: the sum of counts near the largest float overflows)
    weights = n[obs] / n[obs].max() if obs.size else n[obs]
    weights = weights / weights.sum() if obs.size else weights
    logs_of = p if logs_of is None else logs_of
    objective = cp.sum(cp.multiply(weights, cp.log(logs_of[obs]))) if obs.size else cp.Constant(0.0)
    problem = cp.Problem(cp.Maximize(objective), constraints)
    # tight CLARABEL, then default CLARABEL, then SCS: the first answer on the simplex wins
    attempts = ((cp.CLARABEL, _CLARABEL), (cp.CLARABEL, {}), (cp.SCS, _SCS))
    status = "not solved"
    for solver, options in attempts:
        problem = cp.Problem(cp.Maximize(objective), constraints)
        with warnings.catch_warnings():
            # "solution may be inaccurate" is expected at these tolerances; callers compare with slack
            warnings.simplefilter("ignore")
            try:
                problem.solve(solver=solver, **options)
            except cp.SolverError:
                continue
        status = problem.status
        if p.value is not None and status in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) and _on_simplex(p.value):
            return _project(np.asarray(p.value, dtype=np.float64))
    raise RuntimeError(f"reference solver failed: status {status}")


def _on_simplex(p) -> bool:
    p = np.asarray(p, dtype=np.float64)
    return bool(np.isfinite(p).all() and p.min() >= -_SIMPLEX_TOL and abs(p.sum() - 1.0) <= _SIMPLEX_TOL)


def _project(p: np.ndarray) -> np.ndarray:
    p = np.maximum(p, 0.0)
    return p / p.sum()
