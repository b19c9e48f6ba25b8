"""Streamlit side of the "see the mathematics" views: cached calls, page sections, A/B pinning.

Each section is one function a page calls with what it already knows (the
sidebar settings and its own controls).  A section that meets a ``ValueError``
shows it with ``st.error`` and returns, so the rest of the page stays usable.
Nothing numerical lives here: the numbers come from the service layer's
maths views, the figures from ``ibe_core.figures``.
"""
from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import streamlit as st

from ibe_core import service
from ibe_core.service import maths as views
from ui import cache, charts
from ui.figures import grid, robustness, simplex

_data = st.cache_data(show_spinner=False, max_entries=128)

# Settings of these sections (kept across pages like the sidebar's, see ``keep``).
DEFAULTS: dict[str, object] = {
    "si_world": "pair",
    "adv_kernel": "density_local",
    "adv_state": 0,
    "adv_action": 0,
    "price_methods": list(service.ESTIMATORS),
    "price_column": "robust",
    "price_show": False,
    "robust_method": "density_local",
}
PLANNING_DEFAULTS: dict[str, object] = {"plan_kernel": "target", "plan_method": "vi", "plan_radius": 0.0,
                                        "plan_iter": 0}
WORLD_LABELS = {"pair": "a slice of this pair", "teaching": "the three-state teaching world"}
KERNEL_LABELS = {views.TARGET: "the true target", **{m: service.method_label(m) for m in service.ESTIMATORS}}


def keep(defaults: dict[str, object] = DEFAULTS) -> None:
    """Fill in missing settings and re-assign the others (Streamlit drops undrawn widgets' state).

    Call it once per run, before the sections draw their widgets.
    """
    state = st.session_state
    for key, value in defaults.items():
        state[key] = state[key] if key in state else (list(value) if isinstance(value, list) else value)


@contextmanager
def section_errors() -> Iterator[None]:
    """Show a core ``ValueError`` as ``st.error`` and carry on with the rest of the page."""
    try:
        yield
    except ValueError as exc:
        st.error(str(exc))


# --------------------------------------------------------------------------- cached calls
@_data
def default_states(env, params, s, a, world):
    return views.default_states(env, params, s, a, world)


@_data
def simplex_view(env, params, kind, feature_map, mode, amount, n, seed, s, a, states, world):
    return views.simplex_view(env, params, kind, feature_map, mode, amount, n, seed, s, a, states, world)


def _given(env, params, n, seed, kernel):
    return None if kernel == views.TARGET else cache.estimate(env, params, n, seed, kernel)


@_data
def adversary_view(env, params, n, seed, kernel, radius, s, a):
    return views.adversary_view(env, params, n, seed, kernel, radius, s, a,
                                given=_given(env, params, n, seed, kernel))


@_data
def price_training(env, params, n, seed, methods):
    given = {m: cache.estimate(env, params, n, seed, m) for m in methods}
    return views.robust_policies_over_radii(env, params, n, seed, methods, given=given)


@_data
def price_of_robustness(env, params, n, seed, methods, eval_radius):
    # Training is its own entry: a new R re-evaluates only, a new R′ touches nothing.
    return views.price_of_robustness(env, params, price_training(env, params, n, seed, methods), eval_radius)


@_data
def robust_vs_plain(env, params, n, seed, method, train_radius, eval_radius):
    return views.robust_vs_plain(env, params, n, seed, method, train_radius, eval_radius,
                                 given=cache.estimate(env, params, n, seed, method))


@_data
def trace_view(env, params, n, seed, kernel, radius, method):
    return views.trace_view(env, params, n, seed, kernel, radius, method, given=_given(env, params, n, seed, kernel))


# --------------------------------------------------------------------------- side information on a simplex
def _corner_widgets(view_env: dict, cfg, s: int, a: int, world: str) -> tuple[int, int, int]:
    """Three next-state pickers, reset to the default corners when the pair or world changes."""
    if world == views.TEACHING:
        return 0, 1, 2
    labels = view_env["state_labels"]
    options = list(range(len(labels)))
    owner = (cfg.env, cfg.params, s, a)
    corner_keys = [f"si_corner_{i}" for i in range(3)]
    # A new pair, or corners forgotten while another page ran: start from the default corners.
    if st.session_state.get("si_corners_for") != owner or any(k not in st.session_state for k in corner_keys):
        st.session_state["si_corners_for"] = owner
        for i, j in enumerate(default_states(cfg.env, cfg.params, s, a, world)):
            st.session_state[f"si_corner_{i}"] = j
    cols = st.columns(3)
    picked = []
    for i, col in enumerate(cols):
        key = f"si_corner_{i}"
        if st.session_state.get(key) not in options:
            st.session_state[key] = options[min(i, len(options) - 1)]
        picked.append(col.selectbox(f"corner {i + 1}", options, key=key, format_func=lambda j: labels[j]))
    return tuple(picked)


def simplex_section(cfg, view_env: dict, kind: str, feature_map: str, mode: str, amount: float, s: int, a: int) -> None:
    """The feasible set on a ternary plot, with the counts, bounds and estimates of the pair in a table."""
    st.subheader("The feasible set, drawn")
    st.markdown(
        "A distribution over three next states is a point of a triangle. Fix every other coordinate of the row "
        "at the constrained estimate and let three move: the side information cuts out the shaded polygon "
        "(exactly — its edges are the constraints), the dotted curves are the likelihood's level sets around "
        "the vanilla MLE, and the constrained MLE is the best point of the polygon. Move the slack or the "
        "mis-specification factor above and watch the polygon move; a hollow star means the true target is "
        "outside the set."
    )
    world = st.radio("draw", list(WORLD_LABELS), key="si_world", format_func=WORLD_LABELS.get, horizontal=True)
    states = _corner_widgets(view_env, cfg, s, a, world)
    with section_errors():
        res = simplex_view(cfg.env, cfg.params, kind, feature_map, mode, amount, cfg.n, cfg.seed, s, a, states, world)
        for note in res["notes"]:
            st.info(note)
        left, right = st.columns([1.15, 1])
        with left:
            title = "teaching world" if world == views.TEACHING else f"{res['mass']:.3f} of the row's mass on the slice"
            charts.show(simplex.simplex_figure(res, title=title), key="si_simplex")
        with right:
            m = st.columns(3)
            m[0].metric("samples of this pair", res["samples"])
            m[1].metric("share of the triangle feasible", f"{100 * res['area']:.1f} %")
            m[2].metric("target inside?", "yes" if res["inside"] else "no")
            st.dataframe(res["bounds"], hide_index=True, key="si_bounds_table")
            st.dataframe(res["table"], hide_index=True, key="si_rows_table", height=300)
        st.caption("Points marked *projected* are rows that differ from the estimate off the slice: they are "
                   "drawn by their three coordinates, renormalised. In the teaching world every row lies on the "
                   "triangle itself.")


# --------------------------------------------------------------------------- robust page
def adversary_section(cfg, view_env: dict, r_train: float) -> None:
    """What the adversary does to one pair's row at the training radius."""
    st.subheader("What the adversary does")
    st.markdown(
        "Inside the TV ball of radius R′ the worst case for a pair takes up to R′ of probability from the "
        "next states worth most — highest value first — and puts it on the one worth least."
    )
    states = list(range(view_env["n_states"]))
    actions = list(range(view_env["n_actions"]))
    for key, options in (("adv_state", states), ("adv_action", actions)):
        if st.session_state.get(key) not in options:
            st.session_state[key] = options[0]
    c = st.columns(3)
    kernel = c[0].selectbox("planned on", list(KERNEL_LABELS), key="adv_kernel", format_func=KERNEL_LABELS.get)
    s = c[1].selectbox("state s", states, key="adv_state", format_func=lambda i: view_env["state_labels"][i])
    a = c[2].selectbox("action a", actions, key="adv_action", format_func=lambda i: view_env["action_names"][i])
    with section_errors():
        res = adversary_view(cfg.env, cfg.params, cfg.n, cfg.seed, kernel, r_train, s, a)
        m = st.columns(3)
        m[0].metric("expected next value, nominal", f"{res['nominal_value']:.3f}")
        m[1].metric("… in the worst case", f"{res['worst_value']:.3f}",
                    delta=f"{res['worst_value'] - res['nominal_value']:+.3f}")
        m[2].metric("mass moved", f"{res['moved']:.3f}", help=f"at most R′ = {r_train:.2f}")
        charts.show(robustness.adversary_figure(res), key="robust_adversary")
        st.caption("Next states are ordered by V, best first (the dotted line, right axis). Robust policy's "
                   f"action at this state: {res['policy_action']}.")


def price_section(cfg, r_train: float, r_eval: float) -> None:
    """Target value of the policy trained at each R′ of a grid, nominal or robust at R."""
    st.subheader("The price of robustness")
    if not st.toggle("draw the curve (plans every estimator at 21 radii: a few seconds the first time)",
                     key="price_show"):
        return
    st.markdown(
        "Train at every radius R′ from 0 to 1 and judge each policy on the true target. A little robustness "
        "can pay for itself when the estimate is off; too much plans for a world far worse than the target. "
        "The dotted lines mark how far the source is from the target."
    )
    c = st.columns([2, 1])
    options = list(service.ESTIMATORS)
    methods = c[0].multiselect("estimators", options, key="price_methods", format_func=service.method_label)
    column = c[1].radio("value", ["robust", "nominal"], key="price_column", horizontal=True,
                        format_func={"robust": f"robust at R = {r_eval:.2f}", "nominal": "nominal"}.get)
    with section_errors():
        training = price_training(cfg.env, cfg.params, cfg.n, cfg.seed, tuple(methods))
        rows = price_of_robustness(cfg.env, cfg.params, cfg.n, cfg.seed, tuple(methods), r_eval)
        charts.show(robustness.price_figure(rows, training["tv_mean"], training["tv_max"], r_train, column),
                    key="robust_price")
        st.caption("The DRO baselines plan around the source; the over-conservative one adds TV(Ps, Pt) to R′ "
                   "pair by pair. The solid vertical line is the R′ of the sliders above.")


def _plain_robust_figure(view_env: dict, res: dict, slice_index: int):
    return robustness.policy_pair_figure(view_env["layout"], res["plain"], res["robust"], slice_index=slice_index,
                                         meanings=view_env["meanings"], value_label="robust value on target")


def robust_plain_section(cfg, view_env: dict, r_train: float, r_eval: float) -> None:
    """One estimator's plain and robust policies side by side, differing cells ringed."""
    st.subheader("Robust against plain, cell by cell")
    method = st.selectbox("estimator", list(service.ESTIMATORS), key="robust_method",
                          format_func=service.method_label)
    with section_errors():
        res = robust_vs_plain(cfg.env, cfg.params, cfg.n, cfg.seed, method, r_train, r_eval)
        m = st.columns(3)
        m[0].metric("plain policy, robust target value", f"{res['plain']['performance']:.3f}")
        m[1].metric("robust policy, robust target value", f"{res['robust']['performance']:.3f}",
                    delta=f"{res['robust']['performance'] - res['plain']['performance']:+.3f}")
        m[2].metric("states acting differently", res["differ"])
        if view_env["layout"] is None:
            st.info("This environment has no grid picture; the metrics above compare the two policies.")
        else:
            charts.show(_plain_robust_figure(view_env, res, _slice(view_env)), key="robust_plain_maps")


def _slice(view_env: dict) -> int:
    k = st.session_state.get("policy_slice", 0)
    return k if 0 <= k < max(1, len(view_env["slices"])) else 0


# --------------------------------------------------------------------------- A / B
def _setting(cfg, **extra) -> dict:
    return {"env": cfg.env, "params": cfg.params, "n": cfg.n, "seed": cfg.seed, **extra}


def _describe(setting: dict) -> str:
    extra = ", ".join(f"{k} = {v}" for k, v in setting.items() if k not in ("env", "params", "n", "seed"))
    head = f"{setting['env'].replace('_', ' ')}, n = {setting['n']}, seed {setting['seed']}"
    return f"{head}, {extra}" if extra else head


def pin_controls(key: str, current: dict) -> dict | None:
    """The pin / unpin buttons of a page; returns the pinned setting A (None when nothing is pinned)."""
    state_key = f"ab_{key}"
    c = st.columns([1, 1, 3])
    if c[0].button("📌 Pin this setting as A", key=f"{state_key}_pin"):
        st.session_state[state_key] = dict(current)
    pinned = st.session_state.get(state_key)
    if pinned is not None and c[1].button("Unpin A", key=f"{state_key}_unpin"):
        st.session_state.pop(state_key, None)
        pinned = None
    if pinned is not None:
        c[2].caption(f"A: {_describe(pinned)}  ·  B (now): {_describe(current)}")
    return pinned


def _maps_side_by_side(a_view, a_panel, b_view, b_panel, key: str) -> None:
    if a_view["layout"] is None or b_view["layout"] is None:
        return
    if a_view["layout"].shape == b_view["layout"].shape and a_view["n_states"] == b_view["n_states"]:
        fig = robustness.policy_pair_figure(b_view["layout"], a_panel, b_panel, slice_index=_slice(b_view),
                                            meanings=b_view["meanings"])
        charts.show(fig, key=key)
        return
    cols = st.columns(2)
    for col, view, panel, tag in ((cols[0], a_view, a_panel, "a"), (cols[1], b_view, b_panel, "b")):
        with col:
            charts.show(grid.policy_figure(view["layout"], [panel], meanings=view["meanings"]), key=f"{key}_{tag}")


def ab_policy_section(cfg, method: str, res: dict, view_env: dict) -> None:
    """Policy page: pin a setting as A, then show A's metrics and map beside the current B."""
    st.subheader("Compare two settings")
    pinned = pin_controls("policy", _setting(cfg, method=method))
    if pinned is None:
        st.caption("Pin the current setting, change the sidebar or the estimator, and compare.")
        return
    with section_errors():
        a_res = cache.policy_view(pinned["env"], pinned["params"], pinned["method"], pinned["n"], pinned["seed"])
        a_view = cache.environment_view(pinned["env"], pinned["params"])
        a_label, b_label = next(iter(a_res["panels"])), next(iter(res["panels"]))
        a_perf, b_perf = a_res["panels"][a_label]["performance"], res["panels"][b_label]["performance"]
        m = st.columns(4)
        m[0].metric(f"A: {a_label}", f"{a_perf:.3f}")
        m[1].metric(f"B: {b_label}", f"{b_perf:.3f}", delta=f"{b_perf - a_perf:+.3f} vs A")
        m[2].metric("A: same action as optimal", f"{100 * a_res['agreement']:.0f} %")
        m[3].metric("B: same action as optimal", f"{100 * res['agreement']:.0f} %",
                    delta=f"{100 * (res['agreement'] - a_res['agreement']):+.0f} pts vs A")
        _maps_side_by_side(a_view, {**a_res["panels"][a_label], "title": f"A: {a_label}"},
                           view_env, {**res["panels"][b_label], "title": f"B: {b_label}"}, key="ab_policy_maps")


def ab_robust_section(cfg, r_train: float, r_eval: float, table, view_env: dict) -> None:
    """Robust page: pin (setting, R′, R) as A, then show every policy's value under A and B, and two maps."""
    st.subheader("Compare two settings")
    method = st.session_state.get("robust_method", DEFAULTS["robust_method"])
    pinned = pin_controls("robust", _setting(cfg, R_train=r_train, R_eval=r_eval, method=method))
    if pinned is None:
        st.caption("Pin the current setting, change a radius or the sidebar, and compare.")
        return
    with section_errors():
        a_table = cache.robust_evaluation(pinned["env"], pinned["params"], pinned["n"], pinned["seed"],
                                          pinned["R_train"], pinned["R_eval"])
        merged = a_table[["policy", "value"]].merge(table[["policy", "value"]], on="policy", suffixes=(" A", " B"))
        merged["B − A"] = merged["value B"] - merged["value A"]
        best_a, best_b = a_table["value"].iloc[1:].max(), table["value"].iloc[1:].max()
        m = st.columns(2)
        m[0].metric("A: best trained policy", f"{best_a:.3f}")
        m[1].metric("B: best trained policy", f"{best_b:.3f}", delta=f"{best_b - best_a:+.3f} vs A")
        st.dataframe(merged, hide_index=True, key="ab_robust_table")
        a_res = robust_vs_plain(pinned["env"], pinned["params"], pinned["n"], pinned["seed"], pinned["method"],
                                pinned["R_train"], pinned["R_eval"])
        b_res = robust_vs_plain(cfg.env, cfg.params, cfg.n, cfg.seed, method, r_train, r_eval)
        a_view = cache.environment_view(pinned["env"], pinned["params"])
        _maps_side_by_side(a_view, {**a_res["robust"], "title": f"A: {a_res['robust']['title']}"},
                           view_env, {**b_res["robust"], "title": f"B: {b_res['robust']['title']}"},
                           key="ab_robust_maps")

