r"""(Robust) value iteration and policy iteration, recorded step by step (:func:`planning.trace`).

:func:`ibe_core.planning.solve` returns only the answer; a trace keeps every
iterate so that a reader can watch the algorithm work:

- ``method="vi"``: ``V_0 = 0``, ``V_{k+1} = T V_k`` (the paper's Algorithm 1);
  entry ``k`` is ``V_k``, the policy greedy for it and ``||T V_k - V_k||``.
  The residual shrinks at least like ``gamma^k`` (``T`` is a
  ``gamma``-contraction in the sup norm).
- ``method="pi"``: ``pi_0`` greedy for ``V = 0``; entry ``k`` is the (robust)
  value ``V_k`` of ``pi_k``, computed exactly as :func:`planning.evaluate`
  does, ``pi_k`` itself and ``||T V_k - V_k||``; ``pi_{k+1}`` is greedy for
  ``V_k``.  Values never decrease, and the loop ends after finitely many
  steps.

Both stop at the certificate of :func:`planning.solve`:
``||T V - V||_inf <= tol (1 - gamma)``, so the last values are within
``tol`` of the optimum, as the solver's are.  Greedy steps keep an
incumbent action unless another is better by more than ``tol (1 - gamma) / 4``
(the solver's rule), so the "changed actions" are real changes, not rounding.
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from ibe_core._planning import TVModel, single_threaded_blas
from ibe_core._planning.solvers import best_value, check_mdp, evaluate_policy, improve
from ibe_core.checks import check_choice, check_stopping

METHODS = ("vi", "pi")
# Every iterate is kept: refuse traces that would hold more values than this.
MAX_RECORDED = 20_000_000


@dataclass(frozen=True, eq=False)
class Trace:
    """The iterates of :func:`trace`; ``K`` entries, the last one certified when ``converged``.

    Attributes
    ----------
    method : {"vi", "pi"}
    values : ndarray of shape (K, S)
        ``V_k``: the value-iteration iterate, or the value of policy ``k``.
    policies : ndarray of shape (K, S), int
        Value iteration: greedy for ``values[k]``; policy iteration: the
        policy whose value is ``values[k]``.
    residuals : ndarray of shape (K,)
        Bellman residuals ``||T V_k - V_k||_inf``.
    changed : ndarray of shape (K, S), bool
        States whose action differs from the entry before (none at ``k = 0``).
    converged : bool
        Whether the last residual meets ``tol (1 - gamma)``.
    gamma, tol : float
    """

    method: str
    values: np.ndarray
    policies: np.ndarray
    residuals: np.ndarray
    changed: np.ndarray
    converged: bool
    gamma: float
    tol: float

    def __len__(self) -> int:
        return len(self.residuals)

    @property
    def n_changed(self) -> np.ndarray:
        """Number of states whose action changed at each entry, shape (K,) int."""
        return self.changed.sum(axis=1)

    @property
    def contraction(self) -> np.ndarray:
        """The envelope ``residuals[0] * gamma^k`` the value-iteration residuals stay below, shape (K,)."""
        return self.residuals[0] * self.gamma ** np.arange(len(self))


def trace(P, R, gamma, radius=0.0, method: str = "vi", tol: float = 1e-8, max_iter: int = 10_000) -> Trace:
    """Run (robust) value or policy iteration and keep every iterate.

    Parameters
    ----------
    P : array_like of shape (S, A, S), or CSR of shape (S*A, S)
    R : array_like of shape (S, A)
    gamma : float in [0, 1)
    radius : float or array_like of shape (S, A)
        TV radius (0: the ordinary MDP).
    method : {"vi", "pi"}
    tol : float > 0
        The certificate of :func:`planning.solve`.
    max_iter : int >= 1
        At most this many entries (``max_iter * S`` at most ``MAX_RECORDED``).

    Returns
    -------
    Trace

    Warns
    -----
    RuntimeWarning
        If ``max_iter`` entries pass without the certificate (``converged=False``).
    """
    P, R, gamma, rho = check_mdp(P, R, gamma, radius)
    tol, max_iter = check_stopping(tol, max_iter)
    method = check_choice(method, METHODS, "trace method")
    model = TVModel(P, R, gamma, rho)
    S = model.S
    if max_iter * S > MAX_RECORDED:
        raise ValueError(f"max_iter = {max_iter} with S = {S} states would record {max_iter * S:,} values; "
                         f"at most {MAX_RECORDED:,} are kept (lower max_iter)")
    eps = tol * (1.0 - gamma)
    with single_threaded_blas():
        steps = _vi_steps(model, eps, max_iter) if method == "vi" else _pi_steps(model, eps, tol, max_iter)
        values, policies, residuals = (np.array(x) for x in zip(*steps))
    changed = np.zeros(policies.shape, dtype=bool)
    changed[1:] = policies[1:] != policies[:-1]
    converged = bool(residuals[-1] <= eps)
    if not converged:
        warnings.warn(
            f"the {method} trace stopped after max_iter = {max_iter} entries with Bellman residual "
            f"{residuals[-1]:.3g} > tol (1 - gamma) = {eps:.3g}; increase max_iter",
            RuntimeWarning, stacklevel=2,
        )
    for arr in (values, policies, residuals, changed):
        arr.setflags(write=False)
    return Trace(method, values, policies.astype(np.int64), residuals, changed, converged, gamma, tol)


def _vi_steps(model, eps: float, max_iter: int):
    """Yield ``(V_k, greedy policy, residual)`` of value iteration from ``V = 0``."""
    V = np.zeros(model.S)
    pi = None
    margin = eps / 4.0
    for _ in range(max_iter):
        q = model.q(V)
        Tv = best_value(q)
        pi = q.argmax(axis=1) if pi is None else improve(q, pi, margin)
        residual = float(np.abs(Tv - V).max())
        yield V, pi, residual
        if residual <= eps:
            return
        V = Tv


def _pi_steps(model, eps: float, tol: float, max_iter: int):
    """Yield ``(V^{pi_k}, pi_k, residual)`` of (robust) policy iteration from the policy greedy for ``V = 0``."""
    eye_A = np.eye(model.A)
    q = model.q(np.zeros(model.S), cached=False)
    pi = q.argmax(axis=1)
    margin = eps / 4.0
    for _ in range(max_iter):
        # Exact (robust) evaluation, well inside the certificate.
        V = evaluate_policy(model, eye_A[pi], tol * 1e-3, 100_000)
        q = model.q(V, cached=False)
        residual = float(np.abs(best_value(q) - V).max())
        yield V, pi, residual
        nxt = improve(q, pi, margin)
        if residual <= eps or np.array_equal(nxt, pi):
            return
        pi = nxt
