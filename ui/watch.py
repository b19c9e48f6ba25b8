"""Views in motion: one episode of a plan in both worlds (Policy page), one pair's estimate as n grows (Estimation).

Each section is one function a page calls with what it already knows; its
controls are settings like every other (defaults in ``ui.sidebar.DEFAULTS``,
carried by the link, ``ui.links``).  A core ``ValueError`` is shown and the
rest of the page goes on.  The numbers come from the service layer
(``cache.rollout_view``, ``cache.pair_convergence``), the figures from
``ibe_core.figures``.
"""
from __future__ import annotations

import streamlit as st

from ibe_core import service
from ibe_core.figures.text import number, signed
from ui import cache, charts, links, maths, sidebar
from ui.figures import kernels, rollout

#: Where an episode starts: the map's start cell, or the state selected on the page (a click on a map).
STARTS = {"start": "the map's start", "selected": "the selected state"}


def episode_section(cfg: sidebar.Settings, view: dict, method: str, res: dict) -> dict:
    """Policy page: one of the page's plans walked in the source and in the target, same start, same draws.

    Returns the episode's settings (``plan``, ``start``, ``steps``, ``episode_seed``), for the page's script.
    """
    st.subheader("Watch one episode")
    st.markdown(
        "The same plan, walked from the same start in the source and in the target with **the same random "
        "draw at every step** (one uniform number per step, turned into a next state by each world's own "
        "transition probabilities). Wherever the two walks part, the worlds moved the agent differently: that "
        "is the shift, in motion. Press ▶ or drag the step slider."
    )
    labels = list(res["panels"])
    plan, start, steps, seed = _episode_controls(view, labels)
    settings = {"plan": plan, "start": start, "steps": steps, "episode_seed": seed}
    with maths.section_errors():
        out = cache.rollout_view(cfg.env, cfg.params, method, cfg.n, cfg.seed, plan, start, steps, seed)
        episodes = out["episodes"]
        m = st.columns(3)
        m[0].metric("reward collected in the source", number(episodes["source"]["total"], ".2f"))
        m[1].metric("… in the target", number(episodes["target"]["total"], ".2f"),
                    delta=signed(episodes["target"]["total"] - episodes["source"]["total"], "+.2f"))
        m[2].metric("the walks part at step", "never" if out["parted"] is None else out["parted"])
        fig = rollout.episode_figure(episodes, view["layout"], view["state_labels"], view["action_names"],
                                     meanings=view["meanings"])
        charts.show(fig, key="policy_rollout")
        head = (f"{labels[plan]} from {view['state_labels'][start]}, {steps} steps, episode seed {seed}; the number "
                "beside the agent is the reward collected so far")
        st.caption(" ".join([head + (", the line its last moves." if view["layout"] is not None else "."),
                             *_episode_notes(cfg.env, view)]))
    return settings


def _episode_controls(view: dict, labels: list[str]) -> tuple[int, int, int, int]:
    """The episode's plan (index into ``labels``), start state, steps and seed, from its widgets."""
    sidebar.clamp("roll_plan", list(range(len(labels))))
    c = st.columns([3, 2, 2, 1])
    plan = c[0].radio("plan", list(range(len(labels))), key="roll_plan", format_func=labels.__getitem__,
                      horizontal=True)
    if view["start"] is not None:
        where = c[1].radio("start from", list(STARTS), key="roll_from", format_func=STARTS.get, horizontal=True)
    else:  # no start cell (Taxi, the control worlds): the state the page has selected
        where = "selected"
        c[1].caption("Starts from the selected state (a click on a map above, or the state s of the "
                     "Environment page).")
    steps = c[2].slider("steps", *links.ROLL_STEPS, key="roll_steps")
    sidebar.refuse_out_of_range("roll_seed", "episode seed", *sidebar.SEED_BOUNDS, sidebar.DEFAULTS["roll_seed"])
    seed = c[3].number_input("episode seed", key="roll_seed", step=1,
                             help="Seeds the uniform draws both walks share; another seed, another episode.")
    start = view["start"] if where == "start" else int(st.session_state["pair_state"])
    return int(plan), start, int(steps), int(seed)


def _episode_notes(env: str, view: dict) -> list[str]:
    """What a student needs to read the episode's picture right, for this world."""
    notes = []
    grid, physics = view["layout"] is not None, service.is_physics(env)
    if grid and len(view["slices"]) > 1:
        notes.append("Several states share a cell here (the dimensions the map does not draw): the agent stands "
                     "in its state's cell; hover it for the state.")
    if grid and not physics:
        notes.append("A line across the map is a jump: the paper's kernels give every state a small chance.")
    if grid and physics:
        notes.append("The absorbing terminal state (the episode's end in gymnasium) has no cell: an agent that "
                     "reaches it leaves the map and stays there.")
    if view["terminal_note"]:
        notes.append(view["terminal_note"])
    return notes


def pair_section(cfg: sidebar.Settings, view: dict, offered: list[str], s: int, a: int) -> dict:
    """Estimation page: the pair's next-state law at a chosen n, the chosen estimator and vanilla beside the target.

    Returns the scrubber's settings (``pair_method``, ``s``, ``a``, ``pair_n``), for the page's script.
    """
    st.subheader("One pair's estimate as its samples grow")
    st.markdown(
        "Draw n next states from the target row Pt(·|s, a) of the pair above, one after another, and estimate "
        "the row from them: slide n and watch the estimates settle on the target (the first bars). The side "
        "information holds an estimate near the source while the samples are few; vanilla follows the samples "
        "alone."
    )
    options = [m for m in offered if m != "vanilla"] or list(offered)
    sidebar.clamp("pair_method", options)
    c1, c2 = st.columns([1, 3])
    method = c1.selectbox("estimator", options, key="pair_method", format_func=service.method_label)
    n = c2.select_slider("samples n of this pair (the first n draws)", list(service.PAIR_SIZES), key="pair_n")
    settings = {"pair_method": method, "s": s, "a": a, "pair_n": n}
    with maths.section_errors():
        res = cache.pair_convergence(cfg.env, cfg.params, method, s, a, cfg.seed)
        k = list(res["sizes"]).index(n)
        label = service.method_label(method)
        rows = {"target Pt(·|s,a)": res["target"], "vanilla MLE": res["estimates"]["vanilla"][k],
                f"estimate: {label}": res["estimates"][method][k]}
        m = st.columns(3)
        m[0].metric(f"TV to the target, {label}", f"{res['tv'][method][k]:.3f}")
        m[1].metric("TV to the target, vanilla", f"{res['tv']['vanilla'][k]:.3f}")
        m[2].metric("TV of the source row (no samples)", f"{res['tv_source']:.3f}")
        charts.show(kernels.distribution_bars(rows, view["state_labels"], title=f"n = {n} samples of this pair"),
                    key="est_pair_bars")
        st.caption(f"The draws are nested: n = {n} uses the first {n} of the same {res['sizes'][-1]:,} draws "
                   f"(sampling seed {cfg.seed}), so a larger n adds samples. Only this pair has samples here, unlike "
                   "the curves above, which spread n over every pair.")
    return settings
