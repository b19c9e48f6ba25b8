"""The Experiments page: the paper's sweep figures and the studies beyond it, for the visitor's environment.

A sweep a teacher can steer (:func:`sweep_cells`): every finished cell goes
to the engine's per-cell cache at once, so a stopped run keeps its cells and
a re-run -- or more runs, sizes or methods -- computes only the cells not
computed before.  :class:`SweepProgress` turns the engine's
``progress(done, total)`` into a bar text with an ETA.  Nothing here imports
Streamlit; the app passes its per-server cache directory.
"""
from __future__ import annotations

import time
from collections.abc import Callable, Sequence

import pandas as pd

from ibe_core import envs, experiments, side_info
from ibe_core.checks import check_choice
from ibe_core.experiments import FigureSpec, studies
from ibe_core.experiments.figures import CONTROL, STUDIES
from ibe_core.service.params import (
    MAX_RUNS,
    Params,
    Progress,
    check_budget,
    check_count,
    check_sizes,
    check_tv_radius,
    problem,
    size_by_size,
    sweep_env,
)
from ibe_core.service.uploads import split_transitions

#: The feature names of a problem without features of its own (``io.load_problem`` of a file without them).
INDEX_FEATURES = ("state index",)
#: The sweep methods that read the problem's features.
FEATURE_METHODS = ("moment", "fqi", "iwfqi")
#: The sweep methods that need a finite density ratio Pt / Ps.
DENSITY_METHODS = ("density_global", "density_local")


def sweep_figures() -> dict[int | str, str]:
    """The paper's sweep figures (``experiments.FIGURES`` but Fig. 11), then the studies; id -> title.

    Fig. 11 is not a sweep (see ``service.fim_view``).  Titles leave out the
    figure's own environments and radius: here the figure is run for the
    visitor's environment and radius.  Studies (``experiments.STUDIES``,
    named by strings) go beyond the paper.
    """
    figures = {k: f"Fig. {k} — {experiments.FIGURES[k].title}" for k in experiments.sweep_figure_numbers()}
    return {**figures, **{k: f"Study — {spec.title}" for k, spec in STUDIES.items()}}


def figure_spec(figure: int | str) -> FigureSpec:
    """The :class:`~ibe_core.experiments.FigureSpec` of a sweep figure (Fig. 11 is not one) or a study."""
    return experiments.figure_spec(check_choice(figure, list(sweep_figures()), "figure"))


def paper_figures(env: str) -> list[int]:
    """The sweep figures the paper draws for ``env`` (none for a world it does not use)."""
    return [k for k in sweep_figures() if env in figure_spec(k).envs]


def nearest_figures(env: str) -> list[int]:
    """The figures to offer first for ``env``: the paper's own, or for a physics world the control problems'.

    A physics world (``envs.is_physics``) is a classic-control problem with a
    physical shift, so the paper's figures for the control problems are the
    same studies on it (still beyond the paper: :func:`paper_figures` is empty).
    """
    own = paper_figures(env)
    if own or not (env in envs.names() and envs.is_physics(env)):
        return own
    return [k for k in sweep_figures() if set(CONTROL) <= set(figure_spec(k).envs)]


def is_study(figure: int | str) -> bool:
    """Whether ``figure`` names one of the studies beyond the paper."""
    return figure_spec(figure).is_study


def figure_methods(figure: int) -> tuple[list[str], list[str]]:
    """Methods a figure may draw as curves, and its defaults (the paper's choice).

    Returns
    -------
    options : every sweep method except the figure's reference lines, defaults first
    defaults : the figure's own curves
    """
    spec = figure_spec(figure)
    defaults = list(spec.curve_methods)
    allowed = experiments.METHOD_NAMES
    if spec.number == "misspec":  # only side information can be scaled
        allowed = tuple(m for m in experiments.ESTIMATOR_METHODS if m not in ("vanilla", "vanilla_source"))
    elif spec.number == "uncertainty":
        allowed = (*experiments.ESTIMATOR_METHODS, "target_optimal")
    others = [m for m in allowed if m not in defaults and m not in spec.references]
    return [*defaults, *others], defaults


def sweep_size(env: str, params: Params, figure: int, methods: Sequence[str], n: int, runs: int, seed: int,
               radius: float = 0.1) -> pd.DataFrame:
    """The sweep of one paper figure at one sample size (``experiments.sweep``, in this process).

    A sweep's cells do not depend on which other sizes are swept, so the
    sizes of :func:`sweep_rows` can be run (and cached) one at a time.
    Paper figures only: a study runs through :func:`sweep_cells`.
    """
    spec = experiments.FIGURES[check_choice(figure, experiments.sweep_figure_numbers(), "figure")]
    world, env_params = sweep_env(env, params)
    return experiments.sweep(
        world, methods=list(methods), sample_sizes=[check_budget(n)], runs=check_count(runs, "runs", 1, MAX_RUNS),
        setting=spec.setting, radius=check_tv_radius(radius, "radius R"), seed=seed, env_params=env_params,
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
    return size_by_size(sizes, lambda n: size_sweep(env, params, figure, methods, n, runs, seed, radius), progress)


def sweep_limits(env: str, params: Params) -> dict:
    """What the sweeps can run on a problem: the methods they cannot (not offered), and caveats on others.

    Built-in worlds and uploaded problems alike: density IBE needs the target to stay on the
    source's support (``side_info.density_ratio``), and a problem without features of its own
    (:data:`INDEX_FEATURES`) gives moment IBE, FQI and IWFQI the state index as their one feature.

    Returns
    -------
    dict with ``unavailable`` and ``caveats``, each a dict method -> one-line reason.
    """
    prob = problem(env, split_transitions(params)[0])
    unavailable: dict[str, str] = {}
    try:
        side_info.density_ratio(prob.source.P, prob.target.P)
    except ValueError as exc:
        unavailable = dict.fromkeys(DENSITY_METHODS, str(exc))
    caveats: dict[str, str] = {}
    if tuple(prob.feature_names) == INDEX_FEATURES:
        caveats = dict.fromkeys(FEATURE_METHODS, "this problem has no features of its own; its one feature is the "
                                                 "state index scaled to [0, 1]")
    return {"unavailable": unavailable, "caveats": caveats}


# --------------------------------------------------------------------------- a sweep a teacher can steer


def sweep_methods(figure: int | str, methods) -> tuple[str, ...]:
    """The chosen methods and the figure's reference lines, in that order (at least one method chosen)."""
    if not list(methods):
        raise ValueError("choose at least one method to draw")
    return tuple(dict.fromkeys([*methods, *figure_spec(figure).references]))


def sweep_total(figure: int | str, methods, sizes, runs: int) -> int:
    """How many cells the sweep (or study) of ``figure`` has: the chosen methods and its references."""
    spec = figure_spec(figure)
    methods = sweep_methods(figure, methods)
    if spec.is_study:
        return studies.study_total(spec.number, methods, check_sizes(sizes), runs)
    n_settings = 2 if spec.setting == "both" else 1
    return len(methods) * n_settings * len(check_sizes(sizes)) * check_count(runs, "runs", 1, MAX_RUNS)


def cell_count(rows: pd.DataFrame) -> int:
    """How many cells ``rows`` hold (one row per cell)."""
    return len(rows)


def unfinished_sizes(rows: pd.DataFrame, figure: int | str, methods, sizes, runs: int) -> dict[int, float]:
    """Each sample size of a sweep over n whose cells are not all in ``rows``: n -> share finished (0: none).

    A stopped sweep draws only the sizes it finished; the page marks the others with this.
    Empty for a figure whose x axis is not n.
    """
    spec = figure_spec(figure)
    if spec.x != "n" or spec.is_study:
        return {}
    done = rows["n"].value_counts() if len(rows) and "n" in rows else pd.Series(dtype=int)
    out = {}
    for n in check_sizes(sizes):
        total = sweep_total(figure, methods, [n], runs)
        finished = int(done.get(n, 0))
        if finished < total:
            out[int(n)] = finished / total
    return out


def sweep_cells(env: str, params: Params, figure: int | str, methods: Sequence[str], sizes: Sequence[int],
                runs: int, seed: int, radius: float = 0.1, cache_dir=None, progress=None,
                only_cached: bool = False) -> pd.DataFrame:
    """The sweep (or study) behind ``figure`` through the engine's cell cache: only missing cells are computed.

    Parameters
    ----------
    env, params, figure, methods, sizes, runs, seed, radius
        As on the page (``params`` a :func:`~ibe_core.service.params_key`); an uploaded
        problem is swept as it is, its cells keyed by its content (``service.sweep_env``).
    cache_dir : str or Path, optional
        The per-cell cache (the app passes one directory per server).
    progress : callable(done, total), optional
        Called as cells finish (the cached ones count at once); if it raises
        (a Stop or a new widget value interrupts the run) the finished cells
        stay cached.
    only_cached : bool
        Compute nothing: the finished cells (needs ``cache_dir``).

    Returns
    -------
    pandas.DataFrame
        Sweep rows (``experiments.ROW_COLUMNS``), or a study's rows.
    """
    spec = figure_spec(figure)
    world, env_params = sweep_env(env, params)
    common = {"sample_sizes": list(check_sizes(sizes)), "runs": check_count(runs, "runs", 1, MAX_RUNS),
              "seed": seed, "radius": check_tv_radius(radius, "radius R"), "env_params": env_params,
              "cache_dir": cache_dir, "progress": progress, "only_cached": only_cached}
    methods = list(sweep_methods(figure, methods))
    if spec.is_study:
        return studies.study_rows(spec.number, world, methods, **common)
    return experiments.sweep(world, methods=methods, setting=spec.setting, **common)


class SweepProgress:
    """A sweep's ``progress(done, total)`` as a bar text with the cell count and an ETA.

    Parameters
    ----------
    show : callable(fraction, text)
        Draws the bar (the page's ``st.progress``).
    clock : callable() -> float
        Seconds (``time.perf_counter``; tests pass a fake).

    The first call tells how many cells came from the cache; the ETA divides
    the time so far by the cells computed so far.
    """

    def __init__(self, show: Callable[[float, str], object], clock: Callable[[], float] = time.perf_counter):
        self._show, self._clock = show, clock
        self.cached = self.done = self.total = 0
        self._start: float | None = None

    def __call__(self, done: int, total: int) -> None:
        if self._start is None:
            self._start, self.cached = self._clock(), done
        self.done, self.total = done, total
        self._show(done / max(total, 1), self.text())

    @property
    def computed(self) -> int:
        """Cells computed in this run (not read from the cache)."""
        return self.done - self.cached

    def eta(self) -> float | None:
        """Seconds left at the pace so far (``None`` before the first computed cell)."""
        if self.computed <= 0 or self._start is None:
            return None
        return (self._clock() - self._start) / self.computed * (self.total - self.done)

    def text(self) -> str:
        left = self.eta()
        pace = "estimating the time left…" if left is None else f"about {duration(left)} left"
        earlier = f" ({self.cached} from earlier runs)" if self.cached else ""
        return f"{self.done} of {self.total} cells done{earlier} · {pace}"

    def summary(self) -> str:
        return (f"{self.total} cells: {self.computed} computed now, {self.cached} from earlier runs "
                "(finished cells are kept on this server).")


def duration(seconds: float) -> str:
    """``"42 s"`` below 90 seconds, else whole minutes (``"3 min"``)."""
    return f"{seconds:.0f} s" if seconds < 90 else f"{seconds / 60:.0f} min"
