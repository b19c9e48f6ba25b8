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

from ibe_core import baselines, estimation, experiments, planning, sampling, side_info, theory
from ibe_core import radius as radius_lib
from ibe_core._uncertainty import chi2_divergence, kl_divergence
from ibe_core.checks import check_choice, check_seed
from ibe_core.mdp import ShiftProblem
from ibe_core.service.params import Params, check_tv_radius, method_color, method_label, problem, target_counts
from ibe_core.theory import tv_per_pair


def _plan_and_judge(prob: ShiftProblem, P: np.ndarray) -> dict:
    """Plan on ``P`` and evaluate the policy on the true target; ``tied``: the actions equally good on ``P``."""
    result = planning.solve(P, prob.R, prob.gamma)
    values = planning.evaluate(result.policy, prob.target.P, prob.R, prob.gamma)
    return {"policy": np.asarray(result.policy), "values": np.asarray(values),
            "performance": float(planning.performance(values)), "converged": bool(result.converged),
            "tied": planning.tied_actions(P, prob.R, prob.gamma, result.values)}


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
        ``performance`` float, ``converged`` bool, ``tied`` (S, A) bool: the actions within
        rounding of the best on the kernel planned on (:func:`ibe_core.planning.tied_actions`)},
        in the order estimator, target-optimal, source-optimal;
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


def rollout_view(env: str, params: Params, policy: np.ndarray, start: int, steps: int, seed: int) -> dict:
    """The Policy page's episode: ``policy`` walked in the source and in the target, same start, same draws.

    Both episodes are :func:`ibe_core.sampling.rollout` with ``default_rng(seed)``: common random
    numbers, so they part only where the two kernels send the agent differently.

    Parameters
    ----------
    policy : int ndarray of shape (S,)
    start : int in [0, S)
    steps : int in [1, MAX_ROLLOUT_STEPS]
    seed : int, the episode's seed

    Returns
    -------
    dict with
        ``episodes`` : {"source": ..., "target": ...}, each {``states`` (steps + 1,) int,
        ``actions`` (steps,) int, ``rewards`` (steps,), ``total`` float: the rewards' sum,
        ``discounted`` float: ``sum_t gamma^t r_t``};
        ``parted`` : int or None, the first step ``t`` with different states (None if never).
    """
    prob = problem(env, params)
    rng_seed = check_seed(seed, "episode seed")
    episodes = {}
    for world, mdp in (("source", prob.source), ("target", prob.target)):
        ep = sampling.rollout(mdp.P, prob.R, policy, start, steps, np.random.default_rng(rng_seed))
        episodes[world] = {"states": ep.states, "actions": ep.actions, "rewards": ep.rewards,
                           "total": float(ep.rewards.sum()),
                           "discounted": float(np.dot(prob.gamma ** np.arange(len(ep)), ep.rewards))}
    apart = np.flatnonzero(episodes["source"]["states"] != episodes["target"]["states"])
    return {"episodes": episodes, "parted": int(apart[0]) if apart.size else None}


DRO = experiments.method_info("dro").label
OVER_CONSERVATIVE = experiments.method_info("dro_conservative").label
TARGET_OPTIMAL = "Target-optimal (robust)"

#: The uncertainty sets a robust policy can plan against (see :func:`ibe_core.planning.worst_case`).
UNCERTAINTY_LABELS = {"tv": "TV", "kl": "KL", "chi2": "χ²"}
#: Default failure probability of the data-driven radii.
DEFAULT_DELTA = 0.05
# Where the target leaves the source's support no divergence ball around the source contains it; the
# over-conservative radius there is this large (the ball then holds nearly every row on that support).
_OFF_SUPPORT_RADIUS = 1e6


def check_uncertainty(uncertainty: str) -> str:
    """One of :data:`UNCERTAINTY_LABELS` (``"tv"``, ``"kl"``, ``"chi2"``)."""
    return check_choice(uncertainty, tuple(UNCERTAINTY_LABELS), "uncertainty")


def divergence_per_pair(Q: np.ndarray, P: np.ndarray, uncertainty: str) -> np.ndarray:
    """The set's divergence of every row of ``Q`` from ``P``'s, shape (S, A); ``inf`` off ``P``'s support.

    TV ``1/2 ||q - p||_1``; KL ``sum_j q_j log(q_j / p_j)``; chi-square ``sum_j (q_j - p_j)^2 / p_j``:
    ``Q[s, a]`` lies in the ball of radius ``r`` around ``P[s, a]`` exactly when this is at most ``r``.
    """
    uncertainty = check_uncertainty(uncertainty)
    if uncertainty == "tv":
        return tv_per_pair(Q, P)
    S, A, _ = np.shape(P)
    Q2, P2 = np.reshape(Q, (S * A, S)), np.reshape(P, (S * A, S))
    one = kl_divergence if uncertainty == "kl" else chi2_divergence
    return np.maximum(one(Q2, P2), 0.0).reshape(S, A)


def conservative_radius(Ps: np.ndarray, Pt: np.ndarray, radius: float, uncertainty: str = "tv") -> np.ndarray:
    """The over-conservative DRO's radii around the source: ``R′ + D(Pt[s, a] ‖ Ps[s, a])``, shape (S, A).

    With TV (the paper's baseline) the ball around ``Ps`` then contains the whole
    radius-``R′`` ball around ``Pt`` (triangle inequality); KL and chi-square have
    no triangle inequality, but the ball still contains ``Pt`` itself.  Where
    ``Pt`` puts mass off the source's support no such ball exists; the radius
    there is ``1e6`` (nearly every row on that support).
    """
    if check_uncertainty(uncertainty) == "tv":
        return baselines.over_conservative_radius(Ps, Pt, radius)
    gap = divergence_per_pair(Pt, Ps, uncertainty)
    return np.where(np.isfinite(gap), radius + gap, _OFF_SUPPORT_RADIUS)


def _centres(prob: ShiftProblem, kernels: Mapping[str, np.ndarray]) -> dict[str, tuple[str, np.ndarray]]:
    """Label -> (method key, kernel planned around): every estimator, then DRO around the source."""
    out = {method_label(m): (m, kernels[m]) for m in estimation.METHODS}
    out[DRO] = ("dro", prob.source.P)
    return out


def certified_radii(env: str, params: Params, n: int, seed: int, delta: float,
                    given: Mapping[str, np.ndarray] | None = None) -> dict[str, np.ndarray]:
    """Data-driven TV radii (:mod:`ibe_core.radius`) around each estimate and around the source.

    - IBE estimates (distance, moment, density): :func:`ibe_core.radius.ibe`, the
      side-information-aware radius of the oracle side information they were built with;
    - the vanilla estimates and the source (DRO's centre): :func:`ibe_core.radius.data_bound`.

    All use the same Weissman event (probability at least ``1 - delta`` jointly over the
    sampled pairs, a union bound), so with that probability every radius covers ``Pt``.

    Returns
    -------
    dict label -> ndarray of shape (S, A), values in [0, 1]
    """
    prob = problem(env, params)
    delta = radius_lib.check_delta(delta)
    counts = target_counts(prob, n, seed)
    kernels = estimates(env, params, n, seed) if given is None else given
    Ps, Pt = prob.source.P, prob.target.P
    out = {}
    for label, (m, centre) in _centres(prob, kernels).items():
        if m in ("vanilla", "vanilla_source", "dro"):
            out[label] = radius_lib.data_bound(counts, centre, delta)
        else:
            info = side_info.oracle(m, Ps, Pt, features=prob.features)
            out[label] = radius_lib.ibe(counts, centre, Ps, info, delta)
    return out


def robust_training(env: str, params: Params, n: int, seed: int, train_radius: float,
                    given: Mapping[str, np.ndarray] | None = None, uncertainty: str = "tv",
                    delta: float | None = None) -> dict:
    """Robust policies trained at radius R′ (Algorithm 1) for every estimator and both DROs.

    - each estimator: robust value iteration around its estimate P̂;
    - DRO: around the source kernel with radius R′;
    - over-conservative DRO: around the source with radius R′ + D(Pt[s, a] ‖ Ps[s, a])
      (:func:`conservative_radius`).

    ``uncertainty`` is the set (``"tv"``, ``"kl"``, ``"chi2"``), R′ its radius.
    With ``delta`` the radii are data-driven instead (TV only): each estimator and DRO
    plan at their :func:`certified_radii`, the over-conservative DRO keeps R′.
    ``given`` optionally holds :func:`estimates` of the same ``(env, params, n,
    seed)`` (they do not depend on R′, so a training-radius move need not re-estimate).

    Returns
    -------
    dict label -> {``policy`` (S,) int, ``color`` str, ``bound`` float or nan, ``radius`` (S, A)
    radii planned at, ``plan`` (the ``planning.PlanResult``)}; where planning raised (the KL
    worst case can fail to converge) ``policy`` and ``plan`` are None and ``failed`` says why.
    ``bound`` is the reward-scaled evaluation bound
    ``theory.evaluation_bound(P̂, Pt, γ, R)`` (for DRO the source plays P̂; proved for
    TV balls of one radius R′ = R, so nan for KL, chi-square, data-driven radii and the
    over-conservative radius).  With ``delta`` each estimator and DRO also carry
    ``certificate``: {``coverage`` (share of pairs with TV(P̂, Pt) ≤ radius), ``lower``
    (certified lower bound on the target performance, :func:`ibe_core.theory.lower_bound`),
    ``target`` (the true target performance), ``holds`` (bool: the bound's assumption)}.
    """
    prob = problem(env, params)
    r_train = check_tv_radius(train_radius, "training radius R′")
    uncertainty = check_uncertainty(uncertainty)
    if delta is not None and uncertainty != "tv":
        raise ValueError(f"data-driven radii are TV radii; uncertainty = {uncertainty!r} needs a radius R′ instead")
    Ps, Pt, R, gamma = prob.source.P, prob.target.P, prob.R, prob.gamma
    kernels = estimates(env, params, n, seed) if given is None else given
    shape = Ps.shape[:2]
    radii = (certified_radii(env, params, n, seed, delta, given=kernels) if delta is not None
             else dict.fromkeys(_centres(prob, kernels), np.full(shape, r_train)))
    plain_tv = uncertainty == "tv" and delta is None
    out = {}
    wide = conservative_radius(Ps, Pt, r_train, uncertainty)
    centres = {**_centres(prob, kernels), OVER_CONSERVATIVE: ("dro_conservative", Ps)}
    for label, (m, centre) in centres.items():
        rho = wide if label == OVER_CONSERVATIVE else radii[label]
        item = out[label] = {"policy": None, "color": method_color(m), "bound": float("nan"), "radius": rho,
                             "plan": None}
        try:
            plan = planning.solve(centre, R, gamma, radius=rho, uncertainty=uncertainty)
        except RuntimeError as exc:  # a worst case that did not converge: this policy only is missing
            item["failed"] = str(exc)
            continue
        item["policy"], item["plan"] = np.asarray(plan.policy), plan
        if plain_tv and label != OVER_CONSERVATIVE:
            item["bound"] = float(theory.evaluation_bound(centre, Pt, gamma, R))
        if delta is not None and label != OVER_CONSERVATIVE:
            item["certificate"] = _certificate(item["policy"], centre, prob, rho)
    return out


def _certificate(policy: np.ndarray, centre: np.ndarray, prob: ShiftProblem, rho: np.ndarray) -> dict:
    """The Sec. 6 lower bound of ``policy`` on the TV ball of radii ``rho`` around ``centre``, checked on Pt."""
    Pt = prob.target.P
    lb = theory.lower_bound(policy, centre, prob.R, prob.gamma, rho, Pt=Pt)
    return {"coverage": float(np.mean(tv_per_pair(Pt, centre) <= rho + 1e-12)), "lower": lb.performance,
            "target": float(planning.performance(lb.target)), "holds": bool(lb.assumption)}


def certificate_table(training: Mapping[str, Mapping]) -> pd.DataFrame:
    """One row per policy trained at data-driven radii (:func:`robust_training` with ``delta``).

    Columns ``policy``, ``mean radius``, ``max radius``, ``coverage``, ``certified lower bound``,
    ``target value``, ``assumption holds``, ``color``.
    """
    rows = [(label, float(np.mean(item["radius"])), float(np.max(item["radius"])), c["coverage"], c["lower"],
             c["target"], c["holds"], item["color"])
            for label, item in training.items() if (c := item.get("certificate")) is not None]
    return pd.DataFrame(rows, columns=["policy", "mean radius", "max radius", "coverage", "certified lower bound",
                                       "target value", "assumption holds", "color"])


def robust_evaluation(env: str, params: Params, training: Mapping[str, Mapping], eval_radius: float,
                      uncertainty: str = "tv") -> pd.DataFrame:
    """Judge trained policies on the ball of radius R around the true target (Algorithm 2).

    Parameters
    ----------
    training : output of :func:`robust_training`
    eval_radius : float in [0, 1]
    uncertainty : {"tv", "kl", "chi2"}, the set of the ball

    Returns
    -------
    DataFrame, one row per policy (plus the robust target optimum), columns
    ``policy``, ``value`` (state-average robust target value), ``error``
    (‖V^π_R − V*_R‖∞ on the target ball), ``bound`` (nan where none applies),
    ``within_bound`` (bool or None), ``color`` (the method's colour in every figure); nan
    values for a policy whose training failed.
    """
    prob = problem(env, params)
    r_eval = check_tv_radius(eval_radius, "evaluation radius R")
    uncertainty = check_uncertainty(uncertainty)
    Pt, R, gamma = prob.target.P, prob.R, prob.gamma
    v_star = np.asarray(planning.solve(Pt, R, gamma, radius=r_eval, uncertainty=uncertainty).values)
    rows = [(TARGET_OPTIMAL, float(planning.performance(v_star)), 0.0, float("nan"), None,
             method_color("target_optimal"))]
    seen: dict[bytes, np.ndarray] = {}
    for label, item in training.items():
        if item["policy"] is None:  # planning failed for this one (see robust_training)
            rows.append((label, float("nan"), float("nan"), float("nan"), None, item["color"]))
            continue
        key = np.asarray(item["policy"]).tobytes()
        if key not in seen:  # policies often coincide (small radii, DRO at large ones): evaluate each once
            seen[key] = np.asarray(planning.evaluate(item["policy"], Pt, R, gamma, radius=r_eval,
                                                     uncertainty=uncertainty))
        values = seen[key]
        error = float(np.max(np.abs(values - v_star)))
        bound = float(item["bound"])
        within = None if np.isnan(bound) else bool(error <= bound + 1e-9)
        rows.append((label, float(planning.performance(values)), error, bound, within, item["color"]))
    return pd.DataFrame(rows, columns=["policy", "value", "error", "bound", "within_bound", "color"])


def robust_view(env: str, params: Params, n: int, seed: int, train_radius: float, eval_radius: float,
                uncertainty: str = "tv") -> pd.DataFrame:
    """:func:`robust_training` then :func:`robust_evaluation`, in one call."""
    training = robust_training(env, params, n, seed, train_radius, uncertainty=uncertainty)
    return robust_evaluation(env, params, training, eval_radius, uncertainty)
