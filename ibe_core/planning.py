r"""Planning in (TV-robust) tabular MDPs: Bellman operators, solvers, evaluation.

The robust Bellman optimality equation (paper, Appendix C) is

.. math::

    V(s) = \max_a \{ R[s, a] + \gamma\, \sigma_{s,a}(V) \},\qquad
    \sigma_{s,a}(V) = \min \{ q \cdot V : q \in \Delta(\mathcal S),\
    \tfrac12 \|q - P[s, a]\|_1 \le \rho[s, a] \},

with the non-robust case ``rho = 0`` giving ``sigma = P[s, a] . V``.  The
set is (s, a)-rectangular, so the minimum is taken per pair.  The worst case
has a closed form: move up to ``rho`` of probability mass away from the
highest-valued next states, highest first, onto a lowest-valued one.  One
sort of ``V`` serves every pair (:func:`worst_case_tv`).

Solver (:func:`solve`): modified policy iteration
(:mod:`ibe_core._planning.solvers`).  One Bellman sweep gives a greedy
policy; partial evaluation then sweeps ``V <- r_pi + gamma Q_pi V`` with the
adversary's reply ``Q_pi`` (``P_pi`` without robustness) a number of times
that adapts to how fast the span of the change falls, and hands over to an
exact evaluation -- policy iteration, with the robust evaluation done by
policy iteration on the adversary (Iyengar 2005, Sec. 4) -- where a dense
linear solve is the cheaper way.  Kernels may be dense ``(S, A, S)`` or
sparse CSR ``(S*A, S)`` (:mod:`ibe_core.kernels`); a sparse sweep is a CSR
product, and a sparse row's TV worst case needs only its support and the
lowest-valued state (:mod:`ibe_core._planning.sparse_tv`, ``O(nnz)`` per
sweep).  Functions return the kind of kernel they were given.

The robust sweep (:mod:`ibe_core._planning.tv`).  ``sigma`` for all pairs
of a dense kernel costs one pass over the kernel (as a plain sweep ``P V``)
plus work on the top ``K`` next states in ``V`` order only, ``K`` being the
depth at which every row's running mass reaches its radius.  The worst
kernel ``Q`` (all pairs) depends on ``V`` only through its ranking, so value
iteration keeps it while the ranking holds, and such a sweep is one product
``Q V`` (exact, ties included).  What each kind of sweep costs is measured in
``docs/speed.md``.

Stopping rule.  Whatever the path, the answer is certified by the Bellman
residual: the Bellman operator ``T`` is a ``gamma``-contraction in the sup
norm, so for any ``V``

.. math::

    \|V - V^*\|_\infty \le \frac{\|T V - V\|_\infty}{1 - \gamma}.

:func:`solve` returns only when ``||T V - V||_inf <= tol (1 - gamma)``,
which guarantees ``||values - V*||_inf <= tol``.  It gets there early by
MacQueen's bounds: once ``gamma span(T V - V) / 2 <= tol (1 - gamma)``, the
iterate shifted by a constant meets the residual rule (checked by one more
sweep).  If the iteration stalls the solver falls back to plain (robust)
value iteration from the current iterate -- Algorithm 1 of the paper --
under the same certificate.  If ``max_iter`` is exhausted first, it warns
(``RuntimeWarning``) and returns ``converged=False``.

References
----------
Puterman, M. L. (1994). *Markov Decision Processes*, Sec. 6.2-6.5.
Iyengar, G. N. (2005). Robust dynamic programming. *Math. Oper. Res.* 30(2).
Kaufman, D. L. and Schaefer, A. J. (2013). Robust modified policy iteration.
*INFORMS J. Computing* 25(3).
Nilim, A. and El Ghaoui, L. (2005). Robust control of Markov decision
processes with uncertain transition matrices. *Oper. Res.* 53(5).
"""
from __future__ import annotations

import threading
from dataclasses import replace

import numpy as np

from ibe_core._adversary import Adversary, adversary
from ibe_core._planning import TVModel, single_threaded_blas
from ibe_core._planning.solvers import (
    PlanResult,
    check_mdp,
    deadline,
    evaluate_policy,
    exact_solves_fit,
    finish,
    modified_policy_iteration,
)
from ibe_core._planning.solvers import value_iteration as _value_iteration
from ibe_core._ties import break_ties, check_ties, tied
from ibe_core._trace import Trace, trace
from ibe_core._uncertainty import UNCERTAINTIES, make_model
from ibe_core.checks import as_float_array, check_choice, check_policy, check_radius, check_stopping, check_values
from ibe_core.kernels import check_kernel, from_rows, is_sparse, shape_of

__all__ = [
    "Adversary", "PlanResult", "PolicyEvaluator", "Trace", "UNCERTAINTIES", "adversary", "bellman_operator", "evaluate",
    "greedy_policy", "performance", "q_values", "solve", "tied_actions", "trace", "value_iteration",
    "worst_case", "worst_case_tv",
]


def _model(P, R, gamma, rho, uncertainty) -> TVModel:
    """The model of a checked MDP over the ``uncertainty`` set: ``"tv"``, ``"kl"`` or ``"chi2"``."""
    check_choice(uncertainty, UNCERTAINTIES, "uncertainty")
    return make_model(P, R, gamma, rho, uncertainty)


# --------------------------------------------------------------------------
# Public operators
# --------------------------------------------------------------------------


def worst_case_tv(P, V, radius) -> np.ndarray:
    r"""Worst-case expected value over a TV ball around every row of ``P``.

    .. math:: \sigma[s, a] = \min\{q \cdot V : q \in \Delta,\ \tfrac12\|q - P[s,a]\|_1 \le \rho[s,a]\}

    Parameters
    ----------
    P : array_like of shape (S, A, S), or CSR of shape (S*A, S)
    V : array_like of shape (S,)
    radius : float or array_like of shape (S, A)
        TV radius; 0 gives ``P[s, a] . V``, ``>= 1`` gives ``min V``.

    Returns
    -------
    ndarray of shape (S, A)
    """
    P = check_kernel(P, "P")
    S, A = shape_of(P)
    V = check_values(V, S)
    rho = check_radius(radius, S, A)
    model = TVModel(P, np.zeros((S, A)), 0.0, rho)
    return model.sigma(V, cached=False).reshape(S, A)


def worst_case(P, V, radius, uncertainty: str = "tv"):
    r"""The adversary's kernel: for every pair, a minimiser of ``q . V`` over the ball around ``P[s, a]``.

    Balls: TV ``1/2 ||q - p||_1 <= r``; KL ``sum_j q_j log(q_j / p_j) <=
    r``; chi-square ``sum_j (q_j - p_j)^2 / p_j <= r``.  The KL and
    chi-square balls keep ``q`` on the support of ``p``.  Engines:
    :mod:`ibe_core._planning.tv`, :mod:`ibe_core._planning.sparse_tv` and
    :mod:`ibe_core._uncertainty`.

    Parameters
    ----------
    P : array_like of shape (S, A, S), or CSR of shape (S*A, S)
    V : array_like of shape (S,)
    radius : float or array_like of shape (S, A), nonnegative
    uncertainty : {"tv", "kl", "chi2"}

    Returns
    -------
    ndarray of shape (S, A, S), or CSR of shape (S*A, S) for a sparse ``P``
        ``Q`` with ``Q[s, a] . V = sigma[s, a]``, the worst-case expected next
        value.  A sparse row's worst case lives on its support plus
        ``argmin V`` (TV) or on its support (KL, chi-square).
    """
    P = check_kernel(P, "P")
    S, A = shape_of(P)
    V = check_values(V, S)
    rho = check_radius(radius, S, A)
    model = _model(P, np.zeros((S, A)), 0.0, rho, uncertainty)
    if model.worst is None:
        return P.copy()
    Q = from_rows(model.worst.worst_rows(V, np.arange(S * A)), P)
    if is_sparse(Q):
        Q.eliminate_zeros()  # entries the adversary emptied
    return Q


def q_values(P, R, gamma, V, radius=0.0, uncertainty: str = "tv") -> np.ndarray:
    """Robust action values ``R[s, a] + gamma * sigma[s, a](V)``, shape (S, A); ``P`` dense or CSR."""
    P, R, gamma, rho = check_mdp(P, R, gamma, radius)
    V = check_values(V, shape_of(P)[0])
    return _model(P, R, gamma, rho, uncertainty).q(V, cached=False)


def bellman_operator(P, R, gamma, V, radius=0.0) -> np.ndarray:
    """The (robust) Bellman optimality operator ``(T V)(s) = max_a q(V)[s, a]``, shape (S,)."""
    return q_values(P, R, gamma, V, radius).max(axis=1)


def greedy_policy(P, R, gamma, V, radius=0.0) -> np.ndarray:
    """A policy greedy for ``V`` (first maximising action), shape (S,) int."""
    return q_values(P, R, gamma, V, radius).argmax(axis=1)


def tied_actions(P, R, gamma, V, radius=0.0, uncertainty: str = "tv", tol: float = 1e-8) -> np.ndarray:
    """Actions whose robust action value at ``V`` is within ``2 tol`` of the best, shape (S, A) bool.

    With ``V`` the values of :func:`solve` at tolerance ``tol``, these are the
    actions ``ties="random"`` chooses among; a state with more than one is tied.
    """
    tol, _ = check_stopping(tol, 1)
    return tied(q_values(P, R, gamma, V, radius, uncertainty), 2.0 * tol)


def performance(V) -> float:
    """State-average value ``(1/S) sum_s V(s)``, the paper's target performance."""
    V = as_float_array(V, "V", ndim=1)
    if V.size == 0:
        raise ValueError("V is empty; it needs one value per state")
    return float(V.mean())


# --------------------------------------------------------------------------
# Solvers
# --------------------------------------------------------------------------


def solve(P, R, gamma, radius=0.0, tol: float = 1e-8, max_iter: int = 10_000, uncertainty: str = "tv",
          ties: str = "first", rng=None) -> PlanResult:
    """Optimal (robust) values and a greedy policy, certified to ``tol``.

    Parameters
    ----------
    P : array_like of shape (S, A, S), or CSR of shape (S*A, S)
    R : array_like of shape (S, A)
    gamma : float in [0, 1)
    radius : float or array_like of shape (S, A)
        Radius of the uncertainty set around each ``P[s, a]``; 0 is the
        ordinary MDP.
    tol : float > 0
        When ``converged``, ``||values - V*||_inf <= tol`` is guaranteed
        (``residual <= tol (1 - gamma)``; over KL balls up to the accuracy
        of the worst case itself, ``1e-14`` of the span of ``V``).
    max_iter : int >= 1
        Budget of policy-improvement steps plus fallback sweeps.
    uncertainty : {"tv", "kl", "chi2"}
        The set (see :func:`worst_case`); the solver and its certificate are the same.
    ties : {"first", "random"}
        ``"first"``: the solver's deterministic choice (see ``PlanResult.policy``).
        ``"random"``: uniform, from ``rng``, among the actions whose robust
        action value at ``values`` is within ``2 tol`` of the best (values
        are certified to ``tol``, so equally good actions may differ by that
        much); such a policy is within ``2 tol / (1 - gamma)`` of optimal.
    rng : numpy.random.Generator, optional
        Required for ``ties="random"`` (one ``rng.random((S, A))`` call).

    Returns
    -------
    PlanResult
        ``values`` (S,), ``policy`` (S,) int, ``iterations``, ``converged``,
        ``residual``, ``sweeps``, ``solves``, ``policy_sweeps``.

    Examples
    --------
    >>> import numpy as np
    >>> from ibe_core import envs, kernels, planning
    >>> prob = envs.make("frozen_lake")
    >>> V, pi = planning.solve(prob.target.P, prob.R, prob.gamma)
    >>> round(planning.performance(V), 2), pi.shape
    (19.86, (16,))
    >>> robust = planning.solve(prob.target.P, prob.R, prob.gamma, radius=0.1)
    >>> robust.converged, bool((robust.values <= V + 1e-9).all())   # the worst case can only cost
    (True, True)
    >>> sparse = planning.solve(kernels.to_sparse(prob.target.P), prob.R, prob.gamma, radius=0.1)
    >>> bool(np.abs(sparse.values - robust.values).max() <= 2e-8)   # the same problem as a CSR kernel
    True
    """
    P, R, gamma, rho = check_mdp(P, R, gamma, radius)
    tol, max_iter = check_stopping(tol, max_iter)
    ties, rng = check_ties(ties, rng)
    model = _model(P, R, gamma, rho, uncertainty)
    eps = tol * (1.0 - gamma)
    with single_threaded_blas(not is_sparse(P)):
        result = modified_policy_iteration(model, eps, tol, max_iter, exact_solves_fit(P))
        if ties == "first":
            return result
        q = model.q(result.values, cached=False)
        return replace(result, policy=break_ties(q, result.policy, ties, rng, 2.0 * tol))


def value_iteration(P, R, gamma, radius=0.0, tol: float = 1e-8, max_iter: int = 10_000) -> PlanResult:
    """Plain (robust) value iteration from ``V = 0`` -- the paper's Algorithm 1.

    Same inputs (dense or sparse kernels), certificate and result as
    :func:`solve`; kept as the simple reference solver (one sweep per
    iteration, about ``log(tol (1 - gamma) / span) / log(gamma)`` sweeps).
    """
    P, R, gamma, rho = check_mdp(P, R, gamma, radius)
    tol, max_iter = check_stopping(tol, max_iter)
    model = TVModel(P, R, gamma, rho)
    eps = tol * (1.0 - gamma)
    end = deadline()
    with single_threaded_blas(not is_sparse(P)):
        V, q, residual, sweeps = _value_iteration(model, np.zeros(model.S), eps, max_iter, end)
    return finish(V, q.argmax(axis=1), residual, sweeps, sweeps, 0, eps, tol, gamma, max_iter, end=end)


def evaluate(policy, P, R, gamma, radius=0.0, tol: float = 1e-10, max_iter: int = 100_000,
             uncertainty: str = "tv") -> np.ndarray:
    """Value of a policy: exact linear solve, or its robust value over the ball (``uncertainty``: tv, kl, chi2).

    Parameters
    ----------
    policy : array_like of shape (S,) int, or (S, A) action probabilities
    P : array_like of shape (S, A, S), or CSR of shape (S*A, S)
    R : array_like of shape (S, A)
    gamma : float in [0, 1)
    radius : float or array_like of shape (S, A)
        0: ``V = (I - gamma P_pi)^{-1} r_pi``.  Otherwise the robust value
        ``V = r_pi + gamma sum_a pi(a|s) sigma[s, a](V)`` (the paper's
        Algorithm 2), computed by adversary policy iteration and certified by
        ``||T_pi V - V||_inf <= tol (1 - gamma)``.  Sparse kernels (and dense
        ones past ``2000`` states) are evaluated by iterating ``T_pi`` under
        that certificate, as is any evaluation that stalls.
    tol : float > 0
        Bound on the error of the (robust) value (a dense linear solve is exact).
    max_iter : int >= 1
        Sweep budget of the iteration.
    uncertainty : {"tv", "kl", "chi2"}
        The set around each ``P[s, a]`` (see :func:`worst_case`).

    Returns
    -------
    ndarray of shape (S,)
    """
    return PolicyEvaluator(P, R, gamma, radius, tol, max_iter, uncertainty)(policy)


class PolicyEvaluator:
    """:func:`evaluate` of many policies on one MDP: the MDP validated and its model built once.

    ``PolicyEvaluator(P, R, gamma, radius, tol, max_iter, uncertainty)(policy)`` is
    ``evaluate(policy, P, R, gamma, radius, tol, max_iter, uncertainty)``, the same numbers
    (an exact evaluation reads nothing of the model that an earlier one changed).

    Calling it with ``start`` (shape (S,)) starts a robust evaluation from
    the adversary's reply to ``start`` instead of to zeros: with ``start``
    the non-robust values of the same policy this typically takes one or two
    linear solves instead of three or four, and it ends at the same
    adversary (``tests/test_planning_evaluator.py`` compares the two).

    One evaluator may be shared by threads (the dashboard's sessions share
    them): calls take turns, because the model's worst case keeps scratch
    buffers and a cached kernel between calls.
    """

    def __init__(self, P, R, gamma, radius=0.0, tol: float = 1e-10, max_iter: int = 100_000,
                 uncertainty: str = "tv") -> None:
        P, R, gamma, rho = check_mdp(P, R, gamma, radius)
        self.tol, self.max_iter = check_stopping(tol, max_iter)
        self.S, self.A = shape_of(P)
        self.sparse = is_sparse(P)
        self._model = _model(P, R, gamma, rho, uncertainty)
        self._turn = threading.Lock()

    def __call__(self, policy, start=None) -> np.ndarray:
        """The (robust) value of ``policy`` ((S,) int or (S, A) probabilities), shape (S,)."""
        pi = check_policy(policy, self.S, self.A)
        if start is not None:
            start = np.array(check_values(start, self.S, "start"), dtype=np.float64)
        with self._turn, single_threaded_blas(not self.sparse):
            return evaluate_policy(self._model, pi, self.tol, self.max_iter, start)
