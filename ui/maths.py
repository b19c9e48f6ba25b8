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

import pandas as pd
import streamlit as st

from ibe_core import service, theory
from ibe_core.figures.text import number, signed
from ibe_core.service import maths as views
from ibe_core.service import policy as plans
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
    "price_sets": ["tv"],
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
def adversary_view(env, params, n, seed, kernel, radius, s, a, trained=False):
    # ``trained``: the page's robust training planned this estimate at this TV radius already; reuse its plan.
    plan = None
    if trained and kernel != views.TARGET:
        plan = cache.robust_training(env, params, n, seed, radius, "tv", None)[service.method_label(kernel)]["plan"]
    return views.adversary_view(env, params, n, seed, kernel, radius, s, a,
                                given=_given(env, params, n, seed, kernel), plan=plan)


@_data
def _price_one(env, params, n, seed, who, radii, uncertainty, _given=None):
    # One method and one set per entry: adding either computes only what is new.
    given = None if who in views.BASELINES else cache.estimate(env, params, n, seed, who)
    return views.policies_over_radii(env, params, n, seed, who, radii, uncertainty, given=given)


def price_training(env, params, n, seed, methods, uncertainty="tv", progress=None):
    """The curve's policies, one cached entry per method and set; ``progress(fraction, text)`` between them."""
    todo = (*methods, *views.BASELINES)

    def one(*args):
        who = args[4]
        if progress is not None:
            progress(todo.index(who) / len(todo), f"{plans.UNCERTAINTY_LABELS[uncertainty]}: planning "
                                                   f"{service.method_label(who)} at 21 radii…")
        return _price_one(*args)

    return views.robust_policies_over_radii(env, params, n, seed, methods, uncertainty=uncertainty, one=one)


@_data
def _price_nominal(env, params, n, seed, methods, uncertainty):
    return views.judged_values(env, params, price_training(env, params, n, seed, methods, uncertainty))


@_data
def price_of_robustness(env, params, n, seed, methods, eval_radius, uncertainty="tv"):
    # Training and the plain values are their own entries: a new R re-evaluates the robust values only,
    # a new R′ touches nothing.
    return views.price_of_robustness(env, params, price_training(env, params, n, seed, methods, uncertainty),
                                     eval_radius, nominal=_price_nominal(env, params, n, seed, methods, uncertainty))


@_data
def certificate_table(env, params, n, seed, train_radius, delta):
    return plans.certificate_table(cache.robust_training(env, params, n, seed, train_radius, "tv", delta))


@_data
def plain_policy(env, params, n, seed, method):
    return views.plain_policy(env, params, n, seed, method, given=cache.estimate(env, params, n, seed, method))


@_data
def robust_vs_plain(env, params, n, seed, method, train_radius, eval_radius, uncertainty="tv"):
    # Both policies come from caches (the plain one does not depend on R′, the robust one is the page's
    # training): a radius move only re-evaluates.
    trained = cache.robust_training(env, params, n, seed, train_radius, uncertainty, None)[service.method_label(method)]
    if trained["policy"] is None:
        raise ValueError(f"{service.method_label(method)}: planning at R′ = {train_radius:g} did not converge "
                         f"({trained['failed']}); choose another radius, set or estimator")
    policies = {"plain": plain_policy(env, params, n, seed, method), "robust": trained["policy"]}
    return views.robust_vs_plain(env, params, n, seed, method, train_radius, eval_radius, uncertainty=uncertainty,
                                 policies=policies)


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
def adversary_section(cfg, view_env: dict, r_train: float, trained: bool = False) -> None:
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
        res = adversary_view(cfg.env, cfg.params, cfg.n, cfg.seed, kernel, r_train, s, a, trained)
        m = st.columns(3)
        m[0].metric("expected next value, nominal", number(res['nominal_value']))
        m[1].metric("… in the worst case", number(res['worst_value']),
                    delta=signed(res['worst_value'] - res['nominal_value']))
        m[2].metric("mass moved", f"{res['moved']:.3f}", help=f"at most R′ = {r_train:.2f}")
        charts.show(robustness.adversary_figure(res), key="robust_adversary")
        st.caption("Next states are ordered by V, best first (the dotted line, right axis). Robust policy's "
                   f"action at this state: {res['policy_action']}.")


def price_section(cfg, r_train: float, r_eval: float) -> None:
    """Target value of the policy trained at each R′ of a grid, nominal or robust at R, one line per set."""
    st.subheader("The price of robustness")
    if not st.toggle("draw the curve (plans every estimator at 21 radii: a few seconds the first time)",
                     key="price_show"):
        return
    st.markdown(
        "Train at every radius R′ from 0 to 1 and judge each policy on the true target. A little robustness "
        "can pay for itself when the estimate is off; too much plans for a world far worse than the target. "
        "The dotted lines mark how far the source is from the target."
    )
    c = st.columns([2, 1, 1])
    options = list(service.ESTIMATORS)
    methods = c[0].multiselect("estimators", options, key="price_methods", format_func=service.method_label)
    sets = c[1].multiselect("uncertainty sets", list(plans.UNCERTAINTY_LABELS), key="price_sets",
                            format_func=plans.UNCERTAINTY_LABELS.get,
                            help="One line per estimator and set; each set is trained and judged with its own "
                                 "ball (KL and χ² take longer to plan than TV). Computed once per set.")
    column = c[2].radio("value", ["robust", "nominal"], key="price_column", horizontal=True,
                        format_func={"robust": f"robust at R = {r_eval:.2f}", "nominal": "nominal"}.get)
    if not sets:
        st.info("Choose at least one uncertainty set to draw.")
        return
    with section_errors():
        frames, failed = [], []
        bar = st.empty()
        for u in sets:
            training = price_training(cfg.env, cfg.params, cfg.n, cfg.seed, tuple(methods), u,
                                      progress=lambda f, text: bar.progress(f, text=text))
            bar.progress(1.0, text=f"{plans.UNCERTAINTY_LABELS[u]}: judging the policies on the target…")
            frames.append(price_of_robustness(cfg.env, cfg.params, cfg.n, cfg.seed, tuple(methods), r_eval, u))
            failed += [f"{label} ({plans.UNCERTAINTY_LABELS[u]}) at R′ = {', '.join(f'{r:g}' for r, _ in where)}"
                       for label, where in training["failed"].items()]
        bar.empty()
        rows = pd.concat(frames, ignore_index=True)
        charts.show(robustness.price_figure(rows, training["tv_mean"], training["tv_max"], r_train, column),
                    key="robust_price")
        if failed:
            st.warning("Planning did not converge for " + "; ".join(failed) + ": those points are left out.")
        st.caption("The DRO baselines plan around the source; the over-conservative one adds the target's own "
                   "divergence D(Pt ‖ Ps) to R′ pair by pair. The solid vertical line is the R′ of the sliders "
                   "above. With several sets, each line's dash tells its set (solid TV, dashed KL, dotted χ²); "
                   "its radius is in that set's own divergence, and its robust value is over that set's ball.")


def uncertainty_note(uncertainty: str, r_train: float, r_eval: float) -> None:
    """What the chosen set is, and how the TV guarantees carry over to it (``theory.tv_radius``)."""
    if uncertainty == "tv":
        return
    ball = {"kl": r"\mathrm{KL}(q\,\|\,p)=\sum_j q_j\log\frac{q_j}{p_j}\le r",
            "chi2": r"\chi^2(q\,\|\,p)=\sum_j\frac{(q_j-p_j)^2}{p_j}\le r"}[uncertainty]
    st.latex(r"\mathcal P_r(p)=\{\,q\in\Delta:\ " + ball + r",\ q\ll p\,\}")
    # theory.TV_CONTAINMENT in the page's notation; the radii below are theory.tv_radius's.
    rule = {"kl": "Pinsker's inequality, TV(q, p) ≤ √(KL(q ‖ p) / 2)",
            "chi2": "TV(q, p) ≤ ½ √χ²(q ‖ p) (Cauchy–Schwarz)"}[uncertainty]
    st.caption(
        f"Both balls keep q on the support of p. The theorem above and the certified lower bound are stated for "
        f"TV balls; by {rule}, a {plans.UNCERTAINTY_LABELS[uncertainty]} ball of radius r lies inside the TV ball "
        f"of radius {'√(r/2)' if uncertainty == 'kl' else '√r/2'}, so the TV form applies with that radius: here "
        f"R′ = {r_train:.2f} → TV {theory.tv_radius(r_train, uncertainty):.3f}, R = {r_eval:.2f} → TV "
        f"{theory.tv_radius(r_eval, uncertainty):.3f}, and a robust value over this ball is at least the robust "
        "value over that TV ball. The evaluation-error bound compares balls of one radius around P̂ and Pt and is "
        "proved for TV only, so no bound is checked for this set."
    )


def certificate_section(cfg, r_train: float, delta: float) -> None:
    """Data-driven R′: the radii chosen, their coverage of Pt here, and the certified lower bounds."""
    st.subheader("A radius with a guarantee")
    st.markdown(
        f"With data-driven R′ each estimate P̂ is planned against its own per-pair TV radius: the Weissman "
        f"concentration radius of the empirical row (failure probability δ = {delta:g}, shared over the sampled "
        "pairs by a union bound), plus TV(P̂, empirical row), or — for the IBE estimates — the smaller bound the "
        "side information implies. With probability at least 1 − δ every radius covers the target: "
        "TV(P̂, Pt) ≤ radius on every pair. Then the robust value on the ball around P̂ is a **certified lower "
        "bound** on the policy's value on the target. Here Pt is known, so the table checks it."
    )
    with section_errors():
        table = certificate_table(cfg.env, cfg.params, cfg.n, cfg.seed, r_train, delta)
        best = table.loc[table["certified lower bound"].idxmax()]
        m = st.columns(3)
        m[0].metric("mean radius chosen (all policies)", f"{table['mean radius'].mean():.3f}")
        m[1].metric("coverage on this instance", f"{100 * table['coverage'].min():.0f} %",
                    help="The smallest, over the policies, share of pairs where TV(P̂, Pt) ≤ radius.")
        m[2].metric(f"best certified lower bound: {best['policy']}", number(best['certified lower bound']),
                    delta=f"true target value {number(best['target value'])}", delta_color="off")
        charts.show(robustness.certificate_figure(table), key="robust_certificate")
        shown = table.drop(columns="color").copy()
        shown["coverage"] = [f"{100 * v:.1f} %" for v in shown["coverage"]]
        shown["assumption holds"] = ["yes" if v else "no" for v in shown["assumption holds"]]
        st.dataframe(shown, hide_index=True, key="robust_certificate_table")
        if float(table["mean radius"].mean()) > 0.9:
            st.info(f"With n = {cfg.n} samples spread over all pairs most pairs have a few draws, so the radii are "
                    "near 1 (the whole simplex) and the bound is near the worst value: true but weak. It tightens "
                    "as the samples per pair grow (raise n in the sidebar).")
        st.caption("Coverage: share of pairs where TV(P̂, Pt) ≤ radius (the bound's assumption is that it is "
                   "all of them). The over-conservative DRO knows Pt and keeps the slider's R′; it has no row here.")


def _plain_robust_figure(view_env: dict, res: dict, slice_index: int):
    return robustness.policy_pair_figure(view_env["layout"], res["plain"], res["robust"], slice_index=slice_index,
                                         meanings=view_env["meanings"], value_label="robust value on target")


def robust_plain_section(cfg, view_env: dict, r_train: float, r_eval: float, uncertainty: str = "tv") -> None:
    """One estimator's plain and robust policies side by side, differing cells ringed."""
    st.subheader("Robust against plain, cell by cell")
    method = st.selectbox("estimator", list(service.ESTIMATORS), key="robust_method",
                          format_func=service.method_label)
    with section_errors():
        res = robust_vs_plain(cfg.env, cfg.params, cfg.n, cfg.seed, method, r_train, r_eval, uncertainty)
        m = st.columns(3)
        m[0].metric("plain policy, robust target value", number(res['plain']['performance']))
        m[1].metric("robust policy, robust target value", number(res['robust']['performance']),
                    delta=signed(res['robust']['performance'] - res['plain']['performance']))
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


#: How a pinned setting's entries are named in its caption, and how their values read (labels, not keys).
_SETTING_WORDS = {
    "method": ("estimator", service.method_label),
    "set": ("set", lambda v: plans.UNCERTAINTY_LABELS.get(v, v)),
    "R_train": ("R′", "{:g}".format),
    "R_eval": ("R", "{:g}".format),
    "delta": ("δ", "{:g}".format),
}


def _describe(setting: dict) -> str:
    """A pinned setting in the page's words: ``Frozen Lake, n = 500, seed 0, estimator = Density IBE (local)``."""
    parts = []
    for key, value in setting.items():
        if key in ("env", "params", "n", "seed") or value is None:
            continue
        name, show = _SETTING_WORDS.get(key, (key, str))
        parts.append(f"{name} = {show(value)}")
    head = f"{service.env_title(setting['env'])}, n = {setting['n']}, seed {setting['seed']}"
    return ", ".join([head, *parts])


def _pin(state_key: str, setting: dict | None) -> None:
    if setting is None:
        st.session_state.pop(state_key, None)
    else:
        st.session_state[state_key] = setting


def pin_controls(key: str, current: dict) -> dict | None:
    """The pin / unpin buttons of a page; returns the pinned setting A (None when nothing is pinned)."""
    state_key = f"ab_{key}"
    c = st.columns([1, 1, 3])
    # Callbacks run before the next run's sidebar writes the link, so the link carries the pin at once.
    c[0].button("📌 Pin this setting as A", key=f"{state_key}_pin", on_click=_pin, args=(state_key, dict(current)))
    pinned = st.session_state.get(state_key)
    if pinned is not None:
        c[1].button("Unpin A", key=f"{state_key}_unpin", on_click=_pin, args=(state_key, None))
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
        m[0].metric(f"A: {a_label}", number(a_perf))
        m[1].metric(f"B: {b_label}", number(b_perf), delta=f"{signed(b_perf - a_perf)} vs A")
        m[2].metric("A: same action as optimal", f"{100 * a_res['agreement']:.0f} %")
        m[3].metric("B: same action as optimal", f"{100 * res['agreement']:.0f} %",
                    delta=f"{100 * (res['agreement'] - a_res['agreement']):+.0f} pts vs A")
        _maps_side_by_side(a_view, {**a_res["panels"][a_label], "title": f"A: {a_label}"},
                           view_env, {**res["panels"][b_label], "title": f"B: {b_label}"}, key="ab_policy_maps")


def ab_robust_section(cfg, r_train: float, r_eval: float, table, view_env: dict, uncertainty: str = "tv",
                      delta: float | None = None) -> None:
    """Robust page: pin (setting, set, R′, R) as A, then show every policy's value under A and B, and two maps."""
    st.subheader("Compare two settings")
    method = st.session_state.get("robust_method", DEFAULTS["robust_method"])
    pinned = pin_controls("robust", _setting(cfg, R_train=r_train, R_eval=r_eval, method=method, set=uncertainty,
                                             delta=delta))
    if pinned is None:
        st.caption("Pin the current setting, change a radius or the sidebar, and compare.")
        return
    with section_errors():
        a_set, a_delta = pinned.get("set", "tv"), pinned.get("delta")
        a_table = cache.robust_evaluation(pinned["env"], pinned["params"], pinned["n"], pinned["seed"],
                                          pinned["R_train"], pinned["R_eval"], a_set, a_delta)
        merged = a_table[["policy", "value"]].merge(table[["policy", "value"]], on="policy", suffixes=(" A", " B"))
        merged["B − A"] = merged["value B"] - merged["value A"]
        best_a, best_b = a_table["value"].iloc[1:].max(), table["value"].iloc[1:].max()
        m = st.columns(2)
        m[0].metric("A: best trained policy", number(best_a))
        m[1].metric("B: best trained policy", number(best_b), delta=f"{signed(best_b - best_a)} vs A")
        st.dataframe(merged, hide_index=True, key="ab_robust_table")
        a_res = robust_vs_plain(pinned["env"], pinned["params"], pinned["n"], pinned["seed"], pinned["method"],
                                pinned["R_train"], pinned["R_eval"], a_set)
        b_res = robust_vs_plain(cfg.env, cfg.params, cfg.n, cfg.seed, method, r_train, r_eval, uncertainty)
        a_view = cache.environment_view(pinned["env"], pinned["params"])
        _maps_side_by_side(a_view, {**a_res["robust"], "title": f"A: {a_res['robust']['title']}"},
                           view_env, {**b_res["robust"], "title": f"B: {b_res['robust']['title']}"},
                           key="ab_robust_maps")

