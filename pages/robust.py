"""Robust page: robust policies of every estimator and of the DRO baselines, on TV, KL or χ² balls."""
from __future__ import annotations

import streamlit as st

from ibe_core.figures.text import number, signed
from ibe_core.service import policy as plans
from ui import cache, charts, maths, pins, sidebar, snippets
from ui.figures import kernels

# Where the training radius R′ comes from.
RADIUS_MODES = {"slider": "the slider", "data": "data-driven"}

sidebar.show("Robust")
st.title("🛡️ Robust")
st.markdown(
    "A robust policy plans against the worst kernel within distance **R′** of its model (training), and is "
    "judged against the worst kernel within **R** of the true target (evaluation) — distance in total "
    "variation as in the paper, or in KL or χ² divergence (the set chosen below). "
    "DRO plans around the *source* instead; the over-conservative DRO widens its ball by the source–target "
    "gap so that it surely contains the target, and pays for that caution. The paper's theorem bounds how "
    "far the plug-in policy can fall short of the robust optimum:"
)
st.latex(
    r"\big\|V^{\pi_n}_{\mathcal P_R}-V^{*}_{\mathcal P_R}\big\|_\infty\le"
    r"\frac{2\gamma\,\max_{s,a}\mathrm{TV}(\hat P^{s,a},P_t^{s,a})\,\mathrm{span}(R)}{(1-\gamma)^2}"
)
st.caption("The paper's bound has no reward scale (it holds as printed only when span(R) ≤ 1/γ); here it is "
           "scaled by the reward span, and it covers R′ = R.")

cfg, view = sidebar.page_context()

sets = list(plans.UNCERTAINTY_LABELS)
uncertainty = st.radio("uncertainty set", sets, key="robust_uncertainty", horizontal=True,
                       format_func={"tv": "TV (the paper's)", "kl": "KL", "chi2": "χ²"}.get,
                       help="The ball the robust policy plans against (training) and is judged on (evaluation): "
                            "total variation, Kullback–Leibler or χ² divergence from each row.")
c1, c2, c3 = st.columns([2, 2, 1.4])
mode = c3.radio("R′ from", list(RADIUS_MODES), key="robust_radius_mode", format_func=RADIUS_MODES.get,
                help="Data-driven: each estimate gets per-pair TV radii from its samples (ibe_core.radius) that "
                     "cover the target with probability at least 1 − δ.")
data_driven = mode == "data" and uncertainty == "tv"
r_train = c1.slider("training radius R′", 0.0, 0.5, key="robust_train_radius", step=0.01, disabled=data_driven,
                    help="With data-driven R′ only the over-conservative DRO uses it.")
r_eval = c2.slider("evaluation radius R", 0.0, 0.5, key="robust_eval_radius", step=0.01)
delta = None
if data_driven:
    delta = c3.select_slider("δ (failure probability)", list(pins.DELTAS), key="robust_delta")
elif mode == "data":
    st.info("Data-driven radii are TV radii (the concentration bounds are about TV): choose the TV set to use "
            "them. R′ comes from the slider meanwhile.")
maths.uncertainty_note(uncertainty, r_train, r_eval)

with cache.user_errors(), st.spinner(f"planning over {plans.UNCERTAINTY_LABELS[uncertainty]} balls…"):
    table = cache.robust_evaluation(cfg.env, cfg.params, cfg.n, cfg.seed, r_train, r_eval, uncertainty, delta)

best = table.iloc[0]
ours = table.iloc[1:]
missing = list(ours.loc[ours["value"].isna(), "policy"])
if missing:
    st.warning(f"Planning over {plans.UNCERTAINTY_LABELS[uncertainty]} balls did not converge for "
               f"{', '.join(missing)} at this radius (its worst case failed to converge); they are left out. "
               "Another radius or set usually works.")
    ours = ours.dropna(subset=["value"])
    if ours.empty:
        st.stop()
top = ours.loc[ours["value"].idxmax()]
m = st.columns(3)
m[0].metric("robust optimum on the target", number(best['value']))
m[1].metric(f"best trained policy: {top['policy']}", number(top['value']),
            delta=f"{signed(top['value'] - best['value'])} vs optimum")
checked = ours.dropna(subset=["within_bound"])
m[2].metric("evaluation error within bound",
            f"{int(checked['within_bound'].sum())} of {len(checked)}" if len(checked) else "—",
            help=None if len(checked) else "No bound applies to this set or to data-driven radii (see below).")
snippets.reproduce("robust", cfg, train_radius=r_train, eval_radius=r_eval, uncertainty=uncertainty, delta=delta)

trained_at = "data-driven R′" if data_driven else f"R′ = {r_train:.2f}"
set_name = "" if uncertainty == "tv" else f" ({plans.UNCERTAINTY_LABELS[uncertainty]} balls)"
left, right = st.columns([1, 1])
with left:
    charts.show(
        kernels.value_bars(list(ours["policy"]), list(ours["value"]),
                           title=f"Robust target value at R = {r_eval:.2f}, trained at {trained_at}{set_name}",
                           reference=float(best["value"]), reference_label="robust optimum",
                           colors=list(ours["color"])),
        key="robust_values",
    )
with right:
    if len(checked):
        charts.show(
            kernels.error_bound_bars(list(checked["policy"]), list(checked["error"]), list(checked["bound"])),
            key="robust_bound",
        )
    elif data_driven:
        st.info("The theorem's bound is proved for one radius R′ = R for every pair; data-driven radii differ "
                "pair by pair, so it is not checked here. Their own guarantee is below: a certified lower bound.")
    else:
        st.info("The theorem's evaluation-error bound is proved for TV balls; it is not checked for this set "
                "(see how the TV guarantees carry over above).")
st.caption(
    "Left: higher is better; the dashed line is the best any policy can do on the target ball. Right: the "
    "gap to that optimum in the worst state (dark grey) never exceeds the theorem's guarantee (orange), which is "
    "a worst case and therefore loose. The over-conservative DRO has no such bound: its radius is not R′."
)
if abs(r_train - r_eval) > 1e-12 and uncertainty == "tv" and not data_driven:
    st.warning("R′ ≠ R: the bound is proved for R′ = R, so an error above it here is not a contradiction.")
scale = (view["reward_max"] - view["reward_min"]) / (1 - view["gamma"])
if len(checked) and float(checked["bound"].min()) >= scale:
    st.info(f"Here the bound (at least {float(checked['bound'].min()):.3g}) exceeds span(R)/(1 − γ) = {scale:.3g}, "
            "the largest gap two policies' values can have at all: with this few samples per pair it is vacuous "
            "(true but it says nothing). It bites when max TV(P̂, Pt) is small, i.e. with many samples per pair.")
# Text cells: "—" where a policy has no bound (not "None"), numbers to four digits.
shown_table = table.drop(columns="color").copy()
for column in ("value", "error", "bound"):
    shown_table[column] = [f"{v:.4g}" if v == v else "—" for v in shown_table[column].astype(float)]
shown_table["within_bound"] = [{True: "yes", False: "no"}.get(v, "—") for v in shown_table["within_bound"]]
st.dataframe(
    shown_table.rename(columns={"value": "robust target value", "error": "evaluation error",
                                                "within_bound": "error ≤ bound"}),
    hide_index=True, key="robust_table",
)
st.caption(f"n = {cfg.n} target samples (seed {cfg.seed}). Values are state averages, as in the paper's Fig. 4.")

with cache.user_errors():
    view = cache.environment_view(cfg.env, cfg.params)
maths.keep()
if data_driven:
    maths.certificate_section(cfg, r_train, delta)
maths.adversary_section(cfg, view, r_train, trained=uncertainty == "tv" and not data_driven)
if uncertainty != "tv":
    st.caption("The adversary above is drawn for the TV ball of radius R′ (its closed form); the KL and χ² "
               "worst cases tilt the row smoothly instead of moving mass onto one state.")
maths.robust_plain_section(cfg, view, r_train, r_eval, uncertainty)
maths.price_section(cfg, r_train, r_eval)
maths.ab_robust_section(cfg, r_train, r_eval, table, view, uncertainty, delta)
