"""Distance IBE: ``max Σ_j n_j log p_j`` over the simplex subject to ``‖p − q‖₁ <= d``.

If the MLE ``n / N`` lies in the ball it is the answer.  Otherwise the budget
binds: a mass ``t = d / 2`` moves from lowered to raised coordinates.  With
multipliers ``λ = ν + η`` and ``μ = ν − η`` (``ν`` for the simplex, ``η >= 0``
for the L1 ball) the KKT conditions on the observed states read

- raised, ``p_j = n_j / λ > q_j``  where ``n_j / q_j > λ``;
- kept,   ``p_j = q_j``            where ``μ <= n_j / q_j <= λ``;
- lowered, ``p_j = n_j / μ < q_j`` where ``n_j / q_j < μ``.

Lowering an unobserved state costs no likelihood, so unobserved states are
lowered first.  ``λ`` solves ``Σ_O (n_j/λ − q_j)_+ = t``.  If the unobserved
source mass ``q_U >= t`` then ``μ = 0`` (no observed state is lowered) and the
unobserved states keep ``q_U − t`` between them — any split is optimal; we
keep them proportional to the source, ``p_j = q_j (q_U − t) / q_U``.
Otherwise the unobserved states go to 0 and ``μ > 0`` solves
``Σ_O (q_j − n_j/μ)_+ = t − q_U``.  Both equations are piecewise ``a/x − b``
between the sorted ratios ``n_j / q_j``, so sorting gives them exactly.
(Because the MLE is infeasible, ``μ < N < λ``: no state is both raised and lowered.)

Edge cases: ``d = 0`` gives ``p = q`` (observed states with ``q_j = 0`` are then
impossible and carry no mass); ``d >= 2`` never binds; an observed state with
``q_j = 0`` has an infinite ratio and is always raised.
"""
from __future__ import annotations

import numpy as np

from ibe_core._ibe.support import Support


def solve_distance(n: np.ndarray, q: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Exact distance-IBE rows.

    Parameters
    ----------
    n : ndarray of shape (P, S)
        Counts per row (each row with at least one count).
    q : ndarray of shape (P, S)
        Source rows.
    d : ndarray of shape (P,)
        L1 bounds, nonnegative.

    Returns
    -------
    ndarray of shape (P, S)
        Stochastic rows with ``‖p − q‖₁ <= d`` (up to rounding).
    """
    sup = Support.of(n > 0)
    n_obs, q_obs = sup.gather(n), sup.gather(q)
    N = n_obs.sum(axis=1)
    q_unobs = np.maximum(q.sum(axis=1) - q_obs.sum(axis=1), 0.0)
    mle_obs = n_obs / N[:, None]
    free = np.abs(mle_obs - q_obs).sum(axis=1) + q_unobs <= d
    bind = ~free & (d > 0)

    # unobserved states: 0 for the MLE, kept for d = 0, scaled down when the budget binds
    unobs_scale = np.where(free, 0.0, 1.0)
    p_obs = np.where(free[:, None], mle_obs, q_obs)
    if bind.any():
        rows = np.flatnonzero(bind)
        p_obs[rows], unobs_scale[rows] = _transfer(n_obs[rows], q_obs[rows], q_unobs[rows], d[rows] / 2.0)
    return sup.scatter(q * unobs_scale[:, None], p_obs)


def _transfer(n, q, q_unobs, t) -> tuple[np.ndarray, np.ndarray]:
    """Optimal observed entries and the unobserved scale when a mass ``0 < t < 1`` must move.

    ``n``, ``q`` of shape (P, K) hold the observed states (padding: ``n = 0``).
    """
    obs = n > 0
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(obs, n / q, np.nan)  # +inf where q_j = 0
    lam = _solve_raise(n, q, ratio, obs, t)
    p = np.where(obs & (ratio > lam[:, None]), n / lam[:, None], q)

    spare = q_unobs >= t
    scale = np.zeros_like(t)
    np.divide(q_unobs - t, q_unobs, out=scale, where=spare & (q_unobs > 0))
    need = ~spare
    if need.any():
        rows = np.flatnonzero(need)
        mu = _solve_lower(n[rows], q[rows], ratio[rows], obs[rows], t[rows] - q_unobs[rows])
        lowered = obs[rows] & (ratio[rows] < mu[:, None])
        p[rows] = np.where(lowered, n[rows] / mu[:, None], p[rows])
    return p, scale


def _solve_raise(n, q, ratio, obs, t) -> np.ndarray:
    """``λ`` with ``Σ_O (n_j/λ − q_j)_+ = t``: breakpoints sorted from the largest ratio down."""
    key = np.where(obs, ratio, -1.0)
    order = np.argsort(-key, axis=1, kind="stable")
    r = np.take_along_axis(key, order, axis=1)
    N_k = np.cumsum(np.take_along_axis(n, order, axis=1), axis=1)
    Q_k = np.cumsum(np.take_along_axis(np.where(obs, q, 0.0), order, axis=1), axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        excess = N_k / r - Q_k  # f(ρ_(k)), nondecreasing in k; 0 for infinite ratios
    excess = np.where(r >= 0, excess, np.inf)
    # raised = the k largest ratios; f(ρ_(1)) = 0 <= t, so k >= 1 (guard against rounding)
    k = np.maximum((excess <= t[:, None]).sum(axis=1), 1)
    rows = np.arange(n.shape[0])
    return N_k[rows, k - 1] / (t + Q_k[rows, k - 1])


def _solve_lower(n, q, ratio, obs, need) -> np.ndarray:
    """``μ`` with ``Σ_O (q_j − n_j/μ)_+ = need`` (``0 < need < q_O``): ratios sorted up."""
    lowerable = obs & (q > 0)
    key = np.where(lowerable, ratio, np.inf)
    order = np.argsort(key, axis=1, kind="stable")
    r = np.take_along_axis(key, order, axis=1)
    N_k = np.cumsum(np.take_along_axis(np.where(lowerable, n, 0.0), order, axis=1), axis=1)
    Q_k = np.cumsum(np.take_along_axis(np.where(lowerable, q, 0.0), order, axis=1), axis=1)
    with np.errstate(invalid="ignore"):
        deficit = Q_k - N_k / r  # g(ρ_(k)), nondecreasing in k
    deficit = np.where(np.isfinite(r), deficit, np.inf)
    # lowered = the k smallest ratios; g(ρ_(1)) = 0 <= need, so k >= 1 (guard against rounding)
    k = np.maximum((deficit <= need[:, None]).sum(axis=1), 1)
    rows = np.arange(n.shape[0])
    return N_k[rows, k - 1] / (Q_k[rows, k - 1] - need)
