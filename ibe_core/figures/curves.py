"""The paper's curves: a metric against the sample size, mean and 95 % band per method.

Pure plotly builders (no Streamlit) over the tidy rows of
:func:`ibe_core.experiments.sweep`:

- :func:`curves_figure` -- one panel per environment, one curve per method
  (mean over runs, shaded t-interval), log-scale sample axis, the source and
  target policies as horizontal reference lines (Fig. 2, 3, 4, 7, 8).
- :func:`bound_curves_figure` -- evaluation error and its bound (Thm 5,
  Cor. 7), one panel per method (Fig. 9, 10).

Names, colours and dash styles come from :mod:`ibe_core.experiments.registry`,
so a method looks the same everywhere.
"""
from __future__ import annotations

import math

import numpy as np
import pandas as pd
import plotly.graph_objects as go
from plotly.subplots import make_subplots

from ibe_core.envs import title as title_of
from ibe_core.experiments.registry import REFERENCE_METHODS, method_info
from ibe_core.experiments.summary import summarize

METRIC_TITLES = {
    "tv_error": "mean TV(P̂, Pt) over pairs",
    "max_tv": "max TV(P̂, Pt) over pairs",
    "performance": "target performance (1/|S|) Σ V^π(s)",
    "robust_performance": "robust target performance (TV ball, radius R)",
    "eval_error": "evaluation error ‖V^π − V*‖∞",
    "eval_bound": "bound 2γ·maxTV·span(R)/(1−γ)²",
    "seconds": "seconds per cell",
}
SAMPLE_AXIS = "number of target samples n"


def band_color(color: str, alpha: float = 0.18) -> str:
    """``"#rrggbb"`` -> ``"rgba(r, g, b, alpha)"`` for a translucent band."""
    h = color.lstrip("#")
    if len(h) != 6:
        raise ValueError(f"colour {color!r} must be of the form '#rrggbb'")
    r, g, b = (int(h[i:i + 2], 16) for i in (0, 2, 4))
    return f"rgba({r}, {g}, {b}, {alpha})"


def _band(x, low, high, color: str, group: str, log_y: bool = False) -> go.Scatter | None:
    x, low, high = (np.asarray(v, dtype=float) for v in (x, low, high))
    ok = np.isfinite(low) & np.isfinite(high)
    if log_y:
        ok &= high > 0
    if ok.sum() < 1:
        return None
    x, low, high = x[ok], low[ok], high[ok]
    if log_y:
        # a band reaching below 0 cannot be drawn on a log axis: stop it a decade below its top
        low = np.maximum(low, high / 10.0)
    return go.Scatter(
        x=np.concatenate([x, x[::-1]]), y=np.concatenate([high, low[::-1]]),
        fill="toself", fillcolor=band_color(color), line={"width": 0}, mode="lines",
        hoverinfo="skip", showlegend=False, legendgroup=group,
    )


def _mean_curve(x, mean, ci, method: str, show_legend: bool, name: str | None = None,
                dash: str | None = None) -> go.Scatter:
    info = method_info(method)
    label = name or info.label
    return go.Scatter(
        x=x, y=mean, mode="lines+markers", name=label, legendgroup=label, showlegend=show_legend,
        line={"color": info.color, "dash": dash or info.dash, "width": 2}, marker={"size": 5},
        customdata=np.nan_to_num(ci, nan=0.0),
        hovertemplate=f"{label}<br>n = %{{x}}<br>%{{y:.4g}} ± %{{customdata:.2g}}<extra></extra>",
    )


def _reference_line(x_range, value: float, method: str, show_legend: bool) -> go.Scatter:
    info = method_info(method)
    return go.Scatter(
        x=list(x_range), y=[value, value], mode="lines", name=info.label, legendgroup=info.label,
        showlegend=show_legend, line={"color": info.color, "dash": "dash", "width": 1.5},
        hovertemplate=f"{info.label}: %{{y:.4g}}<extra></extra>",
    )


def _check_rows(rows) -> pd.DataFrame:
    if not isinstance(rows, pd.DataFrame) or rows.empty:
        raise ValueError("rows must be a non-empty DataFrame of sweep rows (experiments.sweep)")
    return rows


def curves_figure(
    rows: pd.DataFrame,
    metric: str,
    methods=None,
    envs=None,
    setting: str | None = None,
    references=REFERENCE_METHODS,
    title: str = "",
    log_y: bool = False,
    level: float = 0.95,
) -> go.Figure:
    """Mean ``metric`` vs ``n`` with a ``level`` t-band, one panel per environment.

    Parameters
    ----------
    rows : pandas.DataFrame
        Sweep rows (columns ``env, method, setting, n, run`` and the metric).
    metric : str
        A metric column, e.g. ``"tv_error"`` (Fig. 2), ``"performance"``
        (Fig. 3, 7), ``"robust_performance"`` (Fig. 4, 8).
    methods : list of str, optional
        Curves to draw, in order (default: every method in ``rows`` that is
        not a reference).
    envs : list of str, optional
        Panels, in order (default: the environments in ``rows``).
    setting : str, optional
        Keep only rows of this setting (required if ``rows`` holds several).
    references : list of str
        Methods drawn as horizontal lines at their mean over runs and sizes
        (their rows do not depend on ``n``).  A reference with no finite
        value for ``metric`` is skipped.
    title : str
    log_y : bool
    level : float
        Confidence level of the bands.

    Returns
    -------
    plotly.graph_objects.Figure
    """
    rows = _check_rows(rows)
    if setting is not None:
        rows = rows[rows["setting"] == setting]
        if rows.empty:
            raise ValueError(f"rows hold no cells of setting {setting!r}")
    elif rows["setting"].nunique() > 1:
        raise ValueError(f"rows mix the settings {sorted(rows['setting'].unique())}; pass setting=")
    envs = list(dict.fromkeys(rows["env"])) if envs is None else list(envs)
    references = [m for m in references if m in set(rows["method"])]
    if methods is None:
        methods = [m for m in dict.fromkeys(rows["method"]) if m not in references]
    table = summarize(rows, metrics=[metric], level=level)
    fig = make_subplots(rows=1, cols=len(envs), subplot_titles=[title_of(e) for e in envs],
                        horizontal_spacing=0.06 if len(envs) > 1 else 0.0)
    shown: set[str] = set()
    for col, env in enumerate(envs, start=1):
        env_table = table[table["env"] == env]
        sizes = np.sort(rows.loc[rows["env"] == env, "n"].unique())
        if sizes.size == 0:
            raise ValueError(f"rows hold no cells of environment {env!r}")
        for method in methods:
            t = env_table[env_table["method"] == method].sort_values("n")
            if t.empty:
                continue
            band = _band(t["n"], t["ci_low"], t["ci_high"], method_info(method).color, method_info(method).label,
                         log_y)
            if band is not None:
                fig.add_trace(band, row=1, col=col)
            fig.add_trace(_mean_curve(t["n"], t["mean"], t["ci_half"], method, method not in shown),
                          row=1, col=col)
            shown.add(method)
        for method in references:
            t = env_table[env_table["method"] == method]
            if t.empty or not math.isfinite(float(t["mean"].mean())):
                continue
            fig.add_trace(_reference_line((sizes[0], sizes[-1]), float(t["mean"].mean()), method,
                                          method not in shown), row=1, col=col)
            shown.add(method)
    fig.update_xaxes(type="log", dtick=1, title_text=SAMPLE_AXIS)  # ticks at powers of 10 only
    fig.update_yaxes(title_text=METRIC_TITLES.get(metric, metric), row=1, col=1)
    if log_y:
        fig.update_yaxes(type="log")
    fig.update_layout(
        title=title, height=480, width=max(520, 430 * len(envs)), template="plotly_white",
        margin={"l": 70, "r": 20, "t": 80, "b": 150},
        legend={"orientation": "h", "y": -0.42, "x": 0.5, "xanchor": "center", "yanchor": "top"},
    )
    return fig


def bound_curves_figure(
    rows: pd.DataFrame,
    methods=None,
    env: str | None = None,
    setting: str | None = None,
    title: str = "",
    level: float = 0.95,
) -> go.Figure:
    """Evaluation error and its bound vs ``n``, one panel per method (Fig. 9, 10).

    Parameters
    ----------
    rows : pandas.DataFrame
        Sweep rows with ``eval_error`` and ``eval_bound``.
    methods : list of str, optional
        Panels (default: every method of ``rows`` with a finite bound).
    env, setting : str, optional
        Required if ``rows`` holds several.
    title : str
    level : float

    Returns
    -------
    plotly.graph_objects.Figure
        Log-log axes; the error solid, the bound dashed, in the method's colour.
    """
    rows = _check_rows(rows)
    for col, value in (("env", env), ("setting", setting)):
        if value is not None:
            rows = rows[rows[col] == value]
            if rows.empty:
                raise ValueError(f"rows hold no cells with {col} = {value!r}")
        elif rows[col].nunique() > 1:
            raise ValueError(f"rows mix several values of {col} {sorted(rows[col].unique())}; pass {col}=")
    if methods is None:
        finite = rows.groupby("method", sort=False)["eval_bound"].apply(lambda s: bool(np.isfinite(s).any()))
        methods = [m for m in finite.index if finite[m]]
    table = summarize(rows, metrics=["eval_error", "eval_bound"], level=level)
    n_cols = min(3, max(1, len(methods)))
    n_rows = math.ceil(len(methods) / n_cols)
    fig = make_subplots(rows=n_rows, cols=n_cols, subplot_titles=[method_info(m).label for m in methods],
                        vertical_spacing=0.16, horizontal_spacing=0.07)
    for i, method in enumerate(methods):
        r, c = i // n_cols + 1, i % n_cols + 1
        info = method_info(method)
        for metric, dash, name in (("eval_error", "solid", "EV error"), ("eval_bound", "dash", "bound")):
            t = table[(table["method"] == method) & (table["metric"] == metric)].sort_values("n")
            if t.empty:
                continue
            band = _band(t["n"], t["ci_low"], t["ci_high"], info.color, f"{info.label} {name}", log_y=True)
            if band is not None:
                fig.add_trace(band, row=r, col=c)
            fig.add_trace(_mean_curve(t["n"], t["mean"], t["ci_half"], method, True,
                                      name=f"{info.label}: {name}", dash=dash), row=r, col=c)
    # Decades only: plotly labels the minor ticks of a short log range (2, 5, ...), which crowds small panels.
    fig.update_xaxes(type="log", title_text=SAMPLE_AXIS, dtick=1)
    fig.update_yaxes(type="log", dtick=1, exponentformat="power")
    fig.update_yaxes(title_text="‖V^π − V*‖∞ (value units)", col=1)
    fig.update_layout(
        title=title, height=330 * n_rows + 80, width=1200, template="plotly_white",
        margin={"l": 60, "r": 20, "t": 80, "b": 50}, legend={"font": {"size": 10}},
    )
    return fig
