r"""The planning loops behind :mod:`ibe_core.planning` and :mod:`ibe_core._trace`.

Every loop works on a *model* (:class:`~ibe_core._planning.TVModel` or a
divergence model): ``q(V)`` (one Bellman sweep over all pairs),
``policy_kernel(V, pi)`` (the adversary's best reply, dense or CSR) and, for
robust evaluation, its worst-case engine.  Dense and sparse kernels run the
same code; only the products differ.

Glossary: ``Tv`` -- ``T`` applied to ``V``; ``d = Tv - V``; ``span(x) =
max x - min x``; ``eps = tol (1 - gamma)``, the residual that certifies
``||V - V*||_inf <= tol``.

Modified policy iteration (Puterman 1994, Sec. 6.5; robust: Kaufman and
Schaefer 2013).  Repeat: one Bellman sweep gives ``Tv`` and a greedy policy
``pi``; then *partial evaluation* applies ``V <- r_pi + gamma Q_pi V`` with
``Q_pi`` the adversary's reply to the current ``V`` (``P_pi`` without
robustness), ``m`` times.  ``m`` adapts: evaluation stops once
``span(ΔV)`` is :data:`EVAL_FRACTION` of the last Bellman span (or, when the
improvement step kept the policy, once it is at the certificate's level: that
policy is likely the answer), and when the
measured contraction of ``span(ΔV)`` predicts more sweeps than an exact dense
solve costs (:func:`solve_sweeps`), an exact evaluation replaces them --
that is policy iteration, chosen where it is the cheaper way.

Certificate (MacQueen 1966; Puterman Thm 6.6.6).  ``T`` is monotone, a
``gamma``-contraction, and ``T(V + c) = T V + gamma c`` for constants ``c``
(every row of every kernel in the ball sums to 1).  Hence, with ``lo, hi``
the extremes of ``d``,

.. math:: Tv + \frac{\gamma\, lo}{1-\gamma} \le V^* \le Tv + \frac{\gamma\, hi}{1-\gamma},

and the shifted point ``V' = V + c``, ``c = (lo + hi) / (2 (1 - gamma))``,
has ``T V' - V' = d - (lo + hi) / 2`` (as ``T V' = T V + gamma c``), within
``± span(d) / 2``.  So once ``span(d) / 2 <= eps``, ``V'`` meets the residual
rule ``||T V' - V'||_inf <= eps`` that :func:`ibe_core.planning.solve`
certifies and returns; its residual and greedy policy come from the sweep
that gave ``d`` (a shift changes no greedy policy), and the rule is
accepted only with room for the rounding of ``T V + gamma c`` (else the
loop goes on and certifies from a fresh sweep).  The span of ``d`` falls
much faster than its sup norm when the kernel mixes (its error along the
constant vector, which only decays like ``gamma^k``, is what the shift
removes), so the span rule typically saves most sweeps.  Every iterate is
shifted the same way (``Tv + gamma c``).

If the iteration stalls (the span stops falling: rounding, or a partial
evaluation against a fixed adversary that does not help), plain value
iteration -- the paper's Algorithm 1 -- finishes from the current iterate
under the same certificate; if ``max_iter`` runs out first the result says
``converged=False`` with a ``RuntimeWarning``.

References
----------
Puterman, M. L. (1994). *Markov Decision Processes*, Sec. 6.5-6.6.
MacQueen, J. (1966). A modified dynamic programming method for Markovian
decision problems. *J. Math. Anal. Appl.* 14.
Kaufman, D. L. and Schaefer, A. J. (2013). Robust modified policy iteration.
*INFORMS J. Computing* 25(3).
"""
from __future__ import annotations

import math
import os
import sys
import time
import warnings
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from ibe_core._planning import policy_solve
from ibe_core._planning.sparse_tv import policy_sweep
from ibe_core.checks import check_gamma, check_radius, check_rewards
from ibe_core.kernels import check_kernel, is_sparse, shape_of
from ibe_core.limits import MAX_SOLVE_SECONDS

#: Dense policy evaluation by linear solves only up to this many states (an S x S factorisation).
MAX_STATES_FOR_SOLVES = 2000
#: An exact robust evaluation that has not settled after this many adversary steps is stalled (2-4 are typical).
MAX_ADVERSARY_STEPS = 50
#: Partial evaluation stops when ``span(ΔV)`` is this fraction of the last Bellman span ``span(d)``.
EVAL_FRACTION = 0.05
#: At most this many partial-evaluation sweeps per improvement step.
MAX_PARTIAL_SWEEPS = 400
#: This many outer steps (or sweeps) without a new lowest span mean rounding has taken over.
STALL_STEPS = 20


@dataclass(frozen=True, eq=False)
class PlanResult:
    """Result of :func:`~ibe_core.planning.solve` or :func:`~ibe_core.planning.value_iteration`; unpacks as ``V, pi``.

    Attributes
    ----------
    values : ndarray of shape (S,)
        Optimal (robust) values, within ``tol`` of the true ones when
        ``converged``.
    policy : ndarray of shape (S,), int
        A policy greedy with respect to ``values`` (first maximiser, or the
        incumbent among actions tied within rounding).
    iterations : int
        Policy-improvement steps plus any value-iteration sweeps.
    converged : bool
        Whether the residual certificate ``residual <= tol (1 - gamma)`` was met.
    residual : float
        ``||T V - V||_inf`` for the returned values; ``residual / (1 - gamma)``
        bounds the error ``||values - V*||_inf``.
    sweeps : int
        Full Bellman sweeps over all ``(s, a)`` pairs.
    solves : int
        Linear solves ``(I - gamma Q_pi) V = r_pi``.
    policy_sweeps : int
        Partial-evaluation sweeps ``V <- r_pi + gamma Q_pi V`` (``S`` rows
        each, against ``S * A`` for a full sweep).
    """

    values: np.ndarray
    policy: np.ndarray
    iterations: int
    converged: bool
    residual: float = float("nan")
    sweeps: int = 0
    solves: int = 0
    policy_sweeps: int = 0

    def __iter__(self) -> Iterator[np.ndarray]:
        yield self.values
        yield self.policy


# --------------------------------------------------------------------------
# Validation
# --------------------------------------------------------------------------


def check_mdp(P, R, gamma, radius):
    """Validate a planning problem: kernel (dense or sparse), rewards, discount and radius."""
    P = check_kernel(P, "P")
    S, A = shape_of(P)
    R = check_rewards(R, S, A, "R")
    gamma = check_gamma(gamma)
    rho = check_radius(radius, S, A)
    return P, R, gamma, rho


def exact_solves_fit(P) -> bool:
    """Whether policy evaluation may factorise ``S x S`` systems: a dense kernel of ``<= MAX_STATES_FOR_SOLVES``."""
    return not is_sparse(P) and shape_of(P)[0] <= MAX_STATES_FOR_SOLVES


def solve_sweeps(S: int) -> float:
    """Cost of one exact dense solve of ``S`` states in policy sweeps (one thread; measured in ``docs/speed.md``)."""
    return 20.0 + S / 50.0


# --------------------------------------------------------------------------
# Small pieces
# --------------------------------------------------------------------------


def greedy(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(q.max(axis=1), q.argmax(axis=1))`` of an (S, A) array, in passes over the action columns.

    A reduction along a short contiguous axis is slow in numpy; a running
    maximum over the few action columns is several times faster.  Ties go to
    the first maximiser, as with ``argmax``.
    """
    if q.shape[1] > 8:
        return q.max(axis=1), q.argmax(axis=1)
    best = best_value(q)
    arg = np.full(q.shape[0], q.shape[1] - 1, dtype=np.int64)
    for a in range(q.shape[1] - 2, -1, -1):  # last to first: the first maximiser is written last
        arg = np.where(q[:, a] == best, a, arg)
    return best, arg


def best_value(q: np.ndarray) -> np.ndarray:
    """``q.max(axis=1)`` of an (S, A) array, shape (S,) (see :func:`greedy`)."""
    if q.shape[1] > 8:
        return q.max(axis=1)
    best = q[:, 0].copy()
    for a in range(1, q.shape[1]):
        np.maximum(best, q[:, a], out=best)
    return best


def residual_of(q: np.ndarray, V: np.ndarray) -> float:
    """``||max_a q - V||_inf``."""
    return float(np.abs(best_value(q) - V).max())


def improve(q: np.ndarray, pi: np.ndarray, margin: float, greedy_q=None) -> np.ndarray:
    """Greedy policy that keeps the incumbent action unless beaten by more than ``margin``.

    ``greedy_q`` is :func:`greedy` of ``q`` when the caller has it already.
    """
    best, arg = greedy(q) if greedy_q is None else greedy_q
    keep = q[np.arange(q.shape[0]), pi] >= best - margin
    return np.where(keep, pi, arg)


def macqueen_shift(d: np.ndarray, gamma: float) -> tuple[float, float]:
    """``(c, span(d) / 2)`` for ``d = T V - V``: ``V + c`` has residual at most ``span(d) / 2`` (module docstring)."""
    lo, hi = float(d.min()), float(d.max())
    return (lo + hi) / (2.0 * (1.0 - gamma)), (hi - lo) / 2.0


def shifted_if_certified(V: np.ndarray, Tv: np.ndarray, d: np.ndarray, gamma: float, eps: float):
    """``(V + c, its residual)`` when MacQueen's shift certifies it with room for rounding, else ``None``."""
    c, half_span = macqueen_shift(d, gamma)
    rounding = 64.0 * np.finfo(np.float64).eps * (float(np.abs(Tv).max()) + abs(c))
    if half_span + rounding > eps:
        return None
    V_c = V + c
    residual = float(np.abs(Tv + gamma * c - V_c).max())
    return (V_c, residual) if residual + rounding <= eps else None


# --------------------------------------------------------------------------
# Evaluation
# --------------------------------------------------------------------------


def evaluate_exact(model, pi: np.ndarray, V0: np.ndarray, eps: float, solve=policy_solve.solve):
    """Robust value of policy ``pi`` ((S, A) probabilities) by adversary policy iteration (dense kernels).

    Starts from the adversary's best reply to ``V0``; ``solve(Q, gamma, r)``
    is the linear solve (:mod:`.policy_solve`: a sparse LU where it pays).  Returns
    ``(V, residual, solves, settled)`` with ``residual = ||T_pi V - V||_inf``;
    ``settled`` says the residual met ``eps`` or the adversary's reply stopped
    changing (then ``V`` is exact up to rounding).  Without robustness a
    single exact solve is the answer.
    """
    r_pi = (pi * model.R).sum(axis=1)
    Q = model.policy_kernel(V0, pi)
    for solves in range(1, MAX_ADVERSARY_STEPS + 1):
        V = solve(Q, model.gamma, r_pi)
        if not model.robust:
            return V, 0.0, solves, True
        Q_next = model.policy_kernel(V, pi)
        residual = float(np.abs(r_pi + model.gamma * (Q_next @ V) - V).max())
        # Settled, or the adversary's reply no longer changes (rounding floor).
        if residual <= eps or np.array_equal(Q_next, Q):
            return V, residual, solves, True
        Q = Q_next
    return V, residual, solves, False


def _policy_operator(model, pi: np.ndarray):
    """``V -> r_pi + gamma sum_a pi(a|s) sigma[s, a](V)`` on the pairs ``pi`` uses, and ``r_pi`` (S,)."""
    S, A = model.S, model.A
    r_pi = (pi * model.R).sum(axis=1)
    if model.worst is None:
        P_pi = model.policy_kernel(np.zeros(S), pi)
        return (lambda V: r_pi + model.gamma * (P_pi @ V)), r_pi
    pairs = np.flatnonzero(pi.ravel() > 0)
    weights = pi.ravel()[pairs]
    engine = model.worst.restricted(pairs)
    states = pairs // A

    def apply(V: np.ndarray) -> np.ndarray:
        return r_pi + model.gamma * np.bincount(states, weights=weights * engine.sweep(V), minlength=S)

    return apply, r_pi


def evaluate_policy(model, pi: np.ndarray, tol: float, max_iter: int, start: np.ndarray | None = None) -> np.ndarray:
    """(Robust) value of ``pi`` ((S, A) probabilities), certified by ``||T_pi V - V||_inf <= tol (1 - gamma)``.

    Dense kernels of at most ``MAX_STATES_FOR_SOLVES`` states: exact
    (adversary) policy iteration.  Otherwise, or if that stalls, iterations
    of ``T_pi`` with the MacQueen shift (``T_pi`` has the same three
    properties as ``T``).  Policy iteration starts from the adversary's
    reply to ``start`` (default zeros): a start near the answer (the
    non-robust values of ``pi``, for a robust evaluation) saves adversary
    steps, and the iteration ends at the same adversary whatever its start
    (the one whose reply no longer changes), so at the same values up to
    rounding.  Without solves (sparse or large kernels) the iterations of
    ``T_pi`` start from zeros whatever ``start`` (their answer moves with
    their start, within ``tol``).
    """
    S, gamma = model.S, model.gamma
    eps = tol * (1.0 - gamma)
    V = np.zeros(S)
    if not model.sparse and S <= MAX_STATES_FOR_SOLVES:
        V, residual, _, _ = evaluate_exact(model, pi, V if start is None else start, eps)
        if residual <= eps:
            return V
    apply, _ = _policy_operator(model, pi)
    best, since_best = math.inf, 0
    end = deadline()
    for sweep in range(1, max_iter + 1):  # noqa: B007 - read after the loop
        Tv = apply(V)
        d = Tv - V
        residual = float(np.abs(d).max())
        if residual <= eps:
            return V
        certified = shifted_if_certified(V, Tv, d, gamma, eps)
        if certified is not None:
            return certified[0]
        shift, spread = macqueen_shift(d, gamma)
        V = Tv + gamma * shift
        since_best = 0 if spread < best else since_best + 1
        best = min(best, spread)
        if since_best > STALL_STEPS or time.monotonic() >= end:
            break
    warn_not_converged(residual, tol, gamma, max_iter, exhausted=sweep >= max_iter,
                       timed_out=time.monotonic() >= end)
    return V


def _evaluate_partially(model, pi: np.ndarray, V: np.ndarray, target: float, exact: bool, eps: float):
    """Partial evaluation of the deterministic ``pi`` from ``V``: ``(V, policy sweeps, solves)``.

    Sweeps ``V <- r_pi + gamma Q_pi V`` with the adversary's reply ``Q_pi`` to
    the starting ``V`` held fixed (one dense or CSR product each), until
    ``span(ΔV) <= target``; with ``exact``, an exact evaluation takes over
    when the measured contraction predicts more sweeps than a solve costs.
    """
    r_pi = model.R[np.arange(model.S), pi]
    Q = model.action_kernel(V, pi)
    gamma = model.gamma
    previous = None
    diff = np.empty(model.S)
    for k in range(1, MAX_PARTIAL_SWEEPS + 1):
        if model.sparse:
            V, change = policy_sweep(Q, r_pi, gamma, V)
        else:
            V_next = Q @ V  # in place from here on: these sweeps are short, their overhead shows
            V_next *= gamma
            V_next += r_pi
            np.subtract(V_next, V, out=diff)
            change = float(diff.max() - diff.min())
            V = V_next
        if change <= target:
            return V, k, 0
        if exact and previous is not None and k >= 3:
            rate = change / previous  # previous > target > 0
            # (a target that underflowed to 0 -- tol near 5e-324 -- is never reached by sweeping)
            if rate >= 1.0 or target <= 0.0 or math.log(target / change) / math.log(rate) > solve_sweeps(model.S):
                onehot = np.zeros((model.S, model.A))
                onehot[np.arange(model.S), pi] = 1.0
                # the dense solve: a sparse one rounds differently, and the loop's path (so its
                # certified answer, within tol) would follow that rounding
                V, _, solves, _ = evaluate_exact(model, onehot, V, eps / 4.0, policy_solve.solve_dense)
                return V, k, solves
        previous = change
    return V, MAX_PARTIAL_SWEEPS, 0


# --------------------------------------------------------------------------
# Solvers
# --------------------------------------------------------------------------


def deadline() -> float:
    """The ``time.monotonic()`` by which a loop started now stops (:data:`~ibe_core.limits.MAX_SOLVE_SECONDS`)."""
    return time.monotonic() + MAX_SOLVE_SECONDS


def value_iteration(model, V: np.ndarray, eps: float, budget: int, end: float | None = None):
    """Algorithm 1 from ``V``: sweep until ``||T V - V|| <= eps``, ``budget`` sweeps, a stall or time ``end``.

    Returns ``(V, q(V), residual, sweeps)``.
    """
    end = deadline() if end is None else end
    q = model.q(V)
    Tv = best_value(q)  # T applied to V
    residual = best = float(np.abs(Tv - V).max())
    sweeps = since_best = 1
    while residual > eps and sweeps < budget and since_best <= STALL_STEPS and time.monotonic() < end:
        V = Tv
        q = model.q(V)
        Tv = best_value(q)
        residual = float(np.abs(Tv - V).max())
        sweeps += 1
        since_best = 0 if residual < best else since_best + 1
        best = min(best, residual)
    return V, q, residual, sweeps


def modified_policy_iteration(model, eps: float, tol: float, max_iter: int, exact: bool) -> PlanResult:
    """(Robust) modified policy iteration from ``V = 0`` (module docstring); value iteration if it stalls.

    ``exact`` allows exact dense evaluations where they are cheaper than partial sweeps.
    """
    gamma, margin = model.gamma, eps / 4.0
    V = np.zeros(model.S)
    q = model.R.copy()  # q(0) = R: every row of every kernel in the ball sums to 1
    pi = greedy(q)[1]
    iterations = solves = policy_sweeps = 0
    sweeps = 1
    best, since_best = math.inf, 0
    end = deadline()
    while True:
        Tv, arg = greedy(q)
        d = Tv - V
        residual = float(np.abs(d).max())
        certified = (V, residual) if residual <= eps else shifted_if_certified(V, Tv, d, gamma, eps)
        if certified is not None:
            return finish(certified[0], improve(q, pi, margin, (Tv, arg)), certified[1], iterations, sweeps, solves,
                          eps, tol, gamma, max_iter, policy_sweeps, end)
        shift, spread = macqueen_shift(d, gamma)
        since_best = 0 if spread < best else since_best + 1
        best = min(best, spread)
        if since_best > STALL_STEPS or iterations >= max_iter or time.monotonic() >= end:
            break
        iterations += 1
        previous, pi = pi, improve(q, pi, margin, (Tv, arg))
        V = Tv + gamma * shift
        if gamma * spread > eps:  # evaluate the greedy policy a while; to the end if it did not change
            target = eps if np.array_equal(pi, previous) else EVAL_FRACTION * 2.0 * spread
            V, n, k = _evaluate_partially(model, pi, V, target, exact, eps)
            policy_sweeps += n
            solves += k
        q = model.q(V, cached=False)
        sweeps += 1
    budget = max_iter - iterations
    if budget > 0:
        V, q, residual, n = value_iteration(model, V, eps, budget, end)
        iterations += n
        sweeps += n
        pi = q.argmax(axis=1)
    return finish(V, pi, residual, iterations, sweeps, solves, eps, tol, gamma, max_iter, policy_sweeps, end)


def finish(V, pi, residual, iterations, sweeps, solves, eps, tol, gamma, max_iter, policy_sweeps=0,
           end: float | None = None) -> PlanResult:
    """The :class:`PlanResult` of a loop, warning if it is not certified (``end``: the loop's deadline)."""
    converged = residual <= eps
    if not converged:
        warn_not_converged(residual, tol, gamma, max_iter, exhausted=iterations >= max_iter,
                           timed_out=end is not None and time.monotonic() >= end)
    return PlanResult(np.array(V, dtype=np.float64), np.asarray(pi, dtype=np.int64), int(iterations),
                      bool(converged), float(residual), int(sweeps), int(solves), int(policy_sweeps))


# --------------------------------------------------------------------------
# Warnings
# --------------------------------------------------------------------------


def warn_not_converged(residual: float, tol: float, gamma: float, max_iter: int, exhausted: bool = True,
                       timed_out: bool = False) -> None:
    """``RuntimeWarning`` for an uncertified answer: out of iterations or time, or stalled at rounding."""
    bound = residual / (1 - gamma)
    if timed_out and not exhausted:
        why = f"stopped at its time budget of {MAX_SOLVE_SECONDS:g} s (ibe_core.limits.MAX_SOLVE_SECONDS)"
        hint = "raise tol, or lower gamma"
    elif exhausted:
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


_PACKAGE = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
_INTERNAL = (os.path.dirname(os.path.abspath(__file__)),
             *(os.path.join(_PACKAGE, f) for f in ("planning.py", "_trace.py", "_uncertainty.py")))


def _caller_level() -> int:
    """``stacklevel`` that points a warning at the first frame outside the planning modules."""
    frame, level = sys._getframe(1), 1
    while frame is not None and os.path.abspath(frame.f_code.co_filename).startswith(_INTERNAL):
        frame, level = frame.f_back, level + 1
    return level
