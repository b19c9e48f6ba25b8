"""curves_figure, built as plain properties and validated once, against the same figure built update by update."""
from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd
import plotly.graph_objects as go
import pytest
from plotly.subplots import make_subplots

from ibe_core import experiments
from ibe_core.experiments.registry import REFERENCE_METHODS, method_info
from ibe_core.experiments.summary import summarize
from ibe_core.figures import curves
from ibe_core.figures.curves import METRIC_TITLES, SAMPLE_AXIS, curves_figure, title_of


def curves_figure_by_updates(rows, metric, methods=None, envs=None, setting=None, references=REFERENCE_METHODS,
                             title="", log_y=False, level=0.95):
    """The builder as first written: make_subplots, one add_trace per trace, then the axis and layout updates."""
    if setting is not None:
        rows = rows[rows["setting"] == setting]
    envs = list(dict.fromkeys(rows["env"])) if envs is None else list(envs)
    references = [m for m in references if m in set(rows["method"])]
    if methods is None:
        methods = [m for m in dict.fromkeys(rows["method"]) if m not in references]
    table = summarize(rows, metrics=[metric], level=level)
    fig = make_subplots(rows=1, cols=len(envs), subplot_titles=[title_of(e) for e in envs],
                        horizontal_spacing=0.06 if len(envs) > 1 else 0.0)
    shown = set()
    for col, env in enumerate(envs, start=1):
        env_table = table[table["env"] == env]
        sizes = np.sort(rows.loc[rows["env"] == env, "n"].unique())
        for method in methods:
            t = env_table[env_table["method"] == method].sort_values("n")
            if t.empty:
                continue
            band = curves._band(t["n"], t["ci_low"], t["ci_high"], method_info(method).color,
                                method_info(method).label, log_y)
            if band is not None:
                fig.add_trace(band, row=1, col=col)
            fig.add_trace(curves._mean_curve(t["n"], t["mean"], t["ci_half"], method, method not in shown),
                          row=1, col=col)
            shown.add(method)
        for method in references:
            t = env_table[env_table["method"] == method]
            if t.empty or not math.isfinite(float(t["mean"].mean())):
                continue
            fig.add_trace(curves._reference_line((sizes[0], sizes[-1]), float(t["mean"].mean()), method,
                                                 method not in shown), row=1, col=col)
            shown.add(method)
    fig.update_xaxes(type="log", dtick=1, title_text=SAMPLE_AXIS)
    fig.update_yaxes(title_text=METRIC_TITLES.get(metric, metric), row=1, col=1)
    if log_y:
        fig.update_yaxes(type="log")
    fig.update_layout(title=title, height=480, width=max(520, 430 * len(envs)), template="plotly_white",
                      margin={"l": 70, "r": 20, "t": 80, "b": 150},
                      legend={"orientation": "h", "y": -0.42, "x": 0.5, "xanchor": "center", "yanchor": "top"})
    return fig


@pytest.fixture(scope="module")
def rows():
    kw = {"methods": ["vanilla", "distance", "q_learning", "dro", "source_optimal", "target_optimal"],
          "sample_sizes": [5, 50, 200], "runs": 2, "setting": ["nonrobust", "robust"], "seed": 4}
    one = experiments.sweep("frozen_lake", **kw)
    return pd.concat([one, experiments.sweep("cliff_walking", **kw)], ignore_index=True)


def _same(a: go.Figure, b: go.Figure) -> None:
    assert json.loads(a.to_json()) == json.loads(b.to_json())


@pytest.mark.parametrize("metric", ["performance", "robust_performance", "tv_error", "eval_error"])
@pytest.mark.parametrize("log_y", [False, True])
def test_the_figure_is_the_update_built_one(rows, metric, log_y):
    for envs in (None, ["cliff_walking"], ["cliff_walking", "frozen_lake"]):
        for methods in (None, ["distance", "vanilla"], ["q_learning"]):
            kw = {"methods": methods, "envs": envs, "setting": "robust", "log_y": log_y, "title": "t"}
            _same(curves_figure(rows, metric, **kw), curves_figure_by_updates(rows, metric, **kw))


def test_one_run_no_references_and_missing_methods(rows):
    one = rows[(rows["run"] == 0) & (rows["setting"] == "nonrobust")]
    for references in ((), ("source_optimal",), ("target_optimal", "not_in_rows")):
        kw = {"methods": ["vanilla", "fqi"], "references": references, "level": 0.9}
        _same(curves_figure(one, "performance", **kw), curves_figure_by_updates(one, "performance", **kw))


def test_figures_do_not_share_their_layout(rows):
    a = curves_figure(rows, "performance", setting="robust", title="first")
    a.layout.xaxis.title.text = "changed"
    b = curves_figure(rows, "performance", setting="robust", title="second")
    assert b.layout.xaxis.title.text == SAMPLE_AXIS and b.layout.title.text == "second"
