"""Experiments page: the paper's sweeps for the chosen environment, their curves and the tidy CSV."""
from __future__ import annotations

import streamlit as st

from ibe_core import service
from ibe_core.figures import curves
from ui import cache, charts, links, sidebar

SIZE_CHOICES = list(links.EXP_SIZES)

sidebar.show("Experiments")
st.title("🧪 Experiments")
st.markdown(
    "Reproduce the paper's sweeps for the environment chosen in the sidebar: for every method, sample "
    "size n and run, draw n target transitions, learn a policy and judge it on the true target; the "
    "curves show the mean over runs with a 95 % band. The paper uses 20 runs and sizes up to 10,000; the "
    "defaults here are small so the page answers quickly — raise them for the real figure."
)
st.latex(r"\mathrm{perf}(\pi_n)=\frac1{|S|}\sum_s V^{\pi_n}_{P_t}(s),\qquad"
         r"\mathrm{perf}_R(\pi_n)=\frac1{|S|}\sum_s\min_{P\in\mathcal P_R(P_t)}V^{\pi_n}_{P}(s)")

with cache.user_errors():
    cfg = sidebar.settings()

titles = service.sweep_figures()
c1, c2 = st.columns([1, 2])
figure = c1.selectbox("figure", list(titles), key="exp_figure", format_func=titles.get,
                      on_change=sidebar.reset_sweep_methods)
spec = service.figure_spec(figure)
options, _ = service.figure_methods(figure)
sidebar.keep_valid("exp_methods", options)
methods = c2.multiselect("methods", options, key="exp_methods", format_func=service.method_label)
d1, d2, d3 = st.columns([2, 1, 1])
sizes = d1.multiselect("sample sizes n", SIZE_CHOICES, key="exp_sizes")
runs = d2.slider("runs", 1, 20, key="exp_runs")
radius = d3.slider("radius R (robust figures)", 0.0, 0.5, key="exp_radius", step=0.01,
                   disabled=spec.setting != "robust")

bar = st.progress(0.0, text="sweeping…")
with cache.user_errors():
    rows = cache.sweep_rows(cfg.env, cfg.params, figure, tuple(methods), tuple(sorted(sizes)), runs, cfg.seed,
                             radius, progress=lambda frac, text: bar.progress(frac, text=text))
bar.empty()

with cache.user_errors():
    if spec.metric == "bound":
        fig = curves.bound_curves_figure(rows, methods=[m for m in methods if m in service.ESTIMATORS] or None,
                                         setting=spec.setting, title=titles[figure])
    else:
        fig = curves.curves_figure(rows, spec.metric, methods=methods, setting=spec.setting,
                                   references=spec.references, title=titles[figure])
charts.show(fig, key="exp_curves")
st.download_button("Download the tidy results (CSV)", rows.to_csv(index=False),
                   file_name=f"fig{figure}_{cfg.env}.csv", mime="text/csv", key="exp_csv")
st.caption(f"{len(rows)} rows, one per (method, n, run); seed {cfg.seed}. Columns: {', '.join(rows.columns)}.")
