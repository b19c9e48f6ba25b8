"""The paper's claims as code: the sweeps they need, one function per claim, and the fidelity doc.

:func:`gather` runs every sweep of a :class:`Plan` (through the cell cache),
each ``claim_*`` function of :data:`CLAIMS` turns the rows into a
:class:`Claim` (its numbers and a verdict), and :func:`render` writes the
markdown of ``docs/fidelity.md`` (:data:`FULL`) or ``docs/fidelity_quick.md``
(:data:`QUICK`).  :func:`generate` does all three; ``python -m ibe_core
fidelity [--quick]`` calls it.

Every number in the written doc comes from the rows or from exact
computations here (Thm 3's Cramér–Rao diagonals, Thm 4's training errors,
Fig. 11's FIM traces); the prose around them is fixed text.  Verdicts:
``agrees`` (the claim holds wherever it is checked), ``partly`` (somewhere,
not everywhere) and ``disagrees`` (nowhere).

Determinism.  Cells draw from their own seeded streams, so the rows do not
depend on the number of workers; the doc rounds to two decimals (TV errors
to three).  The quick doc holds no measured time, so it is the same file on
every machine, with any number of BLAS threads, with or without the
compiled kernels (``IBE_LAB_NO_JIT=1``) and for any ``--jobs``
(``tests/test_fidelity.py``).
"""
from __future__ import annotations

import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from ibe_core import baselines, envs, estimation, planning, theory
from ibe_core.experiments.cells import SweepConfig
from ibe_core.experiments.engine import DEFAULT_RADIUS, cell_counts, sweep
from ibe_core.experiments.figures import (
    CONTROL,
    FIM_MEAN_BOUND,
    FIM_SECOND_MOMENT_BOUND,
    TOY_TEXT,
    fim_priors,
    fim_rows,
)
from ibe_core.experiments.registry import REGISTRY
from ibe_core.experiments.studies import study_rows

IBE = ("distance", "moment", "density_global", "density_local")
ESTIMATORS = ("vanilla", "vanilla_source", *IBE)
LEARNERS = ("q_learning", "fqi", "iwfqi", "iwfqi_select")
PLANNERS = ("dro", "dro_conservative", "source_optimal", "target_optimal")
SWEEP_METHODS = (*ESTIMATORS, *LEARNERS, *PLANNERS)
#: The worlds of Thm 4's check: the smallest reward span (6) and the largest (150).
TRAINING_ENVS = ("frozen_lake", "cliff_walking")
#: Fig. 11's second prior: a bound on the mean alone, just below the uniform law's 0.5.
FIM_LOOSE_MEAN = 0.45
#: Fig. 11's "significantly": the prior multiplies the least information by at least this.
FIM_SIGNIFICANT = 1.5


@dataclass(frozen=True)
class Plan:
    """The grid of one fidelity run.

    Attributes
    ----------
    name : {"full", "quick"}
    sizes, runs : the toy-text sweep (Figs 2-4, 9, 10)
    control_sizes, control_runs : the classic-control sweep (Figs 7, 8)
    per_pair_envs, per_pair_sizes : n next states for every pair (Thm 1's setting)
    iwfqi_grid, iwfqi_sizes : source transitions per pair, and the sizes of the IWFQI comparison
    streams : random tie streams of the planners around the source
    table_sizes : the two sizes of the Fig. 3 / 4 table
    """

    name: str
    sizes: tuple[int, ...]
    runs: int
    control_sizes: tuple[int, ...]
    control_runs: int
    per_pair_envs: tuple[str, ...]
    per_pair_sizes: tuple[int, ...]
    iwfqi_grid: tuple[int, ...]
    iwfqi_sizes: tuple[int, ...]
    streams: int
    table_sizes: tuple[int, int]
    toy_envs: tuple[str, ...] = TOY_TEXT
    control_envs: tuple[str, ...] = CONTROL
    radius: float = DEFAULT_RADIUS
    seed: int = 0

    @property
    def doc_name(self) -> str:
        return "fidelity.md" if self.name == "full" else "fidelity_quick.md"


#: The classic-control sizes of the full run: the toy-text grid without 1, 5, 150 and 10^4 (the control
#: sweeps are most of the run's time).
CONTROL_SIZES = (10, 50, 100, 500, 1000, 5000)
#: The paper's grid {1, 5, 10, 50, 100, 150, ..., 10^4} at the sizes the project runs, 20 runs (Sec. 5).
FULL = Plan("full", sizes=(1, 5, 10, 50, 100, 150, 500, 1000, 5000, 10000), runs=20,
            control_sizes=CONTROL_SIZES, control_runs=20,
            per_pair_envs=("frozen_lake", "cliff_walking"),
            per_pair_sizes=(1, 5, 10, 50, 100, 150, 500, 1000, 5000, 10000),
            iwfqi_grid=(1, 3, 10), iwfqi_sizes=(10, 100, 1000, 5000), streams=20, table_sizes=(100, 1000))
#: Under a minute of one core (13 s here): the same claims on three sizes and three runs.
QUICK = Plan("quick", sizes=(10, 100, 1000), runs=3, control_sizes=(10, 1000), control_runs=2,
             per_pair_envs=("frozen_lake",), per_pair_sizes=(10, 100, 1000), iwfqi_grid=(1, 10),
             iwfqi_sizes=(100, 1000), streams=3, table_sizes=(100, 1000))


@dataclass
class Data:
    """The rows and exact computations every claim reads."""

    plan: Plan
    toy: pd.DataFrame
    control: pd.DataFrame
    per_pair: pd.DataFrame
    iwfqi: pd.DataFrame
    streams: pd.DataFrame
    training: pd.DataFrame
    extra: dict = field(default_factory=dict)


@dataclass(frozen=True)
class Claim:
    """One row of the claims table."""

    key: str
    paper: str
    measured: str
    verdict: str
    cause: str
    numbers: dict = field(default_factory=dict)


# --------------------------------------------------------------------------- gathering


def _sweep(env, methods, sizes, runs, plan, common, **kw) -> pd.DataFrame:
    return sweep(env, list(methods), sample_sizes=list(sizes), runs=runs, radius=plan.radius, seed=plan.seed,
                 **common, **kw)


def training_errors(env: str, sizes, runs: int, radius: float, seed: int = 0) -> pd.DataFrame:
    """Thm 4 / Cor. 7a: ``||V*_{P_hat} - V*_{Pt}||_inf`` for every estimator, cell and setting, with the bounds.

    The estimate is the sweep cell's own (``experiments.cell_counts``); the
    values are the (robust, radius ``radius``) optima of ``P_hat`` and of
    ``Pt``.  Columns ``env, method, setting, n, run, max_tv, error, bound``
    (``theory.training_bound``: ``gamma span(R) max TV / (1 - gamma)^2``)
    and ``paper_bound`` (the printed ``max TV / (1 - gamma)^2``).
    """
    prob = envs.make(env)
    Ps, Pt, R, gamma = prob.source.P, prob.target.P, prob.R, prob.gamma
    optimum = {s: planning.solve(Pt, R, gamma, radius=r).values for s, r in (("nonrobust", 0.0), ("robust", radius))}
    out = []
    for n in sizes:
        for run in range(runs):
            counts = cell_counts(env, n, run, seed)
            for method in ESTIMATORS:
                P_hat = estimation.estimate_method(method, counts, Ps, Pt, features=prob.features)
                largest = theory.max_tv(P_hat, Pt)
                for setting, r in (("nonrobust", 0.0), ("robust", radius)):
                    V = planning.solve(P_hat, R, gamma, radius=r).values
                    out.append({"env": env, "method": method, "setting": setting, "n": int(n), "run": run,
                                "max_tv": largest, "error": float(np.abs(V - optimum[setting]).max()),
                                "bound": theory.training_bound(P_hat, Pt, gamma, R),
                                "paper_bound": largest / (1.0 - gamma) ** 2})
    return pd.DataFrame(out)


def gather(plan: Plan, cache_dir=None, n_jobs: int = 1, progress: Callable[[str], object] | None = None) -> Data:
    """Run every sweep of ``plan`` (cached cells are read) and the exact computations."""
    say = progress or (lambda _text: None)
    common = {"cache_dir": cache_dir, "n_jobs": n_jobs}

    def each(label: str, envs, rows: Callable[[str], pd.DataFrame]) -> pd.DataFrame:
        frames = []
        for env in envs:
            say(f"{label} {env}")
            frames.append(rows(env))
        return pd.concat(frames, ignore_index=True)

    def tie_streams(env: str) -> pd.DataFrame:
        return pd.concat([sweep(env, ["dro_conservative", "source_optimal"], sample_sizes=[1], runs=1,
                                setting=["nonrobust", "robust"], radius=plan.radius, seed=s,
                                config=SweepConfig(ties="random"), **common).assign(stream=s)
                          for s in range(plan.streams)], ignore_index=True)

    toy = each("toy text", plan.toy_envs, lambda env: _sweep(env, SWEEP_METHODS, plan.sizes, plan.runs, plan, common,
                                                             setting=["nonrobust", "robust"]))
    per_pair = each("per-pair sampling", plan.per_pair_envs, lambda env: _sweep(
        env, ("vanilla", *IBE), plan.per_pair_sizes, plan.runs, plan, common,
        config=SweepConfig(sampling="per-pair"), metrics=("tv_error", "max_tv")))
    iwfqi = each("IWFQI source sizes", plan.toy_envs, lambda env: study_rows(
        "iwfqi-source", env, methods=["iwfqi", "iwfqi_select"], sample_sizes=list(plan.iwfqi_sizes),
        runs=plan.runs, seed=plan.seed, grid=list(plan.iwfqi_grid), **common))
    streams = each("tie streams", (*plan.toy_envs, *plan.control_envs), tie_streams)
    training = each("training errors", TRAINING_ENVS,
                    lambda env: training_errors(env, plan.sizes, plan.runs, plan.radius, plan.seed))
    control = each("classic control", plan.control_envs, lambda env: _sweep(
        env, SWEEP_METHODS, plan.control_sizes, plan.control_runs, plan, common, setting=["nonrobust", "robust"]))
    return Data(plan, toy, control, per_pair, iwfqi, streams, training)


# --------------------------------------------------------------------------- helpers


def f2(x) -> str:
    """Two decimals with a true minus sign."""
    return f"{x:.2f}".replace("-", "−")


def f3(x) -> str:
    return f"{x:.3f}".replace("-", "−")


def mean_table(rows: pd.DataFrame, metric: str, setting: str) -> pd.DataFrame:
    """Mean of ``metric`` over runs: index ``(env, n)``, a column per method."""
    part = rows[rows["setting"] == setting]
    return part.groupby(["env", "n", "method"])[metric].mean().unstack("method")


def ci(values) -> float:
    """Half-width of the 95 % t-interval of the mean (0 for one value)."""
    from scipy import stats

    v = np.asarray(values, dtype=float)
    if v.size < 2:
        return 0.0
    return float(stats.t.ppf(0.975, v.size - 1) * v.std(ddof=1) / math.sqrt(v.size))


def sizes_where(flags: pd.Series) -> str:
    """``"n = 10, 100"`` for the sizes where ``flags`` (indexed by n) holds; ``"no n"`` if none; ``"every n"``."""
    held = [int(n) for n, ok in flags.items() if ok]
    if not held:
        return "no n"
    if len(held) == len(flags):
        return "every n"
    return "n = " + ", ".join(str(n) for n in held)


def verdict(flags) -> str:
    flags = [bool(f) for f in flags]
    if all(flags):
        return "agrees"
    return "partly" if any(flags) else "disagrees"


def title(env: str) -> str:
    return envs.title(env)


def label(method: str) -> str:
    return REGISTRY[method].label


# --------------------------------------------------------------------------- the claims


def claim_convergence(d: Data) -> Claim:
    """Thm 1, Fig. 2: the IBE estimates converge to the target in TV."""
    tv = mean_table(d.toy, "tv_error", "nonrobust")
    pp = mean_table(d.per_pair, "tv_error", "nonrobust")
    parts, flags = [], []
    for env in d.plan.toy_envs:
        t = tv.loc[env, list(ESTIMATORS)]
        lo, hi = t.index.min(), t.index.max()
        flags.append(bool((t.loc[hi] < t.iloc[-2]).all()))  # falling at the largest sizes
        parts.append(f"{title(env)} {f3(t.loc[lo].min())}–{f3(t.loc[lo].max())} at n = {lo} → "
                     f"{f3(t.loc[hi].min())}–{f3(t.loc[hi].max())} at n = {hi}")
    pp_parts = []
    for env in d.plan.per_pair_envs:
        t = pp.loc[env, ["vanilla", *IBE]]
        lo, hi = t.index.min(), t.index.max()
        falling = bool((t.diff().iloc[1:] <= 0).all().all())
        flags.append(bool((t.loc[hi] < t.loc[lo]).all()))
        pp_parts.append(f"{title(env)} {f3(t.loc[hi].min())}–{f3(t.loc[hi].max())} at n = {hi} per pair"
                        + ("" if falling else " (not monotone)"))
    measured = ("mean TV error, n in all: " + "; ".join(parts) + ". With n for every pair: "
                + "; ".join(pp_parts))
    measured += "; verdict: every estimator lower at the largest n than at the one before, in both schemes"
    return Claim("Thm 1, Fig. 2", "IBE estimates converge to the target kernel in TV as n → ∞", measured,
                 verdict(flags),
                 "— (the theorem assumes Pt inside the constraint set; the oracle d, δ and global B put it "
                 "on the boundary, and convergence holds all the same)",
                 {"per_pair": pp.round(4).to_dict()})


def claim_accuracy(d: Data) -> Claim:
    """Fig. 2: side information estimates more accurately than vanilla."""
    tv = mean_table(d.toy, "tv_error", "nonrobust")
    parts, flags = [], []
    for env in d.plan.toy_envs:
        t = tv.loc[env]
        below = (t[list(IBE)].lt(t["vanilla"], axis=0)).all(axis=1)
        flags.append(bool(below.all()))
        parts.append(f"{title(env)}: all four below vanilla at {sizes_where(below)}")
    n_mid = d.plan.table_sizes[0]
    cw = tv.loc["cliff_walking"].loc[n_mid] if "cliff_walking" in d.plan.toy_envs else None
    extra = (f" (cliff walking n = {n_mid}: IBE {f3(cw[list(IBE)].min())}–{f3(cw[list(IBE)].max())} vs vanilla "
             f"{f3(cw['vanilla'])})") if cw is not None else ""
    return Claim("Fig. 2", "side information estimates more accurately than vanilla", "; ".join(parts) + extra,
                 verdict(flags),
                 "**inherent** where it fails: cliff walking's target is diffuse (r_t = 0.2), so vanilla's "
                 "uniform prior on unsampled pairs is already close to it; and **interpretation**: n counts all "
                 "transitions, not per pair (the per-pair table below)")


def _crb_check(env: str = "frozen_lake", n: int = 100) -> dict:
    prob = envs.make(env)
    Pt = prob.target.P.reshape(-1, prob.n_states)
    s = prob.features[:, 0]
    s = (s - s.min()) / (np.ptp(s) or 1.0)
    reg_diff = mom_diff = 0.0
    printed_off = printed_neg = entries = 0
    eq8 = True
    trace_ratio = []
    for p in Pt:
        ones = np.ones((p.size, 1))
        reg = theory.cramer_rao_diagonal(p, n)
        reg_diff = max(reg_diff, float(np.abs(reg - np.diag(theory.constrained_crb(p, n, ones))).max()))
        mom = theory.cramer_rao_diagonal(p, n, s)
        exact = np.diag(theory.constrained_crb(p, n, np.column_stack([np.ones(p.size), s])))
        mom_diff = max(mom_diff, float(np.abs(mom - exact).max()))
        mu, m2 = p @ s, p @ s**2
        v_printed = (m2 - s**2 - mu * s) / (m2 - mu**2)
        printed = (p - v_printed * p**2) / n
        printed_off += int((np.abs(printed - exact) > 1e-9 * np.abs(exact).max()).sum())
        printed_neg += int((v_printed < 0).sum())
        entries += p.size
        v = 1.0 + (s - mu) ** 2 / (m2 - mu**2)
        eq8 = eq8 and bool((v >= 1.0).all() and (v * p <= 1.0 + 1e-12).all())
        trace_ratio.append(float(exact.sum() / reg.sum()))
    return {"env": env, "n": n, "pairs": Pt.shape[0], "entries": entries, "regular_diff": reg_diff,
            "moment_diff": mom_diff, "printed_off": printed_off, "printed_negative": printed_neg, "eq8": eq8,
            "trace_ratio_min": min(trace_ratio), "trace_ratio_max": max(trace_ratio)}


def claim_cramer_rao(d: Data) -> Claim:
    """Thm 3 and eq. 8: the constrained CRB diagonals, and that a moment prior lowers them."""
    c = d.extra.setdefault("crb", _crb_check())
    measured = (f"{title(c['env'])} target rows ({c['pairs']} pairs, scalar feature = the first state feature "
                f"scaled to [0, 1], n = {c['n']}): the simplex closed form matches eq. 27 to {c['regular_diff']:.1e}; "
                f"the moment closed form with v_i = 1 + (s_i − μ)²/Var(s) matches it to {c['moment_diff']:.1e}; "
                f"the printed v_i = (m₂ − s_i² − μ s_i)/(m₂ − μ²) misses it in {c['printed_off']} of "
                f"{c['entries']} entries and is negative in {c['printed_negative']}; 1 ≤ v_i ≤ 1/p_i (eq. 8) "
                f"{'holds' if c['eq8'] else 'fails'} everywhere; the moment prior lowers the trace to "
                f"{c['trace_ratio_min']:.2f}–{c['trace_ratio_max']:.2f} of the simplex's")
    ok = c["regular_diff"] < 1e-12 and c["moment_diff"] < 1e-12 and c["eq8"]
    return Claim("Thm 3, eq. 8", "CRB diagonals (p − p²)/n and (p − v p²)/n; the moment prior lowers the bound",
                 measured, "partly" if ok and c["printed_off"] else verdict([ok]),
                 "**typo** in the printed v_i (the paper's own eq. 30, h_ii = m₂ − 2μs_i + s_i², gives the "
                 "correct one); the statement holds with it", c)


def _best_ibe(m: pd.DataFrame) -> pd.Series:
    return m[list(IBE)].max(axis=1)


def claim_above_vanilla(d: Data, against: str = "vanilla") -> Claim:
    """Fig. 3: every IBE method above vanilla (or above vanilla + source prior)."""
    perf = mean_table(d.toy, "performance", "nonrobust")
    parts, flags = [], []
    for env in d.plan.toy_envs:
        m = perf.loc[env]
        above = m[list(IBE)].gt(m[against], axis=0).all(axis=1)
        flags.append(bool(above.all()))
        n = d.plan.table_sizes[0]
        parts.append(f"{title(env)} at {sizes_where(above)} (n = {n}: {f2(m.loc[n, list(IBE)].min())} to "
                     f"{f2(m.loc[n, list(IBE)].max())} vs {f2(m.loc[n, against])})")
    if against == "vanilla":
        return Claim("Fig. 3", "side information lifts target performance over vanilla, which needs more samples",
                     "every IBE method above vanilla: " + "; ".join(parts), verdict(flags),
                     "**inherent**: on taxi source and target swap α, so the source prior of unsampled pairs "
                     "misleads at small n; cliff walking's diffuse target as in Fig. 2")
    return Claim("Fig. 3", "the side information does more than initialise (vanilla + source prior is worse)",
                 "every IBE method above vanilla + source prior: " + "; ".join(parts), verdict(flags),
                 "as for vanilla")


def claim_density_local(d: Data) -> Claim:
    """Figs 3, 4: density-local is the best estimator."""
    parts, flags = [], []
    for setting, metric in (("nonrobust", "performance"), ("robust", "robust_performance")):
        m_all = mean_table(d.toy, metric, setting)
        for env in d.plan.toy_envs:
            m = m_all.loc[env, list(ESTIMATORS)]
            best = m.idxmax(axis=1) == "density_local"
            flags.append(bool(best.all()))
            parts.append(f"{title(env)} {'robust' if setting == 'robust' else 'non-robust'}: {sizes_where(best)}")
    return Claim("Figs 3, 4", "density-local is the best estimator",
                 "density-local the best of the six estimators at: " + "; ".join(parts), verdict(flags),
                 "**inherent**: where the source prior misleads (taxi, small n) vanilla leads; on cliff walking "
                 "density-global or the vanilla variants lead")


def claim_baselines(d: Data) -> Claim:
    """Figs 3, 4: IBE beats the transfer baselines and DRO."""
    parts, flags = [], []
    for setting, metric, dro in (("nonrobust", "performance", "dro"), ("robust", "robust_performance", "dro")):
        m_all = mean_table(d.toy, metric, setting)
        for env in d.plan.toy_envs:
            m = m_all.loc[env]
            best = _best_ibe(m)
            words = []
            for b in (dro, "q_learning", "fqi", "iwfqi", "iwfqi_select"):
                above = best.gt(m[b])
                flags.append(bool(above.all()))
                words.append(f"{label(b)} {sizes_where(above)}")
            parts.append(f"{title(env)} {'robust' if setting == 'robust' else 'non-robust'}: " + ", ".join(words))
    return Claim("Figs 3, 4", "IBE beats the transfer baselines (Q-learning, FQI, IWFQI) and DRO",
                 "best IBE method above: " + "; ".join(parts), verdict(flags),
                 "**interpretation**: IWFQI's source sample size is not given (10 per pair here, more source "
                 "transitions than the target's n; see the IWFQI table); the model-free baselines learn "
                 "non-robust policies, judged robustly in Fig. 4")


def _stream_stats(d: Data, env: str, setting: str) -> tuple[float, float]:
    metric = "robust_performance" if setting == "robust" else "performance"
    part = d.streams[(d.streams["env"] == env) & (d.streams["setting"] == setting)
                     & (d.streams["method"] == "dro_conservative")]
    v = part[metric].to_numpy()
    return float(v.mean()), float(v.std(ddof=1)) if v.size > 1 else 0.0


def claim_conservative(d: Data) -> Claim:
    """Fig. 4: over-conservative DRO performs poorly."""
    rob = mean_table(d.toy, "robust_performance", "robust")
    parts, flags = [], []
    for env in d.plan.toy_envs:
        m = rob.loc[env]
        c, src = float(m["dro_conservative"].iloc[0]), float(m["source_optimal"].iloc[0])
        below_dl = m["dro_conservative"].lt(m["density_local"])
        mean, sd = _stream_stats(d, env, "robust")
        flags += [c < src, bool(below_dl.all())]
        parts.append(f"{title(env)}: {f2(c)} first ties, {f2(mean)} ± {f2(sd)} over {d.plan.streams} random tie "
                     f"streams, source policy {f2(src)}; below density-local at {sizes_where(below_dl)}")
    radii = [r for env, r in deviation_radii(d).items() if env in d.plan.toy_envs]
    low, high = min(a for a, _ in radii), max(b for _, b in radii)
    return Claim("Fig. 4", "over-conservative DRO performs poorly", "robust target value " + "; ".join(parts),
                 verdict(flags),
                 f"**tie order**: its radii are so large ({low:.2f}–{high:.2f}) that every move's worst case is "
                 "nearly the same, its plan is greedy on reward and the tie rule picks the action; see below")


def claim_training_bound(d: Data) -> Claim:
    """Thm 4, Cor. 7a: the training error is at most its bound."""
    parts, over_all, over_paper_all = [], 0, 0
    for env, t in d.training.groupby("env", sort=False):
        prob = envs.make(env)
        over = int((t["error"] > t["bound"] + 1e-9).sum())
        over_paper = int((t["error"] > t["paper_bound"] + 1e-9).sum())
        over_all, over_paper_all = over_all + over, over_paper_all + over_paper
        parts.append(f"{title(env)} (span(R) = {theory.reward_span(prob.R):g}, {len(t)} cases): above "
                     f"γ·span(R)·max TV/(1 − γ)² in {over}, at most {100 * float((t['error'] / t['bound']).max()):.1f} "
                     f"% of it; above the printed max TV/(1 − γ)² in {over_paper} (up to "
                     f"{float((t['error'] / t['paper_bound']).max()):.2f}× it)")
    measured = (f"the six estimators, n = {d.training['n'].min()}–{d.training['n'].max()}, {d.plan.runs} runs, "
                "both settings: " + "; ".join(parts))
    return Claim("Thm 4, Cor. 7a", "training error ≤ max TV/(1 − γ)²", measured,
                 "agrees" if over_all == 0 and over_paper_all == 0 else ("partly" if over_all == 0 else "disagrees"),
                 "**reward scale**: the printed bound has no reward scale; the proof's own steps give "
                 "γ·span(R) times it, which is what holds", {"over": over_all, "over_paper": over_paper_all})


def claim_evaluation_bound(d: Data) -> Claim:
    """Thm 5, Cor. 7b, Figs 9, 10: the evaluation error is at most its bound."""
    prob = envs.make("frozen_lake")
    scale = prob.gamma * theory.reward_span(prob.R)
    fl = d.toy[(d.toy["env"] == "frozen_lake") & d.toy["method"].isin(ESTIMATORS)]
    parts, over_all = [], 0
    for setting, fig in (("nonrobust", 9), ("robust", 10)):
        part = fl[fl["setting"] == setting]
        over = int((part["eval_error"] > part["eval_bound"] + 1e-9).sum())
        over_paper = int((part["eval_error"] > part["eval_bound"] / scale + 1e-9).sum())
        over_all += over
        parts.append(f"Fig. {fig}: {len(part)} rows, above the bound in {over}, at most "
                     f"{100 * float((part['eval_error'] / part['eval_bound']).max()):.1f} % of it; above the "
                     f"printed 2 max TV/(1 − γ)² in {over_paper}")
    return Claim("Thm 5, Cor. 7b, Figs 9, 10", "the evaluation error is at most twice the training bound",
                 "frozen lake, the six estimators: " + "; ".join(parts), "agrees" if over_all == 0 else "disagrees",
                 f"— (the bound drawn is γ·span(R) = {scale:g} times the paper's formula; it is loose)")


def claim_control(d: Data) -> Claim:
    """App. E, Figs 7, 8: the same conclusions on the classic-control problems."""
    perf = mean_table(d.control, "performance", "nonrobust")
    rob = mean_table(d.control, "robust_performance", "robust")
    parts, flags = [], []
    n = max(d.plan.control_sizes)
    for env in d.plan.control_envs:
        m = perf.loc[env]
        best = m[list(ESTIMATORS)].idxmax(axis=1) == "density_local"
        above = m[list(IBE)].gt(m["vanilla"], axis=0).all(axis=1)
        r = rob.loc[env]
        c, src = float(r["dro_conservative"].iloc[0]), float(r["source_optimal"].iloc[0])
        mean, sd = _stream_stats(d, env, "robust")
        flags += [bool(best.all()), bool(above.all()), c < src]
        parts.append(f"{title(env)}: density-local best estimator at {sizes_where(best)}, every IBE above vanilla "
                     f"at {sizes_where(above)} (n = {n}: {f2(m.loc[n, 'density_local'])} vs "
                     f"{f2(m.loc[n, 'vanilla'])}); Fig. 8 over-conservative DRO {f2(c)} (random ties "
                     f"{f2(mean)} ± {f2(sd)}) vs source policy {f2(src)}")
    return Claim("App. E, Figs 7, 8", "the same conclusions hold for the classic-control problems",
                 "; ".join(parts), verdict(flags),
                 "over-conservative DRO: **inherent** here (its plan for the larger ball scores higher under the "
                 "radius-0.1 evaluation, whatever the tie rule)")


LOOSE_NAME = f"mean ≤ {FIM_LOOSE_MEAN:g} only"


def _support_text() -> str:
    x = theory.DEFAULT_SUPPORT
    return f"{x.size} support points evenly in [{x.min():g}, {x.max():g}]"


def fim_second_priors() -> tuple[tuple[str, dict], ...]:
    """Fig. 11's two priors: the default (:func:`fim_priors`) and a bound on the mean alone."""
    default = fim_priors()
    loose = (LOOSE_NAME, {"moments_bound": (FIM_LOOSE_MEAN,)})
    return (*default, loose)


def claim_fim(d: Data) -> Claim:
    """App. E.3, Fig. 11: the moment prior increases the FIM trace significantly."""
    rows = d.extra.setdefault("fim", fim_rows(priors=fim_second_priors()))
    by = rows.pivot(index="n", columns="prior", values="trace")
    base = by["without prior"]
    ratio_a = float((by["with prior"] / base).mean())
    ratio_b = float((by[LOOSE_NAME] / base).mean())
    measured = (f"min trace J over the simplex on {_support_text()}: with E[x] ≤ {FIM_MEAN_BOUND:g} and E[x²] ≤ "
                f"{FIM_SECOND_MOMENT_BOUND:g} the trace is {ratio_a:.2f}× the unconstrained n·k² at every n; with "
                f"E[x] ≤ {FIM_LOOSE_MEAN:g} alone {ratio_b:.2f}×; verdict: \"significant\" read as at least "
                f"{FIM_SIGNIFICANT:g}×")
    return Claim("App. E.3, Fig. 11", "the moment prior significantly increases the information (FIM trace)",
                 measured, "agrees" if ratio_a >= FIM_SIGNIFICANT else "partly",
                 "**interpretation**: the paper gives no support and no moment bounds; the size of the increase "
                 "is the prior's choice (the trace is linear in n, so the ratio is the same at every n)",
                 {"ratio_default": ratio_a, "ratio_loose": ratio_b})


def claim_iwfqi(d: Data) -> Claim:
    """Sec. 5: IWFQI uses the weights to select source samples; how it compares at matched source sizes."""
    t = iwfqi_table(d)
    parts, wins = [], []
    for (env, n), row in t.iterrows():
        k_max = max(d.plan.iwfqi_grid)
        sel, wei, dl = row[f"iwfqi_select {k_max}"], row[f"iwfqi {k_max}"], row["density_local"]
        wins.append(dl > max(sel, wei))
        parts.append(f"{title(env)} n = {n}: select {f2(sel)}, weighted {f2(wei)}, density-local {f2(dl)}")
    return Claim("Sec. 5", "IBE beats IWFQI, which uses the true weights to select the most relevant source samples",
                 f"at {max(d.plan.iwfqi_grid)} source transitions per pair: " + "; ".join(parts)
                 + f"; density-local above both in {sum(wins)} of {len(wins)}",
                 verdict(wins),
                 "**interpretation**: no selection rule and no source size are given; select keeps weights ≥ 1 "
                 "(see the IWFQI table for 1 and more per pair)")


CLAIMS: tuple[Callable[[Data], Claim], ...] = (
    claim_convergence, claim_accuracy, claim_cramer_rao, claim_above_vanilla,
    lambda d: claim_above_vanilla(d, "vanilla_source"), claim_density_local, claim_baselines, claim_conservative,
    claim_training_bound, claim_evaluation_bound, claim_control, claim_fim, claim_iwfqi,
)


def evaluate_claims(d: Data) -> list[Claim]:
    """Every claim of :data:`CLAIMS`, in order."""
    return [claim(d) for claim in CLAIMS]


# --------------------------------------------------------------------------- tables


def iwfqi_table(d: Data) -> pd.DataFrame:
    """Mean non-robust target value: IWFQI weighted and select per source size, with density-local and vanilla."""
    rows = d.iwfqi
    out = {}
    for (env, n), part in rows.groupby(["env", "n"]):
        entry = {}
        for (method, k), p in part.groupby(["method", "source_per_pair"]):
            entry[f"{method} {int(k)}"] = float(p["performance"].mean())
        toy = d.toy[(d.toy["env"] == env) & (d.toy["n"] == n) & (d.toy["setting"] == "nonrobust")]
        for m in ("density_local", "vanilla"):
            entry[m] = float(toy[toy["method"] == m]["performance"].mean()) if len(toy) else math.nan
        out[(env, int(n))] = entry
    order = {e: i for i, e in enumerate(d.plan.toy_envs)}
    frame = pd.DataFrame.from_dict(out, orient="index")
    return frame.loc[sorted(frame.index, key=lambda k: (order[k[0]], k[1]))]


def _md(header: list[str], body: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "| " + " | ".join("---" for _ in header) + " |"]
    lines += ["| " + " | ".join(r) + " |" for r in body]
    return "\n".join(lines)


def _cell(rows: pd.DataFrame, env, method, setting, n, metric) -> str:
    part = rows[(rows["env"] == env) & (rows["method"] == method) & (rows["setting"] == setting) & (rows["n"] == n)]
    v = part[metric].to_numpy()
    if v.size == 0:
        return "—"
    if method in PLANNERS:
        return f2(v.mean())
    return f"{f2(v.mean())}±{f2(ci(v))}"


def performance_table(d: Data, setting: str) -> str:
    metric = "performance" if setting == "nonrobust" else "robust_performance"
    cols = [(e, n) for e in d.plan.toy_envs for n in d.plan.table_sizes]
    header = ["method"] + [f"{_SHORT[e]} {n}" for e, n in cols]
    body = [[label(m)] + [_cell(d.toy, e, m, setting, n, metric) for e, n in cols] for m in SWEEP_METHODS]
    return _md(header, body)


_SHORT = {"frozen_lake": "FL", "cliff_walking": "CW", "taxi": "Taxi"}


def per_pair_table(d: Data) -> str:
    tv_total = mean_table(d.toy, "tv_error", "nonrobust")
    pp = mean_table(d.per_pair, "tv_error", "nonrobust")
    body = []
    for env in d.plan.per_pair_envs:
        for m in ("vanilla", "distance", "density_local", "density_global"):
            for scheme, t in (("in all", tv_total), ("per pair", pp)):
                if env not in t.index.get_level_values(0):
                    continue
                row = t.loc[env][m]
                body.append([f"{title(env)}, {label(m)}, n {scheme}"]
                            + [f3(row.get(n, math.nan)) if n in row.index else "—" for n in d.plan.per_pair_sizes])
    return _md(["estimator, sampling"] + [str(n) for n in d.plan.per_pair_sizes], body)


def iwfqi_markdown(d: Data) -> str:
    t = iwfqi_table(d)
    ks = d.plan.iwfqi_grid
    header = ["world", "n", *[f"weighted {k}/pair" for k in ks], *[f"select {k}/pair" for k in ks],
              "density-local", "vanilla"]
    body = [[title(env), str(n), *[f2(r[f"iwfqi {k}"]) for k in ks], *[f2(r[f"iwfqi_select {k}"]) for k in ks],
             f2(r["density_local"]), f2(r["vanilla"])] for (env, n), r in t.iterrows()]
    return _md(header, body)


def selection_facts(d: Data) -> str:
    """How many source transitions select keeps, per world (weights >= threshold), exact over the source kernel."""
    parts = []
    for env in d.plan.toy_envs:
        prob = envs.make(env)
        w = prob.target.P / prob.source.P
        kept = float((prob.source.P * (w >= baselines.SELECT_THRESHOLD)).sum() / (prob.n_states * prob.n_actions))
        parts.append(f"{title(env)} {100 * kept:.0f} %")
    return ", ".join(parts)


def fim_markdown(d: Data) -> str:
    rows = d.extra.setdefault("fim", fim_rows(priors=fim_second_priors()))
    by = rows.pivot(index="n", columns="prior", values="trace")
    names = [p for p, _ in fim_second_priors()]
    show = [n for n in by.index if n in (1, 10, 100, 1000)]
    body = [[str(n), *[f"{by.loc[n, p]:.1f}" for p in names]] for n in show]
    return _md(["n", *names], body)


def deviation_radii(d: Data) -> dict[str, tuple[float, float]]:
    """Smallest and largest over-conservative radius ``R + TV(Ps, Pt)`` per world."""
    radii = {}
    for env in (*d.plan.toy_envs, *d.plan.control_envs):
        p = envs.make(env)
        r = baselines.over_conservative_radius(p.source.P, p.target.P, d.plan.radius)
        radii[env] = (float(r.min()), float(r.max()))
    return radii


def _tier_tol() -> float:
    from ibe_core.envs import acrobot

    return acrobot.TIER_TOL


def acrobot_boundary_states() -> int:
    """Acrobot states whose height lies within ``acrobot.TIER_TOL`` of a reward-tier boundary."""
    from ibe_core.envs import acrobot, control

    c = control.bin_centres(acrobot.SPEC)
    c1, c2 = c[:, 0], c[:, 1]
    phi = -c1 - (c1 * c2 - np.sqrt(1 - c1 * c1) * np.sqrt(1 - c2 * c2))
    return int(sum((np.abs(phi - e) <= acrobot.TIER_TOL).sum() for e in (1.0, 0.5, 0.25, 0.0)))


def deviation_facts(d: Data) -> dict:
    """The numbers of the deviations section."""
    out = {}
    fl = envs.make("frozen_lake")
    out["fl_scale"] = fl.gamma * theory.reward_span(fl.R)
    out["radii"] = deviation_radii(d)
    x = theory.DEFAULT_SUPPORT
    out["uniform"] = (float(x.mean()), float((x**2).mean()))
    out["spans"] = {e: theory.reward_span(envs.make(e).R) for e in (*d.plan.toy_envs, *d.plan.control_envs)}
    toy = d.toy[(d.toy["env"] == "frozen_lake") & (d.toy["setting"] == "nonrobust")]
    n = max(d.plan.table_sizes)
    fqi = toy[(toy["method"] == "fqi") & (toy["n"] == n)].sort_values("run")["performance"].to_numpy()
    van = toy[(toy["method"] == "vanilla") & (toy["n"] == n)].sort_values("run")["performance"].to_numpy()
    out["fqi_n"] = n
    out["fqi_equal"] = int((np.abs(fqi - van) <= 1e-9 * (1 + np.abs(van))).sum())
    out["fqi_runs"] = len(fqi)
    out["fqi_mean"], out["vanilla_mean"] = float(fqi.mean()), float(van.mean())
    counts = [cell_counts("frozen_lake", n, r, d.plan.seed) for r in range(d.plan.runs)]
    out["fl_all_observed"] = sum(int((c.sum(axis=2) > 0).all()) for c in counts)
    return out


# --------------------------------------------------------------------------- the doc


def render(d: Data, claims: list[Claim], timing: str | None = None) -> str:
    """The markdown of the fidelity doc (``timing``: the sentence on the run's measured time, full run only)."""
    p = d.plan
    dev = deviation_facts(d)
    sizes = ", ".join(map(str, p.sizes))
    command = "python -m ibe_core fidelity" + (" --quick" if p.name == "quick" else "")
    lines = [
        "# Fidelity to the paper" + (" (quick run)" if p.name == "quick" else ""),
        "",
        "Each claim of the paper (Sec. 4–5, App. E: Theorems 1, 3, 4, 5, Figs 2–4 and 7–11), measured again, "
        "with a verdict and the root cause of every disagreement: **inherent** (the environment or the method "
        "really behaves so), **interpretation** (the paper leaves a choice open and the result depends on it), "
        "**tie order** (the result hinges on how a greedy policy breaks ties), **reward scale** or **typo**. "
        "This file is written by the generator; every number in it comes from the sweeps or from exact "
        "computations in `ibe_core/experiments/fidelity.py` (one function per claim).",
        "",
        "## How these numbers are made",
        "",
        "```bash",
        command + "            # add --jobs N for N worker processes; the rows do not change",
        "```",
        "",
        f"Toy text: sizes n = {sizes}, {p.runs} runs, both settings (robust: TV radius R = {p.radius}); classic "
        f"control: n = {', '.join(map(str, p.control_sizes))}, {p.control_runs} runs; seed {p.seed}; n target "
        "transitions in all with pairs uniform (Sec. 5), unless said otherwise; means over runs with 95 % "
        "t-intervals (±). A cell's randomness is a function of `(seed, environment, n, run)` only, so the rows "
        "are the same for any `--jobs`. Studies beyond the paper are in [beyond.md](beyond.md).",
    ]
    if p.name == "quick":
        lines += ["", "The quick run has small grids (few runs, three sizes): its numbers are checked by "
                  "`tests/test_fidelity.py` (`slow` tier) against this file, so a change that moves one fails "
                  "until the file is regenerated. The full run is [fidelity.md](fidelity.md)."]
    elif timing is not None:
        lines += ["", timing]
    lines += ["", "## The claims", "",
              _md(["#", "claim (paper)", "the paper says", "measured here", "verdict", "root cause"],
                  [[str(i + 1), c.key, c.paper, c.measured, c.verdict, c.cause] for i, c in enumerate(claims)])]
    lines += ["", "## Deviations from the paper, said once", ""]
    r_fl = dev["radii"].get("frozen_lake", (math.nan, math.nan))
    radii = "; ".join(f"{title(e)} {a:.3f}" + ("" if abs(b - a) < 5e-4 else f"–{b:.3f}")
                      for e, (a, b) in dev["radii"].items())
    lines += [
        "- **Fig. 4's model-free baselines are non-robust policies judged robustly.** Q-learning, FQI and IWFQI "
        "have no robust variant: they learn the same policy in both settings, and Fig. 4 (and Fig. 8) scores "
        "it by its robust value on the TV ball of radius R around the target.",
        f"- **FQI with one sample per leaf is value iteration on the empirical kernel** wherever pairs are "
        f"observed: a fully grown tree returns each training target at its own input, so every fitted backup "
        f"there is the empirical Bellman backup ({baselines.FQIConfig().iterations} backups). "
        f"On frozen lake at n = {dev['fqi_n']} every pair "
        f"is observed in {dev['fl_all_observed']} of {p.runs} runs, and FQI's target value equals vanilla's "
        f"in {dev['fqi_equal']} of {dev['fqi_runs']} runs (means {dev['fqi_mean']:.6f} and "
        f"{dev['vanilla_mean']:.6f}).",
        f"- **The bound drawn in Figs 9–10 is γ·span(R) times the paper's formula** ({dev['fl_scale']:g}× on "
        "frozen lake): `γ · max TV · span(R) / (1 − γ)²` for the training error, twice that for the evaluation "
        "error.",
        "- **The paper's bound carries no reward scale.** Theorems 4–5 and Corollary 7 print "
        "`max TV / (1 − γ)²` with no reward range anywhere in the paper; its proof (eq. 35–37) bounds "
        "`(p̂ − p)·V` by the TV distance, which needs `span(V) ≤ 1/(1 − γ)`. The step that holds is "
        "`|(p̂ − p)·V| ≤ TV · span(V)` with `span(V) ≤ span(R)/(1 − γ)`, so the printed form is guaranteed "
        "only when γ·span(R) ≤ 1, i.e. span(R) ≤ 1/γ; the paper's own worlds have spans of "
        f"{min(dev['spans'].values()):g} to {max(dev['spans'].values()):g}.",
        f"- **The over-conservative radii** `R + TV(Ps, Pt)` per pair: {radii}. On frozen lake every pair has "
        f"the same radius, {r_fl[0]:.3f}.",
        "- **The sample grid.** The paper's grid is written {1, 5, 10, 50, 100, 150, …, 10⁴}; the project runs "
        f"n = {', '.join(map(str, FULL.sizes))} (the paper's listed sizes and 500, 1000, 5000 between them, not "
        "every step of 50 the ellipsis may mean)" + (f"; this quick run uses n = {sizes} only." if p.name == "quick"
                                                   else f"; the classic-control worlds run n = "
                                                   f"{', '.join(map(str, p.control_sizes))} (a smaller grid "
                                                   "bounds the run's time: they are most of it)."),
        "- **IWFQI's source data.** The paper gives no source sample size and no selection rule; `iwfqi` weights "
        "every source transition by `Pt/Ps`, `iwfqi_select` keeps those with weight ≥ "
        f"{baselines.SELECT_THRESHOLD:g} (an interpretation: the next states the target favours over the "
        f"source) with weight 1. Select keeps this share of the source mass: {selection_facts(d)}.",
        f"- **Fig. 11's prior** is the project's choice (the paper gives none): {_support_text()}, "
        f"E[x] ≤ {FIM_MEAN_BOUND:g} and E[x²] ≤ {FIM_SECOND_MOMENT_BOUND:g} — bounds below the unconstrained "
        f"minimiser's (the uniform law on that support: {dev['uniform'][0]:.2f} and {dev['uniform'][1]:.2f}), "
        f"so both bind and the least information the data can carry rises. The second prior, "
        f"E[x] ≤ {FIM_LOOSE_MEAN:g} alone, shows how much the increase depends on that choice.",
    ]
    lines += ["", "## Figures 3 and 4", "", "Target performance, non-robust setting (Fig. 3), first ties:", "",
              performance_table(d, "nonrobust"), "", "Robust target performance (R = 0.1, Fig. 4):", "",
              performance_table(d, "robust")]
    lines += ["", "## Over-conservative DRO, corrected", "",
              "Its per-pair balls are so large that every move's worst-case continuation is nearly the same, so "
              "its plan is greedy on reward and the tie rule picks the action. Robust target value under first "
              f"ties and over {p.streams} random tie streams (mean ± sd), against the source policy:", ""]
    body = []
    for env in (*p.toy_envs, *p.control_envs):
        rows = d.toy if env in p.toy_envs else d.control
        part = rows[(rows["env"] == env) & (rows["setting"] == "robust")]
        first = part[part["method"] == "dro_conservative"]["robust_performance"].iloc[0]
        src = part[part["method"] == "source_optimal"]["robust_performance"].iloc[0]
        mean, sd = _stream_stats(d, env, "robust")
        nmean, nsd = _stream_stats(d, env, "nonrobust")
        body.append([title(env), f2(first), f"{f2(mean)} ± {f2(sd)}", f"{f2(nmean)} ± {f2(nsd)}", f2(src)])
    lines += [_md(["world", "first ties", "random ties", "random ties, non-robust value", "source policy"], body)]
    lines += ["", "## IWFQI: weighted and select at matched source sizes", "",
              "Non-robust target value; both variants draw the same number of source transitions per pair "
              "(pairs uniform), each from its own stream:", "", iwfqi_markdown(d)]
    lines += ["", "## Convergence: n in all against n per pair", "",
              "Mean TV(P̂, Pt) over pairs. With n in all, most pairs of the larger worlds have no sample at small "
              "n and keep their prior (uniform for vanilla, the source for IBE); with n for every pair (Thm 1's "
              "setting) every estimator falls:", "", per_pair_table(d)]
    lines += ["", "## Fig. 11: the information a moment prior adds", "",
              f"Minimum of trace J(p) = n Σ 1/p_j over the simplex on {_support_text()} (App. E.3):", "",
              fim_markdown(d)]
    lines += ["", "## Studies beyond the paper", "",
              "The sensitivity studies the paper does not run (mis-specified side information, other uncertainty "
              "sets, both tie rules, IWFQI's source size, choosing the side information from the data) are "
              "described in [beyond.md](beyond.md); each writes its rows and summary with "
              "`python -m ibe_core reproduce --figure STUDY` (`misspec`, `uncertainty`, `ties`, `iwfqi-source`, "
              "`selection`). This file holds the claims of the paper itself."]
    lines += ["", "## The same rows on every machine", "",
              "Acrobot's reward tiers compare the height φ = −cos θ₁ − cos(θ₁ + θ₂) at the bin centres with 1, "
              f"0.5, 0.25 and 0. {acrobot_boundary_states()} states lie exactly on a boundary, where "
              "`cos(arccos(x))` decided the tier by its last digit, and numpy's trigonometric kernels round "
              "differently on different CPUs (its AVX-512 kernels and its generic ones give different last "
              "digits there), so those states' rewards, and with them every Acrobot row, depended on the "
              "machine. The reward uses only correctly rounded operations (the sines are square roots) and "
              f"compares within {_tier_tol():g}, so the higher tier wins on a boundary on every machine "
              "(`tests/test_fidelity_machine.py` builds the problem with numpy's SIMD kernels switched off and "
              "compares). No other world evaluates a transcendental function near a threshold: their kernels "
              "and rewards are sums and ratios of the shift parameters.",
              "",
              "What remains machine-dependent is below the doc's rounding: BLAS kernels and the compiled "
              "(numba) paths may differ in the last digits of values, far below the solvers' certified "
              "tolerances and the two decimals written here, and greedy ties are decided within a "
              "tolerance (`ibe_core/_ties.py`), not by last digits. The quick table is checked to be identical "
              "with 1 and 2 BLAS threads, with and without the compiled kernels, and under `--jobs 1` and "
              "`--jobs 2` (`tests/test_fidelity.py`)."]
    return "\n".join(lines) + "\n"


def generate(quick: bool = False, out_dir="docs", n_jobs: int = 1, cache_dir=None,
             progress: Callable[[str], object] | None = None) -> Path:
    """Run the plan (:data:`QUICK` or :data:`FULL`), evaluate the claims and write the doc; returns its path."""
    plan = QUICK if quick else FULL
    cached = _cells_in(cache_dir)
    t0, c0 = time.perf_counter(), time.process_time()
    data = gather(plan, cache_dir=cache_dir, n_jobs=n_jobs, progress=progress)
    claims = evaluate_claims(data)
    timing = None if quick else timing_sentence(time.perf_counter() - t0, time.process_time() - c0, n_jobs, cached)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    path = out / plan.doc_name
    path.write_text(render(data, claims, timing), encoding="utf-8")
    return path


def _cells_in(cache_dir) -> int | None:
    """Cell files in the sweep cache before a run (``None``: no cache)."""
    if cache_dir is None:
        return None
    folder = Path(cache_dir)
    return sum(1 for _ in folder.rglob("*.json")) if folder.is_dir() else 0


def timing_sentence(wall: float, cpu: float, n_jobs: int, cached: int | None) -> str:
    """What the doc says about the run's time: wall time; CPU time where it was all in this process.

    With worker processes (``n_jobs != 1``) the CPU spent in them is not this
    process's, so only the wall time is stated.
    """
    cache = ("no cache" if cached is None else "an empty cache" if cached == 0
             else f"a cache already holding {cached:,} cells")
    cpu_part = f" and {cpu / 60:.1f} minutes of CPU" if n_jobs == 1 else ""
    return (f"The full run took {wall / 60:.1f} minutes of wall time{cpu_part} (`--jobs {n_jobs}`, {cache}, "
            f"on a {os.cpu_count()}-core machine).")


__all__ = ["CLAIMS", "FULL", "QUICK", "Claim", "Data", "Plan", "evaluate_claims", "gather", "generate", "render",
           "training_errors"]
