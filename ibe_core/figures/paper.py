"""One builder for every figure of the paper: :func:`figure_for` picks the plot a :class:`FigureSpec` asks for.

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
from ibe_core.figures.curves import bound_curves_figure, curves_figure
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
        From :data:`ibe_core.experiments.FIGURES`.
    rows : pandas.DataFrame
        Sweep rows (``experiments.sweep``, in ``spec.setting``) or, for Fig. 11,
        ``experiments.fim_rows``.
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
