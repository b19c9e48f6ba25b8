"""IBE Lab — the dashboard's entry point: page config, shared sidebar, navigation.

Run with ``streamlit run app.py``.  Pages live in ``app_pages/`` and are listed
here explicitly (``st.navigation`` does not discover them).  The folder is not
called ``pages/``: Streamlit treats a folder of that name as its older
folder-based multipage mode, and a fresh server would then answer a deep link
such as ``/robust`` by running that page alone, without this file's sidebar.
"""
from __future__ import annotations

import streamlit as st

from app_pages import _sidebar

PAGES = (
    ("app_pages/environment.py", "Environment", "🗺️"),
    ("app_pages/side_information.py", "Side information", "🧭"),
    ("app_pages/estimation.py", "Estimation", "📈"),
    ("app_pages/policy.py", "Policy", "🎯"),
    ("app_pages/robust.py", "Robust", "🛡️"),
    ("app_pages/experiments.py", "Experiments", "🧪"),
)


def main() -> None:
    st.set_page_config(page_title="IBE Lab", page_icon="🧪", layout="wide")
    _sidebar.init_state()
    page = st.navigation([st.Page(path, title=title, icon=icon) for path, title, icon in PAGES])
    _sidebar.render()
    page.run()


main()
