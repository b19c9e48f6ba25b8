"""Policy page: greedy-action arrows over the target value, for an estimator's policy and two references."""
from __future__ import annotations

import streamlit as st

from ibe_core import service
from ibe_core.figures.text import number, signed
from ui import cache, charts, clicks, downloads, maths, query, sidebar, snippets, watch
from ui.figures import grid

sidebar.show("Policy")
st.title("🎯 Policy")
st.markdown(
    "Plan on the estimated kernel P̂, then deploy the policy in the **true target** world. Each arrow is "
    "the action the policy takes in that cell; the colour is the policy's value there on the target "
    "(yellow high, dark purple low). Beside it: the best possible policy (planned on the true target) and the "
    "policy planned on the source alone. The score of a policy is its state-average target value:"
)
st.latex(r"\pi_{\hat P}(s)=\arg\max_a\Big[R(s,a)+\gamma\sum_{s'}\hat P(s'\mid s,a)\,V_{\hat P}(s')\Big],"
         r"\qquad \mathrm{perf}(\pi)=\frac1{|S|}\sum_s V^{\pi}_{P_t}(s)")

cfg, view = sidebar.page_context()

methods = list(service.ESTIMATORS)
c1, c2 = st.columns([1, 1])
method = c1.selectbox("estimator", methods, key="policy_method", format_func=service.method_label)
slices = view["slices"]
slice_index = 0
if len(slices) > 1:
    sidebar.clamp("policy_slice", list(range(len(slices))))
    slice_index = c2.select_slider("states shown (other state dimensions fixed at)", list(range(len(slices))),
                                   key="policy_slice", format_func=lambda k: slices[k])

with cache.user_errors():
    res = cache.policy_view(cfg.env, cfg.params, method, cfg.n, cfg.seed)

panels = res["panels"]
labels = list(panels)
st.subheader("Target performance: average value over all states, in the true target")
cols = st.columns(len(labels) + 1)
best = panels["Target-optimal"]["performance"]
for col, label in zip(cols, labels):
    perf = panels[label]["performance"]
    col.metric(label, number(perf),
               delta=None if label == "Target-optimal" else f"{signed(perf - best)} vs optimum")
cols[-1].metric("same action as optimal", f"{100 * res['agreement']:.0f} %",
                help=f"Average TV(P̂, Pt) of this estimate: {res['tv_error']:.3f}")

downloads.estimate_and_policy(cfg, method)

stalled = [label for label in labels if not panels[label]["converged"]]
if stalled:
    st.warning(f"Planning stopped before its tolerance for: {', '.join(stalled)}; their values are approximate.")

if view["layout"] is None:
    st.info("This environment has no grid picture; the metrics above still compare the policies.")
else:
    d1, d2, d3 = st.columns([2, 2, 1])
    compare = d1.radio("compare the policies", list(sidebar.COMPARE), key="policy_compare", horizontal=True,
                       format_func=sidebar.COMPARE.get,
                       help="Side by side shrinks the cells of a wide grid; one at a time or stacked keeps them "
                            "large for projection (auto: side by side when the cells stay large).")
    if compare == "auto":
        side_cell = grid.cell_size(view["layout"].shape, across=len(labels))
        compare = "side" if side_cell >= grid.READABLE_CELL else "one"
    shown = labels
    if compare == "one":
        sidebar.clamp("policy_panel", list(range(len(labels))))
        shown = [labels[d2.radio("policy shown", list(range(len(labels))), key="policy_panel", horizontal=True,
                                 format_func=labels.__getitem__)]]
    values = d3.toggle("values in cells", key="policy_values")
    sidebar.clamp("pair_state", list(range(view["n_states"])))
    fig = grid.policy_figure(
        view["layout"],
        [{"title": label, **panels[label]} for label in shown],
        slice_index=slice_index,
        meanings=view["meanings"],
        stacked=compare == "stacked",
        show_values=values,
        selected=st.session_state["pair_state"],
    )
    # Side by side on a wide screen; on a phone (the sidebar's PHONE_CSS) the same maps stacked, drawn
    # for a phone's width: the server cannot know the screen, the browser picks one of the two.
    side = compare != "stacked" and len(shown) > 1
    with st.container(key="wide_only_policy" if side else None):
        charts.show(fig, key="policy_grid", on_select=clicks.select_state("policy_grid", view["n_states"]),
                    selection_mode="points", columns=view["layout"].shape[1])
    if side:
        phone = grid.policy_figure(view["layout"], [{"title": label, **panels[label]} for label in shown],
                                   slice_index=slice_index, meanings=view["meanings"], stacked=True,
                                   show_values=values, selected=st.session_state["pair_state"],
                                   width=sidebar.PHONE_WIDTH)
        with st.container(key="phone_only_policy"):
            charts.show(phone, key="policy_grid_phone", selection_mode="points", columns=view["layout"].shape[1],
                        on_select=clicks.select_state("policy_grid_phone", view["n_states"]))
    picked = st.session_state["pair_state"]
    glyphs = grid.action_glyphs(view["layout"])
    # (state labels and action names may come from an uploaded file: shown literally)
    chosen = query.markdown(view["state_labels"][picked])
    st.markdown(f"**Selected: {chosen}** (click a cell to choose another) — " + "; ".join(
        f"{label}: {query.markdown(view['action_names'][int(panels[label]['policy'][picked])])} "
        f"{glyphs[int(panels[label]['policy'][picked])]}, value {number(panels[label]['values'][picked])}"
        for label in labels))
    notes = [f"n = {cfg.n} target samples (seed {cfg.seed}); hover a cell for its state, action and value."]
    if view["meanings"]:
        notes.append("Cells: " + ", ".join(f"{k} {v}" for k, v in view["meanings"].items()) + ".")
    legend = grid.glyph_legend(view["layout"])
    if legend:
        notes.append(f"Non-move actions: {legend}.")
    if len(slices) > 1:
        note = f" ({view['slice_note']})" if view["slice_note"] else ""
        notes.append(f"Showing the states with {slices[slice_index]}{note}.")
    tied = {label: int(grid.tied_states(panels[label]["tied"]).sum()) for label in labels}
    if any(tied.values()):
        notes.append("◆ marks a state whose best actions tie on the kernel planned on (within twice the planning "
                     "tolerance): its arrow is the solver's pick among them, and another pick is just as good "
                     f"there — though not necessarily on the target. Tied states: {grid.tied_counts(tied)}.")
    notes.append("Change the budget n in the sidebar to see the estimator's policy approach the optimal one.")
    st.caption(" ".join(notes))

episode = watch.episode_section(cfg, view, method, res)
snippets.reproduce("policy", cfg, method=method, **episode)
maths.ab_policy_section(cfg, method, res, view)
