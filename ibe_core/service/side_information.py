"""The Side-information page: side information of one kind, oracle or loosened or mis-specified, on one pair."""
from __future__ import annotations

import numpy as np

from ibe_core import estimation, side_info
from ibe_core.checks import check_choice
from ibe_core.mdp import ShiftProblem
from ibe_core.service.params import Params, check_pair, problem, target_counts
from ibe_core.theory import tv_per_pair

KIND_LABELS: dict[str, str] = {
    "distance": "Distance (L1 bound d)",
    "moment": "Moment (feature means within δ)",
    "density_global": "Density ratio, one bound B per pair",
    "density_local": "Density ratio, one bound per next state",
}
SIDE_INFO_MODES = ("oracle", "loosened", "mis-specified")
ONE_HOT = "one-hot (every next state)"
ALL_FEATURES = "all features"


def feature_maps(env: str, params: Params) -> list[str]:
    """Feature maps offered for moment side information: all, each one alone, one-hot."""
    prob = problem(env, params)
    names = list(prob.feature_names)
    return [ALL_FEATURES] + (names if len(names) > 1 else []) + [ONE_HOT]


def feature_matrix(prob: ShiftProblem, feature_map: str) -> np.ndarray:
    """The ``(S, M)`` features Φ named by ``feature_map`` (see :func:`feature_maps`)."""
    names = list(prob.feature_names)
    check_choice(feature_map, [ALL_FEATURES, *names, ONE_HOT], "feature map")
    if feature_map == ALL_FEATURES:
        return np.array(prob.features)
    if feature_map == ONE_HOT:
        return np.eye(prob.n_states)
    return np.array(prob.features[:, [names.index(feature_map)]])


def build_side_info(
    prob: ShiftProblem, kind: str, feature_map: str = ALL_FEATURES, mode: str = "oracle", amount: float = 0.0
):
    """Side information of one kind: the oracle, loosened by ``amount``, or scaled by ``amount``.

    Parameters
    ----------
    kind : one of ``side_info.KINDS``
    feature_map : str
        Only for ``kind == "moment"`` (see :func:`feature_maps`).
    mode : ``"oracle"``, ``"loosened"`` (slack = amount >= 0) or ``"mis-specified"``
        (bounds scaled by factor = amount; below 1 the true target may fall outside).
    """
    check_choice(kind, side_info.KINDS, "side-information kind")
    check_choice(mode, SIDE_INFO_MODES, "side-information mode")
    features = feature_matrix(prob, feature_map) if kind == "moment" else None
    slack = float(amount) if mode == "loosened" else 0.0
    info = side_info.oracle(kind, prob.source.P, prob.target.P, features=features, slack=slack)
    if mode == "mis-specified":
        info = side_info.perturb(info, float(amount))
    return info


def side_info_view(
    env: str,
    params: Params,
    kind: str,
    feature_map: str,
    mode: str,
    amount: float,
    n: int,
    seed: int,
    s: int,
    a: int,
) -> dict:
    """The Side-information page: one pair's target, source, vanilla and constrained estimate.

    Returns
    -------
    dict with
        ``rows`` (dict name -> ndarray (S,): target, source, vanilla, constrained),
        ``inside`` (bool: does Pt[s, a] satisfy the constraint),
        ``inside_share`` (float: share of pairs whose target satisfies it),
        ``pair_samples`` (int: samples of (s, a)), ``tv_vanilla``, ``tv_constrained``
        (float: TV to the target at this pair), ``mean_tv_vanilla``, ``mean_tv_constrained``
        (float: averages over pairs).

    Raises
    ------
    ValueError
        Unknown kind/mode/feature map, a bad budget or pair, or infeasible side
        information (``side_info.InfeasibleSideInformation``, naming the pairs).
    """
    prob = problem(env, params)
    s, a = check_pair(prob, s, a)
    info = build_side_info(prob, kind, feature_map, mode, amount)
    Ps, Pt = prob.source.P, prob.target.P
    counts = target_counts(prob, n, seed)
    P_van = estimation.estimate(counts, Ps, None)
    P_ibe = estimation.estimate(counts, Ps, info)  # checks feasibility first
    inside = side_info.contains(info, Ps, Pt)
    tv_van, tv_ibe = tv_per_pair(P_van, Pt), tv_per_pair(P_ibe, Pt)
    return {
        "rows": {
            "target": Pt[s, a].copy(),
            "source": Ps[s, a].copy(),
            "vanilla estimate": P_van[s, a],
            "constrained estimate": P_ibe[s, a],
        },
        "inside": bool(inside[s, a]),
        "inside_share": float(np.mean(inside)),
        "pair_samples": int(counts[s, a].sum()),
        "tv_vanilla": float(tv_van[s, a]),
        "tv_constrained": float(tv_ibe[s, a]),
        "mean_tv_vanilla": float(tv_van.mean()),
        "mean_tv_constrained": float(tv_ibe.mean()),
    }
