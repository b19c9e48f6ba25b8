"""Maths views: feasible sets, the adversary, planning step by step, the price of robustness.

Pure entry points with hashable arguments, like the rest of the service
layer; the pages draw what they return with :mod:`ibe_core.figures.simplex`,
:mod:`ibe_core.figures.robustness` and :mod:`ibe_core.figures.planning`.

- :func:`simplex_view` -- one pair's side information on a three-outcome
  slice of its simplex (or on the three-state teaching world), with the
  likelihood, the source, the target and both estimates;
- :func:`adversary_view` -- what the TV adversary does to one pair's row;
- :func:`robust_policies_over_radii` then :func:`price_of_robustness` -- the
  target value of policies trained at every radius R′ of a grid, judged
  plainly and at R (two stages, so a new R never re-plans);
- :func:`trace_view` -- (robust) value or policy iteration, step by step.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
import pandas as pd

from ibe_core import estimation, planning, service, side_info, simplex
from ibe_core.checks import check_choice
from ibe_core.mdp import ShiftProblem, TabularMDP
from ibe_core.service import policy as plans
from ibe_core.service.params import check_tv_radius
from ibe_core.theory import tv_per_pair

Params = service.Params


_color = service.method_color
_check_radius = check_tv_radius

WORLDS = ("pair", "teaching")
TEACHING = "teaching"
TEACHING_LABELS = ("left", "middle", "right")
# The teaching world: from every state, three next states; the target leans right.
TEACHING_SOURCE = (0.6, 0.3, 0.1)
TEACHING_TARGET = (0.25, 0.35, 0.4)
TARGET = "target"
MAX_SHOWN = 16
MAX_RADII = 101
# Radii of the price-of-robustness curve.
DEFAULT_RADII = tuple(float(r) for r in np.round(np.linspace(0.0, 1.0, 21), 10))


# --------------------------------------------------------------------------- side information on a simplex
def teaching_problem(source=TEACHING_SOURCE, target=TEACHING_TARGET) -> ShiftProblem:
    """A three-state, one-action world whose rows all equal ``source`` / ``target`` (feature: position 0, ½, 1).

    With three next states a row *is* a point of the triangle, so its side
    information is drawn without fixing any coordinate.
    """
    Ps = np.tile(np.asarray(source, dtype=float), (3, 1, 1))
    Pt = np.tile(np.asarray(target, dtype=float), (3, 1, 1))
    R = np.zeros((3, 1))
    return ShiftProblem(TabularMDP(Ps, R, 0.9, "teaching source"), TabularMDP(Pt, R, 0.9, "teaching target"),
                        features=np.array([[0.0], [0.5], [1.0]]), name=TEACHING, feature_names=("position",))


def _world(env: str, params: Params, world: str, s, a) -> tuple[ShiftProblem, int, int, list[str]]:
    check_choice(world, WORLDS, "world")
    if world == TEACHING:
        return teaching_problem(), 0, 0, list(TEACHING_LABELS)
    prob = service.problem(env, params)
    s, a = simplex._check_pair(s, a, prob.n_states, prob.n_actions)
    return prob, s, a, list(service.environment_view(env, params)["state_labels"])


def _one_pair_info(info: side_info.SideInfo, s: int, a: int, S: int) -> side_info.SideInfo:
    """The pair's bound, for a one-action kernel of ``S`` copies of its row (its feasibility alone is checked)."""
    if isinstance(info, side_info.Distance):
        return side_info.Distance(np.full((S, 1), info.d[s, a]))
    if isinstance(info, side_info.Moment):
        return side_info.Moment(info.features, np.broadcast_to(info.delta[s, a], (S, 1, info.n_features)))
    return side_info.Density(np.broadcast_to(info.B[s, a], (S, 1) + info.B.shape[2:]))


def _pair_estimates(counts_row: np.ndarray, q: np.ndarray, info, s: int, a: int):
    """Vanilla MLE and constrained estimate of one row (None, with the reason, when the set is empty)."""
    S = q.size
    n = counts_row.sum()
    mle = counts_row / n if n > 0 else np.full(S, 1.0 / S)
    Ps1 = np.broadcast_to(q, (S, 1, S))
    counts = np.zeros((S, 1, S))
    counts[0, 0] = counts_row
    try:
        constrained = estimation.estimate(counts, Ps1, _one_pair_info(info, s, a, S))[0, 0]
    except side_info.InfeasibleSideInformation as exc:
        return mle, None, str(exc).replace("pair(s) (s, a) = (0, 0)", f"pair ({s}, {a})")
    return mle, constrained, ""


def _bound_rows(info, s: int, a: int, q: np.ndarray, p: np.ndarray, shown: np.ndarray, labels) -> list[dict]:
    """The pair's bound values beside what the true target needs, one dict per bound."""
    if isinstance(info, side_info.Distance):
        return [{"bound": "d  (‖P − Ps‖₁ ≤ d)", "value": float(info.d[s, a]),
                 "target needs": float(np.abs(p - q).sum())}]
    if isinstance(info, side_info.Moment):
        gap = np.abs(info.features.T @ (p - q))
        return [{"bound": f"δ of feature {m + 1}  (|Φᵀ(P − Ps)| ≤ δ)", "value": float(info.delta[s, a, m]),
                 "target needs": float(gap[m])} for m in range(info.n_features)]
    ratio = np.divide(p, q, out=np.zeros_like(p), where=q > 0)
    if info.B.ndim == 2:
        return [{"bound": "B  (P ≤ B·Ps)", "value": float(info.B[s, a]), "target needs": float(ratio.max())}]
    return [{"bound": f"B_j at {labels[j]}  (P_j ≤ B_j·Ps_j)", "value": float(info.B[s, a, j]),
             "target needs": float(ratio[j])} for j in shown]


def _shown_states(T, q: np.ndarray, p: np.ndarray, counts_row: np.ndarray) -> np.ndarray:
    """The slice's states and the others that matter (mass or samples), at most ``MAX_SHOWN``, in index order."""
    weight = q + p + counts_row / max(counts_row.sum(), 1)
    others = [int(j) for j in np.argsort(-weight, kind="stable") if j not in T and weight[j] > 1e-3]
    return np.sort(np.array(list(T) + others[: MAX_SHOWN - 3], dtype=int))


def default_states(env: str, params: Params, s: int, a: int, world: str = "pair") -> tuple[int, int, int]:
    """Three next states worth drawing: the most likely under source and target together (in index order)."""
    prob, s, a, _ = _world(env, params, world, s, a)
    mass = prob.source.P[s, a] + prob.target.P[s, a]
    return tuple(int(j) for j in np.sort(np.argsort(-mass, kind="stable")[:3]))


def simplex_view(env: str, params: Params, kind: str, feature_map: str, mode: str, amount: float, n: int,
                 seed: int, s: int, a: int, states: Sequence[int], world: str = "pair") -> dict:
    """One pair's side information drawn exactly on a three-outcome slice of its simplex.

    ``world="pair"``: the pair ``(s, a)`` of the environment, restricted to
    ``states`` with its other coordinates held at the constrained estimate
    (or at the source row when the set is empty).  ``world="teaching"``: the
    three-state teaching world (:func:`teaching_problem`, pair (0, 0)), whose
    rows live on the triangle itself.

    Returns
    -------
    dict with
        ``labels`` (3 str: the corners), ``states`` (3 int), ``mass`` (float: what the slice moves),
        ``region`` (ndarray (k, 3): the feasible polygon, barycentric), ``area`` (share of the triangle),
        ``whole`` / ``empty`` (bool), ``levels`` (simplex.LevelSets or None), ``points`` (dict name ->
        ndarray (3,) or None: source, target, vanilla MLE, constrained MLE on the slice), ``exact`` (dict
        name -> bool: the row itself lies on the slice, not only its projection), ``inside`` (bool: the
        target satisfies the side information), ``table`` (DataFrame per next state: n_j, Ps, Pt,
        estimates), ``bounds`` (DataFrame: the bound values and what the target needs), ``notes``
        (list of str: why something is not drawn).

    Raises
    ------
    ValueError
        Unknown kind/mode/world, a pair or states out of range, repeated states, or a degenerate slice.
    """
    prob, s, a, labels = _world(env, params, world, s, a)
    info = service.build_side_info(prob, kind, feature_map if world == "pair" else service.ALL_FEATURES,
                                   mode, amount)
    Ps, Pt = prob.source.P, prob.target.P
    q, p = Ps[s, a], Pt[s, a]
    counts_row = service.target_counts(prob, n, seed)[s, a]
    T = simplex._check_states(states, prob.n_states)
    mle, constrained, why = _pair_estimates(counts_row, q, info, s, a)
    notes = [why] if why else []
    base = constrained if constrained is not None else q
    region = simplex.region_on_simplex(info, Ps, s, a, T, base=base)
    slc = region.slice
    if counts_row[list(T)].sum() > 0:
        levels = simplex.loglik_levels(counts_row, T)
    else:
        levels = None
        notes.append(f"No sample of this pair landed on {', '.join(labels[j] for j in T)} "
                     f"({int(counts_row.sum())} samples in all): the likelihood is flat on this slice, so "
                     "no level sets are drawn.")
    rows = {"source Ps": q, "target Pt": p, "vanilla MLE": mle, "constrained MLE": constrained}
    off = np.ones(q.size, dtype=bool)
    off[list(T)] = False
    points = {name: (None if row is None else slc.point(row)) for name, row in rows.items()}
    exact = {name: bool(row is not None and np.allclose(row[off], base[off], atol=1e-9)) for name, row in rows.items()}
    inside = bool(side_info.excess(info, Ps, Pt)[s, a] <= 1e-9)
    shown = _shown_states(T, q, p, counts_row)
    table = pd.DataFrame({
        "next state": [labels[j] for j in shown],
        "on slice": [j in T for j in shown],
        "n_j": counts_row[shown].astype(int),
        "Ps": q[shown], "Pt": p[shown], "vanilla MLE": mle[shown],
        "constrained MLE": constrained[shown] if constrained is not None else np.nan,
    })
    if isinstance(info, side_info.Density):
        table["cap B·Ps"] = (info.B[s, a] * q)[shown]
    return {
        "labels": [labels[j] for j in T], "states": T, "mass": slc.mass,
        "region": region.vertices, "area": simplex.polygon_area(region.vertices),
        "whole": region.whole, "empty": region.empty, "levels": levels,
        "points": points, "exact": exact, "inside": inside, "kind": kind,
        "table": table, "bounds": pd.DataFrame(_bound_rows(info, s, a, q, p, shown, labels)),
        "samples": int(counts_row.sum()), "notes": notes,
    }


# --------------------------------------------------------------------------- the adversary
def _kernel(env: str, params: Params, n: int, seed: int, kernel: str, given: np.ndarray | None = None) -> np.ndarray:
    """The true target (``kernel="target"``) or an estimator's kernel from the page's sample."""
    check_choice(kernel, (TARGET, *service.ESTIMATORS), "kernel")
    if given is not None:
        return given
    prob = service.problem(env, params)
    return prob.target.P if kernel == TARGET else service.estimate(env, params, n, seed, kernel)


def adversary_view(env: str, params: Params, n: int, seed: int, kernel: str, radius: float, s: int, a: int,
                   given: np.ndarray | None = None, plan: planning.PlanResult | None = None) -> dict:
    """What the TV adversary does to one pair's row, against the robust values planned at ``radius``.

    ``kernel`` is ``"target"`` or an estimator (see :func:`service.estimate`;
    ``given`` may hold that kernel already, ``plan`` its ``planning.solve`` at
    ``radius``).  The values are the robust
    optimum ``V`` on that kernel at the radius; the adversary is
    :func:`planning.adversary` of ``P[s, a]`` against them.

    Returns
    -------
    dict with ``labels`` (list of str: the states drawn, by decreasing V), ``values`` (ndarray: their V),
    ``nominal``, ``worst``, ``removed`` (ndarray: the rows there), ``receiver`` (str: label of the state
    receiving the mass), ``moved`` (float), ``nominal_value``, ``worst_value`` (float: p·V and q·V),
    ``radius`` (float), ``action`` (str: the robust policy's action at s), ``state`` (str).
    """
    prob = service.problem(env, params)
    s, a = simplex._check_pair(s, a, prob.n_states, prob.n_actions)
    r = _check_radius(radius, "training radius R′")
    P = _kernel(env, params, n, seed, kernel, given)
    if plan is None:  # a caller that planned already (the robust training) passes its result
        plan = planning.solve(P, prob.R, prob.gamma, radius=r)
    adv = planning.adversary(P[s, a], plan.values, r)
    env_view = service.environment_view(env, params)
    labels = env_view["state_labels"]
    keep = (adv.nominal > 1e-4) | (adv.worst > 1e-4) | (adv.removed > 0)
    order = [int(j) for j in adv.ranking if keep[j]]
    if len(order) > MAX_SHOWN:  # the largest movers and holders, then back in V order
        weight = adv.nominal + adv.worst + adv.removed
        top = set(sorted(order, key=lambda j: -weight[j])[:MAX_SHOWN]) | {adv.receiver}
        order = [j for j in order if j in top]
    names = env_view["action_names"]
    return {
        "labels": [labels[j] for j in order], "values": plan.values[order],
        "nominal": adv.nominal[order], "worst": adv.worst[order], "removed": adv.removed[order],
        "receiver": labels[adv.receiver], "moved": adv.moved, "radius": adv.radius,
        "nominal_value": adv.nominal_value, "worst_value": adv.worst_value,
        "action": names[a], "state": labels[s], "policy_action": names[int(plan.policy[s])],
    }


# --------------------------------------------------------------------------- the price of robustness
def _check_radii(radii: Sequence[float]) -> tuple[float, ...]:
    radii = tuple(sorted({_check_radius(r, "training radius R′") for r in radii}))
    if not 1 <= len(radii) <= MAX_RADII:
        raise ValueError(f"{len(radii)} radii given; choose between 1 and {MAX_RADII}")
    return radii


#: The DRO baselines of the curve, after the estimators.
BASELINES = ("dro", "dro_conservative")


def policies_over_radii(env: str, params: Params, n: int, seed: int, who: str,
                        radii: Sequence[float] = DEFAULT_RADII, uncertainty: str = "tv",
                        given: np.ndarray | None = None) -> dict:
    """One estimator's (or one DRO baseline's) robust policies at every radius R′ of a grid.

    Parameters
    ----------
    who : an estimator (``service.ESTIMATORS``), ``"dro"`` or ``"dro_conservative"``
    radii : radii in [0, 1], of the ``uncertainty`` set
    uncertainty : {"tv", "kl", "chi2"}
    given : the estimator's kernel, optional (already computed)

    Returns
    -------
    dict with ``label`` (str), ``color`` (str), ``policies`` (ndarray (len(radii), S) int; a row of
    ``-1`` where planning failed) and ``failed`` (tuple of the radii where it did, with the reason).
    """
    prob = service.problem(env, params)
    check_choice(who, (*service.ESTIMATORS, *BASELINES), "method")
    radii = _check_radii(radii)
    uncertainty = plans.check_uncertainty(uncertainty)
    Ps, Pt, R, gamma = prob.source.P, prob.target.P, prob.R, prob.gamma
    if who in BASELINES:
        centre, label = Ps, (service.DRO if who == "dro" else service.OVER_CONSERVATIVE)
    else:
        centre = given if given is not None else service.estimate(env, params, n, seed, who)
        label = service.method_label(who)
    policies = np.full((len(radii), prob.n_states), -1, dtype=np.int64)
    failed = []
    for k, r in enumerate(radii):
        rho = plans.conservative_radius(Ps, Pt, r, uncertainty) if who == "dro_conservative" else r
        try:
            policies[k] = planning.solve(centre, R, gamma, radius=rho, uncertainty=uncertainty).policy
        except RuntimeError as exc:  # a worst case that did not converge: leave a gap, say where
            failed.append((r, str(exc)))
    return {"label": label, "color": _color(who), "policies": policies, "failed": tuple(failed)}


def robust_policies_over_radii(env: str, params: Params, n: int, seed: int, methods: Sequence[str],
                               radii: Sequence[float] = DEFAULT_RADII,
                               given: Mapping[str, np.ndarray] | None = None, uncertainty: str = "tv",
                               one=policies_over_radii) -> dict:
    """Robust policies trained at every radius R′ of a grid, for estimators and both DRO baselines.

    Parameters
    ----------
    methods : estimators (``service.ESTIMATORS``) to train on their estimate
    radii : radii in [0, 1]
    given : dict method -> kernel, optional (estimates already computed)
    uncertainty : {"tv", "kl", "chi2"}, the set trained against
    one : computes one method's row (:func:`policies_over_radii`, or a cached twin of it)

    Returns
    -------
    dict with ``radii`` (tuple), ``policies`` (dict label -> ndarray (len(radii), S) int, ``-1``
    where planning failed), ``colors`` (dict label -> colour), ``failed`` (dict label -> tuple of
    (radius, reason)), ``uncertainty`` (str), ``tv_mean``, ``tv_max`` (float: TV(Ps, Pt) over pairs).
    """
    prob = service.problem(env, params)
    methods = tuple(dict.fromkeys(check_choice(m, service.ESTIMATORS, "method") for m in methods))
    radii = _check_radii(radii)
    uncertainty = plans.check_uncertainty(uncertainty)
    policies, colors, failed = {}, {}, {}
    for who in (*methods, *BASELINES):
        kernel = given.get(who) if given else None
        row = one(env, params, n, seed, who, radii, uncertainty, kernel)
        policies[row["label"]], colors[row["label"]] = row["policies"], row["color"]
        if row["failed"]:
            failed[row["label"]] = row["failed"]
    tv = tv_per_pair(prob.source.P, prob.target.P)
    return {"radii": radii, "policies": policies, "colors": colors, "failed": failed, "uncertainty": uncertainty,
            "tv_mean": float(tv.mean()), "tv_max": float(tv.max())}


def judged_values(env: str, params: Params, training: Mapping, eval_radius: float | None = None) -> dict:
    """State-average target value of each distinct trained policy: plain, or robust at R over the training's set.

    Returns
    -------
    dict policy bytes -> float, plus ``"optimum"`` -> the target optimum's value (plain or robust).
    The plain values do not depend on R, so a caller may keep them across radius moves.
    """
    prob = service.problem(env, params)
    Pt, R, gamma = prob.target.P, prob.R, prob.gamma
    uncertainty = plans.check_uncertainty(training.get("uncertainty", "tv"))
    r = 0.0 if eval_radius is None else _check_radius(eval_radius, "evaluation radius R")
    out: dict = {}
    for pols in training["policies"].values():
        for pol in pols:
            key = pol.tobytes()
            if key not in out and not (pol < 0).any():
                out[key] = planning.performance(planning.evaluate(pol, Pt, R, gamma, radius=r, uncertainty=uncertainty))
    out["optimum"] = planning.performance(planning.solve(Pt, R, gamma, radius=r, uncertainty=uncertainty).values)
    return out


def price_of_robustness(env: str, params: Params, training: Mapping, eval_radius: float,
                        nominal: Mapping | None = None) -> pd.DataFrame:
    """Target value of each trained policy, nominal and robust at R (each distinct policy evaluated once).

    Parameters
    ----------
    training : output of :func:`robust_policies_over_radii`; the robust value is taken over the
        ball of its ``uncertainty`` set (TV when absent) around the true target
    eval_radius : float in [0, 1]
    nominal : :func:`judged_values` of ``training`` without a radius, optional (kept by a caller
        across radius moves)

    Returns
    -------
    DataFrame with columns ``policy``, ``radius`` (R′), ``nominal`` (state-average target value),
    ``robust`` (state-average robust target value at R), ``color``, ``set`` (the uncertainty set);
    plus the target optimum of each as rows of policy ``"Target-optimal"`` (one per radius, the same
    value).  Radii where planning failed have nan values.
    """
    uncertainty = plans.check_uncertainty(training.get("uncertainty", "tv"))
    plain = judged_values(env, params, training) if nominal is None else nominal
    robust = judged_values(env, params, training, eval_radius)
    nan = float("nan")
    rows = []
    for label, pols in training["policies"].items():
        for r, pol in zip(training["radii"], pols):
            key = pol.tobytes()
            rows.append((label, r, plain.get(key, nan), robust.get(key, nan), training["colors"][label]))
    color = _color("target_optimal")
    rows += [("Target-optimal", r, plain["optimum"], robust["optimum"], color) for r in training["radii"]]
    out = pd.DataFrame(rows, columns=["policy", "radius", "nominal", "robust", "color"])
    out["set"] = uncertainty
    return out


# --------------------------------------------------------------------------- planning step by step
def trace_view(env: str, params: Params, n: int, seed: int, kernel: str, radius: float, method: str,
               given: np.ndarray | None = None) -> dict:
    """(Robust) value or policy iteration on the target or an estimate, every iterate kept.

    Returns
    -------
    dict with ``values`` (ndarray (K, S)), ``policies`` (ndarray (K, S) int), ``residuals``,
    ``contraction`` (ndarray (K,): residual₀ γ^k), ``n_changed`` (ndarray (K,) int), ``changed``
    (ndarray (K, S) bool), ``converged`` (bool), ``gamma`` (float), ``target_values`` (ndarray (K,):
    state-average target value of each iterate's policy — its plain value on the true target).
    """
    prob = service.problem(env, params)
    r = _check_radius(radius, "planning radius")
    P = _kernel(env, params, n, seed, kernel, given)
    tr = planning.trace(P, prob.R, prob.gamma, radius=r, method=method)
    return {"values": tr.values, "policies": tr.policies, "residuals": tr.residuals,
            "contraction": tr.contraction, "n_changed": tr.n_changed, "changed": tr.changed,
            "converged": tr.converged, "gamma": tr.gamma, "method": method}


def plain_policy(env: str, params: Params, n: int, seed: int, method: str,
                 given: np.ndarray | None = None) -> np.ndarray:
    """The estimator's plug-in policy (R′ = 0), shape (S,) int: ``planning.solve`` on its estimate."""
    prob = service.problem(env, params)
    check_choice(method, service.ESTIMATORS, "method")
    P = given if given is not None else service.estimate(env, params, n, seed, method)
    return np.asarray(planning.solve(P, prob.R, prob.gamma).policy)


def robust_vs_plain(env: str, params: Params, n: int, seed: int, method: str, train_radius: float,
                    eval_radius: float, given: np.ndarray | None = None, uncertainty: str = "tv",
                    policies: Mapping[str, np.ndarray] | None = None) -> dict:
    """One estimator's plain (R′ = 0) and robust (R′) plug-in policies, with their robust target values at R.

    Both radii are of the ``uncertainty`` set (``"tv"``, ``"kl"``, ``"chi2"``).  ``policies``
    optionally holds the two policies already planned (``{"plain": ..., "robust": ...}``, as
    :func:`plain_policy` and the robust training give them), so that only the evaluation runs.

    Returns
    -------
    dict with ``plain`` and ``robust`` panels ({``title``, ``policy`` (S,) int, ``values`` (S,) robust
    target values at R, ``performance`` float}) and ``differ`` (int: states where they act differently).
    """
    prob = service.problem(env, params)
    check_choice(method, service.ESTIMATORS, "method")
    r_train = _check_radius(train_radius, "training radius R′")
    r_eval = _check_radius(eval_radius, "evaluation radius R")
    uncertainty = plans.check_uncertainty(uncertainty)
    Pt, R, gamma = prob.target.P, prob.R, prob.gamma
    if policies is None:
        P = given if given is not None else service.estimate(env, params, n, seed, method)
        policies = {"plain": plain_policy(env, params, n, seed, method, given=P),
                    "robust": planning.solve(P, R, gamma, radius=r_train, uncertainty=uncertainty).policy}
    tag = "" if uncertainty == "tv" else f" {plans.UNCERTAINTY_LABELS[uncertainty]}"
    panels = {}
    for key, title in (("plain", "plain (R′ = 0)"), ("robust", f"robust (R′ = {r_train:.2f}{tag})")):
        pol = policies[key]
        values = planning.evaluate(pol, Pt, R, gamma, radius=r_eval, uncertainty=uncertainty)
        panels[key] = {"title": f"{service.method_label(method)}, {title}", "policy": np.asarray(pol),
                       "values": np.asarray(values), "performance": planning.performance(values)}
    panels["differ"] = int((panels["plain"]["policy"] != panels["robust"]["policy"]).sum())
    return panels
