"""A pair's simplex slice as a ternary plot: the feasible region, likelihood level sets, the rows that matter.

Pure plotly (no Streamlit).  Input is the dict of
:func:`ibe_core.service.simplex_view`: barycentric points ``x`` of shape
``(3,)`` are drawn as ``a = x[0]``, ``b = x[1]``, ``c = x[2]`` on the axes
named after the slice's three next states.
"""
from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import plotly.graph_objects as go

from ibe_core.figures import palette

# The feasible set is where the constrained estimate lives: the estimate's colour, translucent.
REGION_COLOR = palette.translucent(palette.role_color("estimate"), 0.2)
REGION_LINE = palette.role_color("estimate")
LEVEL_COLOR = palette.role_color("reference")
# point name -> its role (colour and marker from the palette, as in the bars beside the simplex)
POINT_ROLES: dict[str, str] = {
    "source Ps": "source",
    "target Pt": "target",
    "vanilla MLE": "vanilla",
    "constrained MLE": "estimate",
}
# name -> (marker symbol, colour)
POINT_STYLE: dict[str, tuple[str, str]] = {
    name: (palette.role_style(role).symbol, palette.role_color(role)) for name, role in POINT_ROLES.items()
}


def _ternary(x: np.ndarray, **kwargs) -> go.Scatterternary:
    x = np.atleast_2d(np.asarray(x, dtype=float))
    return go.Scatterternary(a=x[:, 0], b=x[:, 1], c=x[:, 2], **kwargs)


def simplex_figure(view: Mapping, title: str = "") -> go.Figure:
    """Ternary plot of a :func:`service.simplex_view`.

    Traces, in order: the feasible region (a closed, filled polygon; absent
    when empty), one line per likelihood level set, then one marker per
    point that lies on or projects onto the slice.  A target outside the
    set is drawn hollow and its legend entry says "outside the set".

    Returns
    -------
    plotly Figure
    """
    labels = list(view["labels"])
    fig = go.Figure()
    region = np.asarray(view["region"], dtype=float)
    if len(region):
        closed = np.vstack([region, region[:1]])
        fig.add_trace(_ternary(closed, mode="lines", fill="toself", fillcolor=REGION_COLOR,
                               line={"color": REGION_LINE, "width": 2}, name="feasible set",
                               hoverinfo="skip"))
    levels = view.get("levels")
    if levels is not None:
        for k, (drop, curve) in enumerate(zip(levels.drops, levels.curves)):
            fig.add_trace(_ternary(curve, mode="lines", line={"color": LEVEL_COLOR, "width": 1, "dash": "dot"},
                                   name="log-likelihood − max = " + ", ".join(f"−{d:g}" for d in levels.drops),
                                   legendgroup="levels", showlegend=k == 0, connectgaps=False,
                                   hovertemplate=f"log-likelihood {-drop:g} below its maximum<extra></extra>"))
    for name, point in view["points"].items():
        if point is None:
            continue
        symbol, color = POINT_STYLE.get(name, ("circle", palette.NEUTRAL["dark"]))
        label = name if view["exact"].get(name) else f"{name} (projected)"
        hollow = name == "target Pt" and not view["inside"]
        if hollow:
            label += " — outside the set"
            symbol += "-open"
        fig.add_trace(_ternary(point, mode="markers", name=label,
                               marker={"symbol": symbol, "size": 14 if name == "target Pt" else 11,
                                       "color": color, "line": {"width": 1, "color": palette.NEUTRAL["ink"]}},
                               hovertemplate=f"{name}<br>{labels[0]} %{{a:.3f}}<br>{labels[1]} %{{b:.3f}}<br>"
                                             f"{labels[2]} %{{c:.3f}}<extra></extra>"))
    axis = {"min": 0, "linewidth": 1, "ticks": "outside", "tickformat": ".1f"}
    fig.update_layout(
        ternary={"sum": 1, "aaxis": {**axis, "title": {"text": labels[0]}},
                 "baxis": {**axis, "title": {"text": labels[1]}},
                 "caxis": {**axis, "title": {"text": labels[2]}}},
        title=title or None, height=520, margin={"l": 60, "r": 60, "t": 60 if title else 30, "b": 40},
        legend={"orientation": "h", "y": -0.08},
    )
    return fig
