"""Sensitivity studies the paper does not run: tidy rows, through the sweep engine where it fits.

Each study of :data:`ibe_core.experiments.figures.STUDIES` is run by
:func:`study_rows`; every finished cell goes to the same per-cell cache as a
sweep's (``cache_dir``), ``progress(done, total)`` is called as cells finish
(the cached ones count at once), and ``only_cached=True`` returns what a
stopped run finished.

``"ties"``
    The sweep behind Fig. 3 and 4 (both settings) once with
    ``SweepConfig(ties="first")`` and once with ``ties="random"``; column
    ``ties``.  Sweep cells, so a first-ties cell is the very cell of Fig. 3/4.
``"iwfqi-source"``
    IWFQI and IWFQI-select (the methods that take source data,
    :data:`SOURCE_METHODS`) swept with ``SweepConfig(iwfqi_source_per_pair=k)``
    for every ``k`` of the grid (default 1, 3, 10): the two variants at
    matched source sample sizes; the IBE methods once; column
    ``source_per_pair`` (NaN for the methods that take no source data).
``"misspec"``
    For every IBE method and side-information factor ``f`` of the grid: the
    oracle side information scaled by ``f`` (``side_info.perturb``;
    ``f = 1 + slack`` loosens, ``f < 1`` mis-specifies), the estimate from the
    sweep cell's own target sample (``experiments.cell_counts``), its
    non-robust plan, judged on the true target.  Columns ``factor``,
    ``contains_target`` (the target satisfies the scaled side information on
    every pair) and ``feasible`` (a density set scaled below its capacity is
    empty: no estimate, metrics NaN).  Vanilla and the source and target
    policies come from the sweep engine as reference lines.
``"uncertainty"``
    For every method, uncertainty set (TV, KL, χ²) and radius of the grid: the
    robust plan on the method's kernel (``planning.solve(...,
    uncertainty=...)``), its target value and its robust target value over the
    same ball around the true target.  ``target_optimal`` plans on the true
    target (the best robust value there is; it has no sample, so its rows sit
    at run 0).  Column ``tv_radius``: the TV radius of a ball containing the
    set (``theory.tv_radius``), where the TV bounds apply; ``solved`` is 0
    where the robust solve raised ``RuntimeError`` (a KL worst case that did
    not converge; the cell's values are then NaN).

The studies' own cells (misspec, uncertainty) are seeded like sweep cells and
grouped by ``(n, run)``, one sample per group; they are computed in this
process (``n_jobs`` applies to the sweep parts) and take no claims: two runs
sharing a cache may both compute a missing cell (their rows are the same).
"""
from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import replace

import numpy as np
import pandas as pd

from ibe_core import checks, estimation, planning, side_info, theory
from ibe_core.checks import check_choice, show
from ibe_core.experiments.cache import CellCache, cell_key, source_fingerprint
from ibe_core.experiments.cells import METRICS, SweepConfig, mean_tv, tv_errors
from ibe_core.experiments.engine import (
    DEFAULT_RADIUS,
    check_sizes,
    check_sweep_radius,
    sweep,
    world_counts,
)
from ibe_core.experiments.figures import STUDIES
from ibe_core.experiments.registry import ESTIMATOR_METHODS, REFERENCE_METHODS, check_methods
from ibe_core.experiments.summary import SUMMARY_COLUMNS, summarize
from ibe_core.experiments.worlds import resolve_world
from ibe_core.limits import MAX_SWEEP_CELLS

#: The small default grid of every study: sizes and runs the dashboard can answer quickly.
DEFAULT_SIZES = (10, 100, 1000)
DEFAULT_RUNS = 3
#: Each study's own axis.
GRIDS = {
    "misspec": (0.25, 0.5, 0.75, 0.9, 1.0, 1.5, 2.0, 4.0),
    "iwfqi-source": (1, 3, 10),
    "ties": ("first", "random"),
    "uncertainty": (0.0, 0.02, 0.05, 0.1, 0.2, 0.4),
}
UNCERTAINTY_SETS = ("tv", "kl", "chi2")
#: The study rows' extra columns, after the sweep's.
STUDY_COLUMNS = {
    "misspec": ("factor", "contains_target", "feasible"),
    "iwfqi-source": ("source_per_pair",),
    "ties": ("ties",),
    "uncertainty": ("uncertainty", "tv_radius", "solved"),
}
#: The columns that tell a study's curves apart, besides the sweep's (env, method, setting, n).
#: The methods that take source transitions (swept once per ``source_per_pair`` in ``iwfqi-source``).
SOURCE_METHODS = ("iwfqi", "iwfqi_select")
STUDY_KEYS = {"misspec": ("factor",), "iwfqi-source": ("source_per_pair",), "ties": ("ties",),
              "uncertainty": ("uncertainty", "radius")}
Progress = Callable[[int, int], object]


def check_study(study) -> str:
    """One of the study names of :data:`~ibe_core.experiments.figures.STUDIES`."""
    return check_choice(study, list(STUDIES), "study")


def check_grid(study: str, grid) -> tuple:
    """A study's own axis: ``None`` (its default :data:`GRIDS`), or values it accepts, in order, repeats dropped."""
    study = check_study(study)
    if grid is None:
        return GRIDS[study]
    if isinstance(grid, (str, bytes)) or not isinstance(grid, Sequence) or len(grid) == 0:
        raise ValueError(f"grid of study {study!r} must be a non-empty list, got {show(grid)}")
    if len(grid) > 50:
        raise ValueError(f"grid of study {study!r} has {len(grid)} values; at most 50 are supported")
    values = tuple(dict.fromkeys(grid))
    if study == "ties":
        return checks.check_choices(list(values), GRIDS["ties"], "grid", "tie rule")
    if study == "iwfqi-source":
        return tuple(checks.check_int(v, "source transitions per pair", 1, 1000) for v in values)
    low, high, what = (1e-3, 1e3, "side-information factor") if study == "misspec" else (0.0, 1.0, "radius")
    out = []
    for v in values:
        if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) or not low <= v <= high:
            raise ValueError(f"{what} {show(v)} in the grid of study {study!r} must be a number in [{low:g}, {high:g}]")
        out.append(float(v))
    return tuple(out)


def study_methods(study: str, methods=None) -> tuple[str, ...]:
    """The methods a study runs: ``methods`` (default: its own) with its reference lines, checked.

    ``misspec`` takes IBE methods with side information; ``uncertainty`` takes
    estimators and ``target_optimal``; the others take any sweep method.
    """
    spec = STUDIES[check_study(study)]
    chosen = check_methods(list(spec.methods) if methods is None else methods)
    if not chosen:
        raise ValueError("choose at least one method")
    allowed = {"misspec": (*ESTIMATOR_METHODS, *spec.references),
               "uncertainty": (*ESTIMATOR_METHODS, "target_optimal")}.get(study)
    if allowed is not None:
        for m in chosen:
            check_choice(m, allowed, f"method of study {study!r}")
    return tuple(dict.fromkeys([*chosen, *spec.references]))


def _misspec_methods(methods) -> tuple[list[str], list[str]]:
    """(methods scaled by the factor, methods run by the engine as they are)."""
    scaled = [m for m in methods if m in side_info.KINDS]
    return scaled, [m for m in methods if m not in scaled]


def study_total(study: str, methods=None, sample_sizes=DEFAULT_SIZES, runs: int = DEFAULT_RUNS, grid=None) -> int:
    """How many cells :func:`study_rows` has for these arguments."""
    methods = study_methods(study, methods)
    grid = check_grid(study, grid)
    sizes = check_sizes(sample_sizes)
    runs = checks.check_positive_int(runs, "runs", MAX_SWEEP_CELLS)
    cells = len(sizes) * runs
    if study == "ties":
        return len(methods) * 2 * len(grid) * cells
    if study == "iwfqi-source":
        others = [m for m in methods if m not in SOURCE_METHODS]
        return (len(others) + len(grid) * (len(methods) - len(others))) * cells
    if study == "misspec":
        scaled, plain = _misspec_methods(methods)
        return (len(scaled) * len(grid) + len(plain)) * cells
    sampled = len([m for m in methods if m != "target_optimal"]) * runs
    return (sampled + ("target_optimal" in methods)) * len(UNCERTAINTY_SETS) * len(grid) * len(sizes)


class _Progress:
    """One ``progress(done, total)`` over consecutive parts, each reporting its own ``(done, total)``.

    ``cached[i]`` is how many of part ``i``'s cells were finished before the
    run; the overall count is every cached cell plus the cells the parts have
    computed since, so the first report says what came from the cache.
    """

    def __init__(self, progress: Progress | None, total: int, cached: Sequence[int]) -> None:
        self.progress, self.total = progress, total
        self.done = list(cached)
        self.cached = sum(cached)

    def start(self) -> None:
        if self.progress is not None:
            self.progress(self.cached, self.total)

    def part(self, i: int) -> Progress | None:
        if self.progress is None:
            return None

        def report(done: int, _total: int) -> None:
            if done > self.done[i]:
                self.done[i] = done
                self.progress(sum(self.done), self.total)

        return report


def study_rows(
    study: str,
    env: str,
    methods=None,
    sample_sizes=DEFAULT_SIZES,
    runs: int = DEFAULT_RUNS,
    seed: int = 0,
    radius: float = DEFAULT_RADIUS,
    env_params=None,
    grid=None,
    cache_dir=None,
    progress: Progress | None = None,
    only_cached: bool = False,
    n_jobs: int = 1,
    config: SweepConfig | None = None,
) -> pd.DataFrame:
    """Run one study on one environment (module docstring) and return its tidy rows.

    Parameters
    ----------
    study : str
        A name of :data:`~ibe_core.experiments.figures.STUDIES`.
    env : str or ShiftProblem
        As in :func:`~ibe_core.experiments.sweep`.
    methods : list of str, optional
        Default: the study's own (:func:`study_methods`; its references are always run).
    sample_sizes : list of int
    runs : int
    seed : int
    radius : float
        The robust setting's TV radius (``ties``).
    env_params : mapping, optional
    grid : list, optional
        The study's own axis (default :data:`GRIDS`): factors, source
        transitions per pair, tie rules or radii.
    cache_dir, progress, only_cached, n_jobs, config
        As in :func:`~ibe_core.experiments.sweep`.

    Returns
    -------
    pandas.DataFrame
        The sweep's columns (``experiments.ROW_COLUMNS``) and the study's own
        (:data:`STUDY_COLUMNS`); one row per cell.
    """
    methods = study_methods(study, methods)
    grid = check_grid(study, grid)
    sizes = check_sizes(sample_sizes)
    total = study_total(study, methods, sizes, runs, grid)
    # the arguments every part checks again, checked once before any part runs
    resolve_world(env, env_params)
    checks.check_seed(seed, "seed")
    check_sweep_radius(radius)
    checks.check_path(cache_dir, "cache_dir")
    if total > MAX_SWEEP_CELLS:
        raise ValueError(f"study {study!r} would have {total:,} cells; at most {MAX_SWEEP_CELLS:,} are supported "
                         "(see ibe_core.limits): fewer sizes, runs, methods or grid values")
    config = SweepConfig() if config is None else config
    progress = checks.check_callable(progress, "progress")
    parts = _parts(study, env, methods, grid, {"sample_sizes": sizes, "runs": runs, "seed": seed, "radius": radius,
                                               "env_params": env_params, "cache_dir": cache_dir, "n_jobs": n_jobs},
                   config)
    cached = [0] * len(parts)
    if progress is not None and cache_dir is not None and not only_cached:
        cached = [len(run(only_cached=True, progress=None)) for run in parts]  # reads only
    tracker = _Progress(progress, total, cached)
    tracker.start()
    rows = pd.concat([run(only_cached=only_cached, progress=tracker.part(i)) for i, run in enumerate(parts)],
                     ignore_index=True)
    for col in STUDY_COLUMNS[study]:
        if col not in rows.columns:
            rows[col] = math.nan
    return rows


_IBE = ("distance", "moment", "density_global", "density_local")


def ties_conclusions(rows: pd.DataFrame) -> pd.DataFrame:
    """The conclusions of Fig. 3 and 4, per environment, setting, tie rule and ``n``, from ``"ties"`` study rows.

    The metric is target performance in the non-robust setting (Fig. 3) and
    robust target performance in the robust one (Fig. 4), mean over runs.

    Returns
    -------
    pandas.DataFrame
        Columns ``env, setting, ties, n``, ``best`` (the method with the
        highest mean among the curves, the source and target policies left
        out), ``density_local_best``, ``ibe_above_vanilla`` (every IBE method
        with side information present beats vanilla) and
        ``conservative_below_source`` (over-conservative DRO below the source
        policy; NaN if either is missing).
    """
    if not isinstance(rows, pd.DataFrame) or rows.empty or "ties" not in rows.columns:
        raise ValueError("rows must be a non-empty DataFrame of 'ties' study rows (experiments.study_rows)")
    out = []
    for (env, setting, ties, n), part in rows.groupby(["env", "setting", "ties", "n"], sort=False):
        metric = "robust_performance" if setting == "robust" else "performance"
        mean = part.groupby("method", sort=False)[metric].mean()
        curves = mean.drop([m for m in REFERENCE_METHODS if m in mean.index])
        ibe = [m for m in _IBE if m in mean.index]
        below = math.nan
        if {"dro_conservative", "source_optimal"} <= set(mean.index):
            below = float(mean["dro_conservative"] < mean["source_optimal"])
        out.append({"env": env, "setting": setting, "ties": ties, "n": int(n), "best": curves.idxmax(),
                    "density_local_best": float(curves.idxmax() == "density_local"),
                    "ibe_above_vanilla": float(bool(ibe) and "vanilla" in mean.index
                                               and bool((mean[ibe] > mean["vanilla"]).all())),
                    "conservative_below_source": below})
    return pd.DataFrame(out)


def _parts(study: str, env: str, methods, grid, common: dict, config: SweepConfig) -> list[Callable]:
    """The study as consecutive parts, each ``run(only_cached, progress) -> rows``."""
    def sweep_part(names, cfg, **extra):
        def run(only_cached, progress):
            frame = sweep(env, list(names), config=cfg, progress=progress, only_cached=only_cached,
                          **common, **{k: v for k, v in extra.items() if k == "setting"})
            return frame.assign(**{k: v for k, v in extra.items() if k != "setting"})
        return run

    def own_part(cells_class, names):
        def run(only_cached, progress):
            return _own_cells(cells_class(env, names, grid, common, config), progress, only_cached)
        return run

    if study == "ties":
        return [sweep_part(methods, replace(config, ties=t), setting=["nonrobust", "robust"], ties=t) for t in grid]
    if study == "iwfqi-source":
        others = [m for m in methods if m not in SOURCE_METHODS]
        sourced = [m for m in methods if m in SOURCE_METHODS]
        parts = [sweep_part(others, config)] if others else []
        if sourced:
            parts += [sweep_part(sourced, replace(config, iwfqi_source_per_pair=int(k)), source_per_pair=float(k))
                      for k in grid]
        return parts
    if study == "misspec":
        scaled, plain = _misspec_methods(methods)
        return ([sweep_part(plain, config)] if plain else []) + ([own_part(_MisspecCells, scaled)] if scaled else [])
    return [own_part(_UncertaintyCells, methods)]


def summarize_study(rows: pd.DataFrame, study: str, level: float = 0.95) -> pd.DataFrame:
    """``experiments.summarize`` of study rows, per value of the study's own columns (:data:`STUDY_KEYS`).

    Returns
    -------
    pandas.DataFrame
        ``experiments.SUMMARY_COLUMNS`` with the study's key columns after
        ``setting`` (NaN for the rows the key does not apply to, e.g. the
        references of ``misspec``).
    """
    keys = list(STUDY_KEYS[check_study(study)])
    if not isinstance(rows, pd.DataFrame) or rows.empty or any(c not in rows.columns for c in ("method", *keys)):
        raise ValueError(f"rows must be a non-empty DataFrame of study {study!r} rows (experiments.study_rows, "
                         f"with the columns method, {', '.join(keys)})")
    metrics = [m for m in METRICS if m in rows.columns and rows[m].notna().any()]
    frames = [summarize(part, metrics=metrics, level=level).assign(**dict(zip(keys, values)))
              for values, part in rows.groupby(keys, dropna=False, sort=False)]
    out = pd.concat(frames, ignore_index=True)
    first = list(SUMMARY_COLUMNS[:3])
    return out[[*first, *keys, *[c for c in SUMMARY_COLUMNS if c not in first]]]


# --------------------------------------------------------------------------- the studies' own cells


class _OwnCells:
    """Cells a sweep cannot express: descriptors, and the rows of one ``(n, run)`` group."""

    columns: tuple[str, ...] = ()
    text_columns: tuple[str, ...] = ("env", "method", "setting")

    def __init__(self, env, methods, grid, common: dict, config: SweepConfig) -> None:
        self.world = resolve_world(env, common["env_params"])
        self.env = self.world.env
        self.methods, self.grid, self.config = tuple(methods), tuple(grid), config
        self.sizes, self.seed = common["sample_sizes"], checks.check_seed(common["seed"])
        self.runs = checks.check_positive_int(common["runs"], "runs")
        self.radius = check_sweep_radius(common["radius"])
        self.cache_dir = checks.check_path(common["cache_dir"], "cache_dir")

    @property
    def problem(self):
        return self.world.problem

    def cells(self) -> list[tuple]:
        raise NotImplementedError

    def descriptor(self, cell: tuple) -> dict:
        raise NotImplementedError

    def compute(self, n: int, run: int, wanted: list[tuple]) -> Iterator[dict]:
        raise NotImplementedError

    def counts(self, n: int, run: int) -> np.ndarray:
        """The target sample the sweep cell ``(env, n, run)`` draws (every method of that cell sees it)."""
        return world_counts(self.world, n, run, self.seed)


def _own_cells(study: _OwnCells, progress: Progress | None, only_cached: bool) -> pd.DataFrame:
    """Rows of every cell of ``study``: cached ones read, the missing ones computed group by group."""
    cells = study.cells()
    cache = CellCache(study.cache_dir) if study.cache_dir is not None else None
    if only_cached and cache is None:
        raise ValueError("only_cached needs a cache_dir to read the finished cells from")
    keys = {}
    rows: dict[tuple, dict] = {}
    numeric = tuple(c for c in study.columns if c not in study.text_columns)
    if cache is not None:
        fingerprint = source_fingerprint()
        # the columns join the key: a study that reports another column is another cell, not a corrupt one
        keys = {c: cell_key({**study.descriptor(c), "columns": list(study.columns)}, fingerprint) for c in cells}
        for c in cells:
            row = cache.load(keys[c], study.columns, numeric)
            if row is not None:
                rows[c] = row
    if only_cached:
        return _frame([rows[c] for c in cells if c in rows], study.columns)
    if progress is not None:
        progress(len(rows), len(cells))
    missing = [c for c in cells if c not in rows]
    if missing and cache is not None:
        cache.check_writable()
    groups: dict[tuple, list] = {}
    for c in missing:
        groups.setdefault((c[-2], c[-1]), []).append(c)
    for (n, run), wanted in sorted(groups.items(), key=lambda kv: (-kv[0][0], kv[0][1])):
        for c, row in zip(wanted, study.compute(n, run, wanted)):
            rows[c] = row
            if cache is not None:
                cache.store(keys[c], row, study.descriptor(c))
            if progress is not None:
                progress(len(rows), len(cells))
    return _frame([rows[c] for c in cells], study.columns)


def _frame(rows: list[dict], columns) -> pd.DataFrame:
    df = pd.DataFrame(rows, columns=list(columns))
    for col in ("n", "run", "seed"):
        df[col] = df[col].astype("int64")
    return df


def _value(prob, pi, radius: float = 0.0, uncertainty: str = "tv") -> float:
    """State-average (robust) value of ``pi`` on the true target."""
    V = planning.evaluate(pi, prob.target.P, prob.R, prob.gamma, radius=radius, uncertainty=uncertainty)
    return planning.performance(V)


class _MisspecCells(_OwnCells):
    columns = ("env", "method", "setting", "radius", "n", "run", "seed", "factor", "contains_target", "feasible",
               "tv_error", "max_tv", "performance", "robust_performance", "seconds")

    def cells(self) -> list[tuple]:
        return [(m, f, n, r) for m in self.methods for f in self.grid for n in self.sizes for r in range(self.runs)]

    def descriptor(self, cell) -> dict:
        method, factor, n, run = cell
        return {"study": "misspec", **self.world.descriptor(), "method": method, "factor": factor,
                "radius": self.radius, "n": n, "run": run, "seed": self.seed,
                "backend": self.config.estimation_backend}

    def compute(self, n, run, wanted) -> Iterator[dict]:
        prob = self.problem
        Ps, Pt = prob.source.P, prob.target.P
        counts = self.counts(n, run)
        for method, factor, _, _ in wanted:
            t0 = time.perf_counter()
            oracle = side_info.oracle(method, Ps, Pt, features=prob.features if method == "moment" else None)
            info = side_info.perturb(oracle, factor)
            row = {"env": self.env, "method": method, "setting": "nonrobust", "radius": self.radius, "n": n,
                   "run": run, "seed": self.seed, "factor": factor,
                   "contains_target": float(side_info.contains(info, Ps, Pt).all()), "feasible": 1.0,
                   **dict.fromkeys(("tv_error", "max_tv", "performance", "robust_performance"), math.nan)}
            try:
                P_hat = estimation.estimate(counts, Ps, info, backend=self.config.estimation_backend)
            except side_info.InfeasibleSideInformation:
                row["feasible"] = 0.0  # an empty density set: no estimate to judge
            else:
                pi = planning.solve(P_hat, prob.R, prob.gamma).policy
                tv_error, max_tv = tv_errors(P_hat, Pt)
                row.update(tv_error=tv_error, max_tv=max_tv, performance=_value(prob, pi),
                           robust_performance=_value(prob, pi, self.radius))
            row["seconds"] = time.perf_counter() - t0
            yield row


class _UncertaintyCells(_OwnCells):
    columns = ("env", "method", "setting", "uncertainty", "radius", "tv_radius", "n", "run", "seed", "solved",
               "tv_error", "performance", "robust_performance", "seconds")
    text_columns = ("env", "method", "setting", "uncertainty")

    def cells(self) -> list[tuple]:
        out = []
        for m in self.methods:
            # the target's own robust optimum has no sample: one run per size
            runs = 1 if m == "target_optimal" else self.runs
            out += [(m, u, r, n, k) for u in UNCERTAINTY_SETS for r in self.grid for n in self.sizes
                    for k in range(runs)]
        return out

    def descriptor(self, cell) -> dict:
        method, uncertainty, radius, n, run = cell
        return {"study": "uncertainty", **self.world.descriptor(), "method": method,
                "uncertainty": uncertainty, "radius": radius, "n": n, "run": run, "seed": self.seed,
                "backend": self.config.estimation_backend}

    def compute(self, n, run, wanted) -> Iterator[dict]:
        prob = self.problem
        Ps, Pt = prob.source.P, prob.target.P
        kernels: dict[str, tuple[np.ndarray, float]] = {}
        counts = None
        for method, uncertainty, radius, _, _ in wanted:
            if method not in kernels:
                t0 = time.perf_counter()
                if method == "target_optimal":
                    kernels[method] = (Pt, 0.0)
                else:
                    counts = self.counts(n, run) if counts is None else counts
                    P_hat = estimation.estimate_method(method, counts, Ps, Pt, features=prob.features,
                                                       backend=self.config.estimation_backend)
                    kernels[method] = (P_hat, time.perf_counter() - t0)
            P_hat, fit_seconds = kernels[method]
            t0 = time.perf_counter()
            row = {"env": self.env, "method": method, "setting": "robust", "uncertainty": uncertainty,
                   "radius": radius, "tv_radius": float(theory.tv_radius(radius, uncertainty)), "n": n, "run": run,
                   "seed": self.seed, "solved": 1.0, "tv_error": mean_tv(P_hat, Pt), "performance": math.nan,
                   "robust_performance": math.nan}
            try:
                pi = planning.solve(P_hat, prob.R, prob.gamma, radius=radius, uncertainty=uncertainty).policy
                row.update(performance=_value(prob, pi), robust_performance=_value(prob, pi, radius, uncertainty))
            except RuntimeError:
                # a worst case that did not converge (seen for KL): the cell says so instead of stopping the study
                row["solved"] = 0.0
            yield {**row, "seconds": fit_seconds + time.perf_counter() - t0}
