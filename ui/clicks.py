"""Clicking a map cell selects its state: an ``on_select`` callback for ``st.plotly_chart``.

The grid figures carry the state of each cell as ``customdata`` of their
glyph layer (``ibe_core.figures.grid``); a click there puts that state in
the settings key the page's per-state views read (``pair_state``).  The
callback runs before the page does, so the new figure already frames it.
"""
from __future__ import annotations

from collections.abc import Callable

import streamlit as st


def clicked_state(event, n_states: int) -> int | None:
    """The state of the first clicked point that carries one (``None`` if the click carried none)."""
    try:
        points = event["selection"]["points"]
    except (KeyError, TypeError):
        return None
    for point in points or []:
        value = point.get("customdata") if hasattr(point, "get") else None
        if isinstance(value, (list, tuple)):
            value = value[0] if value else None
        try:
            state = int(value)
        except (TypeError, ValueError):
            continue
        if 0 <= state < n_states:
            return state
    return None


def select_state(chart_key: str, n_states: int, state_key: str = "pair_state") -> Callable[[], None]:
    """A callback for ``st.plotly_chart(..., key=chart_key, on_select=...)`` that stores the clicked state."""

    def callback() -> None:
        state = clicked_state(st.session_state.get(chart_key), n_states)
        if state is not None:
            st.session_state[state_key] = state

    return callback
