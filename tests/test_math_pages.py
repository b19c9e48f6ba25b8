"""AppTest of the "see the mathematics" sections: every new control changes its figure's data; A/B; the lesson.

Figures are read from the plotly spec the page sends (helpers shared with test_app.py).
"""
from __future__ import annotations

import json

import numpy as np
import pytest
import streamlit as st
from test_app import array, assert_fine, errors, figure, start


@pytest.fixture(autouse=True)
def _fresh_caches():
    st.cache_data.clear()
    yield


def data_of(at, key: str) -> list:
    """Every numeric array of a figure's traces, as plain lists (to compare two renders)."""
    out = []
    for trace in figure(at, key)["data"]:
        for name in ("a", "b", "c", "x", "y", "z"):
            if name in trace and trace[name] is not None:
                try:
                    out.append(np.round(array(trace[name]).astype(float), 9).tolist())
                except (TypeError, ValueError):
                    out.append(json.dumps(trace[name]))
    return out


def changes(at, key: str, act) -> None:
    before = data_of(at, key)
    act()
    at.run()
    assert_fine(at)
    assert data_of(at, key) != before, f"{key} did not change"


# --------------------------------------------------------------------------- side information
def test_simplex_figure_reacts_to_every_control():
    at = start("side_information", n=300, pair_state=1)
    assert_fine(at)
    fig = figure(at, "si_simplex")
    assert any(t["type"] == "scatterternary" for t in fig["data"])
    assert any(t.get("fill") == "toself" for t in fig["data"])  # the region is shaded
    changes(at, "si_simplex", lambda: at.radio(key="si_mode").set_value("loosened"))
    changes(at, "si_simplex", lambda: at.slider(key="si_slack").set_value(1.0))
    changes(at, "si_simplex", lambda: at.selectbox(key="si_kind").set_value("density_local"))
    changes(at, "si_simplex", lambda: at.selectbox(key="si_kind").set_value("moment"))
    changes(at, "si_simplex", lambda: at.radio(key="si_mode").set_value("mis-specified"))
    changes(at, "si_simplex", lambda: at.slider(key="si_factor").set_value(0.3))
    changes(at, "si_simplex", lambda: at.selectbox(key="si_corner_2").set_value(9))
    changes(at, "si_simplex", lambda: at.radio(key="si_world").set_value("teaching"))


def test_target_outside_the_set_is_shown():
    at = start("side_information", si_world="teaching", si_mode="mis-specified", si_factor=0.3)
    assert_fine(at)
    names = [t.get("name", "") for t in figure(at, "si_simplex")["data"]]
    assert any("outside the set" in n for n in names)
    assert [m.value for m in at.metric if m.label == "target inside?"] == ["no"]


def test_bad_slice_is_a_message_and_the_page_stays():
    at = start("side_information")
    at.selectbox(key="si_corner_1").set_value(at.selectbox(key="si_corner_0").value).run()
    assert not at.exception
    assert any("repeat a next state" in e for e in errors(at))
    assert at.get_by_key("si_bars") is not None  # the rest of the page is still drawn


# --------------------------------------------------------------------------- robust page
def test_robust_sections_react():
    at = start("robust", env="frozen_lake")
    assert_fine(at)
    changes(at, "robust_adversary", lambda: at.selectbox(key="adv_state").set_value(5))
    changes(at, "robust_adversary", lambda: at.slider(key="robust_train_radius").set_value(0.3))
    changes(at, "robust_adversary", lambda: at.selectbox(key="adv_kernel").set_value("target"))
    changes(at, "robust_plain_maps", lambda: at.selectbox(key="robust_method").set_value("vanilla"))
    at.toggle(key="price_show").set_value(True).run()
    assert_fine(at)
    changes(at, "robust_price", lambda: at.slider(key="robust_eval_radius").set_value(0.3))
    changes(at, "robust_price", lambda: at.radio(key="price_column").set_value("nominal"))
    changes(at, "robust_price", lambda: at.multiselect(key="price_methods").set_value(["distance"]))


def test_ab_robust_shows_two_sets_of_metrics():
    at = start("robust")
    at.button(key="ab_robust_pin").click().run()
    at.slider(key="robust_train_radius").set_value(0.3).run()
    assert_fine(at)
    labels = [m.label for m in at.metric]
    assert "A: best trained policy" in labels and "B: best trained policy" in labels
    tables = [d.value for d in at.dataframe if "B − A" in d.value.columns]
    assert len(tables) == 1 and (tables[0]["value A"] != tables[0]["value B"]).any()
    assert figure(at, "ab_robust_maps")["layout"]["annotations"][0]["text"].startswith("A:")
    at.button(key="ab_robust_unpin").click().run()
    assert "A: best trained policy" not in [m.label for m in at.metric]


# --------------------------------------------------------------------------- policy page
def test_ab_policy_shows_two_sets_of_metrics():
    at = start("policy")
    at.button(key="ab_policy_pin").click().run()
    at.selectbox(key="policy_method").set_value("vanilla").run()
    assert_fine(at)
    a = [m for m in at.metric if m.label.startswith("A: ")]
    b = [m for m in at.metric if m.label.startswith("B: ")]
    assert len(a) == 2 and len(b) == 2
    assert "Vanilla" in b[0].label and "Vanilla" not in a[0].label
    titles = [x["text"] for x in figure(at, "ab_policy_maps")["layout"]["annotations"][:2]]
    assert titles[0].startswith("A:") and titles[1].startswith("B:")


# --------------------------------------------------------------------------- planning page
def test_planning_page_controls_change_the_figures():
    at = start("planning")
    assert_fine(at)
    changes(at, "plan_grid", lambda: at.slider(key="plan_iter").set_value(3))
    changes(at, "plan_curve", lambda: at.slider(key="plan_iter").set_value(8))
    changes(at, "plan_curve", lambda: at.radio(key="plan_method").set_value("pi"))
    changes(at, "plan_grid", lambda: at.slider(key="plan_radius").set_value(0.2))
    changes(at, "plan_grid", lambda: at.selectbox(key="plan_kernel").set_value("vanilla"))
    # An iteration past the end (e.g. after switching to policy iteration) is clamped, not an error.
    at.slider(key="plan_iter").set_value(1).run()
    at.button(key="plan_play").click().run()
    assert_fine(at)


def test_planning_page_on_taxi_slices():
    at = start("planning", env="taxi", policy_slice=1)
    assert_fine(at)
    fig = figure(at, "plan_grid")
    assert fig["data"][0]["type"] == "heatmap"


# --------------------------------------------------------------------------- lesson
@pytest.mark.parametrize("index, title", [(1, "Side information"), (4, "Planning")])
def test_lesson_step_opens_its_page_with_its_scenario(index, title):
    at = start()
    at.button(key=f"lesson_{index + 1}").click().run()
    assert_fine(at)
    assert at.title[0].value.endswith(title)


# --------------------------------------------------------------------------- the service views behind them
from ibe_core import planning, service, simplex  # noqa: E402
from ibe_core.service import maths as views  # noqa: E402

FL = service.default_params("frozen_lake")


def test_price_curve_agrees_with_the_robust_page_at_each_radius():
    training = views.robust_policies_over_radii("frozen_lake", FL, 300, 0, ["distance", "vanilla"],
                                                radii=(0.0, 0.1, 0.3))
    rows = views.price_of_robustness("frozen_lake", FL, training, 0.1)
    for r in (0.0, 0.1, 0.3):
        table = service.robust_evaluation("frozen_lake", FL, service.robust_training("frozen_lake", FL, 300, 0, r), 0.1)
        for label in (service.method_label("distance"), service.DRO, service.OVER_CONSERVATIVE):
            mine = rows[(rows.policy == label) & (rows.radius == r)]["robust"].item()
            theirs = table[table.policy == label]["value"].item()
            assert mine == pytest.approx(theirs, abs=1e-9)
    best = rows[rows.policy == "Target-optimal"]
    assert (rows["robust"] <= best["robust"].iloc[0] + 1e-9).all()
    assert (rows["robust"] <= rows["nominal"] + 1e-9).all()  # a TV ball around the target only lowers values


def test_adversary_view_matches_the_library():
    prob = service.problem("frozen_lake", FL)
    res = views.adversary_view("frozen_lake", FL, 300, 0, "target", 0.2, 6, 1)
    V = planning.solve(prob.target.P, prob.R, prob.gamma, radius=0.2).values
    assert res["worst_value"] == pytest.approx(planning.worst_case_tv(prob.target.P, V, 0.2)[6, 1], abs=1e-10)
    assert (np.diff(res["values"]) <= 1e-12).all()  # drawn best first
    assert res["moved"] == pytest.approx(0.2)


def test_simplex_view_teaching_world_is_exact():
    res = views.simplex_view("frozen_lake", FL, "distance", service.ALL_FEATURES, "oracle", 0.0, 90, 0, 0, 0,
                             (0, 1, 2), world="teaching")
    assert all(res["exact"][name] for name in res["points"])  # three states: every row is on the triangle
    assert res["inside"] and simplex.polygon_area(res["region"]) < 1
    np.testing.assert_allclose(res["points"]["target Pt"], views.TEACHING_TARGET)


def test_simplex_view_zero_counts_and_bad_states():
    res = views.simplex_view("frozen_lake", FL, "distance", service.ALL_FEATURES, "oracle", 0.0, 1, 0, 0, 0, (0, 1, 2))
    assert res["levels"] is None and any("flat" in note for note in res["notes"])
    with pytest.raises(ValueError, match="repeat a next state"):
        views.simplex_view("frozen_lake", FL, "distance", service.ALL_FEATURES, "oracle", 0.0, 100, 0, 0, 0, (1, 1, 2))
    with pytest.raises(ValueError, match="state s = 99"):
        views.simplex_view("frozen_lake", FL, "distance", service.ALL_FEATURES, "oracle", 0.0, 100, 0, 99, 0, (0, 1, 2))
    with pytest.raises(ValueError, match="Unknown world"):
        views.simplex_view("frozen_lake", FL, "distance", service.ALL_FEATURES, "oracle", 0.0, 100, 0, 0, 0, (0, 1, 2),
                           world="moon")


def test_infeasible_pair_is_a_note_not_a_crash():
    res = views.simplex_view("frozen_lake", FL, "density_global", service.ALL_FEATURES, "mis-specified", 0.1, 300, 0,
                             1, 0, views.default_states("frozen_lake", FL, 1, 0))
    assert res["empty"] and res["points"]["constrained MLE"] is None
    assert any("infeasible" in note for note in res["notes"])


@pytest.mark.parametrize("call, match", [
    (lambda: views.trace_view("frozen_lake", FL, 100, 0, "target", 1.5, "vi"), "planning radius"),
    (lambda: views.trace_view("frozen_lake", FL, 100, 0, "oracle", 0.0, "vi"), "Unknown kernel"),
    (lambda: views.robust_policies_over_radii("frozen_lake", FL, 100, 0, ["nope"]), "Unknown method"),
    (lambda: views.robust_policies_over_radii("frozen_lake", FL, 100, 0, ["distance"], radii=()), "radii given"),
])
def test_service_validation(call, match):
    with pytest.raises(ValueError, match=match):
        call()
