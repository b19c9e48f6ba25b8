"""The "Reproduce in Python" expander of every page: the page's settings as a script (``service.snippets``)."""
from __future__ import annotations

import streamlit as st

from ibe_core.service import snippets

EXPANDER = "🐍 Reproduce in Python"


def reproduce(page: str, cfg, **controls) -> None:
    """An expander with the script that prints the numbers this page shows for ``cfg`` and ``controls``."""
    with st.expander(EXPANDER):
        try:
            code = snippets.snippet(page, cfg.env, cfg.params, cfg.n, cfg.seed, controls)
        except ValueError as exc:
            st.caption(f"No script for this view: {exc}.")
            return
        st.caption("Run it in a terminal or a notebook (with this project installed): it makes the same calls "
                   "as this page and prints the numbers shown above, labelled as here.")
        st.code(code, language="python")
