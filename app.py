"""IBE Lab — the dashboard's entry point: page config, shared sidebar, navigation.

Run with ``streamlit run app.py``.  Pages live in ``pages/`` and are listed
here explicitly (``st.navigation`` does not discover them).
"""
from __future__ import annotations

import streamlit as st

from pages import _sidebar

PAGES = (
    ("pages/environment.py", "Environment", "🗺️"),
    ("pages/side_information.py", "Side information", "🧭"),
    ("pages/estimation.py", "Estimation", "📈"),
    ("pages/policy.py", "Policy", "🎯"),
    ("pages/robust.py", "Robust", "🛡️"),
    ("pages/experiments.py", "Experiments", "🧪"),
)


def main() -> None:
    st.set_page_config(page_title="IBE Lab", page_icon="🧪", layout="wide")
    _sidebar.init_state()
    page = st.navigation([st.Page(path, title=title, icon=icon) for path, title, icon in PAGES])
    _sidebar.render()
    page.run()


main()
