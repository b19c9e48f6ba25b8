"""What the dashboard pages call: pure entry points with hashable arguments.

Every function here takes plain, hashable arguments — an environment name,
its parameters as a tuple of ``(name, value)`` items (:func:`params_key`), a
seed, a sample budget, a method name, radii — and returns plain arrays,
dicts and DataFrames.  Nothing here imports Streamlit: the app wraps these
functions in ``st.cache_data`` (``app_pages/_cache.py``), and scripts or notebooks
can call them directly.

Conventions
-----------
- The target samples of a page are ``sampling.sample_counts(Pt, n,
  default_rng(seed))``: the same ``(env, params, n, seed)`` gives the same
  counts on every page.
- Target performance of a policy is the state average of its value on the
  true target, ``(1/S) Σ_s V^π(s)``; robust performance uses the TV ball of
  radius R around the true target (paper, Section 5).
- Invalid input raises ``ValueError`` (from the core, or from the checks here)
  with a message that the app shows as is.

A few functions take the result of another one (e.g.
:func:`robust_evaluation` takes :func:`robust_training`'s output) so that
the app can cache the two stages separately: moving the evaluation radius
then never re-plans.
"""
from __future__ import annotations

import numbers
import re
from collections.abc import Callable, Mapping, Sequence

import numpy as np
import pandas as pd

from ibe_core import baselines, cli, envs, estimation, experiments, planning, sampling, side_info, theory
from ibe_core.checks import check_choice
from ibe_core.mdp import ShiftProblem
from ibe_core.theory import tv_per_pair

Params = tuple[tuple[str, object], ...]
Progress = Callable[[float, str], None]

ESTIMATORS: tuple[str, ...] = tuple(estimation.METHODS)
KIND_LABELS: dict[str, str] = {
    "distance": "Distance (L1 bound d)",
    "moment": "Moment (feature means within δ)",
    "density_global": "Density ratio, one bound B per pair",
    "density_local": "Density ratio, one bound per next state",
}
SIDE_INFO_MODES = ("oracle", "loosened", "mis-specified")
ONE_HOT = "one-hot (every next state)"
ALL_FEATURES = "all features"

MAX_BUDGET = 1_000_000
MAX_RUNS = 100
MAX_SIZES = 30


def method_label(method: str) -> str:
    """Display name of a method, from the experiments registry (shared by every figure)."""
    return experiments.method_info(method).label


def _color(method: str) -> str:
    return experiments.method_info(method).color


# --------------------------------------------------------------------------- environments
def env_names() -> list[str]:
    """The registered environments, as ``envs.names()``."""
    return list(envs.names())


def is_grid(env: str) -> bool:
    """Whether the environment takes a custom map (``desc``)."""
    return bool(envs.is_grid(env))


def params_key(params: Mapping[str, object]) -> Params:
    """Hashable form of ``envs.make`` keywords: sorted items, maps as tuples of rows.

    Parameters
    ----------
    params : mapping keyword -> value

    Returns
    -------
    tuple of (str, value) pairs, sorted by name; values are floats, ints,
    strings or tuples of strings.
    """
    items = []
    for name, value in sorted(params.items()):
        if isinstance(value, (list, tuple)):
            value = tuple(value)
        elif isinstance(value, np.generic):
            value = value.item()
        items.append((str(name), value))
    return tuple(items)


def default_params(env: str) -> Params:
    """The environment's default parameters as a :func:`params_key`."""
    return params_key(envs.parameters(env))


def parse_map(text: str) -> tuple[str, ...]:
    """A map typed in a text area -> rows for ``desc``.

    Rows are the non-blank lines with spaces removed (so ``S F F F`` and
    ``SFFF`` both work); whether the map is valid is for ``envs.make`` to say.
    """
    if not isinstance(text, str):
        raise ValueError(f"the map must be text, one row per line, got {type(text).__name__}")
    rows = tuple(line.replace(" ", "").replace("\t", "") for line in text.splitlines())
    rows = tuple(row for row in rows if row)
    if not rows:
        raise ValueError("the map is empty; type one row of cells per line, e.g. SFFF")
    return rows


def format_map(desc: Sequence[str]) -> str:
    """Rows of a map -> the text shown in a text area."""
    return "\n".join(desc)


def problem(env: str, params: Params) -> ShiftProblem:
    """Build the shift problem ``envs.make(env, **params)`` (which validates both)."""
    return envs.make(env, **_make_kwargs(params))


def _make_kwargs(params: Params) -> dict[str, object]:
    """A :func:`params_key` back to ``envs.make`` keywords (maps as lists of rows)."""
    return {name: (list(value) if isinstance(value, tuple) else value) for name, value in params}


def check_budget(n) -> int:
    """A sample budget: an integer in [1, MAX_BUDGET]."""
    if isinstance(n, bool) or not isinstance(n, numbers.Integral):
        raise ValueError(f"sample budget must be a whole number of transitions, got {n!r}")
    if not 1 <= int(n) <= MAX_BUDGET:
        raise ValueError(
            f"sample budget n = {n}; it must lie in [1, {MAX_BUDGET:,}] transitions "
            "(the paper uses up to 10,000)"
        )
    return int(n)


def _check_count(value, name: str, low: int, high: int) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or not low <= int(value) <= high:
        raise ValueError(f"{name} = {value!r}; it must be a whole number in [{low}, {high}]")
    return int(value)


def _check_pair(prob: ShiftProblem, s, a) -> tuple[int, int]:
    s = _check_count(s, "state s", 0, prob.n_states - 1)
    a = _check_count(a, "action a", 0, prob.n_actions - 1)
    return s, a


def _labels(prob: ShiftProblem) -> list[str]:
    from ibe_core.figures.grid import state_labels

    return state_labels(prob.layout, prob.n_states, slice_names=slice_names(prob) or None)


def _action_names(prob: ShiftProblem) -> tuple[str, ...]:
    if prob.layout is not None:
        return tuple(prob.layout.action_names)
    return tuple(f"a{a}" for a in range(prob.n_actions))


# What the slices of a layout mean where the features alone do not say it plainly.
SLICE_NOTES: dict[str, str] = {
    "taxi": "passenger 1/3 = waiting at the pick-up P, 2/3 = riding in the taxi, 3/3 = delivered at the drop-off D",
}


def cell_meanings(env: str) -> dict[str, str]:
    """What each map character means in this environment (its ``ALPHABET``; empty if none)."""
    check_choice(env, env_names(), "environment")
    return dict(getattr(getattr(envs, env, None), "ALPHABET", {}) or {})


def slice_names(prob: ShiftProblem) -> list[str]:
    """Names of the layout's slices (states sharing a cell, see ``figures.grid.slice_states``).

    A slice is named by the features that are not drawn as grid axes, as the
    level of each among its distinct values (``passenger 2/3``), when that
    level is the same for every state of the slice; otherwise ``slice k``.
    """
    from ibe_core.figures.grid import n_slices, slice_states

    layout = prob.layout
    if layout is None:
        return []
    hidden = [m for m, name in enumerate(prob.feature_names) if name not in layout.axis_names]
    names = []
    for k in range(n_slices(layout)):
        states = slice_states(layout, k)
        parts = []
        for m in hidden:
            levels = np.unique(prob.features[:, m])
            here = np.unique(prob.features[states, m])
            if here.size != 1:
                parts = []
                break
            parts.append(f"{prob.feature_names[m]} {int(np.searchsorted(levels, here[0])) + 1}/{levels.size}")
        names.append(", ".join(parts) if parts else f"slice {k + 1}")
    return names


def environment_view(env: str, params: Params) -> dict:
    """Everything the Environment page draws.

    Returns
    -------
    dict with
        ``layout`` (Layout or None), ``state_labels`` (list of S str),
        ``action_names`` (tuple of A str), ``tv`` (ndarray (S, A): TV(Ps, Pt)),
        ``state_reward`` (ndarray (S,): R averaged over actions),
        ``n_states``, ``n_actions``, ``gamma``, ``reward_min``, ``reward_max``,
        ``mean_tv``, ``max_tv``, ``min_tv`` (floats), ``meanings`` (dict char -> meaning),
        ``slices`` (list of str: names of the layout's slices, see :func:`slice_names`),
        ``slice_note`` (str: what the slices mean, where that needs saying).
    """
    prob = problem(env, params)
    tv = tv_per_pair(prob.source.P, prob.target.P)
    return {
        "layout": prob.layout,
        "state_labels": _labels(prob),
        "action_names": _action_names(prob),
        "tv": tv,
        "n_states": prob.n_states,
        "n_actions": prob.n_actions,
        "gamma": prob.gamma,
        "state_reward": prob.R.mean(axis=1),
        "reward_min": float(prob.R.min()),
        "reward_max": float(prob.R.max()),
        "mean_tv": float(tv.mean()),
        "max_tv": float(tv.max()),
        "min_tv": float(tv.min()),
        "meanings": cell_meanings(env),
        "slices": slice_names(prob),
        "slice_note": SLICE_NOTES.get(env, ""),
    }


def kernel_rows(env: str, params: Params, s: int, a: int) -> dict:
    """Source and target next-state distributions of one pair.

    Returns
    -------
    dict with ``source``, ``target`` (ndarray (S,)) and ``reward`` (float).
    """
    prob = problem(env, params)
    s, a = _check_pair(prob, s, a)
    return {"source": prob.source.P[s, a].copy(), "target": prob.target.P[s, a].copy(),
            "reward": float(prob.R[s, a])}


# --------------------------------------------------------------------------- side information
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


def target_counts(prob: ShiftProblem, n: int, seed: int) -> np.ndarray:
    """The page's target samples: ``sample_counts(Pt, n, default_rng(seed))``, shape (S, A, S)."""
    return sampling.sample_counts(prob.target.P, check_budget(n), np.random.default_rng(seed))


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
    s, a = _check_pair(prob, s, a)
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


# --------------------------------------------------------------------------- estimation
def check_sizes(sizes: Sequence[int]) -> tuple[int, ...]:
    """A grid of sample budgets: 1 to MAX_SIZES distinct budgets, each valid, sorted."""
    sizes = tuple(sorted({check_budget(n) for n in sizes}))
    if not 1 <= len(sizes) <= MAX_SIZES:
        raise ValueError(f"{len(sizes)} sample sizes given; choose between 1 and {MAX_SIZES}")
    return sizes


TV_COLUMNS = ("env", "method", "setting", "n", "run", "seed", "tv_error")


def tv_error_cell(env: str, params: Params, methods: Sequence[str], n: int, run: int, seed: int) -> pd.DataFrame:
    """One (n, run) cell of :func:`tv_error_runs`: every method's TV error on one sample.

    The sample is ``sample_counts(Pt, n, default_rng([seed, run, n]))``, so a
    cell does not depend on which other cells are run.

    Returns
    -------
    DataFrame with columns :data:`TV_COLUMNS`, one row per method plus one of
    method ``"source_optimal"`` holding TV(Ps, Pt), the error of using the source.
    """
    prob = problem(env, params)
    Ps, Pt = prob.source.P, prob.target.P
    counts = sampling.sample_counts(Pt, check_budget(n), np.random.default_rng([seed, run, n]))
    rows = []
    for m in methods:
        P_hat = estimation.estimate_method(m, counts, Ps, Pt, features=prob.features)
        rows.append((env, m, "nonrobust", n, run, seed, float(tv_per_pair(P_hat, Pt).mean())))
    # The reference line "use the source, ignore the samples", as the sweep reports it
    # for the source policy.
    rows.append((env, "source_optimal", "nonrobust", n, run, seed, float(tv_per_pair(Ps, Pt).mean())))
    return pd.DataFrame(rows, columns=list(TV_COLUMNS))


def tv_error_runs(
    env: str,
    params: Params,
    methods: Sequence[str],
    sizes: Sequence[int],
    runs: int,
    seed: int,
    progress: Progress | None = None,
    cell: Callable[..., pd.DataFrame] = tv_error_cell,
) -> pd.DataFrame:
    """Average TV error of each estimator vs sample size over independent runs (paper Fig. 2).

    Only the estimate is computed (no planning), so this is much cheaper than
    the full :func:`ibe_core.experiments.sweep`; the rows have the sweep's
    column names, so ``experiments.summarize`` and the curve builders take them.

    Parameters
    ----------
    progress : callable(fraction, text), optional
        Called after each cell.
    cell : callable
        Computes one cell, with :func:`tv_error_cell`'s signature; the app
        passes a cached version, so cells already computed are not redone.

    Returns
    -------
    DataFrame, one row per (method, n, run) plus the ``"source_optimal"``
    reference rows (see :func:`tv_error_cell`), run-major.
    """
    problem(env, params)
    methods = tuple(check_choice(m, estimation.METHODS, "method") for m in methods)
    if not methods:
        raise ValueError("choose at least one estimator")
    sizes = check_sizes(sizes)
    runs = _check_count(runs, "runs", 1, MAX_RUNS)
    plan = [(r, n) for r in range(runs) for n in sizes]
    frames = []
    for done, (r, n) in enumerate(plan, start=1):
        frames.append(cell(env, params, methods, n, r, seed))
        if progress is not None:
            progress(done / len(plan), f"run {r + 1}/{runs}, n = {n}")
    return pd.concat(frames, ignore_index=True)


def cramer_rao_view(env: str, params: Params, s: int, a: int, n: int, max_states: int = 24) -> dict:
    """Thm 3 at one pair: Cramér–Rao diagonals with and without a moment constraint.

    The moment constraint uses the first feature of the next state as the
    scalar ``s_i`` of the theorem.  Traces are over all next states; the
    returned entries are the next states worth drawing
    (``figures.kernels.shown_states`` of Pt[s, a], at most ``max_states``).

    Returns
    -------
    dict with ``states`` (list of str: labels of the entries shown),
    ``plain`` and ``moment`` (ndarray (k,): the diagonals there),
    ``trace_plain``, ``trace_moment`` (float), ``feature`` (str: the feature used).
    """
    from ibe_core.figures.kernels import shown_states

    prob = problem(env, params)
    s, a = _check_pair(prob, s, a)
    n = check_budget(n)
    p = prob.target.P[s, a].copy()
    plain = np.asarray(theory.cramer_rao_diagonal(p, n))
    moment = np.asarray(theory.cramer_rao_diagonal(p, n, features=prob.features[:, 0]))
    keep = shown_states({"p": p}, max_states=max_states)
    labels = _labels(prob)
    return {
        "states": [labels[j] for j in keep],
        "plain": plain[keep],
        "moment": moment[keep],
        "trace_plain": float(plain.sum()),
        "trace_moment": float(moment.sum()),
        "feature": prob.feature_names[0],
    }


def fim_view(sizes: Sequence[int], mean_bound: float) -> dict:
    """App. E.3 / Fig. 11: worst-case FIM trace vs n, without and with a bound on the mean.

    The next state takes ``theory.DEFAULT_SUPPORT`` (10 points on [0, 1]); the
    prior says ``E[x] <= mean_bound``.  The uniform law has ``E[x] = 0.5``, so
    bounds below that bind.

    Returns
    -------
    dict with ``sizes`` (ndarray (K,)), ``without prior`` and ``with prior``
    (ndarray (K,): optimal values of the program at each n) and ``gain``
    (float: their ratio, the same for every n since both grow like n).
    """
    sizes = check_sizes(sizes)
    without = np.array([theory.fim_trace(n) for n in sizes])
    with_prior = np.array([theory.fim_trace(n, moments_bound=(mean_bound,)) for n in sizes])
    return {"sizes": np.array(sizes, dtype=float), "without prior": without, "with prior": with_prior,
            "gain": float(with_prior[0] / without[0])}


# --------------------------------------------------------------------------- policies
def _plan_and_judge(prob: ShiftProblem, P: np.ndarray) -> dict:
    """Plan on ``P`` and evaluate the policy on the true target."""
    result = planning.solve(P, prob.R, prob.gamma)
    values = planning.evaluate(result.policy, prob.target.P, prob.R, prob.gamma)
    return {"policy": np.asarray(result.policy), "values": np.asarray(values),
            "performance": float(planning.performance(values)), "converged": bool(result.converged)}


def estimate(env: str, params: Params, n: int, seed: int, method: str) -> np.ndarray:
    """One estimator's kernel from the page's target samples (:func:`target_counts`).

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


# --------------------------------------------------------------------------- robust
DRO = experiments.method_info("dro").label
OVER_CONSERVATIVE = experiments.method_info("dro_conservative").label
TARGET_OPTIMAL = "Target-optimal (robust)"


def _check_radius(value, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not 0.0 <= float(value) <= 1.0:
        raise ValueError(f"{name} = {value!r}; a TV radius must lie in [0, 1]")
    return float(value)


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
    r_train = _check_radius(train_radius, "training radius R′")
    Ps, Pt, R, gamma = prob.source.P, prob.target.P, prob.R, prob.gamma
    kernels = estimates(env, params, n, seed) if given is None else given
    out = {}
    for m in estimation.METHODS:
        P_hat = kernels[m]
        pol = planning.solve(P_hat, R, gamma, radius=r_train).policy
        out[method_label(m)] = {"policy": np.asarray(pol), "color": _color(m),
                                "bound": float(theory.evaluation_bound(P_hat, Pt, gamma, R))}
    out[DRO] = {"policy": baselines.dro_policy(Ps, R, gamma, r_train), "color": _color("dro"),
                "bound": float(theory.evaluation_bound(Ps, Pt, gamma, R))}
    out[OVER_CONSERVATIVE] = {"policy": baselines.over_conservative_dro_policy(Ps, Pt, R, gamma, r_train),
                              "color": _color("dro_conservative"), "bound": float("nan")}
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
    r_eval = _check_radius(eval_radius, "evaluation radius R")
    Pt, R, gamma = prob.target.P, prob.R, prob.gamma
    v_star = np.asarray(planning.solve(Pt, R, gamma, radius=r_eval).values)
    rows = [(TARGET_OPTIMAL, float(planning.performance(v_star)), 0.0, float("nan"), None,
             _color("target_optimal"))]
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


# --------------------------------------------------------------------------- experiments
# The CLI's captions name its default environments and radius; here both are the visitor's.
_CAPTION_EXTRAS = re.compile(r"\s*\([^)]*\)$|,?\s*R = [0-9.]+")


def sweep_figures() -> dict[int, str]:
    """The paper's sweep figures (the CLI's ``reproduce --figure`` registry), number -> title.

    Fig. 11 is not a sweep (see :func:`fim_view`).  Titles drop the CLI's
    default environments: here the figure is run for the chosen one.
    """
    return {k: f"Fig. {k} — " + _CAPTION_EXTRAS.sub("", spec.caption)
            for k, spec in cli.FIGURES.items() if spec.metric != "fim"}


def figure_spec(figure: int):
    """The CLI's ``FigureSpec`` of a sweep figure (metric, setting, methods, references)."""
    check_choice(figure, list(sweep_figures()), "figure")
    return cli.FIGURES[figure]


def figure_methods(figure: int) -> tuple[list[str], list[str]]:
    """Methods a figure may draw as curves, and its defaults (the paper's choice).

    Returns
    -------
    options : every sweep method except the figure's reference lines, defaults first
    defaults : the figure's own curves
    """
    spec = figure_spec(figure)
    defaults = [m for m in spec.methods if m not in spec.references]
    others = [m for m in experiments.METHOD_NAMES if m not in defaults and m not in spec.references]
    return [*defaults, *others], defaults


def sweep_size(env: str, params: Params, figure: int, methods: Sequence[str], n: int, runs: int, seed: int,
               radius: float = 0.1) -> pd.DataFrame:
    """The sweep of one paper figure at one sample size (``experiments.sweep``, in this process).

    A sweep's cells do not depend on which other sizes are swept, so the
    sizes of :func:`sweep_rows` can be run (and cached) one at a time.
    """
    spec = figure_spec(figure)
    return experiments.sweep(
        env, methods=list(methods), sample_sizes=[check_budget(n)], runs=_check_count(runs, "runs", 1, MAX_RUNS),
        setting=spec.setting, radius=_check_radius(radius, "radius R"), seed=seed, env_params=_make_kwargs(params),
    )


def sweep_rows(
    env: str,
    params: Params,
    figure: int,
    methods: Sequence[str],
    sizes: Sequence[int],
    runs: int,
    seed: int,
    radius: float = 0.1,
    progress: Progress | None = None,
    size_sweep: Callable[..., pd.DataFrame] = sweep_size,
) -> pd.DataFrame:
    """Run the sweep behind one paper figure for one environment, size by size.

    Parameters
    ----------
    progress : callable(fraction, text), optional
        Called after each sample size.
    size_sweep : callable
        Runs one size, with :func:`sweep_size`'s signature; the app passes a
        cached version.

    Returns
    -------
    DataFrame of sweep rows (``experiments.ROW_COLUMNS``) for ``methods`` and the
    figure's reference methods, in the figure's setting, size-major.
    """
    spec = figure_spec(figure)
    if not list(methods):
        raise ValueError("choose at least one method to draw")
    methods = tuple(dict.fromkeys([*methods, *spec.references]))
    sizes = check_sizes(sizes)
    frames = []
    for done, n in enumerate(sizes, start=1):
        frames.append(size_sweep(env, params, figure, methods, n, runs, seed, radius))
        if progress is not None:
            progress(done / len(sizes), f"n = {n} done ({done} of {len(sizes)} sizes)")
    return pd.concat(frames, ignore_index=True)
