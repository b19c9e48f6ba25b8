"""The Policy and Robust pages: plug-in policies of every estimator, robust training and evaluation.

A few functions take the result of another one (:func:`robust_evaluation`
takes :func:`robust_training`'s output, :func:`policy_view` an optional
:func:`estimate`) so that the app can cache the stages separately: moving
the evaluation radius then never re-plans.
"""
from __future__ import annotations

from collections.abc import Callable, Mapping

import numpy as np
import pandas as pd

from ibe_core import baselines, estimation, experiments, planning, theory
from ibe_core.checks import check_choice
from ibe_core.mdp import ShiftProblem
from ibe_core.service.params import Params, check_tv_radius, method_color, method_label, problem, target_counts
from ibe_core.theory import tv_per_pair


def _plan_and_judge(prob: ShiftProblem, P: np.ndarray) -> dict:
    """Plan on ``P`` and evaluate the policy on the true target."""
    result = planning.solve(P, prob.R, prob.gamma)
    values = planning.evaluate(result.policy, prob.target.P, prob.R, prob.gamma)
    return {"policy": np.asarray(result.policy), "values": np.asarray(values),
            "performance": float(planning.performance(values)), "converged": bool(result.converged)}


def estimate(env: str, params: Params, n: int, seed: int, method: str) -> np.ndarray:
    """One estimator's kernel from the page's target samples (:func:`~ibe_core.service.params.target_counts`).

    Returns
    -------
    read-only ndarray of shape (S, A, S)
    """
    prob = problem(env, params)
    check_choice(method, estimation.METHODS, "method")
    counts = target_counts(prob, n, seed)
    P_hat = estimation.estimate_method(method, counts, prob.source.P, prob.target.P, features=prob.features)
    P_hat.setflags(write=False)
    return P_hat


def estimates(env: str, params: Params, n: int, seed: int,
              one: Callable[..., np.ndarray] = estimate) -> dict[str, np.ndarray]:
    """Every estimator's kernel, in ``estimation.METHODS`` order (``one`` computes each, see :func:`estimate`)."""
    return {m: one(env, params, n, seed, m) for m in estimation.METHODS}


def policy_view(env: str, params: Params, method: str, n: int, seed: int,
                given: np.ndarray | None = None) -> dict:
    """The Policy page: the estimator's plug-in policy beside the target- and source-optimal ones.

    ``given`` optionally holds :func:`estimate` of the same ``(env, params, n,
    seed, method)``, so a caller that caches it does not estimate again.

    Returns
    -------
    dict with
        ``panels`` : dict label -> {``policy`` (S,) int, ``values`` (S,) target values,
        ``performance`` float, ``converged`` bool}, in the order estimator, target-optimal,
        source-optimal;
        ``tv_error`` : float, average TV(P̂, Pt) of the estimate;
        ``agreement`` : float, share of states where the estimator's action equals the
        target-optimal one.
    """
    prob = problem(env, params)
    check_choice(method, estimation.METHODS, "method")
    P_hat = estimate(env, params, n, seed, method) if given is None else given
    panels = {
        f"{method_label(method)}, n = {n}": _plan_and_judge(prob, P_hat),
        "Target-optimal": _plan_and_judge(prob, prob.target.P),
        "Source-optimal": _plan_and_judge(prob, prob.source.P),
    }
    first, best = list(panels.values())[:2]
    return {
        "panels": panels,
        "tv_error": float(tv_per_pair(P_hat, prob.target.P).mean()),
        "agreement": float(np.mean(first["policy"] == best["policy"])),
    }


DRO = experiments.method_info("dro").label
OVER_CONSERVATIVE = experiments.method_info("dro_conservative").label
TARGET_OPTIMAL = "Target-optimal (robust)"


def robust_training(env: str, params: Params, n: int, seed: int, train_radius: float,
                    given: Mapping[str, np.ndarray] | None = None) -> dict:
    """Robust policies trained at TV radius R′ (Algorithm 1) for every estimator and both DROs.

    - each estimator: robust value iteration around its estimate P̂;
    - DRO: around the source kernel with radius R′;
    - over-conservative DRO: around the source with radius R′ + TV(Ps[s, a], Pt[s, a]).

    ``given`` optionally holds :func:`estimates` of the same ``(env, params, n,
    seed)`` (they do not depend on R′, so a training-radius move need not re-estimate).

    Returns
    -------
    dict label -> {``policy`` (S,) int, ``color`` str, ``bound`` float or nan}, where ``bound`` is
    the reward-scaled evaluation bound ``theory.evaluation_bound(P̂, Pt, γ, R)``
    (for DRO the source plays P̂; none for the over-conservative radius).
    """
    prob = problem(env, params)
    r_train = check_tv_radius(train_radius, "training radius R′")
    Ps, Pt, R, gamma = prob.source.P, prob.target.P, prob.R, prob.gamma
    kernels = estimates(env, params, n, seed) if given is None else given
    out = {}
    for m in estimation.METHODS:
        P_hat = kernels[m]
        pol = planning.solve(P_hat, R, gamma, radius=r_train).policy
        out[method_label(m)] = {"policy": np.asarray(pol), "color": method_color(m),
                                "bound": float(theory.evaluation_bound(P_hat, Pt, gamma, R))}
    out[DRO] = {"policy": baselines.dro_policy(Ps, R, gamma, r_train), "color": method_color("dro"),
                "bound": float(theory.evaluation_bound(Ps, Pt, gamma, R))}
    out[OVER_CONSERVATIVE] = {"policy": baselines.over_conservative_dro_policy(Ps, Pt, R, gamma, r_train),
                              "color": method_color("dro_conservative"), "bound": float("nan")}
    return out


def robust_evaluation(env: str, params: Params, training: Mapping[str, Mapping], eval_radius: float) -> pd.DataFrame:
    """Judge trained policies on the TV ball of radius R around the true target (Algorithm 2).

    Parameters
    ----------
    training : output of :func:`robust_training`
    eval_radius : float in [0, 1]

    Returns
    -------
    DataFrame, one row per policy (plus the robust target optimum), columns
    ``policy``, ``value`` (state-average robust target value), ``error``
    (‖V^π_R − V*_R‖∞ on the target ball), ``bound`` (nan where none applies),
    ``within_bound`` (bool or None), ``color`` (the method's colour in every figure).
    """
    prob = problem(env, params)
    r_eval = check_tv_radius(eval_radius, "evaluation radius R")
    Pt, R, gamma = prob.target.P, prob.R, prob.gamma
    v_star = np.asarray(planning.solve(Pt, R, gamma, radius=r_eval).values)
    rows = [(TARGET_OPTIMAL, float(planning.performance(v_star)), 0.0, float("nan"), None,
             method_color("target_optimal"))]
    for label, item in training.items():
        values = np.asarray(planning.evaluate(item["policy"], Pt, R, gamma, radius=r_eval))
        error = float(np.max(np.abs(values - v_star)))
        bound = float(item["bound"])
        within = None if np.isnan(bound) else bool(error <= bound + 1e-9)
        rows.append((label, float(planning.performance(values)), error, bound, within, item["color"]))
    return pd.DataFrame(rows, columns=["policy", "value", "error", "bound", "within_bound", "color"])


def robust_view(env: str, params: Params, n: int, seed: int, train_radius: float, eval_radius: float) -> pd.DataFrame:
    """:func:`robust_training` then :func:`robust_evaluation`, in one call."""
    training = robust_training(env, params, n, seed, train_radius)
    return robust_evaluation(env, params, training, eval_radius)
