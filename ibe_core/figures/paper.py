"""One builder for every figure of the paper and every study: :func:`figure_for` picks the plot a spec asks for.

The CLI (``python -m ibe_core reproduce``) and the Experiments page both call
it, so a figure looks the same wherever it is drawn.
"""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pandas as pd
import plotly.graph_objects as go

from ibe_core.experiments.figures import FigureSpec
from ibe_core.experiments.registry import REFERENCE_METHODS, method_info
from ibe_core.figures.curves import bound_curves_figure, curves_figure, panel_curves_figure
from ibe_core.figures.kernels import fim_figure


def bounded_methods(methods: Sequence[str]) -> list[str]:
    """The methods of ``methods`` whose rows carry an evaluation bound: estimators and the reference policies."""
    return [m for m in methods if method_info(m).kind == "estimator" or m in REFERENCE_METHODS]


def figure_for(spec: FigureSpec, rows: pd.DataFrame, methods: Sequence[str] | None = None,
               envs: Sequence[str] | None = None, title: str = "") -> go.Figure:
    """The plotly figure of ``spec`` over its rows.

    Parameters
    ----------
    spec : FigureSpec
        From :data:`ibe_core.experiments.FIGURES` or :data:`~ibe_core.experiments.STUDIES`.
    rows : pandas.DataFrame
        Sweep rows (``experiments.sweep``, in ``spec.setting``), for Fig. 11
        ``experiments.fim_rows``, for a study ``experiments.study_rows``.
    methods : list of str, optional
        Curves to draw (default: the figure's own); reference lines are drawn
        whenever their rows are present.
    envs : list of str, optional
        Panels of a curve figure (default: the environments of ``rows``).  A
        bound figure (Fig. 9, 10) has one panel per method and needs rows of
        a single environment.
    title : str

    Returns
    -------
    plotly.graph_objects.Figure
    """
    if spec.is_study:
        return study_figure(spec, rows, methods=methods, title=title)
    if spec.metric == "fim":
        priors = list(dict.fromkeys(rows["prior"]))
        sizes = np.sort(rows["n"].unique())
        traces = {p: rows[rows["prior"] == p].sort_values("n")["trace"].to_numpy() for p in priors}
        fig = fim_figure(sizes, traces)
        if title:
            fig.update_layout(title=title)
        return fig
    methods = list(spec.curve_methods if methods is None else methods)
    if spec.metric == "bound":
        return bound_curves_figure(rows, methods=bounded_methods(methods) or None, setting=spec.setting,
                                   title=title)
    curves = [m for m in methods if m not in spec.references]
    return curves_figure(rows, spec.metric, methods=curves, envs=envs, setting=spec.setting,
                         references=spec.references, title=title)


_SET_NAMES = {"tv": "TV", "kl": "KL", "chi2": "χ²"}


def study_figure(spec: FigureSpec, rows: pd.DataFrame, methods: Sequence[str] | None = None,
                 title: str = "") -> go.Figure:
    """The plot of a study (:data:`~ibe_core.experiments.STUDIES`) over ``experiments.study_rows`` rows.

    ``misspec``: performance vs factor, a panel per n, vanilla and the source
    and target policies as lines.  ``iwfqi-source``: performance vs n, one
    IWFQI curve per source size.  ``ties``: Fig. 3's and Fig. 4's metric vs n,
    panels by setting and tie rule.  ``uncertainty``: robust target value vs
    radius, a panel per set and n.  Rows of one environment (``ties`` and
    ``iwfqi-source`` take several, a panel each).
    """
    curves = [m for m in (spec.curve_methods if methods is None else methods) if m not in spec.references]
    n_label = {"n": lambda n: f"n = {n}"}
    if spec.number == "misspec":
        return panel_curves_figure(rows, "performance", x="factor", cols="n", methods=curves,
                                   references=spec.references, labels=n_label, title=title,
                                   x_title="side-information factor (1 = oracle; < 1 mis-specified)")
    if spec.number == "iwfqi-source":
        return panel_curves_figure(rows, "performance", variant="source_per_pair", methods=curves,
                                   references=spec.references, title=title,
                                   labels={"source_per_pair": lambda k: f"{k:g} source per pair"})
    if spec.number == "ties":
        robust = rows["setting"] == "robust"
        both = pd.concat([rows[~robust].assign(panel="Fig. 3: performance"),
                          rows[robust].assign(panel="Fig. 4: robust performance",
                                              performance=rows.loc[robust, "robust_performance"])])
        return panel_curves_figure(both, "performance", cols="ties", facet_rows="panel", methods=curves,
                                   references=spec.references, title=title,
                                   labels={"ties": lambda t: f"{t} ties"})
    return panel_curves_figure(rows, "robust_performance", x="radius", cols="uncertainty", facet_rows="n",
                               methods=curves, title=title, log_x=False, x_title="radius of the ball",
                               y_title="robust target value over the ball",
                               labels={"uncertainty": _SET_NAMES.get, **n_label})
