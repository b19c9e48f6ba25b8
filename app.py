"""IBE Lab — the entry page (the lesson) of the dashboard.

Run with ``streamlit run app.py``.  The other pages live in ``pages/`` and
Streamlit runs them in its folder mode: a page file may run on its own (a
fresh server's first request to ``/robust`` does), so every page, this one
included, sets itself up with ``ui.sidebar.show``.
"""
from __future__ import annotations

import streamlit as st

from ui import lesson, sidebar

sidebar.show("Lesson")
st.title("🧪 IBE Lab")
st.markdown(
    "A policy trained in one world (the **source**) is deployed in another (the **target**) that moves the "
    "agent differently and is seen only through a few sampled transitions. IBE Lab walks through the "
    "remedy of the paper *Robust Policy Adaptation in Markov Decision Processes under Environmental "
    "Shift*: estimate the target's transition kernel by maximum likelihood *constrained by side "
    "information* about how the two worlds relate, then plan on that estimate — plainly or robustly."
)
st.latex(r"\hat P=\arg\max_{P\in\mathcal C}\ \sum_{s,a,s'} n(s,a,s')\,\log P(s'\mid s,a),"
         r"\qquad \mathcal C=\{P:\ \text{side information holds}\}")
st.markdown("Follow the pages in order; the sidebar's settings are shared by all of them.")
lesson.show()
for path, label, icon in sidebar.PAGES[1:]:
    st.page_link(path, label=label, icon=icon)
st.caption(
    "Environment: the two worlds and their gap. Side information: what a constraint does to one estimate. "
    "Estimation: error against the number of samples. Policy: the plans that result. Planning: how value and "
    "policy iteration reach a plan, step by step. Robust: planning against the worst kernel near the estimate. "
    "Experiments: the paper's sweeps."
)
