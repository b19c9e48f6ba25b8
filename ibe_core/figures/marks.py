"""Marks added to a finished figure: sample sizes a stopped sweep has not computed (pure; returns a copy)."""
from __future__ import annotations

import math
from collections.abc import Mapping

import plotly.graph_objects as go

from ibe_core.figures import palette

MISSING_COLOR = palette.NEUTRAL["dim"]


def _axis_x(fig: go.Figure, axis: str, n: float) -> float:
    # Shapes and annotations on a log axis are placed in log10 units.
    kind = getattr(fig.layout, axis.replace("x", "xaxis", 1)).type
    return math.log10(n) if kind == "log" else n


def mark_missing_sizes(fig: go.Figure, unfinished: Mapping[int, float]) -> go.Figure:
    """A copy of ``fig`` with a dotted vertical line at each unfinished n and a note at its top.

    ``unfinished``: n -> share of its cells finished (``service.unfinished_sizes``); a size with
    none is labelled "not computed", a partial one with its share.  Every x axis of the figure
    (one per panel) gets the lines.
    """
    out = go.Figure(fig)
    if not unfinished:
        return out
    axes = [name for name in out.layout if name.startswith("xaxis")] or ["xaxis"]
    for name in axes:
        axis = "x" + name.removeprefix("xaxis")
        anchor = getattr(out.layout, name).anchor or "y"
        anchor = anchor if anchor != "free" else "y"
        for n, share in sorted(unfinished.items()):
            x = _axis_x(out, axis, n)
            out.add_shape(type="line", xref=axis, yref=f"{anchor} domain", x0=x, x1=x, y0=0, y1=1,
                          line={"color": MISSING_COLOR, "width": 1.5, "dash": "dot"})
            text = "not computed" if share == 0 else f"{share:.0%} done"
            out.add_annotation(xref=axis, yref=f"{anchor} domain", x=x, y=1, yanchor="bottom", showarrow=False,
                               text=f"n = {n:g}: {text}", font={"size": 11, "color": MISSING_COLOR}, textangle=-30)
    return out
