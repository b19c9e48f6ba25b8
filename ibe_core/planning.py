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

Solver (:func:`solve`).  Robust policy iteration (Iyengar 2005, Sec. 4;
the Hoffman--Karp scheme for the max--min game):

1. *Evaluate* the current policy robustly.  For a fixed ``V`` the adversary's
   worst kernel is fixed by the order of ``V`` and the radius, so the robust
   evaluation is itself policy iteration on the adversary: solve the linear
   system ``(I - gamma Q_pi) V = r_pi`` for the current worst kernel
   ``Q_pi``, recompute the worst kernel at the new ``V``, repeat until the
   robust evaluation residual vanishes.  Each step lowers ``V`` and there are
   finitely many worst kernels, so this ends after a few exact solves.
2. *Improve*: ``pi <- argmax_a q(V)``, keeping the current action unless
   another is better by more than a small tie margin (so rounding cannot make
   the loop cycle between equally good actions).

The non-robust problem is the same loop with ``Q_pi = P_pi`` (plain policy
iteration, Howard 1960).

The robust sweep (:mod:`ibe_core._planning.tv`).  ``sigma`` for all pairs
costs one pass over the kernel (as a plain sweep ``P V``) plus work on the
top ``K`` next states in ``V`` order only, ``K`` being the depth at which
every row's running mass reaches its radius.  The worst kernel ``Q`` (all
pairs) depends on ``V`` only through its ranking, so value iteration keeps
it while the ranking holds, and such a sweep is one product ``Q V`` (exact,
ties included).  Policy iteration gains nothing from that cache: each exact
evaluation moves ``V`` to a new ranking, so its sweeps and policy kernels
are computed from scratch.  What each kind of sweep costs is measured in
``docs/speed.md``.

Stopping rule.  Whatever the path, the answer is certified by the Bellman
residual: the Bellman operator ``T`` is a ``gamma``-contraction in the sup
norm, so for any ``V``

.. math::

    \|V - V^*\|_\infty \le \frac{\|T V - V\|_\infty}{1 - \gamma}.

:func:`solve` returns only when ``||T V - V||_inf <= tol (1 - gamma)``,
which guarantees ``||values - V*||_inf <= tol``.  If policy iteration stalls
(a cycle, a value that does not improve, an evaluation that does not settle)
the solver falls back to plain (robust) value iteration from the current
iterate -- Algorithm 1 of the paper -- under the same certificate.  If
``max_iter`` is exhausted first, it warns (``RuntimeWarning``) and returns
``converged=False``.

References
----------
Puterman, M. L. (1994). *Markov Decision Processes*, Sec. 6.2-6.5.
Iyengar, G. N. (2005). Robust dynamic programming. *Math. Oper. Res.* 30(2).
Nilim, A. and El Ghaoui, L. (2005). Robust control of Markov decision
processes with uncertain transition matrices. *Oper. Res.* 53(5).
"""
from __future__ import annotations

import sys
import warnings
from collections.abc import Iterator
from dataclasses import dataclass, replace

import numpy as np

from ibe_core._planning import TVModel, single_threaded_blas
from ibe_core._ties import break_ties, check_ties, tied
from ibe_core._uncertainty import UNCERTAINTIES, make_model
from ibe_core.checks import (
    as_float_array,
    check_choice,
    check_gamma,
    check_kernel,
    check_policy,
    check_radius,
    check_rewards,
    check_stopping,
    check_values,
)

# Policy iteration factorises an S x S system per evaluation; past this size
# value iteration (S*A*S per sweep, no factorisation) is the better deal.
_MAX_STATES_FOR_SOLVES = 2000
# An evaluation that has not settled after this many adversary steps is
# treated as stalled (typically 2-4 are needed).
_MAX_ADVERSARY_STEPS = 50


@dataclass(frozen=True, eq=False)
class PlanResult:
    """Result of :func:`solve` or :func:`value_iteration`; unpacks as ``V, pi``.

    Attributes
    ----------
    values : ndarray of shape (S,)
        Optimal (robust) values, within ``tol`` of the true ones when
        ``converged``.
    policy : ndarray of shape (S,), int
        A policy greedy with respect to ``values`` (first maximiser, or the
        policy-iteration incumbent among actions tied within rounding).
    iterations : int
        Policy-improvement steps (each with an exact evaluation) plus any
        value-iteration sweeps.
    converged : bool
        Whether the residual certificate ``residual <= tol (1 - gamma)`` was met.
    residual : float
        ``||T V - V||_inf`` for the returned values; ``residual / (1 - gamma)``
        bounds the error ``||values - V*||_inf``.
    sweeps : int
        Full Bellman sweeps over all ``(s, a)`` pairs.
    solves : int
        Linear solves ``(I - gamma Q_pi) V = r_pi``.
    """

    values: np.ndarray
    policy: np.ndarray
    iterations: int
    converged: bool
    residual: float = float("nan")
    sweeps: int = 0
    solves: int = 0

    def __iter__(self) -> Iterator[np.ndarray]:
        yield self.values
        yield self.policy

# --------------------------------------------------------------------------
# Validation
# --------------------------------------------------------------------------


def _check_mdp(P, R, gamma, radius):
    P = check_kernel(P, "P")
    S, A, _ = P.shape
    R = check_rewards(R, S, A, "R")
    gamma = check_gamma(gamma)
    rho = check_radius(radius, S, A)
    return P, R, gamma, rho


def _model(P, R, gamma, rho, uncertainty) -> TVModel:
    """The model of a checked MDP over the ``uncertainty`` set: ``"tv"``, ``"kl"`` or ``"chi2"``."""
    check_choice(uncertainty, UNCERTAINTIES, "uncertainty")
    return make_model(P, R, gamma, rho, uncertainty)


_check_values = check_values
_check_stopping = check_stopping


# --------------------------------------------------------------------------
# Public operators
# --------------------------------------------------------------------------


def worst_case_tv(P, V, radius) -> np.ndarray:
    r"""Worst-case expected value over a TV ball around every row of ``P``.

    .. math:: \sigma[s, a] = \min\{q \cdot V : q \in \Delta,\ \tfrac12\|q - P[s,a]\|_1 \le \rho[s,a]\}

    Parameters
    ----------
    P : array_like of shape (S, A, S)
    V : array_like of shape (S,)
    radius : float or array_like of shape (S, A)
        TV radius; 0 gives ``P[s, a] . V``, ``>= 1`` gives ``min V``.

    Returns
    -------
    ndarray of shape (S, A)
    """
    P = check_kernel(P, "P")
    S, A, _ = P.shape
    V = _check_values(V, S)
    rho = check_radius(radius, S, A)
    model = TVModel(P, np.zeros((S, A)), 0.0, rho)
    return model.sigma(V, cached=False).reshape(S, A)


def worst_case(P, V, radius, uncertainty: str = "tv") -> np.ndarray:
    r"""The adversary's kernel: for every pair, a minimiser of ``q . V`` over the ball around ``P[s, a]``.

    Balls: TV ``1/2 ||q - p||_1 <= r``; KL ``sum_j q_j log(q_j / p_j) <=
    r``; chi-square ``sum_j (q_j - p_j)^2 / p_j <= r``.  The KL and
    chi-square balls keep ``q`` on the support of ``p``.  Engines:
    :mod:`ibe_core._planning.tv` and :mod:`ibe_core._uncertainty`.

    Parameters
    ----------
    P : array_like of shape (S, A, S)
    V : array_like of shape (S,)
    radius : float or array_like of shape (S, A), nonnegative
    uncertainty : {"tv", "kl", "chi2"}

    Returns
    -------
    ndarray of shape (S, A, S)
        ``Q`` with ``Q[s, a] . V = sigma[s, a]``, the worst-case expected next value.
    """
    P = check_kernel(P, "P")
    S, A, _ = P.shape
    V = _check_values(V, S)
    rho = check_radius(radius, S, A)
    model = _model(P, np.zeros((S, A)), 0.0, rho, uncertainty)
    if model.worst is None:
        return P.copy()
    return model.worst.worst_rows(V, np.arange(S * A)).reshape(S, A, S)


def q_values(P, R, gamma, V, radius=0.0, uncertainty: str = "tv") -> np.ndarray:
    """Robust action values ``R[s, a] + gamma * sigma[s, a](V)``, shape (S, A)."""
    P, R, gamma, rho = _check_mdp(P, R, gamma, radius)
    V = _check_values(V, P.shape[0])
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
    tol, _ = _check_stopping(tol, 1)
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


def _best_value(q: np.ndarray) -> np.ndarray:
    """``q.max(axis=1)`` of an (S, A) array, shape (S,).

    A reduction along a short contiguous axis is slow in numpy; a running
    maximum over the few action columns is several times faster.
    """
    if q.shape[1] > 8:
        return q.max(axis=1)
    best = q[:, 0].copy()
    for a in range(1, q.shape[1]):
        np.maximum(best, q[:, a], out=best)
    return best


def _residual(q: np.ndarray, V: np.ndarray) -> float:
    return float(np.abs(_best_value(q) - V).max())


def _improve(q: np.ndarray, pi: np.ndarray, margin: float) -> np.ndarray:
    """Greedy policy that keeps the incumbent action unless beaten by more than ``margin``."""
    best = q.argmax(axis=1)
    idx = np.arange(q.shape[0])
    keep = q[idx, pi] >= q[idx, best] - margin
    return np.where(keep, pi, best)


def _evaluate_exact(model: TVModel, pi: np.ndarray, V0: np.ndarray, eps: float):
    """Robust value of policy ``pi`` ((S, A) probabilities) by adversary policy iteration.

    Starts from the adversary's best reply to ``V0``.  Returns
    ``(V, residual, solves, settled)`` with ``residual = ||T_pi V - V||_inf``;
    ``settled`` says the residual met ``eps`` or the adversary's reply stopped
    changing (then ``V`` is exact up to rounding).  Without robustness a
    single exact solve is the answer.
    """
    r_pi = (pi * model.R).sum(axis=1)
    eye = np.eye(model.S)
    Q = model.policy_kernel(V0, pi)
    for solves in range(1, _MAX_ADVERSARY_STEPS + 1):
        V = np.linalg.solve(eye - model.gamma * Q, r_pi)
        if not model.robust:
            return V, 0.0, solves, True
        Q_next = model.policy_kernel(V, pi)
        residual = float(np.abs(r_pi + model.gamma * (Q_next @ V) - V).max())
        # Settled, or the adversary's reply no longer changes (rounding floor).
        if residual <= eps or np.array_equal(Q_next, Q):
            return V, residual, solves, True
        Q = Q_next
    return V, residual, solves, False


# In exact arithmetic the value-iteration residual shrinks by gamma every
# sweep; this many sweeps without a new low mean rounding has taken over.
_STALL_SWEEPS = 20


def _value_iteration(model: TVModel, V: np.ndarray, eps: float, budget: int):
    """Algorithm 1 from ``V``: sweep until ``||T V - V|| <= eps``, ``budget`` sweeps, or a stall.

    Returns ``(V, q(V), residual, sweeps)``.
    """
    q = model.q(V)
    Tv = _best_value(q)  # T applied to V
    residual = best = float(np.abs(Tv - V).max())
    sweeps = since_best = 1
    while residual > eps and sweeps < budget and since_best <= _STALL_SWEEPS:
        V = Tv
        q = model.q(V)
        Tv = _best_value(q)
        residual = float(np.abs(Tv - V).max())
        sweeps += 1
        since_best = 0 if residual < best else since_best + 1
        best = min(best, residual)
    return V, q, residual, sweeps


def _warn_not_converged(residual: float, tol: float, gamma: float, max_iter: int, exhausted: bool = True) -> None:
    bound = residual / (1 - gamma)
    if exhausted:
        why = f"stopped after max_iter = {max_iter} iterations"
        hint = "increase max_iter (or tol)"
    else:
        why = "stalled at the floating-point rounding level of these values"
        hint = f"a tol below about {bound:.1g} cannot be certified in double precision; raise tol"
    warnings.warn(
        f"planning {why} with Bellman residual {residual:.3g} > tol (1 - gamma) = {tol * (1 - gamma):.3g}; "
        f"the values are certified only to {bound:.3g} -- {hint}",
        RuntimeWarning,
        stacklevel=_caller_level(),
    )


def _caller_level() -> int:
    """``stacklevel`` that points a warning at the first frame outside this module."""
    frame, level = sys._getframe(1), 1
    while frame is not None and frame.f_code.co_filename == __file__:
        frame, level = frame.f_back, level + 1
    return level


def solve(P, R, gamma, radius=0.0, tol: float = 1e-8, max_iter: int = 10_000, uncertainty: str = "tv",
          ties: str = "first", rng=None) -> PlanResult:
    """Optimal (robust) values and a greedy policy, certified to ``tol``.

    Parameters
    ----------
    P : array_like of shape (S, A, S)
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
        ``residual``, ``sweeps``, ``solves``.

    Examples
    --------
    >>> import numpy as np
    >>> from ibe_core import envs, planning
    >>> prob = envs.make("frozen_lake")
    >>> V, pi = planning.solve(prob.target.P, prob.R, prob.gamma)
    >>> round(planning.performance(V), 2), pi.shape
    (19.86, (16,))
    >>> robust = planning.solve(prob.target.P, prob.R, prob.gamma, radius=0.1)
    >>> robust.converged, bool((robust.values <= V + 1e-9).all())   # the worst case can only cost
    (True, True)
    """
    P, R, gamma, rho = _check_mdp(P, R, gamma, radius)
    tol, max_iter = _check_stopping(tol, max_iter)
    ties, rng = check_ties(ties, rng)
    model = _model(P, R, gamma, rho, uncertainty)
    eps = tol * (1.0 - gamma)
    V = np.zeros(model.S)
    with single_threaded_blas(model.S <= _MAX_STATES_FOR_SOLVES):
        if model.S > _MAX_STATES_FOR_SOLVES:
            V, q, residual, sweeps = _value_iteration(model, V, eps, max_iter)
            result = _finish(V, q.argmax(axis=1), residual, sweeps, sweeps, 0, eps, tol, gamma, max_iter)
        else:
            result = _policy_iteration(model, V, eps, tol, max_iter)
        if ties == "first":
            return result
        q = model.q(result.values, cached=False)
        return replace(result, policy=break_ties(q, result.policy, ties, rng, 2.0 * tol))


def _policy_iteration(model: TVModel, V: np.ndarray, eps: float, tol: float, max_iter: int) -> PlanResult:
    """Robust (Hoffman--Karp) policy iteration from ``V``, value iteration if it stalls."""
    gamma, eye_A = model.gamma, np.eye(model.A)
    # Switch actions only for a gain that cannot be rounding, yet small enough
    # that "no switch" already implies the certificate.
    margin = eps / 4.0
    # Each exact evaluation moves V to a new ranking, so a cached worst kernel
    # would serve one policy kernel at most and cost more to build than that
    # saves: these sweeps go without the cache (value iteration below uses it).
    q = model.q(V, cached=False)
    pi = q.argmax(axis=1)
    seen = {pi.tobytes()}
    sweeps, solves, iterations = 1, 0, 0
    while iterations < max_iter:
        iterations += 1
        V_next, _, n, settled = _evaluate_exact(model, eye_A[pi], V, margin)
        solves += n
        q = model.q(V_next, cached=False)
        sweeps += 1
        residual = _residual(q, V_next)
        # Robust PI never lowers the value; if it does, rounding or an
        # unsettled evaluation has taken over.
        slack = max(eps, 1e-12 * float(np.abs(V).max()))
        regressed = iterations > 1 and bool((V_next < V - slack).any())
        V = V_next
        if residual <= eps:
            return _finish(V, _improve(q, pi, margin), residual, iterations, sweeps, solves,
                           eps, tol, gamma, max_iter)
        pi = _improve(q, pi, margin)
        if regressed or not settled or pi.tobytes() in seen:
            break  # stalled: let value iteration finish from the current iterate
        seen.add(pi.tobytes())
    budget = max_iter - iterations
    if budget > 0:
        V, q, residual, n = _value_iteration(model, V, eps, budget)
        iterations += n
        sweeps += n
        pi = q.argmax(axis=1)
    return _finish(V, pi, residual, iterations, sweeps, solves, eps, tol, gamma, max_iter)


def _finish(V, pi, residual, iterations, sweeps, solves, eps, tol, gamma, max_iter) -> PlanResult:
    converged = residual <= eps
    if not converged:
        _warn_not_converged(residual, tol, gamma, max_iter, exhausted=iterations >= max_iter)
    return PlanResult(np.array(V, dtype=np.float64), np.asarray(pi, dtype=np.int64), int(iterations),
                      bool(converged), float(residual), int(sweeps), int(solves))


def value_iteration(P, R, gamma, radius=0.0, tol: float = 1e-8, max_iter: int = 10_000) -> PlanResult:
    """Plain (robust) value iteration from ``V = 0`` -- the paper's Algorithm 1.

    Same inputs, certificate and result as :func:`solve`; kept as the simple
    reference solver (one sweep per iteration, about
    ``log(tol (1 - gamma) / span) / log(gamma)`` sweeps).
    """
    P, R, gamma, rho = _check_mdp(P, R, gamma, radius)
    tol, max_iter = _check_stopping(tol, max_iter)
    model = TVModel(P, R, gamma, rho)
    eps = tol * (1.0 - gamma)
    with single_threaded_blas(model.S <= _MAX_STATES_FOR_SOLVES):
        V, q, residual, sweeps = _value_iteration(model, np.zeros(model.S), eps, max_iter)
    return _finish(V, q.argmax(axis=1), residual, sweeps, sweeps, 0, eps, tol, gamma, max_iter)


def evaluate(policy, P, R, gamma, radius=0.0, tol: float = 1e-10, max_iter: int = 100_000,
             uncertainty: str = "tv") -> np.ndarray:
    """Value of a policy: exact linear solve, or its robust value over the ball (``uncertainty``: tv, kl, chi2).

    Parameters
    ----------
    policy : array_like of shape (S,) int, or (S, A) action probabilities
    P : array_like of shape (S, A, S)
    R : array_like of shape (S, A)
    gamma : float in [0, 1)
    radius : float or array_like of shape (S, A)
        0: ``V = (I - gamma P_pi)^{-1} r_pi``.  Otherwise the robust value
        ``V = r_pi + gamma sum_a pi(a|s) sigma[s, a](V)`` (the paper's
        Algorithm 2), computed by adversary policy iteration and certified by
        ``||T_pi V - V||_inf <= tol (1 - gamma)``; value iteration takes over
        if that stalls.
    tol : float > 0
        Bound on the error of the robust value (the linear solve is exact).
    max_iter : int >= 1
        Sweep budget of the fallback iteration.
    uncertainty : {"tv", "kl", "chi2"}
        The set around each ``P[s, a]`` (see :func:`worst_case`).

    Returns
    -------
    ndarray of shape (S,)
    """
    P, R, gamma, rho = _check_mdp(P, R, gamma, radius)
    tol, max_iter = _check_stopping(tol, max_iter)
    S, A = P.shape[:2]
    pi = check_policy(policy, S, A)
    model = _model(P, R, gamma, rho, uncertainty)
    with single_threaded_blas(S <= _MAX_STATES_FOR_SOLVES):
        return _evaluate(model, pi, tol, max_iter)


def _evaluate(model: TVModel, pi: np.ndarray, tol: float, max_iter: int) -> np.ndarray:
    S, A, gamma = model.S, model.A, model.gamma
    eps = tol * (1.0 - gamma)
    if S <= _MAX_STATES_FOR_SOLVES:
        V, residual, _, _ = _evaluate_exact(model, pi, np.zeros(S), eps)
        if residual <= eps:
            return V
    else:
        V, residual = np.zeros(S), np.inf
    r_pi = (pi * model.R).sum(axis=1)
    best, since_best = np.inf, 0
    # The loop variable is read after the loop (how many sweeps ran).
    for sweep in range(1, max_iter + 1):  # noqa: B007
        V_next = r_pi + gamma * (pi * model.sigma(V).reshape(S, A)).sum(axis=1)
        residual = float(np.abs(V_next - V).max())
        V = V_next
        if residual <= eps:
            return V
        since_best = 0 if residual < best else since_best + 1
        best = min(best, residual)
        if since_best > _STALL_SWEEPS:
            break
    _warn_not_converged(residual, tol, gamma, max_iter, exhausted=sweep >= max_iter)
    return V


_EXTRAS = {"trace": "ibe_core._trace", "Trace": "ibe_core._trace", "adversary": "ibe_core._adversary",
           "Adversary": "ibe_core._adversary"}


def __getattr__(name: str):
    # The step-by-step views build on the solvers above, so they load on first use (PEP 562, no import cycle).
    if name in _EXTRAS:
        import importlib

        return getattr(importlib.import_module(_EXTRAS[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
