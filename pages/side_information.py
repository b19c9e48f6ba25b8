"""Side-information page: what a constraint does to one pair's estimate."""
from __future__ import annotations

import streamlit as st

from ibe_core import service
from ibe_core.figures.text import signed
from ui import cache, charts, maths, sidebar, snippets
from ui.figures import kernels

sidebar.show("Side information")
st.title("🧭 Side information")
st.markdown(
    "With few target samples the plain maximum-likelihood estimate is noisy. Side information — something "
    "known about how the target relates to the source — restricts where the estimate may lie: the "
    "**information-based estimator (IBE)** maximises the likelihood of the observed next-state counts "
    "n_j only over kernels that satisfy it. The *oracle* uses the true values (as in the paper); you can "
    "loosen it, or mis-specify it (scale the bounds down) so that the true target may fall outside."
)
st.latex(
    r"\hat P(\cdot\mid s,a)=\arg\max_{p\in\Delta(S)}\sum_j n_j\log p_j\ \ \text{s.t.}\ "
    r"\|p-P_s\|_1\le d\ \ \text{or}\ \ |\Phi^\top p-\Phi^\top P_s|\le\delta\ \ \text{or}\ \ p_j\le B\,P_{s,j}"
)

cfg, view = sidebar.page_context()
with cache.user_errors():
    maps = cache.feature_maps(cfg.env, cfg.params)

c1, c2, c3 = st.columns([1.2, 1, 1])
kind = c1.selectbox("kind of side information", list(service.KIND_LABELS), key="si_kind",
                    format_func=service.KIND_LABELS.get)
sidebar.clamp("si_feature_map", maps)
feature_map = c1.selectbox("feature map Φ (moment only)", maps, key="si_feature_map",
                           disabled=kind != "moment",
                           help="Which state features' expected values are bounded.")
mode = c2.radio("how good is it?", list(service.SIDE_INFO_MODES), key="si_mode",
                captions=["the true bound", "bound × (1 + slack)", "bound × factor"])
if mode == "loosened":
    amount = c2.slider("slack", 0.0, 2.0, key="si_slack", step=0.05)
elif mode == "mis-specified":
    amount = c2.slider("factor (below 1: too tight)", 0.05, 1.5, key="si_factor", step=0.05)
else:
    amount = 0.0
states = list(range(view["n_states"]))
actions = list(range(view["n_actions"]))
sidebar.clamp("pair_state", states)
sidebar.clamp("pair_action", actions)
s = c3.selectbox("state s", states, key="pair_state", format_func=lambda i: view["state_labels"][i])
a = c3.selectbox("action a", actions, key="pair_action", format_func=lambda i: view["action_names"][i])

with cache.user_errors():
    res = cache.side_info_view(cfg.env, cfg.params, kind, feature_map, mode, amount, cfg.n, cfg.seed, s, a)

m = st.columns(4)
m[0].metric("true target inside the set?", "yes" if res["inside"] else "no")
m[1].metric("samples of this pair", res["pair_samples"], help=f"out of n = {cfg.n} in all")
m[2].metric("TV to target, vanilla", f"{res['tv_vanilla']:.3f}")
m[3].metric("TV to target, constrained", f"{res['tv_constrained']:.3f}",
            delta=signed(res['tv_constrained'] - res['tv_vanilla']), delta_color="inverse")
snippets.reproduce("side_information", cfg, kind=kind, feature_map=feature_map, mode=mode, amount=amount, s=s, a=a)

charts.show(
    kernels.distribution_bars(res["rows"], view["state_labels"],
                              title=f"{view['state_labels'][s]}, action {view['action_names'][a]}"),
    key="si_bars",
)
st.caption(
    f"Over all pairs: average TV to the target {res['mean_tv_vanilla']:.3f} (vanilla) vs "
    f"{res['mean_tv_constrained']:.3f} (constrained); the true target satisfies the constraint at "
    f"{100 * res['inside_share']:.0f} % of the pairs. Pairs without samples fall back to the source "
    "(constrained) or to the uniform law (vanilla)."
)

maths.keep()
maths.simplex_section(cfg, view, kind, feature_map, mode, amount, s, a)
