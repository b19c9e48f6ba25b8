"""What robustness does: the adversary at one pair, the price-of-robustness curve, two policies side by side.

Pure plotly (no Streamlit).  Inputs are the outputs of
:func:`ibe_core.service.adversary_view` and :func:`ibe_core.service.price_of_robustness`.
"""
from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import pandas as pd
import plotly.graph_objects as go
from plotly.subplots import make_subplots

from ibe_core.figures import grid, palette
from ibe_core.figures.kernels import axis_names
from ibe_core.figures.planning import mark_states
from ibe_core.mdp import Layout


def adversary_figure(view: Mapping) -> go.Figure:
    """Nominal and worst-case rows of one pair over the next states ranked by V, the mass moved, and V.

    Bars: nominal row, worst-case row; a red bar below zero is the mass taken
    from a state, the receiver's gain is the difference of its two bars.  The
    line (right axis) is V, decreasing from left to right.
    """
    x = axis_names(view["labels"])
    fig = make_subplots(specs=[[{"secondary_y": True}]])
    fig.add_trace(go.Bar(x=x, y=view["nominal"], name="nominal row P̂(·|s,a)",
                         marker=palette.bar_marker("estimate")))
    fig.add_trace(go.Bar(x=x, y=view["worst"], name="worst case in the TV ball",
                         marker=palette.bar_marker("worst")))
    fig.add_trace(go.Bar(x=x, y=-np.asarray(view["removed"]), name="mass taken away",
                         marker_color=palette.translucent(palette.role_color("worst"), 0.4)))
    fig.add_trace(go.Scatter(x=x, y=view["values"], mode="lines+markers", name="V (robust value)",
                             line={"color": palette.role_color("value"), "dash": "dot"}), secondary_y=True)
    fig.update_yaxes(title_text="probability", secondary_y=False)
    fig.update_yaxes(title_text="V", showgrid=False, secondary_y=True)
    fig.update_layout(
        barmode="group", height=400, margin={"l": 60, "r": 60, "t": 60, "b": 100},
        title=(f"{view['state']}, action {view['action']}: the adversary moves {view['moved']:.3f} of mass onto "
               f"{view['receiver']}"),
        legend={"orientation": "h", "y": -0.35},
    )
    return fig


SET_DASH = {"tv": None, "kl": "dash", "chi2": "dot"}
SET_NAMES = {"tv": "TV", "kl": "KL", "chi2": "χ²"}


def price_figure(rows: pd.DataFrame, tv_mean: float, tv_max: float, train_radius: float | None = None,
                 column: str = "robust") -> go.Figure:
    """Target value of the policy trained at R′, against R′, one line per method and uncertainty set.

    Parameters
    ----------
    rows : DataFrame of :func:`service.price_of_robustness` (several sets concatenated, told
        apart by the ``set`` column: one dash per set, the method's colour)
    column : "robust" or "nominal"
    train_radius : float, optional
        The R′ the rest of the page uses (a vertical line).
    """
    fig = go.Figure()
    sets = list(dict.fromkeys(rows["set"])) if "set" in rows else ["tv"]
    for (label, kind), part in rows.assign(set=rows.get("set", "tv")).groupby(["policy", "set"], sort=False):
        target = label == "Target-optimal"
        dash = SET_DASH.get(kind) if len(sets) > 1 else ("dash" if target else None)
        name = label if len(sets) == 1 else f"{label} · {SET_NAMES.get(kind, kind)}"
        fig.add_trace(go.Scatter(x=part["radius"], y=part[column], mode="lines+markers", name=name,
                                 line={"color": part["color"].iloc[0], "dash": dash,
                                       "width": 3 if target else 2},
                                 marker={"size": 5, "symbol": "star" if target else "circle"}))
    fig.add_vline(x=tv_mean, line={"color": palette.NEUTRAL["mid"], "dash": "dot"}, annotation_text="mean TV(Ps, Pt)",
                  annotation_position="top right")
    fig.add_vline(x=tv_max, line={"color": palette.NEUTRAL["light"], "dash": "dot"}, annotation_text="max TV(Ps, Pt)",
                  annotation_position="bottom right")
    if train_radius is not None:
        fig.add_vline(x=train_radius, line={"color": palette.NEUTRAL["dark"], "width": 1})
    what = "robust target value at R" if column == "robust" else "target value (nominal)"
    axis = "training radius R′" if sets == ["tv"] else "training radius R′ (in each set's own divergence)"
    fig.update_layout(xaxis_title=axis, yaxis_title=what, height=420 + 20 * (len(sets) - 1),
                      margin={"l": 60, "r": 10, "t": 30, "b": 40}, legend={"orientation": "h", "y": -0.2})
    return fig


def certificate_figure(table: pd.DataFrame) -> go.Figure:
    """The certified lower bound beside the true target value, one pair of bars per policy.

    ``table`` is :func:`ibe_core.service.policy.certificate_table`; a policy whose radius
    does not cover the target on every pair (the bound's assumption fails) is marked.
    """
    x = axis_names(list(table["policy"]))
    fig = go.Figure()
    fig.add_trace(go.Bar(x=x, y=table["certified lower bound"], name="certified lower bound",
                         marker={"color": list(table["color"]), "pattern": {"shape": "/"}}))
    fig.add_trace(go.Bar(x=x, y=table["target value"], name="true target value",
                         marker_color=palette.role_color("value")))
    broken = ~table["assumption holds"].astype(bool)
    if broken.any():
        fig.add_trace(go.Scatter(x=[v for v, b in zip(x, broken) if b], y=table["target value"][broken],
                                 mode="markers", name="radius misses Pt somewhere (no guarantee)",
                                 marker={"symbol": "x", "size": 14, "color": palette.role_color("mark")}))
    fig.update_layout(barmode="group", height=380, yaxis_title="state-average value",
                      margin={"l": 60, "r": 10, "t": 30, "b": 100}, legend={"orientation": "h", "y": -0.35})
    return fig


def policy_pair_figure(layout: Layout, left: Mapping, right: Mapping, slice_index: int = 0,
                       meanings: Mapping[str, str] | None = None, value_label: str = "value on target") -> go.Figure:
    """Two policies' arrows over their values, side by side, with the cells where they act differently ringed.

    ``left`` and ``right`` are panels as for :func:`grid.policy_figure` (``title``, ``values``, ``policy``).
    """
    fig = grid.policy_figure(layout, [left, right], slice_index=slice_index, meanings=meanings,
                             value_label=value_label)
    differ = np.asarray(left["policy"]) != np.asarray(right["policy"])
    for col in (1, 2):
        mark_states(fig, layout, differ, slice_index, col=col, name="different action", showlegend=col == 1)
    fig.update_layout(legend={"orientation": "h", "y": -0.12})
    return fig
