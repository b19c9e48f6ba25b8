"""Planning page: (robust) value iteration sweep by sweep and policy iteration step by step."""
from __future__ import annotations

import time

import streamlit as st

from ibe_core import service
from ibe_core.figures.text import number
from ui import cache, charts, maths, sidebar, snippets
from ui.figures import planning as planning_figures

sidebar.show("Planning")
maths.keep(maths.PLANNING_DEFAULTS)
st.title("🧮 Planning")
st.markdown(
    "How does a plan come about? **Value iteration** applies the Bellman operator again and again; each "
    "sweep shrinks the distance to the optimum by at least the factor γ, so the residual falls below the "
    "dashed line γᵏ. **Policy iteration** evaluates a policy exactly, then switches every state to its "
    "best action, and stops after a handful of steps. With a radius R′ > 0 both plan against the worst "
    "kernel in the TV ball."
)
st.latex(r"V_{k+1}(s)=\max_a\Big[R(s,a)+\gamma\min_{q:\,\mathrm{TV}(q,P(\cdot|s,a))\le R'} q\cdot V_k\Big],"
         r"\qquad \|V_{k+1}-V^*\|_\infty\le\gamma\,\|V_k-V^*\|_\infty")

cfg, view = sidebar.page_context()

c = st.columns([1.4, 1, 1])
kernel = c[0].selectbox("plan on", list(maths.KERNEL_LABELS), key="plan_kernel", format_func=maths.KERNEL_LABELS.get)
method = c[1].radio("algorithm", ["vi", "pi"], key="plan_method", horizontal=True,
                    format_func={"vi": "value iteration", "pi": "policy iteration"}.get)
radius = c[2].slider("radius R′", 0.0, 0.5, key="plan_radius", step=0.01)

with cache.user_errors():
    res = maths.trace_view(cfg.env, cfg.params, cfg.n, cfg.seed, kernel, radius, method)

K = len(res["residuals"])
if st.session_state.get("plan_iter", 0) > K - 1:
    st.session_state["plan_iter"] = K - 1
s1, s2 = st.columns([5, 1])
k = s1.slider("iteration k", 0, max(K - 1, 1), key="plan_iter", disabled=K == 1)
k = min(k, K - 1)


def _play(last: int) -> None:
    # Before the next run draws the slider: it ends where the animation ends (the last iteration).
    st.session_state["_plan_play_from"] = st.session_state.get("plan_iter", 0)
    st.session_state["plan_iter"] = last


s2.button("▶ play", key="plan_play", help="Step through the iterations from the one shown.", on_click=_play,
          args=(K - 1,))
start = st.session_state.pop("_plan_play_from", None)
slice_index = 0
if view["layout"] is not None and len(view["slices"]) > 1:
    sidebar.clamp("policy_slice", list(range(len(view["slices"]))))
    slice_index = st.select_slider("states shown", list(range(len(view["slices"]))), key="policy_slice",
                                   format_func=lambda i: view["slices"][i])

metrics, grid_spot, curve_spot = st.empty(), st.empty(), st.empty()
tolerance = 1e-8 * (1 - res["gamma"])


def draw(step: int, tag: str = "") -> None:
    with metrics.container():
        m = st.columns(4)
        m[0].metric("iterations to certify", K, help="until ‖TV − V‖∞ ≤ tol (1 − γ), tol = 1e-8")
        m[1].metric(f"Bellman residual at k = {step}", f"{res['residuals'][step]:.2e}")
        m[2].metric("actions changed at this step", int(res["n_changed"][step]))
        m[3].metric("average V_k", number(res['values'][step].mean()))
    title = (f"{'sweep' if method == 'vi' else 'step'} {step}: V_k and its greedy actions"
             f" ({maths.KERNEL_LABELS[kernel]}, R′ = {radius:.2f})")
    if view["layout"] is None:
        fig = planning_figures.values_figure(res["values"][step], step, view["state_labels"])
    else:
        fig = planning_figures.iterate_figure(view["layout"], res["values"][step], res["policies"][step],
                                              res["changed"][step], title, slice_index=slice_index,
                                              meanings=view["meanings"])
    with grid_spot.container():
        charts.show(fig, key=f"plan_grid{tag}")
    with curve_spot.container():
        charts.show(planning_figures.residual_figure(res["residuals"], res["contraction"], res["n_changed"], step,
                                                     tolerance, method), key=f"plan_curve{tag}")


if start is not None and K > 1:
    # A short animation: at most 25 frames from the iteration shown to the last one (where the slider is).
    start = min(int(start), K - 1)
    stride = max(1, (K - 1 - start) // 25)
    for step in [*range(start, K - 1, stride), K - 1]:
        draw(step, tag=f"_{step}")
        time.sleep(0.15)
else:
    draw(k)
snippets.reproduce("planning", cfg, kernel=kernel, radius=radius, algorithm=method, k=k)
if not res["converged"]:
    st.warning("The iteration budget ran out before the certificate; the last values are approximate.")
st.caption(
    f"{service.method_label(kernel) if kernel != 'target' else 'True target'}; n = {cfg.n} samples (seed {cfg.seed}) "
    "for the estimates. Ringed cells changed their action at this step. Policy iteration evaluates each policy "
    "exactly, so its residual is that of the policy's own values."
)
