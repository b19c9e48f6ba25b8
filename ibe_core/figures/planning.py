"""Planning step by step: one iterate's values and greedy arrows on the grid, and the residual curve.

Pure plotly (no Streamlit).  Inputs are the arrays of
:func:`ibe_core.service.trace_view`.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
import plotly.graph_objects as go
from plotly.subplots import make_subplots

from ibe_core.figures import grid, palette
from ibe_core.mdp import Layout

MARK_COLOR = palette.role_color("mark")


def mark_states(fig: go.Figure, layout: Layout, marked: np.ndarray, slice_index: int = 0, col: int = 1,
                name: str = "changed", showlegend: bool = True) -> None:
    """Ring the cells of the slice's states where ``marked`` (bool, shape (S,)) holds, in panel ``col``."""
    states = layout.slice_states(slice_index)
    states = states[np.asarray(marked, dtype=bool)[states]]
    cells = layout.cells[states]
    fig.add_trace(
        go.Scatter(x=cells[:, 1], y=cells[:, 0], mode="markers", name=name, showlegend=showlegend,
                   legendgroup=name, marker={"symbol": "square-open", "size": 22, "color": MARK_COLOR,
                                             "line": {"width": 3}},
                   customdata=states, hovertemplate=f"state %{{customdata}}: {name}<extra></extra>"),
        row=1, col=col,
    )


def iterate_figure(layout: Layout, values: np.ndarray, policy: np.ndarray, changed: np.ndarray, title: str,
                   slice_index: int = 0, meanings: Mapping[str, str] | None = None,
                   value_label: str = "V_k") -> go.Figure:
    """One iterate on the grid: ``V_k`` as colour, greedy arrows, cells whose action just changed ringed.

    Parameters
    ----------
    values : ndarray of shape (S,)
    policy : int ndarray of shape (S,)
    changed : bool ndarray of shape (S,)
    """
    fig = grid.policy_figure(layout, [{"title": title, "values": values, "policy": policy}],
                             slice_index=slice_index, value_label=value_label, meanings=meanings)
    mark_states(fig, layout, changed, slice_index, name="action changed at this step")
    fig.update_layout(legend={"orientation": "h", "y": -0.12})
    return fig


def residual_figure(residuals: np.ndarray, contraction: np.ndarray, n_changed: np.ndarray, k: int,
                    tolerance: float | None = None, method: str = "vi") -> go.Figure:
    """Bellman residual per iteration on a log axis with the γ^k envelope, and the actions changed (bars).

    Parameters
    ----------
    residuals, contraction : ndarray of shape (K,)
    n_changed : int ndarray of shape (K,)
    k : int
        The iteration shown (a vertical line).
    tolerance : float, optional
        The stopping threshold ``tol (1 − γ)`` (a horizontal line).
    """
    steps = np.arange(len(residuals))
    fig = make_subplots(specs=[[{"secondary_y": True}]])
    fig.add_trace(go.Bar(x=steps, y=n_changed, name="states whose action changed",
                         marker_color=palette.translucent(MARK_COLOR, 0.35),
                         opacity=0.7), secondary_y=True)
    # Residuals can reach exactly 0 (a policy-iteration step that is already optimal): floor them for the log axis.
    floor = np.maximum(residuals, 1e-16)
    fig.add_trace(go.Scatter(x=steps, y=floor, mode="lines+markers", name="Bellman residual ‖TV_k − V_k‖∞",
                             line={"color": palette.role_color("value")}, marker={"size": 5}), secondary_y=False)
    if method == "vi":
        fig.add_trace(go.Scatter(x=steps, y=np.maximum(contraction, 1e-16), mode="lines", name="residual₀ · γᵏ",
                                 line={"color": palette.role_color("bound"), "dash": "dash"}), secondary_y=False)
    if tolerance is not None:
        fig.add_trace(go.Scatter(x=[0, max(len(steps) - 1, 1)], y=[tolerance, tolerance], mode="lines",
                                 name="stop at tol (1 − γ)",
                                 line={"color": palette.role_color("reference"), "dash": "dot"}),
                      secondary_y=False)
    fig.add_vline(x=k, line={"color": palette.NEUTRAL["dark"], "width": 1})
    fig.add_trace(go.Scatter(x=[k], y=[floor[k]], mode="markers", name=f"iteration {k}",
                             marker={"size": 12, "color": palette.role_color("selected"), "symbol": "circle-open",
                                     "line": {"width": 2}}),
                  secondary_y=False)
    fig.update_yaxes(type="log", title_text="residual", exponentformat="power", secondary_y=False)
    top = int(np.max(n_changed)) if len(n_changed) else 0
    fig.update_yaxes(title_text="actions changed", rangemode="tozero", showgrid=False, secondary_y=True,
                     dtick=max(1, int(np.ceil(top / 4))))
    fig.update_xaxes(title_text="policy-iteration step" if method == "pi" else "value-iteration sweep k")
    fig.update_layout(height=360, margin={"l": 60, "r": 60, "t": 30, "b": 40}, legend={"orientation": "h", "y": -0.25},
                      bargap=0.1)
    return fig


def values_figure(values: np.ndarray, k: int, labels: Sequence[str] | None = None) -> go.Figure:
    """Iterate values per state as bars (for environments without a grid picture)."""
    v = np.asarray(values, dtype=float)
    names = list(labels) if labels is not None else [f"s{s}" for s in range(v.size)]
    fig = go.Figure(go.Bar(x=names, y=v, marker_color=palette.role_color("value"), name=f"V_{k}"))
    fig.update_layout(height=320, title=f"values after step {k}", margin={"l": 50, "r": 10, "t": 50, "b": 80},
                      xaxis={"showticklabels": v.size <= 40})
    return fig
