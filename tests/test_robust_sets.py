"""The Robust page beyond TV: the uncertainty-set selector, data-driven R′ with its certificate, the curve per set.

Library side: the service functions behind them (divergences, the over-conservative
radius, certified radii and lower bounds) against direct computations.  App side:
every new control changes its figure's data, the new settings travel in the link,
and hostile values for them are warned about and dropped.
"""
from __future__ import annotations

import numpy as np
import pytest
import streamlit as st
from hypothesis import given, settings
from hypothesis import strategies as hst
from scipy.special import rel_entr
from test_app import assert_fine, figure, from_link, metric, query_params, start
from test_math_pages import changes

from ibe_core import baselines, planning, radius, service, side_info, theory
from ibe_core.service import maths as views
from ibe_core.service import policy as plans

FL = service.default_params("frozen_lake")


@pytest.fixture(autouse=True)
def _fresh_caches():
    st.cache_data.clear()
    yield


def _kernel(rng, S: int, A: int, zeros: bool = True) -> np.ndarray:
    P = rng.random((S, A, S)) ** 3
    if zeros:
        P[rng.random((S, A, S)) < 0.3] = 0.0
        P[..., 0] += 1e-3  # every row keeps some mass
    return P / P.sum(axis=2, keepdims=True)


# --------------------------------------------------------------------------- divergences and radii
@settings(max_examples=40)
@given(hst.integers(0, 2**32 - 1), hst.integers(2, 6), hst.integers(1, 3))
def test_divergences_match_their_definitions(seed, S, A):
    rng = np.random.default_rng(seed)
    P, Q = _kernel(rng, S, A), _kernel(rng, S, A)
    np.testing.assert_allclose(plans.divergence_per_pair(Q, P, "tv"), 0.5 * np.abs(Q - P).sum(axis=2))
    kl = rel_entr(Q, P).sum(axis=2)  # inf where Q leaves P's support
    np.testing.assert_allclose(plans.divergence_per_pair(Q, P, "kl"), kl, rtol=1e-12, atol=1e-14)
    off = ((P == 0) & (Q > 0)).any(axis=2)
    with np.errstate(divide="ignore", invalid="ignore"):
        chi2 = np.where(P > 0, (Q - P) ** 2 / P, 0.0).sum(axis=2)
    expected = np.where(off, np.inf, chi2)
    np.testing.assert_allclose(plans.divergence_per_pair(Q, P, "chi2"), expected, rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize("uncertainty", ["tv", "kl", "chi2"])
def test_over_conservative_ball_contains_the_target(uncertainty):
    rng = np.random.default_rng(3)
    Ps, Pt = _kernel(rng, 5, 2, zeros=False), _kernel(rng, 5, 2, zeros=False)
    wide = plans.conservative_radius(Ps, Pt, 0.1, uncertainty)
    assert (plans.divergence_per_pair(Pt, Ps, uncertainty) <= wide).all()
    assert (wide >= 0.1).all()
    if uncertainty == "tv":
        np.testing.assert_array_equal(wide, baselines.over_conservative_radius(Ps, Pt, 0.1))


def test_over_conservative_radius_off_the_source_support_is_large_not_infinite():
    Ps = np.array([[[1.0, 0.0]], [[0.5, 0.5]]])
    Pt = np.array([[[0.5, 0.5]], [[0.5, 0.5]]])
    wide = plans.conservative_radius(Ps, Pt, 0.1, "kl")
    assert np.isfinite(wide).all() and wide[0, 0] >= 1e5 and wide[1, 0] == pytest.approx(0.1)


def test_tv_training_is_the_papers_baselines():
    prob = service.problem("frozen_lake", FL)
    training = plans.robust_training("frozen_lake", FL, 300, 0, 0.2)
    np.testing.assert_array_equal(training[service.DRO]["policy"],
                                  baselines.dro_policy(prob.source.P, prob.R, prob.gamma, 0.2))
    np.testing.assert_array_equal(
        training[service.OVER_CONSERVATIVE]["policy"],
        baselines.over_conservative_dro_policy(prob.source.P, prob.target.P, prob.R, prob.gamma, 0.2))


@pytest.mark.parametrize("uncertainty", ["kl", "chi2"])
def test_training_and_evaluation_use_the_chosen_set(uncertainty):
    prob = service.problem("frozen_lake", FL)
    training = plans.robust_training("frozen_lake", FL, 300, 0, 0.2, uncertainty=uncertainty)
    P_hat = service.estimate("frozen_lake", FL, 300, 0, "distance")
    label = service.method_label("distance")
    expected = planning.solve(P_hat, prob.R, prob.gamma, radius=0.2, uncertainty=uncertainty).policy
    np.testing.assert_array_equal(training[label]["policy"], expected)
    assert all(np.isnan(item["bound"]) for item in training.values())  # the theorem is for TV balls
    table = plans.robust_evaluation("frozen_lake", FL, training, 0.15, uncertainty)
    value = planning.performance(planning.evaluate(expected, prob.target.P, prob.R, prob.gamma, radius=0.15,
                                                   uncertainty=uncertainty))
    assert table[table.policy == label]["value"].item() == pytest.approx(value, abs=1e-12)
    tv_table = plans.robust_evaluation("frozen_lake", FL, training, 0.15, "tv")
    assert not np.allclose(table["value"], tv_table["value"])


def test_data_bound_is_the_ibe_radius_without_side_information():
    prob = service.problem("taxi", service.default_params("taxi"))
    counts = service.target_counts(prob, 3000, 1)
    P_hat = service.estimate("taxi", service.default_params("taxi"), 3000, 1, "distance")
    data = radius.data_bound(counts, P_hat, 0.1)
    info = side_info.oracle("distance", prob.source.P, prob.target.P, features=prob.features)
    np.testing.assert_allclose(radius.ibe(counts, P_hat, prob.source.P, info, 0.1),
                               np.minimum(data, radius.side_bound(info, prob.source.P, P_hat)))
    n = counts.sum(axis=2)
    p_emp = np.where(n[..., None] > 0, counts / np.maximum(n, 1)[..., None], P_hat)
    np.testing.assert_allclose(radius.data_bound(counts, p_emp, 0.1)[n > 0],
                               radius.concentration(counts, 0.1)[n > 0])
    assert (data[n == 0] == 1.0).all()
    with pytest.raises(ValueError, match="counts has shape"):
        radius.data_bound(counts[:, :2], P_hat, 0.1)
    with pytest.raises(ValueError, match="delta"):
        radius.data_bound(counts, P_hat, 1.5)


def test_certified_radii_cover_and_the_lower_bound_holds_over_seeds():
    # Many draws per pair, so the radii are informative; the bound must hold wherever its assumption does.
    misses = 0
    for seed in range(12):
        training = plans.robust_training("frozen_lake", FL, 20_000, seed, 0.1, delta=0.1)
        table = plans.certificate_table(training)
        assert len(table) == 7 and (table["max radius"] <= 1).all()
        estimators = table[table.policy != service.DRO]  # the source itself is far from the target
        assert (estimators["mean radius"] < 0.5).all()
        held = table[table["assumption holds"]]
        assert (held["certified lower bound"] <= held["target value"] + 1e-9).all()
        misses += int((~table["assumption holds"]).any())
    assert misses <= 4  # at most delta of the draws may miss (12 draws: generous Monte-Carlo slack)


def test_certificate_matches_the_library():
    prob = service.problem("frozen_lake", FL)
    training = plans.robust_training("frozen_lake", FL, 5000, 2, 0.1, delta=0.05)
    label = service.method_label("density_local")
    rho = plans.certified_radii("frozen_lake", FL, 5000, 2, 0.05)[label]
    P_hat = service.estimate("frozen_lake", FL, 5000, 2, "density_local")
    pol = planning.solve(P_hat, prob.R, prob.gamma, radius=rho).policy
    np.testing.assert_array_equal(training[label]["policy"], pol)
    lb = theory.lower_bound(pol, P_hat, prob.R, prob.gamma, rho, Pt=prob.target.P)
    row = plans.certificate_table(training).set_index("policy").loc[label]
    assert row["certified lower bound"] == pytest.approx(lb.performance)
    assert row["assumption holds"] == lb.assumption
    assert row["coverage"] == pytest.approx(np.mean(theory.tv_per_pair(prob.target.P, P_hat) <= rho + 1e-12))


@pytest.mark.parametrize("call, match", [
    (lambda: plans.robust_training("frozen_lake", FL, 100, 0, 0.1, uncertainty="wasserstein"), "uncertainty"),
    (lambda: plans.robust_training("frozen_lake", FL, 100, 0, 0.1, uncertainty="kl", delta=0.1), "TV radii"),
    (lambda: plans.robust_training("frozen_lake", FL, 100, 0, 0.1, delta=0.0), "delta"),
    (lambda: plans.robust_training("frozen_lake", FL, 100, 0, 0.1, delta=float("nan")), "delta"),
    (lambda: plans.robust_evaluation("frozen_lake", FL, {}, 0.1, "tvv"), "uncertainty"),
    (lambda: views.policies_over_radii("frozen_lake", FL, 100, 0, "dro", uncertainty="l2"), "uncertainty"),
])
def test_bad_input_names_the_argument(call, match):
    with pytest.raises(ValueError, match=match):
        call()


def test_price_curve_per_set_agrees_with_the_page():
    training = views.robust_policies_over_radii("frozen_lake", FL, 300, 0, ["distance"], radii=(0.0, 0.2),
                                                uncertainty="chi2")
    rows = views.price_of_robustness("frozen_lake", FL, training, 0.1)
    assert set(rows["set"]) == {"chi2"}
    for r in (0.0, 0.2):
        table = plans.robust_evaluation("frozen_lake", FL,
                                        plans.robust_training("frozen_lake", FL, 300, 0, r, uncertainty="chi2"),
                                        0.1, "chi2")
        for label in (service.method_label("distance"), service.DRO, service.OVER_CONSERVATIVE):
            mine = rows[(rows.policy == label) & (rows.radius == r)]["robust"].item()
            assert mine == pytest.approx(table[table.policy == label]["value"].item(), abs=1e-9)


def test_a_failed_radius_is_a_gap_not_a_crash(monkeypatch):
    real = planning.solve

    def flaky(P, R, gamma, radius=0.0, **kw):
        if np.max(radius) == 0.2:
            raise RuntimeError("the KL worst case did not converge")
        return real(P, R, gamma, radius=radius, **kw)

    monkeypatch.setattr(planning, "solve", flaky)
    row = views.policies_over_radii("frozen_lake", FL, 300, 0, "dro", radii=(0.1, 0.2), uncertainty="kl")
    assert (row["policies"][1] == -1).all() and row["failed"][0][0] == 0.2
    training = views.robust_policies_over_radii("frozen_lake", FL, 300, 0, [], radii=(0.1, 0.2), uncertainty="kl",
                                                one=lambda *a: row)
    rows = views.price_of_robustness("frozen_lake", FL, training, 0.1)
    gap = rows[(rows.policy == service.DRO) & (rows.radius == 0.2)]
    assert gap["robust"].isna().all()


# --------------------------------------------------------------------------- the page
def test_set_selector_changes_the_values_and_says_how_the_bound_applies():
    at = start("robust", env="frozen_lake")
    assert metric(at, "evaluation error within bound").endswith("of 7")
    changes(at, "robust_values", lambda: at.radio(key="robust_uncertainty").set_value("kl"))
    assert metric(at, "evaluation error within bound") == "—"
    assert any("Pinsker" in c.value for c in at.caption)
    changes(at, "robust_values", lambda: at.radio(key="robust_uncertainty").set_value("chi2"))
    assert any("½ √χ²" in c.value for c in at.caption)
    changes(at, "robust_plain_maps", lambda: at.radio(key="robust_uncertainty").set_value("tv"))


def test_data_driven_radius_shows_its_certificate_and_reacts_to_delta():
    at = start("robust", env="frozen_lake", n=20_000)
    with pytest.raises(KeyError):
        at.get_by_key("robust_certificate")
    at.radio(key="robust_radius_mode").set_value("data").run()
    assert_fine(at)
    assert at.slider(key="robust_train_radius").disabled
    fig = figure(at, "robust_certificate")
    names = [t["name"] for t in fig["data"]]
    assert "certified lower bound" in names and "true target value" in names
    assert float(metric(at, "coverage on this instance").rstrip(" %")) > 0
    changes(at, "robust_certificate", lambda: at.select_slider(key="robust_delta").set_value(0.2))
    # Data-driven radii are TV radii: with KL the slider is back and the page says why.
    at.radio(key="robust_uncertainty").set_value("kl").run()
    assert_fine(at)
    assert not at.slider(key="robust_train_radius").disabled
    assert any("TV radii" in i.value for i in at.info)


def test_price_curve_draws_one_line_per_chosen_set():
    at = start("robust", env="frozen_lake", price_show=True, price_methods=["distance"])
    assert_fine(at)
    one = len(figure(at, "robust_price")["data"])
    changes(at, "robust_price", lambda: at.multiselect(key="price_sets").set_value(["tv", "chi2"]))
    traces = figure(at, "robust_price")["data"]
    assert len(traces) == 2 * one and any(t["name"].endswith("· χ²") for t in traces)
    at.multiselect(key="price_sets").set_value([]).run()
    assert not at.exception and any("at least one uncertainty set" in i.value for i in at.info)


def test_the_new_robust_settings_travel_in_the_link():
    at = start("robust", env="frozen_lake", n=20_000)
    at.radio(key="robust_radius_mode").set_value("data").run()
    at.select_slider(key="robust_delta").set_value(0.1).run()
    params = query_params(at)
    assert params["rmode"] == "data" and params["delta"] == "0.1"
    again = from_link("robust", params)
    assert_fine(again)
    assert {m.label: m.value for m in again.metric} == {m.label: m.value for m in at.metric}
    at.radio(key="robust_radius_mode").set_value("slider").run()
    at.radio(key="robust_uncertainty").set_value("chi2").run()
    assert query_params(at)["set"] == "chi2"


@pytest.mark.parametrize("params, named", [
    ({"set": "wasserstein"}, "set=wasserstein"),
    ({"delta": "0.5"}, "delta=0.5"),
    ({"delta": "nan"}, "delta=nan"),
    ({"rmode": "magic"}, "rmode=magic"),
])
def test_hostile_values_of_the_new_keys_are_warned_and_dropped(params, named):
    at = from_link("robust", params)
    assert not at.exception
    assert any(named in w.value for w in at.warning), [w.value for w in at.warning]
    assert at.session_state["robust_uncertainty"] == "tv" and at.session_state["robust_delta"] == 0.05
    assert at.session_state["robust_radius_mode"] == "slider"


def test_reused_plans_give_the_same_views_as_planning_afresh():
    training = plans.robust_training("taxi", service.default_params("taxi"), 300, 0, 0.15)
    TX = service.default_params("taxi")
    label = service.method_label("distance")
    fresh = views.adversary_view("taxi", TX, 300, 0, "distance", 0.15, 7, 2)
    reused = views.adversary_view("taxi", TX, 300, 0, "distance", 0.15, 7, 2, plan=training[label]["plan"])
    for key in ("values", "nominal", "worst", "removed"):
        np.testing.assert_array_equal(fresh[key], reused[key])
    policies = {"plain": views.plain_policy("taxi", TX, 300, 0, "distance"), "robust": training[label]["policy"]}
    a = views.robust_vs_plain("taxi", TX, 300, 0, "distance", 0.15, 0.05)
    b = views.robust_vs_plain("taxi", TX, 300, 0, "distance", 0.15, 0.05, policies=policies)
    for key in ("plain", "robust"):
        np.testing.assert_array_equal(a[key]["policy"], b[key]["policy"])
        assert a[key]["performance"] == b[key]["performance"]
    assert a["differ"] == b["differ"]


def _fail_fourth_kl_solve(monkeypatch) -> None:
    """planning.solve raises (as a KL worst case that does not converge) on the 4th KL solve: Moment IBE's."""
    real, calls = planning.solve, []

    def flaky(P, R, gamma, radius=0.0, uncertainty="tv", **kw):
        if uncertainty == "kl":
            calls.append(1)
            if len(calls) == 4:
                raise RuntimeError("the KL worst case did not converge")
        return real(P, R, gamma, radius=radius, uncertainty=uncertainty, **kw)

    monkeypatch.setattr(planning, "solve", flaky)


def test_a_policy_whose_planning_fails_is_left_out_of_the_table(monkeypatch):
    _fail_fourth_kl_solve(monkeypatch)
    training = plans.robust_training("frozen_lake", FL, 300, 0, 0.1, uncertainty="kl")
    moment = service.method_label("moment")
    assert training[moment]["policy"] is None and "did not converge" in training[moment]["failed"]
    table = plans.robust_evaluation("frozen_lake", FL, training, 0.1, "kl")
    assert table[table.policy == moment]["value"].isna().all()
    assert table[table.policy != moment]["value"].notna().all()


def test_the_page_says_which_policy_failed_and_draws_the_rest(monkeypatch):
    at = start("robust", env="frozen_lake")
    _fail_fourth_kl_solve(monkeypatch)
    at.radio(key="robust_uncertainty").set_value("kl").run()
    assert not at.exception
    assert any("did not converge for Moment IBE" in w.value for w in at.warning)
    bars = figure(at, "robust_values")["data"][0]
    names = bars["y"] if isinstance(bars["y"], list) else bars["x"]
    assert "Moment IBE" not in str(names) and len(names) == 7
