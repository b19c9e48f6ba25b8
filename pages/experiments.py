"""Experiments page: the paper's sweeps and the studies beyond it for the chosen environment, their curves and CSV."""
from __future__ import annotations

import streamlit as st

from ibe_core import service
from ibe_core.figures import marks
from ui import cache, charts, links, query, sidebar, snippets, uploads
from ui.figures import figure_for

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

cfg, _ = sidebar.page_context()

titles = service.sweep_figures()
# The figures the paper draws for this environment come first; the others run the same study beyond the
# paper, and the studies (which the paper does not run) close the list.
own, nearest = service.paper_figures(cfg.env), service.nearest_figures(cfg.env)
order = nearest + [k for k in titles if k not in nearest and not service.is_study(k)] + \
    [k for k in titles if service.is_study(k)]
c1, c2 = st.columns([1, 2])
figure = c1.selectbox("figure", order, key="exp_figure", on_change=sidebar.reset_sweep_methods,
                      format_func=lambda k: titles[k] + ("" if k in own else " (beyond the paper)"))
spec = service.figure_spec(figure)
if spec.is_study:
    st.caption(f"Beyond the paper: {spec.beyond}")
elif figure not in own:
    drawn = ", ".join(sidebar.pretty(e) for e in spec.envs)
    here = query.markdown(sidebar.pretty(cfg.env, uploads.problem_name(st.session_state)))  # (a file name)
    st.caption(f"Fig. {figure} shows {drawn}; this is the same study on {here}.")
if not spec.is_study and spec.metric == "bound":
    st.caption("The bound drawn is γ·span(R)·max TV/(1 − γ)² (twice that for the evaluation error): γ·span(R) "
               "times the paper's formula, which has no reward scale.")
elif not spec.is_study and spec.metric != "tv_error":
    st.caption("Q-learning, FQI and IWFQI learn non-robust policies (judged robustly in the robust figures); FQI "
               "with fully grown trees is value iteration on the empirical kernel wherever pairs are observed.")
options = sidebar.offered_methods(cfg, service.figure_methods(figure)[0])
sidebar.keep_valid("exp_methods", options)
methods = c2.multiselect("methods", options, key="exp_methods", format_func=service.method_label,
                         help=f"At most {sidebar.READABLE_CURVES} curves keep the figure readable on a projector.")
d1, d2, d3 = st.columns([2, 1, 1])
sizes = d1.multiselect("sample sizes n", SIZE_CHOICES, key="exp_sizes")
runs = d2.slider("runs", 1, 20, key="exp_runs")
radius = d3.slider("radius R (robust figures)", 0.0, 0.5, key="exp_radius", step=0.01,
                   disabled=spec.setting not in ("robust", "both") or spec.x == "radius")

# A sweep a teacher can steer: every finished cell goes to this server's cell cache at once, so Stop keeps
# them, and a re-run, or more runs, sizes or methods, computes only the cells not computed before.
request = (cfg.env, cfg.params, figure, tuple(methods), tuple(sorted(sizes)), runs, cfg.seed, radius)
stopped = st.session_state.get("exp_stopped") == request
if not stopped:
    sidebar.forget_stop()  # a Stop holds for the request it stopped; any change computes again
with cache.user_errors():
    total = cache.sweep_total(figure, methods, sizes, runs)
if stopped:
    with cache.user_errors():
        rows = cache.sweep_cells(*request, only_cached=True)
    st.info(f"Stopped after {cache.cell_count(rows)} of {total} cells; the curves below use the finished ones.")
    st.button("▶ Continue (computes only the missing cells)", key="exp_continue", on_click=sidebar.forget_stop)
else:
    stop = st.empty()
    stop.button("⏹ Stop (keeps the finished cells)", key="exp_stop", on_click=sidebar.remember_stop, args=(request,))
    bar = st.progress(0.0, text=f"sweeping {total} cells…")
    watch = cache.SweepProgress(lambda frac, text: bar.progress(frac, text=text))
    with cache.user_errors():
        rows = cache.sweep_cells(*request, progress=watch)
    bar.empty()
    stop.empty()
    st.caption(watch.summary())
if rows.empty:
    st.warning("No cell is finished yet: press Continue to compute them.")
    st.stop()

shown = methods[: sidebar.PRESENT_CURVES] if charts.presenting() else methods
with cache.user_errors():
    fig = figure_for(spec, rows, methods=shown, title=titles[figure])
    unfinished = service.unfinished_sizes(rows, figure, methods, sizes, runs)
if unfinished:  # a stopped sweep: the sizes it has not finished are marked, not silently left out
    fig = marks.mark_missing_sizes(fig, unfinished)
charts.show(fig, key="exp_curves")
if unfinished:
    none = [f"{n:,}" for n, share in unfinished.items() if share == 0]
    part = [f"{n:,} ({share:.0%} of its cells)" for n, share in unfinished.items() if share > 0]
    st.caption("Not finished, marked by dotted lines: " + "; ".join(
        ([f"n = {', '.join(none)} not computed (no point drawn)"] if none else [])
        + ([f"n = {', '.join(part)} drawn from the finished runs only"] if part else []))
        + ". Continue computes the missing cells.")
if len(shown) < len(methods):
    st.caption(f"Presentation mode draws the first {len(shown)} of the {len(methods)} chosen methods.")
st.download_button("Download the tidy results (CSV)", service.table_csv(rows),
                   file_name=f"{figure if spec.is_study else f'fig{figure}'}_{cfg.env}.csv", mime="text/csv",
                   key="exp_csv")
st.caption(f"{len(rows)} rows, one per cell; seed {cfg.seed}. Columns: {', '.join(rows.columns)}.")
snippets.reproduce("experiments", cfg, figure=figure, methods=list(methods), sizes=sorted(sizes), runs=runs,
                   radius=radius)
