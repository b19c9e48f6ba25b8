"""What one sweep cell computes: a policy per method, judged on the true target.

A *cell* is ``(env, method, setting, n, run)``; its row holds

``tv_error``
    ``(1 / SA) sum_{s,a} TV(P_hat[s, a], Pt[s, a])`` for the kernel the method
    plans on (paper, Fig. 2): the estimate for an estimator, the source kernel
    (the centre of the ball) for DRO, over-conservative DRO and the source
    policy, the target for the target policy.  NaN for the model-free
    learners (Q-learning, FQI, IWFQI): they have no kernel ("not applicable").
``max_tv``
    ``max_{s,a} TV(P_hat[s, a], Pt[s, a])`` (the quantity in the bounds); NaN
    as above.
``performance``
    ``(1/S) sum_s V^pi_{Pt}(s)``: exact value of the policy on the target.
``robust_performance``
    ``(1/S) sum_s`` of its robust value over the TV ball of radius ``R``
    around ``Pt`` (Algorithm 2).
``eval_error``
    ``||V^pi - V^*||_inf`` on the target, non-robust values in the
    ``"nonrobust"`` setting and robust values (radius ``R``) in the
    ``"robust"`` one (paper, Thm 5 / Cor. 7b, Fig. 9/10).  ``V^*`` is the value
    of the target's optimal policy evaluated the same way, so the target
    policy's error is exactly 0.
``eval_bound``
    ``theory.evaluation_bound(P_hat, Pt, gamma, R)``.  It holds for a policy
    that is optimal (robustly at the setting's radius) for ``P_hat``: the
    estimators, the source and target policies, and DRO in the robust
    setting.  NaN where it does not apply (model-free learners,
    over-conservative DRO, DRO in the non-robust setting).
``seconds``
    Wall time of the cell as if computed alone: fitting (estimation or
    learning), planning and the two evaluations.  Work shared by the two
    settings of one method (the estimate, a model-free policy) counts in
    both rows.  Planner rows do not depend on ``n`` or the run; they are
    computed once per sweep and their one-off time is repeated.

Settings.  ``"nonrobust"`` plans with radius 0, ``"robust"`` with the sweep's
radius ``R`` (paper: ``R = 0.1``, Algorithm 1).  The model-free learners have
no robust variant; they learn the same policy in both settings.  In the
robust setting DRO and the source policy coincide (both plan robustly on the
source kernel with radius ``R``).

Metric sets.  A sweep may ask for a subset of :data:`METRICS`; the others are
NaN.  Without ``performance``, ``robust_performance`` and ``eval_error`` no
policy is needed, so nothing is planned or learned (:data:`KERNEL_METRICS`
alone cost one estimate per cell: the TV-error curves of Fig. 2).  The
metrics computed are the same numbers as in a full sweep.

Randomness.  Every cell of ``(env, n, run)`` draws from generators built
from ``SeedSequence(seed, spawn_key=(env_id, n, run, ...))``: one stream
samples the target transitions (shared by every method of that ``(n, run)``,
common random numbers), one stream per method (keyed by a CRC of its name)
drives the learner, and with ``SweepConfig.ties == "random"`` one stream
per (method, setting) breaks the ties of its greedy policy (planner rows:
``n = run = 0``).  Nothing depends on the worker that runs the cell.

IWFQI and IWFQI-select get ``iwfqi_source_per_pair * S * A`` source
transitions per cell (10 per pair by default), drawn from ``Ps`` with pairs
uniform like the target sample, each from its own method stream.  IWFQI
weights every source transition by ``Pt / Ps``; IWFQI-select keeps those
whose weight is at least ``iwfqi_select_threshold`` (default 1) with
weight 1 (``baselines.select_source``).
"""
from __future__ import annotations

import functools
import hashlib
import json
import math
import time
import zlib
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType

import numpy as np

from ibe_core import baselines, checks, envs, estimation, planning, sampling, theory
from ibe_core._ties import TIES
from ibe_core.baselines import FQIConfig, QLearningConfig
from ibe_core.checks import check_choice, check_int
from ibe_core.experiments import shared
from ibe_core.limits import MAX_SAMPLES
from ibe_core.mdp import ShiftProblem

SETTINGS = ("nonrobust", "robust")
SAMPLING = ("total", "per-pair")

ROW_COLUMNS = (
    "env", "method", "setting", "radius", "n", "run", "seed",
    "tv_error", "max_tv", "performance", "robust_performance",
    "eval_error", "eval_bound", "seconds",
)
METRICS = ("tv_error", "max_tv", "performance", "robust_performance", "eval_error", "eval_bound")
#: The metrics of a kernel alone: a sweep asking only for these plans nothing.
KERNEL_METRICS = ("tv_error", "max_tv", "eval_bound")

_MODEL_FREE = ("q_learning", "fqi", "iwfqi", "iwfqi_select")
_PLANNERS = ("dro", "dro_conservative", "source_optimal", "target_optimal")


@dataclass(frozen=True)
class SweepConfig:
    """Hyper-parameters that determine cells beyond the grid.

    Parameters
    ----------
    q_learning : baselines.QLearningConfig
    fqi : baselines.FQIConfig
        Used by FQI and IWFQI.
    iwfqi_source_per_pair : int
        IWFQI's (and IWFQI-select's) source sample size per state-action pair.
    iwfqi_select_threshold : float
        IWFQI-select keeps the source transitions with importance weight at
        least this (``baselines.select_source``).
    estimation_backend : str
        Passed to ``estimation.estimate_method``.
    ties : {"first", "random"}
        How greedy policies break ties (``ibe_core._ties``); default
        ``"first"``, the rule of every earlier result.  ``"random"`` draws
        each cell's ties from its own stream (see Randomness), so rows do
        not depend on the number of workers.
    sampling : {"total", "per-pair"}
        ``n`` transitions in all, pairs uniform (the paper's Sec. 5;
        default), or ``n`` next states for every pair (its Sec. 4.3).
    """

    q_learning: QLearningConfig = field(default_factory=QLearningConfig)
    fqi: FQIConfig = field(default_factory=FQIConfig)
    iwfqi_source_per_pair: int = 10
    iwfqi_select_threshold: float = baselines.SELECT_THRESHOLD
    estimation_backend: str = "fast"
    ties: str = "first"
    sampling: str = "total"

    def __post_init__(self) -> None:
        if not isinstance(self.q_learning, QLearningConfig):
            raise ValueError("q_learning must be a baselines.QLearningConfig")
        if not isinstance(self.fqi, FQIConfig):
            raise ValueError("fqi must be a baselines.FQIConfig")
        check_int(self.iwfqi_source_per_pair, "iwfqi_source_per_pair", 0, MAX_SAMPLES)
        checks.check_real(self.iwfqi_select_threshold, "iwfqi_select_threshold", 0.0, 1e12)
        check_choice(self.estimation_backend, estimation.BACKENDS, "estimation backend")
        check_choice(self.ties, TIES, "ties")
        check_choice(self.sampling, SAMPLING, "sampling")

    def method_params(self, method: str) -> dict:
        """The hyper-parameters of ``method`` (part of its cache key); non-default ties and sampling join them."""
        shared = {k: getattr(self, k) for k, default in (("ties", "first"), ("sampling", "total"))
                  if getattr(self, k) != default}
        return {**self._own_params(method), **shared}

    def _own_params(self, method: str) -> dict:
        if method == "q_learning":
            return {"passes": self.q_learning.passes, "step_size": "(H+1)/(H+k)"}
        if method in ("fqi", "iwfqi", "iwfqi_select"):
            f = self.fqi
            out = {"n_estimators": f.n_estimators, "iterations": f.iterations,
                   "min_samples_leaf": f.min_samples_leaf, "backend": f.backend}
            if method != "fqi":
                out["source_per_pair"] = self.iwfqi_source_per_pair
            if method == "iwfqi_select":
                out["threshold"] = float(self.iwfqi_select_threshold)
            return out
        if method in estimation.METHODS:
            return {"backend": self.estimation_backend}
        return {}


def check_metrics(metrics) -> tuple[str, ...]:
    """A non-empty subset of :data:`METRICS` (a name or a list), in :data:`METRICS` order."""
    chosen = checks.check_choices(metrics, METRICS, "metrics", "metric")
    return tuple(m for m in METRICS if m in chosen)


def needs_policy(metrics) -> bool:
    """Whether any of ``metrics`` judges a policy (so cells must plan or learn)."""
    return any(m not in KERNEL_METRICS for m in metrics)


def setting_radius(setting: str, radius: float) -> float:
    """Planning radius of a setting: 0 (non-robust) or ``radius`` (robust)."""
    return 0.0 if check_choice(setting, SETTINGS, "setting") == "nonrobust" else float(radius)


def stable_id(text: str) -> int:
    """A 32-bit id of ``text`` that is the same in every process (CRC-32)."""
    return zlib.crc32(text.encode("utf-8"))


def cell_generator(seed: int, env_id: int, n: int, run: int, *stream: int) -> np.random.Generator:
    """Generator of one stream of cell ``(env, n, run)``, independent of worker order."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(env_id, n, run, *stream)))


def mean_tv(P, Q) -> float:
    """``(1 / SA) sum_{s,a} TV(P[s, a], Q[s, a])``."""
    return float(theory.tv_per_pair(P, Q).mean())


def tv_errors(P, Q) -> tuple[float, float]:
    """The mean and the largest ``TV(P[s, a], Q[s, a])`` over the pairs, from one validated pass."""
    tv = theory.tv_per_pair(P, Q)
    return float(tv.mean()), float(tv.max())


#: Problems a process keeps built (one per environment and parameters), so a worker builds each once and
#: the dashboard keeps every built-in world at its defaults (a physics world takes up to a second to simulate).
BUILT_PROBLEMS = 10


@functools.lru_cache(maxsize=BUILT_PROBLEMS)
def _built(env: str, params_json: str) -> ShiftProblem:
    return envs.make(env, **json.loads(params_json))


def built_problem(env: str, env_params: Mapping) -> ShiftProblem:
    """``envs.make(env, **env_params)``, built once per process (problems are read-only).

    Keywords that are not JSON have no cache key: :func:`envs.make` is then
    called directly (and says what is wrong with them).
    """
    try:
        key = _params_key(env_params)
    except TypeError:
        return envs.make(env, **env_params)
    return _built(env, key)


def _params_key(env_params: Mapping) -> str:
    return json.dumps(dict(env_params), sort_keys=True)


@functools.lru_cache(maxsize=BUILT_PROBLEMS)
def _built_digest(env: str, params_json: str) -> str:
    """:func:`problem_digest` of :func:`_built`, hashed once per process."""
    return problem_digest(_built(env, params_json))


def problem_digest(prob: ShiftProblem) -> str:
    """SHA-256 of the arrays that determine a problem's cells (kernels, rewards, discount, features)."""
    digest = hashlib.sha256()
    for arr in (prob.source.P, prob.target.P, prob.R, prob.features):
        digest.update(np.ascontiguousarray(arr).tobytes())
    digest.update(repr(float(prob.gamma)).encode())
    return digest.hexdigest()


def _shipped_context(fields: dict) -> EnvContext:
    """An :class:`EnvContext` unpickled in a worker: the problem rebuilt there once, and checked."""
    key = _params_key(fields["env_params"])
    prob = _built(fields["env"], key)
    if _built_digest(fields["env"], key) != fields["digest"]:
        raise RuntimeError(f"environment {fields['env']!r} built in a worker differs from the sweep's; "
                           "its construction must be deterministic")
    return EnvContext(problem=prob, v_star=MappingProxyType(fields.pop("v_star")),
                      planned=MappingProxyType(fields.pop("planned")), **fields)


@dataclass(frozen=True, eq=False)
class EnvContext:
    """Everything a worker needs for the cells of one environment (picklable).

    With ``env_params`` set, pickling leaves the problem's arrays out: the
    receiving process builds the problem from ``(env, env_params)`` once (and
    keeps it for later tasks and sweeps), then checks it against ``digest``.

    Attributes
    ----------
    env : str
    env_id : int
        Stable id of the environment and its parameters (seeds the cells).
    problem : ShiftProblem
    radius : float
    seed : int
    config : SweepConfig
    v_star : mapping setting -> ndarray (S,)
        Value of the target-optimal policy, evaluated as in that setting.
    planned : mapping (method, setting) -> dict
        Finished metrics of the planner methods (independent of ``n``, run).
    metrics : tuple of str
        The metrics the rows report (the others are NaN).
    env_params : mapping or None
        The resolved ``envs.make`` keywords that built ``problem`` (``None``:
        the problem travels with the context).
    digest : str
        :func:`problem_digest` of ``problem`` (with ``env_params``).
    """

    env: str
    env_id: int
    problem: ShiftProblem
    radius: float
    seed: int
    config: SweepConfig
    v_star: Mapping[str, np.ndarray] = field(default_factory=dict)
    planned: Mapping[tuple, dict] = field(default_factory=dict)
    metrics: tuple[str, ...] = METRICS
    env_params: Mapping | None = None
    digest: str = ""

    def shared(self) -> shared.SharedWork:
        """The work every cell of this problem shares (:mod:`.shared`), keyed by :attr:`digest`."""
        return shared.shared_work(self.digest or problem_digest(self.problem), self.problem)

    def __reduce__(self):
        fields = {"env": self.env, "env_id": self.env_id, "radius": self.radius, "seed": self.seed,
                  "config": self.config, "v_star": dict(self.v_star), "planned": dict(self.planned),
                  "metrics": self.metrics, "env_params": self.env_params, "digest": self.digest}
        if self.env_params is None:
            return _travelling_context, (self.problem, fields)
        return _shipped_context, (fields,)


def _travelling_context(problem: ShiftProblem, fields: dict) -> EnvContext:
    return EnvContext(problem=problem, v_star=MappingProxyType(fields.pop("v_star")),
                      planned=MappingProxyType(fields.pop("planned")), **fields)


class _Evaluator:
    """Evaluations of policies on the true target, memoised within one task."""

    def __init__(self, ctx: EnvContext) -> None:
        self.ctx = ctx
        self._memo: dict = {}

    def value(self, pi: np.ndarray, robust: bool) -> tuple[np.ndarray, float]:
        """``(V, seconds)``: target value of ``pi`` (robust over radius ``R`` if asked)."""
        key = (np.asarray(pi, dtype=np.int64).tobytes(), robust)
        if key not in self._memo:
            t0 = time.perf_counter()
            V = target_value(self.ctx, pi, robust, start=self.value(pi, False)[0] if robust else None)
            self._memo[key] = (V, time.perf_counter() - t0)
        return self._memo[key]

    def metrics(self, setting: str, pi, P_hat, plug_in: bool) -> tuple[dict, float]:
        """Metrics of one row (see the module docstring) and the evaluation time."""
        V_nom, t_nom = self.value(pi, robust=False)
        V_rob, t_rob = self.value(pi, robust=True)
        V_set = V_rob if setting == "robust" else V_nom
        out = {
            "performance": planning.performance(V_nom),
            "robust_performance": planning.performance(V_rob),
            "eval_error": float(np.abs(V_set - self.ctx.v_star[setting]).max()),
            **self.kernel_metrics(P_hat, plug_in),
        }
        return out, t_nom + t_rob

    def kernel_metrics(self, P_hat, plug_in: bool) -> dict:
        """The :data:`KERNEL_METRICS` of the kernel a method plans on (NaN without one, or not reported).

        One TV pass gives all three, on kernels the sweep trusts (the
        problem's, or an estimate of it): the numbers of :func:`tv_errors`
        and ``theory.evaluation_bound`` (``tests/test_experiments_shared.py``
        compares them).
        """
        prob = self.ctx.problem
        out = dict.fromkeys(KERNEL_METRICS, math.nan)
        if P_hat is None or not any(m in self.ctx.metrics for m in KERNEL_METRICS):
            return out
        if P_hat is prob.source.P:
            tv = self.ctx.shared().source_tv()
        else:
            tv = theory.tv_per_pair_trusted(P_hat, prob.target.P)
        out["tv_error"], out["max_tv"] = float(tv.mean()), float(tv.max())
        if plug_in:
            bound = theory.training_bound_of(out["max_tv"], checks.check_gamma(prob.gamma), theory.reward_span(prob.R))
            out["eval_bound"] = float(2.0 * bound)
        return out

    def without_policy(self, P_hat, plug_in: bool) -> dict:
        """The metrics of a row when no policy is judged: the kernel's, the rest NaN."""
        return {**dict.fromkeys(METRICS, math.nan), **self.kernel_metrics(P_hat, plug_in)}


def target_value(ctx: EnvContext, pi, robust: bool, start=None) -> np.ndarray:
    """``planning.evaluate(pi, Pt, R, gamma, radius)`` with ``radius = R`` if ``robust`` else 0, shape (S,).

    Through the problem's shared evaluator (validated once); a robust
    evaluation may ``start`` from the non-robust values of ``pi``, which
    saves adversary steps and ends at the same values
    (``planning.PolicyEvaluator``).
    """
    return ctx.shared().evaluator(ctx.radius if robust else 0.0)(pi, start=start)


def _plan(P, prob, radius, ties: str = "first", rng=None) -> tuple[np.ndarray, float]:
    t0 = time.perf_counter()
    pi = np.asarray(planning.solve(P, prob.R, prob.gamma, radius=radius, ties=ties, rng=rng).policy, dtype=np.int64)
    return pi, time.perf_counter() - t0


def _tie_rng(ctx, method: str, setting: str, n: int = 0, run: int = 0):
    """The tie stream of one cell (None for ``ties="first"``): its own seed, whatever the worker."""
    if ctx.config.ties == "first":
        return None
    return cell_generator(ctx.seed, ctx.env_id, n, run, 2, stable_id(method), SETTINGS.index(setting))


def build_context(env: str, env_params: Mapping, radius: float, seed: int, config: SweepConfig,
                  env_id: int, needed: set, metrics: tuple[str, ...] = METRICS,
                  problem: ShiftProblem | None = None) -> EnvContext:
    """Build the problem, the target optima and the planner rows a set of cells needs.

    Parameters
    ----------
    needed : set of (method, setting)
        The missing cells' methods and settings (planner rows are computed
        only for these).
    metrics : tuple of str
        What the rows report (:func:`check_metrics`); without a policy metric
        nothing is planned.
    problem : ShiftProblem, optional
        A problem no name rebuilds (``env`` is then only its label): the
        context travels to workers with its arrays instead of its keywords
        (``ibe_core.experiments.worlds`` says why).
    """
    prob = built_problem(env, env_params) if problem is None else problem
    reported = tuple(metrics)
    plans = needs_policy(reported)
    settings = sorted({s for _, s in needed}, key=SETTINGS.index) if plans else []
    v_star, target_pi = {}, {}
    for setting in settings:
        target_pi[setting] = _plan(prob.target.P, prob, setting_radius(setting, radius))
    digest = problem_digest(prob) if problem is not None else _built_digest(env, _params_key(env_params))
    ctx = EnvContext(env, env_id, prob, float(radius), int(seed), config, MappingProxyType(v_star),
                     metrics=reported, digest=digest)
    for setting in settings:
        v_star[setting] = target_value(ctx, target_pi[setting][0], setting == "robust")
    evaluator = _Evaluator(ctx)
    planned = {}
    Ps, Pt = prob.source.P, prob.target.P
    for method, setting in sorted(needed):
        if method not in _PLANNERS:
            continue
        # The kernel each planner plans on, and whether its policy is that kernel's (robust) optimum.
        kernel = Pt if method == "target_optimal" else Ps
        plug_in = method in ("target_optimal", "source_optimal") or (method == "dro" and setting == "robust")
        if not plans:
            planned[(method, setting)] = {**evaluator.without_policy(kernel, plug_in), "seconds": 0.0}
            continue
        if method == "target_optimal":
            pi, t_plan = target_pi[setting]  # the very policy behind v_star: error exactly 0
        elif method == "source_optimal":
            pi, t_plan = _plan(Ps, prob, setting_radius(setting, radius), config.ties, _tie_rng(ctx, method, setting))
        elif method == "dro":
            pi, t_plan = _plan(Ps, prob, radius, config.ties, _tie_rng(ctx, method, setting))
        else:  # dro_conservative
            pi, t_plan = _plan(Ps, prob, baselines.over_conservative_radius(Ps, Pt, radius), config.ties,
                               _tie_rng(ctx, method, setting))
        row, t_eval = evaluator.metrics(setting, pi, kernel, plug_in)
        planned[(method, setting)] = {**row, "seconds": t_plan + t_eval}
    return EnvContext(env, env_id, prob, float(radius), int(seed), config,
                      MappingProxyType(v_star), MappingProxyType(planned), reported,
                      None if problem is not None else dict(env_params), digest)


def target_sample(ctx: EnvContext, n: int, run: int) -> sampling.Transitions:
    """The ``n`` target transitions of cell ``(env, n, run)``, shared by every method."""
    rng = cell_generator(ctx.seed, ctx.env_id, n, run, 0)
    return sampling.sample_transitions(ctx.problem.target.P, n, rng, per_pair=ctx.config.sampling == "per-pair")


def shared_target_sample(ctx: EnvContext, n: int, run: int) -> sampling.Transitions:
    """:func:`target_sample`, drawn once per process for every sweep of the problem (read-only arrays).

    The key is everything the draw depends on: the problem (its digest),
    the seed, the stream ``(env_id, n, run)`` and the sampling scheme.
    """
    key = (ctx.digest or problem_digest(ctx.problem), ctx.seed, ctx.env_id, int(n), int(run), ctx.config.sampling)
    return shared.sample(key, lambda: target_sample(ctx, n, run))


def _learn_model_free(ctx: EnvContext, method: str, tr, rng, tie_rng=None) -> np.ndarray:
    prob, cfg = ctx.problem, ctx.config
    ties = {"ties": cfg.ties, "tie_rng": tie_rng}
    if method == "q_learning":
        return baselines.q_learning(tr, prob.R, prob.gamma, rng, cfg.q_learning, **ties)
    if method == "fqi":
        return baselines.fqi(tr, prob.R, prob.gamma, prob.features, rng, cfg.fqi, **ties)
    n_source = cfg.iwfqi_source_per_pair * prob.n_states * prob.n_actions
    source_tr = sampling.sample_transitions(prob.source.P, n_source, rng)
    if method == "iwfqi_select":
        return baselines.iwfqi_select(tr, source_tr, prob.source.P, prob.target.P, prob.R, prob.gamma,
                                      prob.features, rng, cfg.fqi, cfg.iwfqi_select_threshold, **ties)
    return baselines.iwfqi(tr, source_tr, prob.source.P, prob.target.P, prob.R, prob.gamma,
                           prob.features, rng, cfg.fqi, **ties)


def task_rows(ctx: EnvContext, n: int, run: int, wanted: tuple) -> Iterator[dict]:
    """Compute the cells ``(method, setting) in wanted`` for one ``(n, run)``, yielding each row when done.

    The sample is drawn once; a method's fit (estimate or learned policy)
    serves both its settings.  Callers run it on one BLAS thread
    (``ibe_core._planning.blas``): the linear algebra is small, and threaded
    BLAS in several workers at once oversubscribes the cores (the
    measurement is in docs/speed.md).

    Parameters
    ----------
    ctx : EnvContext
    n : int
        Number of target transitions.
    run : int
    wanted : tuple of (method, setting)

    Yields
    ------
    dict
        One row per wanted cell, with the columns :data:`ROW_COLUMNS`.
    """
    prob = ctx.problem
    S, A = prob.n_states, prob.n_actions
    evaluator = _Evaluator(ctx)
    methods = list(dict.fromkeys(m for m, _ in wanted))
    need_sample = any(m not in _PLANNERS for m in methods)
    if need_sample:
        tr = shared_target_sample(ctx, n, run)
        counts = sampling.counts_from_transitions(tr, S, A)
    plans = needs_policy(ctx.metrics)
    for method in methods:
        settings = [s for m, s in wanted if m == method]
        fitted = None  # (kernel or None, policy or None, seconds)
        if method in _MODEL_FREE and not plans:
            fitted = (None, None, 0.0)  # nothing to report: a learner has no kernel
        elif method in estimation.METHODS:
            t0 = time.perf_counter()
            info = None if method in estimation.VANILLA else ctx.shared().oracle(method)
            # the sweep's own counts, the problem's kernel, its oracle information: nothing to validate again
            P_hat = estimation.estimate_trusted(counts, prob.source.P, info, estimation.method_prior(method),
                                                backend=ctx.config.estimation_backend)
            fitted = (P_hat, None, time.perf_counter() - t0)
        elif method in _MODEL_FREE:
            rng = cell_generator(ctx.seed, ctx.env_id, n, run, 1, stable_id(method))
            t0 = time.perf_counter()
            pi = _learn_model_free(ctx, method, tr, rng, _tie_rng(ctx, method, SETTINGS[0], n, run))
            fitted = (None, pi, time.perf_counter() - t0)
        for setting in settings:
            if method in _PLANNERS:
                metrics = dict(ctx.planned[(method, setting)])
            elif not plans:
                P_hat, _, seconds = fitted
                metrics = {**evaluator.without_policy(P_hat, plug_in=P_hat is not None), "seconds": seconds}
            else:
                P_hat, pi, seconds = fitted
                if P_hat is not None:
                    pi, t_plan = _plan(P_hat, prob, setting_radius(setting, ctx.radius), ctx.config.ties,
                                       _tie_rng(ctx, method, setting, n, run))
                    seconds += t_plan
                metrics, t_eval = evaluator.metrics(setting, pi, P_hat, plug_in=P_hat is not None)
                metrics["seconds"] = seconds + t_eval
            for m in METRICS:  # a metric not asked for is not reported
                if m not in ctx.metrics:
                    metrics[m] = math.nan
            yield {"env": ctx.env, "method": method, "setting": setting, "radius": ctx.radius,
                   "n": int(n), "run": int(run), "seed": ctx.seed, **metrics}
