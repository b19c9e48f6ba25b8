"""Environment page: the map, one pair's source vs target next-state law, and the TV gap per pair."""
from __future__ import annotations

import streamlit as st

from ibe_core import service
from ibe_core.figures.text import number
from ui import cache, charts, clicks, downloads, sidebar, snippets, uploads
from ui.figures import grid, kernels

# Gaps within this share of the largest count as "the same" (one colour on a heat map).
FLAT_TV = 0.01

sidebar.show("Environment")
st.title("🗺️ Environment")
env = st.session_state["env"]
if env == service.UPLOADED:
    how = "Here both kernels, the rewards and the discount are those of the uploaded file. "
elif service.is_physics(env):
    how = ("Here gymnasium's own physics moves the agent, discretised into cells; the target world has "
           "different physical constants (below). ")
elif cache.is_grid(env):
    how = ("In these grid worlds an action reaches the intended cell, the opposite cell or any other cell; "
           "source and target swap the weights α and 1 − α of the two heavy next states, and r_s, r_t set how "
           "concentrated each kernel is. ")
else:
    how = ("In these discretised control problems each action leads to two random states or anywhere else; "
           "source and target swap the weights α and 1 − α of the two heavy next states, and r_s, r_t set how "
           "concentrated each kernel is. ")
st.markdown(
    "A **source** world is known exactly; the **target** world has the same states, actions and rewards "
    "but moves the agent differently, and we only see a few of its transitions. " + how
    + "The gap between the two worlds at a state–action pair is the total-variation distance:"
)
st.latex(
    r"\mathrm{TV}\big(P_s(\cdot\mid s,a),\,P_t(\cdot\mid s,a)\big)"
    r"=\tfrac12\sum_{s'}\big|P_s(s'\mid s,a)-P_t(s'\mid s,a)\big|"
)

with st.expander("📂 Your own problem: upload one, or download this one"):
    uploads.problem_uploader()
    spot = st.container()
cfg, view = sidebar.page_context()
with spot:
    downloads.problem_and_sample(cfg)

cols = st.columns(5)
cols[0].metric("states |S|", view["n_states"])
cols[1].metric("actions |A|", view["n_actions"])
cols[2].metric("discount γ", f"{view['gamma']:.3g}")
cols[3].metric("mean TV(Ps, Pt)", f"{view['mean_tv']:.3f}")
cols[4].metric("rewards", f"{number(view['reward_min'], 'g')} … {number(view['reward_max'], 'g')}")
snippets.reproduce("environment", cfg)
if view["changes"]:
    st.markdown("**What changed physically** (source → target): " + "; ".join(view["changes"]) + ".")

states = list(range(view["n_states"]))
actions = list(range(view["n_actions"]))
sidebar.clamp("pair_state", states)
sidebar.clamp("pair_action", actions)
# The map takes the full width (cells sized from the grid, see figures.grid); a click on a cell selects its state.
pick = clicks.select_state("env_map", view["n_states"])
if view["layout"] is not None and grid.has_labels(view["layout"]):
    charts.show(grid.map_figure(view["layout"], title="Map (click a cell to look at its state)",
                                    meanings=view["meanings"], selected=st.session_state["pair_state"]),
                    key="env_map", on_select=pick, selection_mode="points", columns=view["layout"].shape[1])
elif view["layout"] is not None:
    charts.show(grid.value_map(view["layout"], view["state_reward"], "Reward by state (other dimensions "
                                   "averaged; click a cell to look at one of its states)", "R(s)",
                                   selected=st.session_state["pair_state"]),
                    key="env_map", on_select=pick, selection_mode="points", columns=view["layout"].shape[1])
else:
    st.info("This environment has no grid picture.")
if view["terminal_note"]:  # gymnasium's users expect holes and goals to end an episode
    st.caption(view["terminal_note"])
with st.container():
    st.subheader("One pair: where does the agent go next?")
    c1, c2 = st.columns(2)
    s = c1.selectbox("state s", states, key="pair_state", format_func=lambda i: view["state_labels"][i])
    a = c2.selectbox("action a", actions, key="pair_action", format_func=lambda i: view["action_names"][i])
    with cache.user_errors():
        rows = cache.kernel_rows(cfg.env, cfg.params, s, a)
    charts.show(
        kernels.distribution_bars(
            {"source Ps(·|s,a)": rows["source"], "target Pt(·|s,a)": rows["target"]},
            view["state_labels"],
            title=f"{view['state_labels'][s]}, action {view['action_names'][a]}: TV = {view['tv'][s][a]:.3f}",
        ),
        key="env_kernel",
    )
    st.caption(f"Reward R(s, a) = {number(rows['reward'], 'g')}, the same in both worlds.")

if view["max_tv"] - view["min_tv"] <= FLAT_TV * max(view["max_tv"], 1e-12):
    st.info(f"Every state–action pair has the same gap here, TV(Ps, Pt) ≈ {view['mean_tv']:.3f} (from "
            f"{view['min_tv']:.4f} to {view['max_tv']:.4f}): the shift moves the same share of probability at every "
            "pair, so a per-pair map would be one flat colour. Taxi's map is the one where the gap varies.")
else:
    charts.show(kernels.tv_heatmap(view["tv"], view["action_names"], view["state_labels"]), key="env_tv")
    if view["changes"] and view["layout"] is not None:
        charts.show(grid.value_map(view["layout"], view["tv"].mean(axis=1), "Gap by cell: TV(Ps, Pt) averaged over "
                                   "actions (and the dimensions not drawn)", "TV"),
                    key="env_tv_cells", columns=view["layout"].shape[1])
st.caption(
    f"Gaps range from {view['min_tv']:.3f} to {view['max_tv']:.3f}. A policy planned on the source alone is "
    "judged on the target; the other pages show how a few target samples plus side information close this gap."
)
