"""The paper's curves: a metric against the sample size, mean and 95 % band per method.

Pure plotly builders (no Streamlit) over the tidy rows of
:func:`ibe_core.experiments.sweep`:

- :func:`curves_figure` -- one panel per environment, one curve per method
  (mean over runs, shaded t-interval), log-scale sample axis, the source and
  target policies as horizontal reference lines (Fig. 2, 3, 4, 7, 8).
- :func:`bound_curves_figure` -- evaluation error and its bound (Thm 5,
  Cor. 7), one panel per method (Fig. 9, 10).
- :func:`panel_curves_figure` -- a metric against any column, panels by
  one or two columns, several curves per method (the studies).

Names come from :mod:`ibe_core.experiments.registry`, colours, dash styles and
markers from :mod:`ibe_core.figures.palette`, so a method looks the same everywhere.
"""
from __future__ import annotations

import functools
import json
import math

import numpy as np
import pandas as pd
import plotly.graph_objects as go
from plotly.subplots import make_subplots

from ibe_core import envs as _envs
from ibe_core.experiments.registry import REFERENCE_METHODS, method_info
from ibe_core.experiments.summary import summarize, t_half_width
from ibe_core.figures import palette


def title_of(env: str) -> str:
    """A panel's title: a built-in environment's title, or a given problem's own name (rows of ``sweep(problem)``)."""
    return _envs.title(env) if env in _envs.names() else str(env)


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
    return palette.translucent(color, alpha)


def _band(x, low, high, color: str, group: str, log_y: bool = False) -> go.Scatter | None:
    spec = _band_spec(x, low, high, color, group, log_y)
    return None if spec is None else go.Scatter(spec)


def _band_spec(x, low, high, color: str, group: str, log_y: bool = False) -> dict | None:
    """The properties of :func:`_band`'s trace (``type`` included), unvalidated; ``None`` without finite bounds."""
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
    return dict(
        type="scatter", x=np.concatenate([x, x[::-1]]), y=np.concatenate([high, low[::-1]]),
        fill="toself", fillcolor=band_color(color), line={"width": 0}, mode="lines",
        hoverinfo="skip", showlegend=False, legendgroup=group,
    )


def _mean_curve(x, mean, ci, method: str, show_legend: bool, name: str | None = None,
                dash: str | None = None) -> go.Scatter:
    return go.Scatter(_mean_curve_spec(x, mean, ci, method, show_legend, name, dash))


def _mean_curve_spec(x, mean, ci, method: str, show_legend: bool, name: str | None = None,
                     dash: str | None = None) -> dict:
    """The properties of :func:`_mean_curve`'s trace (``type`` included), unvalidated."""
    info = method_info(method)
    label = name or info.label
    return dict(
        type="scatter", x=x, y=mean, mode="lines+markers", name=label, legendgroup=label, showlegend=show_legend,
        line={"color": info.color, "dash": dash or info.dash, "width": 2},
        marker={"size": 7, "symbol": info.symbol},
        customdata=np.nan_to_num(ci, nan=0.0),
        hovertemplate=f"{label}<br>n = %{{x}}<br>%{{y:.4g}} ± %{{customdata:.2g}}<extra></extra>",
    )


def _reference_line(x_range, value: float, method: str, show_legend: bool) -> go.Scatter:
    return go.Scatter(_reference_line_spec(x_range, value, method, show_legend))


def _reference_line_spec(x_range, value: float, method: str, show_legend: bool) -> dict:
    """The properties of :func:`_reference_line`'s trace (``type`` included), unvalidated."""
    info = method_info(method)
    return dict(
        type="scatter", x=list(x_range), y=[value, value], mode="lines", name=info.label, legendgroup=info.label,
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
    # The figure is built as plain properties and validated once (plotly validates every update it is
    # given, which made most of the time); tests/test_curves_fast.py compares it with the update-built one.
    layout = _panel_row_layout(tuple(title_of(e) for e in envs))
    traces, shown = [], set()
    for col, env in enumerate(envs, start=1):
        axes = {"xaxis": "x" if col == 1 else f"x{col}", "yaxis": "y" if col == 1 else f"y{col}"}
        env_table = table[table["env"] == env]
        sizes = np.sort(rows.loc[rows["env"] == env, "n"].unique())
        if sizes.size == 0:
            raise ValueError(f"rows hold no cells of environment {env!r}")
        for method in methods:
            t = env_table[env_table["method"] == method].sort_values("n")
            if t.empty:
                continue
            band = _band_spec(t["n"], t["ci_low"], t["ci_high"], method_info(method).color,
                              method_info(method).label, log_y)
            if band is not None:
                traces.append({**band, **axes})
            traces.append({**_mean_curve_spec(t["n"], t["mean"], t["ci_half"], method, method not in shown), **axes})
            shown.add(method)
        for method in references:
            t = env_table[env_table["method"] == method]
            if t.empty or not math.isfinite(float(t["mean"].mean())):
                continue
            line = _reference_line_spec((sizes[0], sizes[-1]), float(t["mean"].mean()), method, method not in shown)
            traces.append({**line, **axes})
            shown.add(method)
    for name, axis in layout.items():
        if name.startswith("xaxis"):  # ticks at powers of 10 only
            axis.update(type="log", dtick=1, title={"text": SAMPLE_AXIS})
        elif name.startswith("yaxis") and log_y:
            axis["type"] = "log"
    layout["yaxis"]["title"] = {"text": METRIC_TITLES.get(metric, metric)}
    layout.update(
        title={"text": title}, height=480, width=max(520, 430 * len(envs)), template="plotly_white",
        margin={"l": 70, "r": 20, "t": 80, "b": 150},
        legend={"orientation": "h", "y": -0.42, "x": 0.5, "xanchor": "center", "yanchor": "top"},
    )
    return go.Figure(data=traces, layout=layout)


@functools.lru_cache(maxsize=64)
def _panel_row_json(titles: tuple[str, ...]) -> str:
    spacing = 0.06 if len(titles) > 1 else 0.0
    layout = make_subplots(rows=1, cols=len(titles), subplot_titles=list(titles),
                           horizontal_spacing=spacing).layout.to_plotly_json()
    layout.pop("template", None)  # the figure sets its own
    return json.dumps(layout)


def _panel_row_layout(titles: tuple[str, ...]) -> dict:
    """The layout ``make_subplots`` gives one row of panels with these titles (axes, domains, titles), a fresh copy."""
    return json.loads(_panel_row_json(titles))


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


_VARIANT_DASHES = ("solid", "dash", "dot", "dashdot", "longdash", "longdashdot")


def _facet_values(rows: pd.DataFrame, column: str | None) -> list:
    return [None] if column is None else list(dict.fromkeys(rows[column]))


def panel_curves_figure(
    rows: pd.DataFrame,
    metric: str,
    x: str = "n",
    cols: str | None = "env",
    facet_rows: str | None = None,
    variant: str | None = None,
    methods=None,
    references=(),
    labels=None,
    title: str = "",
    log_x: bool = True,
    x_title: str | None = None,
    y_title: str | None = None,
    level: float = 0.95,
) -> go.Figure:
    """Mean ``metric`` vs any column ``x``, a ``level`` t-band per curve, panels by one or two columns.

    The studies' figure: like :func:`curves_figure`, but the horizontal axis,
    the panel columns and rows, and a second curve key (``variant``: a
    method's curves for several tie rules or source sizes, drawn in the
    method's colour with one dash style per variant) are columns of ``rows``.

    Parameters
    ----------
    rows : pandas.DataFrame
        Tidy rows with the columns ``method``, ``x``, ``metric`` and those named below.
    metric, x : str
    cols, facet_rows : str, optional
        Columns whose values are the panel columns and rows (``None``: one).
    variant : str, optional
        Column telling apart several curves of one method (NaN: the method's only curve).
    methods : list of str, optional
        Curves, in order (default: every method in ``rows`` that is not a reference).
    references : list of str
        Methods drawn as horizontal lines at their mean in each panel.
    labels : mapping column -> callable(value) -> str, optional
        How panel and variant values are written (default ``str``; environments by their title).
    title : str
    log_x : bool
    x_title, y_title : str, optional
        Axis titles (default: the sample axis or ``x``; the metric's title).
    level : float

    Returns
    -------
    plotly.graph_objects.Figure
    """
    rows = _check_rows(rows)
    for col in (x, metric, cols, facet_rows, variant):
        if col is not None and col not in rows.columns:
            raise ValueError(f"rows lack the column {col!r}")
    labels = {"env": title_of, **(labels or {})}
    show = {c: labels.get(c, str) for c in (cols, facet_rows, variant) if c is not None}
    references = [m for m in references if m in set(rows["method"])]
    if methods is None:
        methods = [m for m in dict.fromkeys(rows["method"]) if m not in references]
    col_values, row_values = _facet_values(rows, cols), _facet_values(rows, facet_rows)
    titles = [" · ".join(show[c](v) for c, v in ((facet_rows, rv), (cols, cv)) if c is not None)
              for rv in row_values for cv in col_values]
    fig = make_subplots(rows=len(row_values), cols=len(col_values), subplot_titles=titles,
                        horizontal_spacing=0.06 if len(col_values) > 1 else 0.0,
                        vertical_spacing=0.14 if len(row_values) > 1 else 0.0)
    data = rows.assign(_variant=rows[variant].fillna(-1) if variant else 0)
    keys = [k for k in (facet_rows, cols) if k is not None]
    table = (data.dropna(subset=[metric, x]).groupby([*keys, "method", "_variant", x], sort=False)[metric]
             .agg(mean="mean", std="std", count="count").reset_index())
    table["ci_half"] = t_half_width(table["std"].to_numpy(), table["count"].to_numpy(), level)
    variants = list(dict.fromkeys(data["_variant"]))
    shown: set[str] = set()
    for i, rv in enumerate(row_values, start=1):
        for j, cv in enumerate(col_values, start=1):
            panel, raw = table, data
            for c, v in ((facet_rows, rv), (cols, cv)):
                if c is not None:
                    panel, raw = panel[panel[c] == v], raw[raw[c] == v]
            if panel.empty:
                continue
            xs = np.sort(panel[x].unique())
            for method in methods:
                for var in variants:
                    t = panel[(panel["method"] == method) & (panel["_variant"] == var)].sort_values(x)
                    if t.empty:
                        continue
                    info = method_info(method)
                    name = info.label if variant is None or var == -1 else f"{info.label} ({show[variant](var)})"
                    dash = info.dash if variant is None or var == -1 else \
                        _VARIANT_DASHES[variants.index(var) % len(_VARIANT_DASHES)]
                    band = _band(t[x], t["mean"] - t["ci_half"], t["mean"] + t["ci_half"], info.color, name)
                    if band is not None:
                        fig.add_trace(band, row=i, col=j)
                    curve = _mean_curve(t[x], t["mean"], t["ci_half"], method, name not in shown, name=name,
                                        dash=dash)
                    curve.hovertemplate = curve.hovertemplate.replace("n = ", f"{x} = ")
                    fig.add_trace(curve, row=i, col=j)
                    shown.add(name)
            for method in references:
                # a reference does not vary along x (its rows may not even have an x): its mean in the panel
                value = float(raw.loc[raw["method"] == method, metric].mean())
                if not math.isfinite(value):
                    continue
                ends = (xs[0], xs[-1]) if xs.size > 1 else (xs[0] * 0.9, xs[0] * 1.1)
                fig.add_trace(_reference_line(ends, value, method,
                                              method_info(method).label not in shown), row=i, col=j)
                shown.add(method_info(method).label)
    if log_x:
        # decades for sample sizes; the grid's own values otherwise (plotly would label minor ticks)
        ticks = {"dtick": 1} if x == "n" else {"tickvals": sorted(set(table[x]))}
        fig.update_xaxes(type="log", **ticks)
    fig.update_xaxes(title_text=x_title or (SAMPLE_AXIS if x == "n" else x), row=len(row_values))
    for i in range(1, len(row_values) + 1):
        fig.update_yaxes(title_text=y_title or METRIC_TITLES.get(metric, metric), row=i, col=1)
    height = 380 * len(row_values) + 170
    fig.update_layout(
        title=title, height=height, width=max(560, 430 * len(col_values)),
        template="plotly_white", margin={"l": 70, "r": 20, "t": 80, "b": 130},
        legend={"orientation": "h", "y": -70 / (height - 210), "x": 0.5, "xanchor": "center", "yanchor": "top"},
    )
    return fig


def selection_figure(summary: pd.DataFrame, title: str = "") -> go.Figure:
    """How often the held-out choice of side information is the best by true TV, vs ``n``, one line per environment.

    Parameters
    ----------
    summary : pandas.DataFrame
        ``experiments.selection.hit_rates`` rows (``env, n, hit_rate, ci_low, ci_high``).
    """
    fig = go.Figure()
    for i, (env, t) in enumerate(summary.groupby("env", sort=False)):
        t = t.sort_values("n")
        color = palette.categorical(i)
        band = _band(t["n"], t["ci_low"], t["ci_high"], color, env)
        if band is not None:
            fig.add_trace(band)
        fig.add_trace(go.Scatter(x=t["n"], y=t["hit_rate"], mode="lines+markers", name=title_of(env),
                                 line={"color": color, "width": 2},
                                 hovertemplate=f"{title_of(env)}<br>n = %{{x}}<br>%{{y:.0%}}<extra></extra>"))
    fig.update_xaxes(type="log", dtick=1, title_text=SAMPLE_AXIS)
    fig.update_yaxes(range=[0, 1.02], tickformat=".0%", title_text="choice = best candidate by true TV")
    fig.update_layout(title=title, height=460, width=720, template="plotly_white")
    return fig
