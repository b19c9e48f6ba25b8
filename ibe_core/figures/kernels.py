"""Pictures of transition kernels, side information and estimator information.

Pure plotly builders (no Streamlit): next-state distributions side by side,
the TV gap between two kernels per pair, the Cramér–Rao diagonals of Thm 3 and
the FIM-trace program of Appendix E.3, and bar charts for the robust page.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
import plotly.graph_objects as go
from plotly.subplots import make_subplots

from ibe_core.figures import palette
from ibe_core.figures.text import number

# A series named after a role ("source Ps(·|s,a)", "constrained MLE") is drawn in the role's colour
# (:data:`palette.ROLE_STYLES`), the same on every page; its first word names the role.
SERIES_ROLES: dict[str, str] = {
    "source": "source",
    "target": "target",
    "vanilla": "vanilla",
    "estimate": "estimate",
    "constrained": "estimate",
}


def series_color(name: str, index: int = 0) -> str:
    """Colour for a series: its role's for the named kinds, else the ``index``-th categorical colour."""
    role = SERIES_ROLES.get(name.split(" ")[0].lower())
    return palette.role_color(role) if role else palette.categorical(index)


_SERIES_DASHES = ("solid", "dash", "dot", "dashdot")


def series_marker(name: str, index: int = 0) -> dict:
    """A bar's ``marker`` for a series: its role's colour and pattern, else a categorical colour."""
    role = SERIES_ROLES.get(name.split(" ")[0].lower())
    return palette.bar_marker(role) if role else {"color": palette.categorical(index)}


def shown_states(dists: Mapping[str, np.ndarray], max_states: int = 24, min_mass: float = 1e-3) -> np.ndarray:
    """Next states worth drawing: those carrying mass in some distribution.

    With at most ``max_states`` states all are drawn.  Otherwise a state is
    drawn when some distribution gives it at least ``max(min_mass, 1.5 / S)``
    (more than its share of a background spread evenly over all states), the
    heaviest first, at most ``max_states`` of them.

    Parameters
    ----------
    dists : mapping name -> ndarray of shape (S,)
    max_states : int
    min_mass : float

    Returns
    -------
    ndarray of int, sorted state indices (at least one).
    """
    stacked = np.vstack([np.asarray(p, dtype=float) for p in dists.values()])
    peak = stacked.max(axis=0)
    if peak.size <= max_states:
        return np.arange(peak.size)
    keep = np.flatnonzero(peak >= max(min_mass, 1.5 / peak.size))
    if keep.size == 0:
        keep = np.array([int(np.argmax(peak))])
    if keep.size > max_states:
        keep = keep[np.argsort(-peak[keep], kind="stable")[:max_states]]
    return np.sort(keep)


def axis_names(labels: Sequence[str], longest: int = 20) -> list[str]:
    """Tick labels: the names themselves, or their first word (``s85``) when some are long.

    The full names then belong in the hover.
    """
    labels = [str(v) for v in labels]
    if labels and max(map(len, labels)) > longest:
        return [v.split(" ")[0] for v in labels]
    return labels


def distribution_bars(
    dists: Mapping[str, np.ndarray],
    state_labels: Sequence[str],
    title: str = "",
    max_states: int = 24,
) -> go.Figure:
    """Grouped bars of next-state distributions ``p[s']``, one colour per distribution.

    Parameters
    ----------
    dists : mapping name -> ndarray of shape (S,)
        E.g. ``{"source": Ps[s, a], "target": Pt[s, a]}``.
    state_labels : sequence of str, length S
    title : str
    max_states : int
        Only the heaviest next states are drawn; the others are summed into the
        caption so nothing is hidden silently.
    """
    keep = shown_states(dists, max_states=max_states)
    full = [state_labels[j] for j in keep]
    x = axis_names(full)
    fig = go.Figure()
    for i, (name, p) in enumerate(dists.items()):
        p = np.asarray(p, dtype=float)
        fig.add_trace(
            go.Bar(
                x=x, y=p[keep], name=name, marker=series_marker(name, i), customdata=full,
                hovertemplate="next state %{customdata}<br>" + name + " probability %{y:.4f}<extra></extra>",
            )
        )
    hidden = {name: 1.0 - float(np.asarray(p, dtype=float)[keep].sum()) for name, p in dists.items()}
    note = ", ".join(f"{k} {v:.3f}" for k, v in hidden.items() if v > 5e-4)
    if note:
        title = f"{title}<br><sup>mass on the {len(state_labels) - keep.size} states not drawn: {note}</sup>"
    fig.update_layout(
        barmode="group", title=title, yaxis_title="probability", xaxis_title="next state s'",
        margin={"l": 50, "r": 10, "t": 90, "b": 90}, height=400,
        legend={"orientation": "h", "y": -0.45, "x": 0, "xanchor": "left", "yanchor": "top"},
    )
    return fig


def tv_heatmap(
    tv: np.ndarray,
    action_names: Sequence[str],
    state_labels: Sequence[str],
    title: str = "TV(Ps[s,a], Pt[s,a]) per pair",
) -> go.Figure:
    """Heat map of a per-pair distance, actions down the side and states along the bottom.

    Parameters
    ----------
    tv : ndarray of shape (S, A)
    action_names : sequence of str, length A
    state_labels : sequence of str, length S
    """
    tv = np.asarray(tv, dtype=float)
    fig = go.Figure(
        go.Heatmap(
            # A fixed scale from 0: equal gaps (the control problems) look equal, not like noise.
            z=tv.T, x=list(state_labels), y=list(action_names), colorscale=palette.VALUE_SCALE, zmin=0.0,
            zmax=max(float(tv.max()), 1e-9), colorbar={"title": {"text": "TV"}, "tickformat": ".3f"},
            hovertemplate="state %{x}<br>action %{y}<br>TV %{z:.4f}<extra></extra>",
        )
    )
    # Many states: label every k-th one (about 40 labels), so the axis still says where a column is.
    step = max(1, -(-tv.shape[0] // 40))
    ticks = list(state_labels)[::step]
    fig.update_layout(
        title=title, xaxis={"title": "state s", "tickmode": "array", "tickvals": ticks,
                            "ticktext": axis_names(ticks), "tickangle": -60},
        yaxis={"title": "action a", "autorange": "reversed"},
        margin={"l": 80, "r": 10, "t": 50, "b": 60}, height=180 + 28 * tv.shape[1],
    )
    return fig


def cramer_rao_figure(
    diagonals: Mapping[str, np.ndarray],
    state_labels: Sequence[str],
    title: str = "Cramér–Rao lower bound per next state",
) -> go.Figure:
    """Bars of Cramér–Rao variance lower bounds ``C_ii`` per next state (Thm 3).

    Parameters
    ----------
    diagonals : mapping name -> ndarray of shape (k,)
        E.g. ``{"simplex only": ..., "with moment constraint": ...}``.
    state_labels : sequence of str, length k
    """
    fig = go.Figure()
    for i, (name, c) in enumerate(diagonals.items()):
        c = np.asarray(c, dtype=float)
        fig.add_trace(
            go.Bar(
                x=axis_names(state_labels), y=c, name=f"{name} (trace {c.sum():.3g})",
                marker_color=palette.categorical(i), customdata=list(state_labels),
                hovertemplate="next state %{customdata}<br>variance bound %{y:.3g}<extra></extra>",
            )
        )
    fig.update_layout(
        barmode="group", title=title, yaxis_title="lower bound on Var(p̂ⱼ)", xaxis_title="next state j",
        margin={"l": 60, "r": 10, "t": 50, "b": 60}, height=400,
        legend={"orientation": "h", "y": -0.45, "x": 0, "xanchor": "left", "yanchor": "top"},
    )
    return fig


def fim_figure(sizes: np.ndarray, traces: Mapping[str, np.ndarray]) -> go.Figure:
    """Worst-case FIM trace vs sample size (top, log axes) and each trace over the first one (below) (Fig. 11).

    The trace grows like n for every prior, so on log axes a constant gain (×1.12 for Fig. 11's prior)
    is a sliver between two lines that look the same; the lower panel divides it out and draws the ratio
    on a linear axis, where a constant gain is a flat line above 1.

    Parameters
    ----------
    sizes : ndarray of shape (K,)
        Sample sizes n.
    traces : mapping name -> ndarray of shape (K,)
        Optimal values of the App. E.3 program, e.g. ``{"without prior": ..., "with prior": ...}``; the
        first is the baseline of the ratios.
    """
    sizes = np.asarray(sizes, dtype=float)
    names = list(traces)
    base = np.asarray(traces[names[0]], dtype=float) if names else np.ones_like(sizes)
    # One above the other: two titles side by side collide on a phone's width.
    fig = make_subplots(rows=2, cols=1, vertical_spacing=0.2, subplot_titles=[
        "trace J (information)", f"gain: trace J ÷ trace J {names[0]}" if names else "gain"])
    ratios = []
    for i, (name, t) in enumerate(traces.items()):
        t = np.asarray(t, dtype=float)
        ratio = t / base
        ratios.append(ratio)
        # Dash as a second channel: the series are told apart without their colour.
        line = {"color": palette.categorical(i), "dash": _SERIES_DASHES[i % len(_SERIES_DASHES)]}
        for row, y, what in ((1, t, "trace J %{y:.4g}"), (2, ratio, "× %{y:.3f}")):
            fig.add_trace(
                go.Scatter(
                    x=sizes, y=y, name=name, mode="lines+markers", line=line,
                    legendgroup=name, showlegend=row == 1,
                    hovertemplate="n = %{x}<br>" + what + "<extra>" + name + "</extra>",
                ),
                row=row, col=1,
            )
    fig.update_xaxes(type="log", title_text="sample size n")
    fig.update_yaxes(type="log", row=1, col=1)
    # Linear, and wide enough around 1 that a gain of a few per cent is visible and labelled.
    finite = np.concatenate([r[np.isfinite(r)] for r in ratios]) if ratios else np.ones(1)
    low, high = min(1.0, float(finite.min())), max(1.0, float(finite.max()))
    pad = max(0.05, 0.15 * (high - low))
    fig.update_yaxes(type="linear", range=[low - pad, high + pad], tickformat=".2f", row=2, col=1)
    fig.update_layout(
        height=620, margin={"l": 60, "r": 10, "t": 50, "b": 50},
        legend={"orientation": "h", "y": -0.15, "x": 0, "xanchor": "left", "yanchor": "top"},
    )
    return fig


def value_bars(
    labels: Sequence[str],
    values: Sequence[float],
    title: str = "",
    axis_title: str = "robust target value (state average)",
    reference: float | None = None,
    reference_label: str = "",
    colors: Sequence[str] | None = None,
) -> go.Figure:
    """Horizontal bars, one per policy, with an optional reference line (e.g. the optimum).

    ``colors`` (one per bar) keeps a method's colour the same as in the curves.
    """
    values = np.asarray(values, dtype=float)
    if colors is None:
        colors = [palette.categorical(i) for i in range(len(labels))]
    fig = go.Figure(
        go.Bar(
            x=values, y=list(labels), orientation="h", name="value", marker_color=list(colors),
            text=[number(v) for v in values], textposition="auto",
            hovertemplate="%{y}<br>%{x:.4f}<extra></extra>",
        )
    )
    if reference is not None:
        fig.add_vline(
            # The reference is the optimum on the true target: the target's colour, as on every curve.
            x=float(reference), line_dash="dash", line_color=palette.role_color("target"),
            annotation_text=reference_label, annotation_position="top",
        )
    fig.update_layout(
        title=title, xaxis_title=axis_title, yaxis={"autorange": "reversed"},
        margin={"l": 10, "r": 10, "t": 60, "b": 50}, height=90 + 34 * len(labels), showlegend=False,
    )
    return fig


def error_bound_bars(
    labels: Sequence[str],
    errors: Sequence[float],
    bounds: Sequence[float],
    title: str = "Evaluation error and its bound",
) -> go.Figure:
    """Grouped bars of an evaluation error beside its bound, log scale (Fig. 9–10).

    A missing bound (``nan``) draws no bar for that policy.
    """
    errors = np.asarray(errors, dtype=float)
    bounds = np.asarray(bounds, dtype=float)
    fig = go.Figure(
        [
            go.Bar(
                x=list(labels), y=errors, name="evaluation error ‖V^π − V*‖∞", marker_color=palette.role_color("value"),
                hovertemplate="%{x}<br>error %{y:.4g}<extra></extra>",
            ),
            go.Bar(
                x=list(labels), y=bounds, name="bound 2γ·maxTV·span(R)/(1−γ)²",
                marker_color=palette.role_color("bound"),
                hovertemplate="%{x}<br>bound %{y:.4g}<extra></extra>",
            ),
        ]
    )
    fig.update_layout(
        barmode="group", title=title, yaxis={"type": "log", "dtick": 1, "title": "value units (log scale)"},
        margin={"l": 60, "r": 10, "t": 50, "b": 40}, height=440,
        legend={"orientation": "h", "y": -0.55, "x": 0, "xanchor": "left", "yanchor": "top"},
    )
    return fig
