"""Sweeps of the paper's experiments (Section 5, Appendix E).

>>> from ibe_core import experiments
>>> rows = experiments.sweep("frozen_lake", ["vanilla", "density_local", "q_learning"],
...                          sample_sizes=[10, 100], runs=3, setting=["nonrobust", "robust"])
>>> table = experiments.summarize(rows)          # mean and 95 % t-interval per (env, method, setting, n)

Modules: :mod:`.registry` (method names, labels, colours), :mod:`.figures`
(the paper's figures: metric, setting, methods, environments), :mod:`.cells`
(what a cell computes; the columns), :mod:`.engine` (the sweep, joblib and
Dask back ends), :mod:`.cache` (per-cell on-disk cache), :mod:`.summary`,
:mod:`.studies` (sensitivity studies beyond the paper), :mod:`.selection`
(choosing the side information from the data).
"""
from __future__ import annotations

from ibe_core.experiments.cache import CODE_VERSION, CellCache
from ibe_core.experiments.cells import KERNEL_METRICS, METRICS, ROW_COLUMNS, SETTINGS, SweepConfig
from ibe_core.experiments.engine import (
    DEFAULT_RADIUS,
    DEFAULT_RUNS,
    DEFAULT_SIZES,
    cell_counts,
    sweep,
)
from ibe_core.experiments.figures import (
    FIGURES,
    FIM_SIZES,
    STUDIES,
    FigureSpec,
    figure_spec,
    fim_priors,
    fim_rows,
    sweep_figure_numbers,
)
from ibe_core.experiments.registry import (
    ESTIMATOR_METHODS,
    METHOD_NAMES,
    REFERENCE_METHODS,
    REGISTRY,
    MethodInfo,
    check_methods,
    method_info,
)
from ibe_core.experiments.selection import Selection, select_side_info, selection_study
from ibe_core.experiments.studies import study_rows, study_total, summarize_study
from ibe_core.experiments.summary import SUMMARY_COLUMNS, markdown_table, summarize

__all__ = [
    "CODE_VERSION",
    "DEFAULT_RADIUS",
    "DEFAULT_RUNS",
    "DEFAULT_SIZES",
    "ESTIMATOR_METHODS",
    "FIGURES",
    "FIM_SIZES",
    "METHOD_NAMES",
    "KERNEL_METRICS",
    "METRICS",
    "REFERENCE_METHODS",
    "REGISTRY",
    "ROW_COLUMNS",
    "SETTINGS",
    "STUDIES",
    "SUMMARY_COLUMNS",
    "CellCache",
    "FigureSpec",
    "MethodInfo",
    "SweepConfig",
    "cell_counts",
    "check_methods",
    "figure_spec",
    "fim_priors",
    "fim_rows",
    "Selection",
    "markdown_table",
    "method_info",
    "select_side_info",
    "selection_study",
    "study_rows",
    "study_total",
    "summarize_study",
    "summarize",
    "sweep",
    "sweep_figure_numbers",
]
