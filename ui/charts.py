"""Every figure goes to the page through ``show``: one plotly config and the presentation style.

Presentation mode (the sidebar's toggle, ``st.session_state["present"]``)
enlarges fonts and thickens lines for a projector; the camera button of
every chart saves an SVG for slides.
"""
from __future__ import annotations

import plotly.graph_objects as go
import streamlit as st

PRESENT_KEY = "present"
PRESENT_FONT = 20  # px, figure text in presentation mode (plotly's default is 12)
PRESENT_LINE = 4  # px, curve width in presentation mode


def config(name: str) -> dict:
    """Plotly options: the camera button saves an SVG named after the chart; no plotly logo."""
    return {"toImageButtonOptions": {"format": "svg", "filename": f"ibe_lab_{name}"}, "displaylogo": False}


def presenting() -> bool:
    return bool(st.session_state.get(PRESENT_KEY, False))


PRESENT_MARKER = 1.6  # marker size factor of a data curve's points in presentation mode


def is_band(trace) -> bool:
    """A filled area (a confidence band, a feasible region): not a curve, so presentation mode leaves it alone."""
    return getattr(trace, "fill", None) not in (None, "none")


def is_data_line(trace) -> bool:
    """A drawn curve: a scatter-family trace whose mode has lines, not a band, and not an invisible (width 0) line."""
    if not trace.type.startswith("scatter") or is_band(trace) or "lines" not in (trace.mode or "lines"):
        return False
    width = trace.line.width if trace.line is not None else None
    return width is None or width > 0


def present_style(fig: go.Figure) -> go.Figure:
    """Larger fonts, thicker data curves and larger curve markers, in place (returns ``fig``).

    Bands and filled regions (:func:`is_band`), bars, heat maps and shapes keep their style, so a
    band never gains an outline that reads as another curve.  Never on a shared figure.
    """
    fig.update_layout(font={"size": PRESENT_FONT}, title_font={"size": PRESENT_FONT + 4},
                      legend_font={"size": PRESENT_FONT - 2})
    fig.update_annotations(font_size=PRESENT_FONT)
    for trace in fig.data:
        if not is_data_line(trace):
            continue
        width = trace.line.width if trace.line.width is not None else 2
        trace.line.width = max(PRESENT_LINE, 2 * width)
        if "markers" in (trace.mode or "") and trace.marker is not None:
            size = trace.marker.size if isinstance(trace.marker.size, (int, float)) else 6
            trace.marker.size = PRESENT_MARKER * size
    return fig


# A grid with more columns than this has cells too small for their glyphs on a phone (see BASE_CSS in sidebar).
PHONE_COLUMNS = 8


def show(fig: go.Figure, key: str, columns: int = 0, **kwargs):
    """``st.plotly_chart`` with the shared config, styled for presentation when the toggle is on.

    ``columns``: the grid's width in cells, for maps; a wide grid's glyphs are hidden on a phone
    (the colours and the hover stay), since the server cannot know the screen is narrow.
    """
    if presenting():
        fig = present_style(go.Figure(fig))  # a copy: the figure may be shared (see ui.figures)
    if columns > PHONE_COLUMNS:
        with st.container(key=f"wide_grid_{key}"):
            return st.plotly_chart(fig, key=key, config=config(key), **kwargs)
    return st.plotly_chart(fig, key=key, config=config(key), **kwargs)
