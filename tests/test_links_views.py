"""Every view in the link: each page's keyed widgets are carried by the URL, and a reload keeps them.

The walk opens every page (and the states that unfold more controls: the
price curve, data-driven radii, a loosened bound, one map at a time, a
sliced world), collects every widget with a key and checks that the link's
fields carry it.  The few widgets that are not views are listed with why.
"""
from __future__ import annotations

from pathlib import Path

import pytest
import streamlit as st
from streamlit.testing.v1 import AppTest

from ui import cache, links

APP = str(Path(__file__).resolve().parents[1] / "app.py")

#: Keyed widgets that are actions or transient, not views, and why a link does not carry them.
NOT_VIEWS = {
    "reset_params": "a button: it acts on the parameters, which the link carries",
    "upload_problem_file": "an upload: files stay in the session that uploaded them (the link says so)",
    "upload_transitions_file": "an upload: as above",
    "dl_problem": "a download button", "dl_transitions": "a download button", "dl_estimate": "a download button",
    "dl_policy": "a download button", "est_csv": "a download button", "exp_csv": "a download button",
    "plan_play": "a button: it animates the iterations and leaves k at the last one (which the link carries)",
    "ab_policy_pin": "a button: the pinned setting it makes is carried (pa=)",
    "ab_policy_unpin": "a button", "ab_robust_pin": "a button: the pinned setting is carried (ra=)",
    "ab_robust_unpin": "a button",
    "exp_stop": "a button: a stopped sweep is the same request, continued on demand",
    "exp_continue": "a button",
    "lesson_answer_": "the student's guess in the lesson: a link opens the question unanswered",
    **{f"lesson_{i}": "a button that opens a page" for i in range(1, 7)},
}
#: Charts with a key carry a click selection, which becomes ``pair_state`` (carried).
CHART = "UnknownElement"
#: Keyed containers are layout, not settings (the Policy page's wide and phone twins of its maps).
CONTAINER = "Block"

# (page, settings preset before the run) — the default view and the states that unfold more controls.
WALK = [
    ("app", {}),
    ("environment", {}),
    ("side_information", {"si_mode": "loosened"}),
    ("side_information", {"si_mode": "mis-specified"}),
    ("estimation", {"est_sizes": [10], "est_runs": 1}),
    ("policy", {"policy_compare": "one"}),
    ("policy", {"env": "taxi", "param_gamma": 0.9}),
    ("planning", {}),
    ("robust", {"robust_radius_mode": "data", "price_show": True, "price_methods": ["vanilla"]}),
    ("experiments", {"exp_sizes": [10], "exp_runs": 1}),
]


@pytest.fixture(autouse=True)
def _fresh_caches():
    st.cache_data.clear()
    yield


def keyed_widgets(at: AppTest) -> dict[str, str]:
    out: dict[str, str] = {}

    def walk(node) -> None:
        key = getattr(node, "key", None)
        if isinstance(key, str) and key:
            out[key] = type(node).__name__
        children = getattr(node, "children", None)
        for child in children.values() if isinstance(children, dict) else ():
            walk(child)

    walk(at._tree)
    return out


def carried(env: str, figure: int) -> set[str]:
    params = cache.default_params(env)
    view = cache.environment_view(env, params)
    fields = [links.env_field(), *links.param_fields(env),
              *links.page_fields(view, cache.feature_maps(env, params), figure), links.data_field()]
    return {f.key for f in fields}


def not_a_view(key: str) -> bool:
    return key in NOT_VIEWS or any(key.startswith(p) for p in NOT_VIEWS if p.endswith("_"))


def open_page(page: str, **state) -> AppTest:
    at = AppTest.from_file(APP, default_timeout=180)
    for key, value in state.items():
        at.session_state[key] = value
    at.run()
    if page != "app":
        at.switch_page(f"pages/{page}.py").run()
    assert not at.exception, at.exception
    return at


@pytest.mark.parametrize("page, state", WALK, ids=[f"{p}-{i}" for i, (p, _) in enumerate(WALK)])
def test_every_keyed_widget_of_every_page_is_carried_by_the_link(page, state):
    at = open_page(page, **state)
    found = keyed_widgets(at)
    keys = carried(at.session_state["env"], at.session_state["exp_figure"])
    missing = {k: t for k, t in found.items() if k not in keys and not not_a_view(k) and t not in (CHART, CONTAINER)}
    assert not missing, f"widgets on {page} that no link carries: {missing}"


def query(at: AppTest) -> dict[str, str]:
    return {k: at.query_params[k][-1] if isinstance(at.query_params[k], list) else at.query_params[k]
            for k in at.query_params}


def from_link(page: str, params: dict[str, str]) -> AppTest:
    at = AppTest.from_file(APP, default_timeout=180)
    for key, value in params.items():
        at.query_params[key] = value
    at.switch_page(f"pages/{page}.py").run()
    assert not at.exception, at.exception
    return at


def metrics(at: AppTest) -> dict[str, str]:
    return {m.label: m.value for m in at.metric}


def test_a_planning_view_survives_a_reload():
    at = open_page("planning")
    at.selectbox(key="plan_kernel").set_value("vanilla").run()
    at.radio(key="plan_method").set_value("pi").run()
    at.slider(key="plan_radius").set_value(0.1).run()
    at.slider(key="plan_iter").set_value(2).run()
    assert not at.exception
    params = query(at)
    assert params == {"pk": "vanilla", "alg": "pi", "rplan": "0.1", "k": "2"}
    again = from_link("planning", params)  # a reload is a new session on the same address
    for key, value in {"plan_kernel": "vanilla", "plan_method": "pi", "plan_radius": 0.1, "plan_iter": 2}.items():
        assert again.session_state[key] == value, key
    assert metrics(again) == metrics(at)
    assert query(again) == params


def test_the_robust_pairs_and_the_price_curve_travel_in_the_link():
    at = open_page("robust", price_methods=["vanilla"])
    at.selectbox(key="robust_method").set_value("moment").run()
    at.selectbox(key="adv_kernel").set_value("vanilla").run()
    at.selectbox(key="adv_state").set_value(5).run()
    at.toggle(key="price_show").set_value(True).run()
    at.radio(key="price_column").set_value("nominal").run()
    assert not at.exception
    params = query(at)
    assert {"rmethod": "moment", "advk": "vanilla", "advs": "5", "price": "1", "pvalue": "nominal",
            "pmethods": "vanilla"}.items() <= params.items()
    again = from_link("robust", params)
    assert again.session_state["robust_method"] == "moment" and again.session_state["adv_state"] == 5
    assert metrics(again) == metrics(at)


def test_the_teaching_world_and_the_corners_travel_in_the_link():
    at = open_page("side_information")
    at.selectbox(key="si_corner_0").set_value(7).run()
    assert query(at) == {"c1": "7"}
    again = from_link("side_information", {"c1": "7"})
    assert again.selectbox(key="si_corner_0").value == 7
    at.radio(key="si_world").set_value("teaching").run()
    assert query(at)["world"] == "teaching"
    again = from_link("side_information", {"world": "teaching"})
    assert again.radio(key="si_world").value == "teaching"


@pytest.mark.parametrize("params, named", [
    ({"k": "-1"}, "k=-1"), ({"alg": "dijkstra"}, "alg=dijkstra"), ({"pk": "<b>x</b>"}, "pk="),
    ({"rplan": "nan"}, "rplan=nan"), ({"c2": "999"}, "c2=999"), ({"advs": "1e9"}, "advs="),
    ({"psets": "tv,tv"}, "psets="), ({"teacher": "yes"}, "teacher=yes"),
])
def test_a_hostile_page_value_is_refused_with_one_warning(params, named):
    at = from_link("planning", {**params, "rplan": params.get("rplan", "0.2")} if "rplan" not in params
                   else params)
    warnings = [w.value for w in at.warning if w.value.startswith("Link")]
    assert len(warnings) == 1 and named in warnings[0], warnings
    assert "<b>" not in warnings[0]
    if "rplan" not in params:
        assert at.session_state["plan_radius"] == pytest.approx(0.2)  # the good value is kept

