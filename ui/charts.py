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


def present_style(fig: go.Figure) -> go.Figure:
    """Larger fonts and thicker lines, in place (returns ``fig``); never on a shared figure."""
    fig.update_layout(font={"size": PRESENT_FONT}, title_font={"size": PRESENT_FONT + 4},
                      legend_font={"size": PRESENT_FONT - 2})
    fig.update_annotations(font_size=PRESENT_FONT)
    fig.update_traces(line_width=PRESENT_LINE, selector={"type": "scatter", "mode": "lines"})
    fig.update_traces(line_width=PRESENT_LINE, selector={"type": "scatter", "mode": "lines+markers"})
    fig.update_traces(marker_size=12, selector={"type": "scatter", "mode": "lines+markers"})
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
