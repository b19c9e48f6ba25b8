"""Estimation page: TV error vs sample size per estimator (Fig. 2) and the Cramér–Rao / FIM view."""
from __future__ import annotations

import streamlit as st

from ibe_core import service
from ui import cache, charts, links, sidebar, snippets, watch
from ui.figures import figure_for, kernels

SIZE_CHOICES = list(links.EST_SIZES)

sidebar.show("Estimation")
st.title("📈 Estimation")
st.markdown(
    "How close does each estimator get to the true target kernel as target samples accumulate? For every "
    "sample budget n and independent run we draw n transitions, estimate the kernel and average the "
    "total-variation error over all state–action pairs; the band is the 95 % confidence interval over "
    "runs (paper, Fig. 2). The dashed line is the source kernel itself, i.e. ignoring the samples."
)
st.latex(
    r"\overline{\mathrm{TV}}(n)=\frac{1}{|S||A|}\sum_{s,a}"
    r"\mathrm{TV}\big(\hat P_n(\cdot\mid s,a),\,P_t(\cdot\mid s,a)\big)"
)

cfg, view = sidebar.page_context()

offered = sidebar.offered_methods(cfg, list(service.ESTIMATORS))
sidebar.keep_valid("est_methods", offered)
c1, c2, c3 = st.columns([2, 2, 1])
methods = c1.multiselect("estimators", offered, key="est_methods", format_func=service.method_label)
sizes = c2.multiselect("sample budgets n", SIZE_CHOICES, key="est_sizes")
runs = c3.slider("runs", 1, 20, key="est_runs")

bar = st.progress(0.0, text="estimating…")
with cache.user_errors():
    rows = cache.tv_error_runs(cfg.env, cfg.params, tuple(methods), tuple(sorted(sizes)), runs, cfg.seed,
                                progress=lambda frac, text: bar.progress(frac, text=text))
bar.empty()

with cache.user_errors():
    fig = figure_for(service.figure_spec(2), rows,
                     methods=methods[: sidebar.PRESENT_CURVES] if charts.presenting() else methods,
                     title=f"TV error vs n, {runs} run{'s' if runs != 1 else ''}")
charts.show(fig, key="est_curves")
pairs = view["n_states"] * view["n_actions"]
if sizes and max(sizes) < 5 * pairs:
    st.caption(f"n is the total over all |S|·|A| = {pairs} state–action pairs, so n = {max(sizes)} gives about "
               f"{max(sizes) / pairs:.2g} samples per pair: most pairs have none (the estimate is the source or "
               "uniform prior there) or one. A single sample pulls a constrained estimate away from the source, "
               "so with this few samples per pair the average error can rise with n before it falls.")
st.download_button("Download these runs (CSV)", service.table_csv(rows), file_name=f"tv_error_{cfg.env}.csv",
                   mime="text/csv", key="est_csv")

st.header("How much can side information help? (Cramér–Rao)")
st.markdown(
    "No unbiased estimator of p = Pt(·|s, a) from n samples can have variances below the Cramér–Rao bound. "
    "Knowing a moment of the next-state law (here: the mean of the first feature) lowers that bound "
    "(paper, Thm 3):"
)
st.latex(r"C_{ii}=\tfrac1n\big(p_i-p_i^2\big)\ \ \text{(simplex only)}\qquad "
         r"C_{ii}=\tfrac1n\big(p_i-v_i\,p_i^2\big),\ v_i\ge 1\ \ \text{(with a known mean)}")
states = list(range(view["n_states"]))
actions = list(range(view["n_actions"]))
sidebar.clamp("pair_state", states)
sidebar.clamp("pair_action", actions)
d1, d2, d3 = st.columns(3)
s = d1.selectbox("state s", states, key="pair_state", format_func=lambda i: view["state_labels"][i])
a = d2.selectbox("action a", actions, key="pair_action", format_func=lambda i: view["action_names"][i])
n_crb = d3.select_slider("samples n of this pair", list(links.CRB_SIZES), key="crb_n")
with cache.user_errors():
    crb = cache.cramer_rao_view(cfg.env, cfg.params, s, a, n_crb)
left, right = st.columns(2)
with left:
    charts.show(
        kernels.cramer_rao_figure(
            {"simplex only": crb["plain"], f"known mean of '{crb['feature']}'": crb["moment"]}, crb["states"],
        ),
        key="est_crb",
    )
    drawn = len(crb["states"])
    if drawn < view["n_states"]:
        st.caption(f"The bars show the {drawn} likeliest of the {view['n_states']} next states; the legend's "
                   f"traces sum those bars ({crb['plain'].sum():.4g} without, {crb['moment'].sum():.4g} with the "
                   f"moment). Over all {view['n_states']} next states the trace is {crb['trace_plain']:.4g} "
                   f"without and {crb['trace_moment']:.4g} with the moment.")
    else:
        st.caption(f"Trace (sum of variance bounds, as in the legend): {crb['trace_plain']:.4g} without, "
                   f"{crb['trace_moment']:.4g} with the moment.")
with right:
    c_1 = st.slider("prior: mean of the next state x ∈ [0, 1] is at most", 0.05, 0.5, key="fim_mean_bound",
                    step=0.05, help=f"The prior also says E[x²] ≤ {service.FIM_SECOND_MOMENT_BOUND}. The uniform "
                                    "law has E[x] = 0.5 and E[x²] ≈ 0.35, so smaller bounds carry information.")
    with cache.user_errors():
        fim = cache.fim_view(tuple(SIZE_CHOICES), c_1)
    st.metric("information gained from the prior", f"× {fim['gain']:.2f}",
              help="trace J with the prior divided by trace J without; the same for every n")
    charts.show(figure_for(service.FIM_FIGURE, fim["rows"]), key="est_fim")
    st.caption("Worst-case Fisher information min trace J(p) = min n Σ 1/p_j over laws p on 10 points, "
               f"without and with the prior E[x] ≤ c, E[x²] ≤ {service.FIM_SECOND_MOMENT_BOUND} (App. E.3; "
               f"c = {service.FIM_MEAN_BOUND} gives Fig. 11 of the command line). "
               "More information means a lower achievable variance.")
scrubber = watch.pair_section(cfg, view, offered, s, a)
snippets.reproduce("estimation", cfg, methods=list(methods), sizes=sorted(sizes), runs=runs,
                   fim_sizes=tuple(SIZE_CHOICES), mean_bound=c_1, **scrubber)
