"""The Experiments page: the paper's sweep figures, run for the visitor's environment, size by size."""
from __future__ import annotations

from collections.abc import Callable, Sequence

import pandas as pd

from ibe_core import experiments
from ibe_core.checks import check_choice
from ibe_core.experiments import FigureSpec
from ibe_core.service.params import (
    MAX_RUNS,
    Params,
    Progress,
    check_budget,
    check_count,
    check_tv_radius,
    make_kwargs,
    size_by_size,
)


def sweep_figures() -> dict[int, str]:
    """The paper's sweep figures (``experiments.FIGURES`` but Fig. 11), number -> title.

    Fig. 11 is not a sweep (see ``service.fim_view``).  Titles leave out the
    figure's own environments and radius: here the figure is run for the
    visitor's environment and radius.
    """
    return {k: f"Fig. {k} — {experiments.FIGURES[k].title}" for k in experiments.sweep_figure_numbers()}


def figure_spec(figure: int) -> FigureSpec:
    """The :class:`~ibe_core.experiments.FigureSpec` of a sweep figure (Fig. 11 is not one)."""
    return experiments.FIGURES[check_choice(figure, experiments.sweep_figure_numbers(), "figure")]


def figure_methods(figure: int) -> tuple[list[str], list[str]]:
    """Methods a figure may draw as curves, and its defaults (the paper's choice).

    Returns
    -------
    options : every sweep method except the figure's reference lines, defaults first
    defaults : the figure's own curves
    """
    spec = figure_spec(figure)
    defaults = list(spec.curve_methods)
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
        env, methods=list(methods), sample_sizes=[check_budget(n)], runs=check_count(runs, "runs", 1, MAX_RUNS),
        setting=spec.setting, radius=check_tv_radius(radius, "radius R"), seed=seed, env_params=make_kwargs(params),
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
