"""Every page in Streamlit's AppTest: renders from defaults, reacts to a widget, shows bad input as an error.

Figures are checked on the plotly spec the page sends; numbers on the
metrics.  Budgets are kept small (through the same session-state keys the
widgets use) so the whole file runs in well under a minute.
"""
from __future__ import annotations

import base64
import json
from pathlib import Path

import numpy as np
import pytest
import streamlit as st
from streamlit.testing.v1 import AppTest

from ui import scenarios

APP = str(Path(__file__).resolve().parents[1] / "app.py")


@pytest.fixture(autouse=True)
def _fresh_caches():
    st.cache_data.clear()
    yield


def start(page: str | None = None, **state) -> AppTest:
    """The app after one run (on ``pages/<page>.py`` if given, else the lesson), with ``state`` preset."""
    at = AppTest.from_file(APP, default_timeout=120)
    for key, value in state.items():
        at.session_state[key] = value
    at.run()
    assert not at.exception, at.exception
    if page is not None:
        at.switch_page(f"pages/{page}.py").run()
        assert not at.exception, at.exception
    return at


def figure(at: AppTest, key: str) -> dict:
    return json.loads(at.get_by_key(key).proto.spec)


def array(x) -> np.ndarray:
    """A plotly array from the spec: plain list, or plotly >= 6's base64 typed array."""
    if isinstance(x, dict) and "bdata" in x:
        out = np.frombuffer(base64.b64decode(x["bdata"]), dtype=x["dtype"])
        if "shape" in x:
            shape = x["shape"]
            shape = [int(v) for v in shape.split(",")] if isinstance(shape, str) else shape
            out = out.reshape(shape)
        return out
    return np.asarray(x, dtype=float)


def metric(at: AppTest, label: str) -> str:
    found = [m.value for m in at.metric if m.label.startswith(label)]
    assert found, f"no metric {label!r} among {[m.label for m in at.metric]}"
    return found[0]


def errors(at: AppTest) -> list[str]:
    return [e.value for e in at.error]


def assert_fine(at: AppTest) -> None:
    assert not at.exception, at.exception
    assert not errors(at), errors(at)


# --------------------------------------------------------------------------- Lesson and layout
def test_lesson_page_links_every_page_and_draws_the_sidebar():
    at = start()
    assert_fine(at)
    assert at.title[0].value.endswith("IBE Lab")
    assert at.sidebar.selectbox(key="env").value == "frozen_lake"


@pytest.mark.parametrize("page", ["environment", "side_information", "estimation", "policy", "robust",
                                  "experiments"])
def test_every_page_as_the_first_run_draws_the_sidebar(page):
    # A deep link: the page is the session's first run, the lesson never ran before it.
    at = AppTest.from_file(APP, default_timeout=120)
    at.session_state["est_runs"] = 1
    at.session_state["exp_runs"] = 1
    at.switch_page(f"pages/{page}.py").run()
    assert_fine(at)
    assert at.sidebar.selectbox(key="env").value == "frozen_lake"
    assert at.get("plotly_chart"), f"{page} drew no figure"


def test_sidebar_values_survive_page_switches():
    at = start("environment")
    at.sidebar.number_input(key="seed").set_value(7).run()
    at.sidebar.number_input(key="param_alpha").set_value(0.6).run()
    for page in ("robust", "lesson", "environment"):
        at.switch_page("app.py" if page == "lesson" else f"pages/{page}.py").run()
        assert_fine(at)
        assert at.sidebar.number_input(key="seed").value == 7
        assert at.sidebar.number_input(key="param_alpha").value == pytest.approx(0.6)


# --------------------------------------------------------------------------- Environment
def test_environment_page_from_defaults():
    at = start("environment")
    assert_fine(at)
    assert at.title[0].value.endswith("Environment")
    assert at.latex, "teaching formula missing"
    assert metric(at, "states") == "16"
    heat = figure(at, "env_map")["data"][0]
    assert array(heat["z"]).shape == (4, 4)


def test_environment_choice_changes_map_and_kernel_and_holds_across_pages():
    at = start("environment")
    before = array(figure(at, "env_kernel")["data"][1]["y"])
    at.selectbox(key="pair_action").set_value(2).run()
    assert_fine(at)
    assert not np.allclose(array(figure(at, "env_kernel")["data"][1]["y"]), before)
    at.selectbox(key="env").set_value("taxi").run()
    assert_fine(at)
    assert metric(at, "states") == "108"
    assert array(figure(at, "env_map")["data"][0]["z"]).shape == (6, 6)
    at.switch_page("pages/policy.py").run()
    assert_fine(at)
    at.switch_page("pages/environment.py").run()
    assert at.selectbox(key="env").value == "taxi"
    assert metric(at, "states") == "108"


def test_shift_parameter_moves_the_tv_gap():
    at = start("environment")
    gap = metric(at, "mean TV")
    at.number_input(key="param_alpha").set_value(0.5).run()
    assert_fine(at)
    assert metric(at, "mean TV") != gap


def test_control_environment_draws_its_reward_by_state():
    at = start("environment", env="pendulum")
    assert_fine(at)
    heat = figure(at, "env_map")["data"][0]
    assert array(heat["z"]).shape == (12, 20)
    assert "Reward" in figure(at, "env_map")["layout"]["title"]["text"]


def test_custom_map_is_drawn():
    at = start("environment")
    at.text_area(key="param_desc").set_value("SFH\nFFG").run()
    assert_fine(at)
    assert metric(at, "states") == "6"
    assert array(figure(at, "env_map")["data"][0]["z"]).shape == (2, 3)


def test_malformed_map_shows_the_cores_message_and_the_page_recovers():
    at = start("environment")
    at.text_area(key="param_desc").set_value("SFX\nFFG").run()
    assert not at.exception
    assert any("unknown character 'X'" in e for e in errors(at))
    at.button(key="reset_params").click().run()
    assert_fine(at)
    assert metric(at, "states") == "16"


def test_out_of_range_shift_parameter_is_an_error_not_a_traceback():
    at = start("environment")
    at.number_input(key="param_alpha").set_value(1.5).run()
    assert not at.exception
    assert any("alpha must be a number in [0, 1], got 1.5" in e for e in errors(at))


# --------------------------------------------------------------------------- Side information
def test_side_information_page_from_defaults():
    at = start("side_information")
    assert_fine(at)
    assert metric(at, "true target inside") == "yes"
    names = [t["name"] for t in figure(at, "si_bars")["data"]]
    assert names == ["target", "source", "vanilla estimate", "constrained estimate"]


def test_mis_specified_side_information_leaves_the_target_outside():
    at = start("side_information")
    constrained = array(figure(at, "si_bars")["data"][3]["y"])
    at.radio(key="si_mode").set_value("mis-specified").run()
    at.slider(key="si_factor").set_value(0.5).run()
    assert_fine(at)
    assert metric(at, "true target inside") == "no"
    assert not np.allclose(array(figure(at, "si_bars")["data"][3]["y"]), constrained)


def test_infeasible_side_information_is_an_error():
    at = start("side_information")
    at.selectbox(key="si_kind").set_value("density_global").run()
    at.radio(key="si_mode").set_value("mis-specified").run()
    at.slider(key="si_factor").set_value(0.1).run()
    assert not at.exception
    assert errors(at), "an infeasible density bound must be reported"
    # Still usable: back to the oracle.
    at.radio(key="si_mode").set_value("oracle").run()
    assert_fine(at)


# --------------------------------------------------------------------------- Estimation
QUICK_EST = {"est_sizes": [10, 100], "est_runs": 2, "est_methods": ["vanilla", "distance", "density_local"]}


def test_estimation_page_from_defaults():
    at = start("estimation")
    assert_fine(at)
    names = {t.get("name") for t in figure(at, "est_curves")["data"]}
    assert {"Vanilla IBE", "Density IBE (local)", "Source"} <= names
    assert figure(at, "est_fim")["data"] and figure(at, "est_crb")["data"]


def test_estimation_methods_choose_the_curves():
    at = start("estimation", **QUICK_EST)
    assert_fine(at)
    curves = lambda: {t.get("name") for t in figure(at, "est_curves")["data"] if t.get("mode")}  # noqa: E731
    assert "Distance IBE" in curves()
    at.multiselect(key="est_methods").unselect("distance").run()
    assert_fine(at)
    assert "Distance IBE" not in curves() and "Vanilla IBE" in curves()


def test_a_tighter_moment_prior_gains_more_information():
    at = start("estimation", **QUICK_EST)
    gain = float(metric(at, "information gained").lstrip("× "))
    at.slider(key="fim_mean_bound").set_value(0.1).run()
    assert_fine(at)
    assert float(metric(at, "information gained").lstrip("× ")) > gain > 1.0


def test_estimation_without_sizes_is_an_error():
    at = start("estimation", **QUICK_EST)
    at.multiselect(key="est_sizes").unselect(10).unselect(100).run()
    assert not at.exception
    assert any("sample sizes is empty" in e for e in errors(at))


# --------------------------------------------------------------------------- Policy
def test_policy_page_from_defaults_draws_three_panels():
    at = start("policy")
    assert_fine(at)
    heats = [t for t in figure(at, "policy_grid")["data"] if t["type"] == "heatmap"]
    assert len(heats) == 3
    assert float(metric(at, "Target-optimal")) >= float(metric(at, "Source-optimal"))
    assert "→" in np.asarray(heats[1]["text"]).ravel() or "←" in np.asarray(heats[1]["text"]).ravel()


def test_policy_follows_the_estimator_and_the_budget():
    at = start("policy")
    first = figure(at, "policy_grid")["data"][0]
    at.sidebar.number_input(key="n").set_value(5).run()
    assert_fine(at)
    assert figure(at, "policy_grid")["data"][0] != first
    at.selectbox(key="policy_method").set_value("vanilla").run()
    assert_fine(at)
    assert any(label.startswith("Vanilla IBE") for label in (m.label for m in at.metric))


def test_policy_taxi_slices():
    at = start("policy", env="taxi")
    assert_fine(at)
    z0 = array(figure(at, "policy_grid")["data"][0]["z"])
    at.select_slider(key="policy_slice").set_value(1).run()
    assert_fine(at)
    assert not np.allclose(array(figure(at, "policy_grid")["data"][0]["z"]), z0, equal_nan=True)


def test_control_policy_uses_the_layouts_two_dimensions():
    at = start("policy", env="cart_pole")
    assert_fine(at)
    heat = figure(at, "policy_grid")["data"][0]
    assert array(heat["z"]).shape == (5, 4)
    assert figure(at, "policy_grid")["layout"]["yaxis"]["title"]["text"] == "pole angle (deg)"


def test_absurd_budget_is_an_error():
    at = start("policy")
    at.sidebar.number_input(key="n").set_value(10**9).run()
    assert not at.exception
    assert any("sample budget n must be a whole number in [1, 1,000,000], got 1000000000" in e for e in errors(at))


# --------------------------------------------------------------------------- Robust
def test_robust_page_from_defaults():
    at = start("robust")
    assert_fine(at)
    assert metric(at, "evaluation error within bound").endswith(" of 7")
    assert len(figure(at, "robust_values")["data"][0]["y"]) == 8


def test_radius_sliders_change_values():
    at = start("robust")
    optimum = metric(at, "robust optimum")
    bars = array(figure(at, "robust_values")["data"][0]["x"])
    at.slider(key="robust_eval_radius").set_value(0.3).run()
    assert_fine(at)
    assert float(metric(at, "robust optimum")) < float(optimum)
    assert np.all(array(figure(at, "robust_values")["data"][0]["x"]) <= bars + 1e-9)
    assert at.warning, "R' != R must be flagged"
    at.slider(key="robust_train_radius").set_value(0.3).run()
    assert_fine(at)
    assert not at.warning


def test_radius_choice_survives_a_visit_elsewhere():
    at = start("robust")
    at.slider(key="robust_eval_radius").set_value(0.25).run()
    at.switch_page("pages/policy.py").run()
    at.switch_page("pages/robust.py").run()
    assert_fine(at)
    assert at.slider(key="robust_eval_radius").value == pytest.approx(0.25)


def test_robust_bad_budget_is_an_error():
    at = start("robust")
    at.sidebar.number_input(key="n").set_value(0).run()
    assert not at.exception
    assert any("sample budget" in e for e in errors(at))


# --------------------------------------------------------------------------- Experiments
QUICK_EXP = {"exp_sizes": [10, 100], "exp_runs": 2}


def test_experiments_page_from_defaults():
    at = start("experiments")
    assert_fine(at)
    names = {t.get("name") for t in figure(at, "exp_curves")["data"]}
    assert "Density IBE (local)" in names
    assert at.get("download_button")


def test_experiments_figure_choice_changes_the_metric():
    at = start("experiments", **QUICK_EXP)
    at.selectbox(key="exp_figure").set_value(3).run()
    at.multiselect(key="exp_methods").set_value(["vanilla", "dro"]).run()
    assert_fine(at)
    fig = figure(at, "exp_curves")
    assert "performance" in fig["layout"]["yaxis"]["title"]["text"]
    names = {t.get("name") for t in fig["data"]}
    assert {"Vanilla IBE", "DRO (source)", "Target"} <= names


def test_experiments_without_methods_is_an_error():
    at = start("experiments", **QUICK_EXP)
    at.multiselect(key="exp_methods").set_value([]).run()
    assert not at.exception
    assert any("at least one method" in e for e in errors(at))


# --------------------------------------------------------------------------- caching
def test_returning_to_a_page_does_not_recompute(monkeypatch):
    from ibe_core import service

    calls = []
    real = service.policy_view
    monkeypatch.setattr(service, "policy_view", lambda *a, **k: calls.append(a) or real(*a, **k))
    at = start("policy")
    at.switch_page("pages/environment.py").run()
    at.switch_page("pages/policy.py").run()
    assert_fine(at)
    assert len(calls) == 1


# --------------------------------------------------------------------------- links
def query_params(at: AppTest) -> dict[str, str]:
    return {key: at.query_params[key][-1] if isinstance(at.query_params[key], list) else at.query_params[key]
            for key in at.query_params}


def from_link(page: str, params: dict[str, str]) -> AppTest:
    """A fresh session (another browser) opening ``page`` with the query ``params``."""
    at = AppTest.from_file(APP, default_timeout=120)
    for key, value in params.items():
        at.query_params[key] = value
    at.switch_page(f"pages/{page}.py").run()
    assert not at.exception, at.exception
    return at


def shown(at: AppTest) -> dict[str, str]:
    return {m.label: m.value for m in at.metric}


def test_defaults_make_a_bare_link():
    at = start("robust")
    assert query_params(at) == {}


@pytest.mark.parametrize("page, controls", [
    ("robust", {"robust_train_radius": 0.2, "robust_eval_radius": 0.3}),
    ("policy", {"policy_method": "moment"}),
    ("side_information", {"si_kind": "moment", "si_mode": "loosened", "si_slack": 0.5, "si_feature_map": "row",
                          "pair_state": 5, "pair_action": 2}),
    ("estimation", {"est_methods": ["vanilla", "moment"], "est_sizes": [10, 50], "est_runs": 2,
                    "crb_n": 1000, "fim_mean_bound": 0.2}),
    ("experiments", {"exp_figure": 3, "exp_methods": ["vanilla", "dro"], "exp_sizes": [10, 50], "exp_runs": 2}),
])
def test_a_link_opens_the_same_view_in_a_new_session(page, controls):
    at = start(page)
    at.sidebar.selectbox(key="env").set_value("cliff_walking").run()
    at.sidebar.number_input(key="param_alpha").set_value(0.4).run()
    at.sidebar.number_input(key="seed").set_value(3).run()
    at.sidebar.number_input(key="n").set_value(300).run()
    for key, value in controls.items():
        at.session_state[key] = value
    at.run()
    assert_fine(at)
    params = query_params(at)
    assert params["env"] == "cliff_walking" and params["alpha"] == "0.4" and params["n"] == "300"
    again = from_link(page, params)
    assert_fine(again)
    assert not again.warning or all("Link" not in w.value for w in again.warning)
    for key, value in {"env": "cliff_walking", "param_alpha": 0.4, "seed": 3, "n": 300, **controls}.items():
        assert again.session_state[key] == value, key
    assert shown(again) == shown(at)
    assert query_params(again) == params


def test_a_custom_map_travels_in_the_link():
    at = start("environment")
    at.text_area(key="param_desc").set_value("SFH\nFFG").run()
    params = query_params(at)
    assert params == {"map": "SFH/FFG"}
    again = from_link("environment", params)
    assert_fine(again)
    assert metric(again, "states") == "6"


@pytest.mark.parametrize("params, named", [
    ({"n": "-5"}, "n=-5"),
    ({"n": "lots"}, "n=lots"),
    ({"reval": "7"}, "reval=7"),
    ({"env": "mars"}, "env=mars"),
    ({"alpha": "1.5"}, "alpha"),
    ({"map": "SFX/FFG"}, "map"),
    ({"map": "SF/F"}, "map=SF/F"),
    ({"est": "vanilla,oracle"}, "est=vanilla,oracle"),
    ({"s": "999"}, "s=999"),
    ({"fig": "99"}, "fig=99"),
    ({"hack": "<script>"}, "hack"),
])
def test_a_hostile_or_stale_link_warns_and_keeps_the_default(params, named):
    at = from_link("robust", {**params, "rtrain": "0.2"})
    assert_fine(at)
    warnings = [w.value for w in at.warning if w.value.startswith("Link")]
    assert len(warnings) == 1 and named in warnings[0], warnings
    assert at.session_state["robust_train_radius"] == pytest.approx(0.2)  # the good value is kept
    assert at.session_state["n"] == 500 and at.session_state["env"] == "frozen_lake"
    assert metric(at, "robust optimum")


def test_a_link_to_the_lesson_sets_the_environment():
    at = AppTest.from_file(APP, default_timeout=120)
    at.query_params["env"] = "taxi"
    at.run()
    assert_fine(at)
    assert at.session_state["env"] == "taxi"


# --------------------------------------------------------------------------- scenarios
PAGE_FILES = ["app.py"] + [f"pages/{p}.py" for p in
                           ("environment", "side_information", "estimation", "policy", "robust", "experiments")]


@pytest.mark.parametrize("name", list(scenarios.SCENARIOS))
def test_every_page_renders_under_each_scenario(name):
    at = start()
    at.sidebar.selectbox(key="scenario").set_value(name).run()
    assert_fine(at)
    for key, value in scenarios.SCENARIOS[name].values.items():
        assert at.session_state[key] == value, key
    assert scenarios.SCENARIOS[name].explanation in [c.value for c in at.sidebar.caption][0]
    for page in PAGE_FILES[1:]:
        at.switch_page(page).run()
        assert_fine(at)
        assert at.get("plotly_chart"), f"{page} drew no figure under {name}"
        for key, value in scenarios.SCENARIOS[name].values.items():
            assert at.session_state[key] == value, (page, key)


def test_a_scenario_resets_what_it_does_not_list():
    at = start("robust")
    at.slider(key="robust_eval_radius").set_value(0.3).run()
    at.sidebar.selectbox(key="scenario").set_value("large_shift").run()
    assert_fine(at)
    assert at.session_state["robust_eval_radius"] == pytest.approx(0.1)
    assert at.session_state["param_alpha"] == pytest.approx(0.9)
    assert query_params(at)["scenario"] == "large_shift"


def test_a_link_naming_only_a_scenario_opens_that_scenario():
    at = from_link("robust", {"scenario": "robustness_pays"})
    assert_fine(at)
    for key, value in scenarios.SCENARIOS["robustness_pays"].values.items():
        assert at.session_state[key] == value, key
    assert "Settings changed since" not in [c.value for c in at.sidebar.caption][0]
    chosen = start("robust")
    chosen.sidebar.selectbox(key="scenario").set_value("robustness_pays").run()
    assert shown(at) == shown(chosen)
    assert query_params(at) == query_params(chosen) == {"scenario": "robustness_pays"}


def test_a_link_under_a_scenario_keeps_a_setting_put_back_to_the_paper_default():
    # the scenario sets R = 0.15; put back to the paper's 0.1 the link must say so, being read on top of it
    at = start("robust")
    at.sidebar.selectbox(key="scenario").set_value("robustness_pays").run()
    at.slider(key="robust_eval_radius").set_value(0.1).run()
    at.sidebar.number_input(key="seed").set_value(4).run()
    assert_fine(at)
    params = query_params(at)
    assert params == {"scenario": "robustness_pays", "reval": "0.1", "seed": "4"}
    again = from_link("robust", params)
    assert_fine(again)
    for key in ("env", "robust_train_radius", "robust_eval_radius", "policy_method", "seed", "scenario"):
        assert again.session_state[key] == at.session_state[key], key
    assert shown(again) == shown(at)
    assert query_params(again) == params


# --------------------------------------------------------------------------- steering long work
from ui import cache as ui_cache  # noqa: E402

SMALL_SWEEP = ("frozen_lake", None, 3, ("vanilla", "distance"), (10, 50), 2, 0, 0.1)


def small_sweep(**change):
    from ibe_core import service

    env, _, figure, methods, sizes, runs, seed, radius = SMALL_SWEEP
    args = {"env": env, "params": service.default_params(env), "figure": figure, "methods": methods,
            "sizes": sizes, "runs": runs, "seed": seed, "radius": radius, **change}
    return args


class Interrupt(Exception):
    pass


def test_a_stopped_sweep_keeps_its_cells_and_a_rerun_computes_only_the_rest(monkeypatch, tmp_path):
    monkeypatch.setattr(ui_cache, "cell_dir", lambda: str(tmp_path))
    args = small_sweep()
    total = ui_cache.sweep_total(args["figure"], args["methods"], args["sizes"], args["runs"])

    def stop_after_one_task(done, total):
        if done > 0:
            raise Interrupt  # what a Stop click does to the running page

    with pytest.raises(Interrupt):
        ui_cache.sweep_cells(**args, progress=stop_after_one_task)
    kept = ui_cache.sweep_cells(**args, only_cached=True)
    assert 0 < len(kept) < total
    watch = ui_cache.SweepProgress(lambda frac, text: None)
    full = ui_cache.sweep_cells(**args, progress=watch)
    assert len(full) == total
    assert watch.cached == len(kept) and watch.computed == total - len(kept)
    # More runs: only the new run's cells are computed.
    watch = ui_cache.SweepProgress(lambda frac, text: None)
    ui_cache.sweep_cells(**{**args, "runs": 3}, progress=watch)
    assert watch.cached == total and watch.computed == total // 2
    # A method taken away and put back costs nothing.
    watch = ui_cache.SweepProgress(lambda frac, text: None)
    ui_cache.sweep_cells(**{**args, "methods": ("vanilla",)}, progress=watch)
    assert watch.computed == 0


def test_sweep_progress_reports_cells_and_an_eta():
    clock = iter([0.0, 10.0, 10.0, 20.0, 20.0])
    shown = []
    watch = ui_cache.SweepProgress(lambda frac, text: shown.append((frac, text)), clock=lambda: next(clock))
    watch(4, 20)  # 4 cells from the cache, the clock starts
    assert shown[-1] == (0.2, "4 of 20 cells done (4 from earlier runs) · estimating the time left…")
    watch(8, 20)  # 4 computed in 10 s -> 12 left, 30 s
    assert shown[-1][1] == "8 of 20 cells done (4 from earlier runs) · about 30 s left"
    assert watch.summary().startswith("20 cells: 4 computed now, 4 from earlier runs")


def test_experiments_stop_button_shows_the_finished_cells_and_continue_resumes():
    from ibe_core import service

    at = start("experiments", **QUICK_EXP)
    assert_fine(at)
    # The Stop button exists only while cells are computed; its callback stores the request it stops.
    state = at.session_state
    request = (state["env"], service.default_params(state["env"]), state["exp_figure"], tuple(state["exp_methods"]),
               tuple(sorted(state["exp_sizes"])), state["exp_runs"], state["seed"], state["exp_radius"])
    at.session_state["exp_stopped"] = request
    at.run()
    assert_fine(at)
    assert any(i.value.startswith("Stopped after") for i in at.info)
    assert figure(at, "exp_curves")["data"]
    at.button(key="exp_continue").click().run()
    assert_fine(at)
    assert not at.info
    assert any("0 computed now" in c.value for c in at.caption)


def test_the_figure_list_puts_the_environments_own_figures_first():
    at = start("experiments", env="pendulum", exp_figure=7, **QUICK_EXP)
    assert_fine(at)
    options = at.selectbox(key="exp_figure").options
    assert options[0].startswith("Fig. 7") and options[1].startswith("Fig. 8")
    assert all("beyond the paper" in o for o in options[2:])
    at.selectbox(key="exp_figure").set_value(3).run()
    assert_fine(at)
    assert any("Fig. 3 shows Frozen Lake, Cliff Walking, Taxi; this is the same study on Pendulum" in c.value
               for c in at.caption)


def test_choosing_an_environment_picks_one_of_its_own_figures_with_readable_curves():
    at = start("experiments", **QUICK_EXP)
    at.selectbox(key="exp_figure").set_value(3).run()
    assert len(at.multiselect(key="exp_methods").value) <= 6
    at.sidebar.selectbox(key="env").set_value("cart_pole").run()
    assert_fine(at)
    assert at.session_state["exp_figure"] == 7
    assert 1 <= len(at.multiselect(key="exp_methods").value) <= 6


# --------------------------------------------------------------------------- smaller defects
import re  # noqa: E402


def test_cramer_rao_caption_and_legend_name_the_same_traces():
    at = start("estimation", env="taxi", est_runs=1, est_sizes=[10], est_methods=["vanilla"])
    assert_fine(at)
    bars = figure(at, "est_crb")["data"]
    assert len(array(bars[0]["y"])) < 108  # not every next state is drawn
    legend = float(re.search(r"trace ([\d.e+-]+)\)", bars[0]["name"]).group(1))
    caption = next(c.value for c in at.caption if "legend" in c.value)
    said = float(re.search(r"sum those bars \(([\d.e+-]+) without", caption).group(1))
    assert said == pytest.approx(array(bars[0]["y"]).sum(), rel=1e-3)
    assert said == pytest.approx(legend, rel=1e-2)


@pytest.mark.parametrize("env, flat", [("frozen_lake", True), ("pendulum", True), ("taxi", False)])
def test_a_flat_tv_map_is_said_in_words(env, flat):
    at = start("environment", env=env)
    assert_fine(at)
    said = any("same gap" in i.value for i in at.info)
    assert said == flat
    if not flat:
        axis = figure(at, "env_tv")["layout"]["xaxis"]
        assert 20 <= len(axis["ticktext"]) <= 60  # Taxi's 108 states are labelled, every k-th one
    else:
        with pytest.raises(KeyError):
            at.get_by_key("env_tv")


def test_robust_table_has_no_none_and_a_vacuous_bound_is_named():
    at = start("robust")
    assert_fine(at)
    table = at.dataframe[0].value
    assert not table.isna().any().any()
    assert "None" not in table.astype(str).to_numpy().ravel()
    assert any("vacuous" in i.value for i in at.info)
    at.sidebar.number_input(key="n").set_value(1_000_000).run()
    assert_fine(at)
    assert not any("vacuous" in i.value for i in at.info)


def test_estimation_explains_that_n_is_spread_over_every_pair():
    at = start("estimation", env="pendulum", est_runs=1, est_sizes=[10, 100], est_methods=["vanilla"])
    assert_fine(at)
    assert any("1200 state–action pairs" in c.value for c in at.caption)
    at = start("estimation", est_runs=1, est_sizes=[1000], est_methods=["vanilla"])
    assert not any("state–action pairs" in c.value for c in at.caption)


def test_bound_figures_have_decade_ticks_and_a_y_title():
    at = start("experiments", exp_figure=9, exp_methods=["vanilla", "distance"], **QUICK_EXP)
    assert_fine(at)
    layout = figure(at, "exp_curves")["layout"]
    assert layout["yaxis"]["title"]["text"] and layout["yaxis"]["dtick"] == 1 and layout["xaxis"]["dtick"] == 1


def test_an_estimator_taken_away_and_put_back_is_not_recomputed(monkeypatch):
    from ibe_core import service

    calls = []
    real = service.tv_error_size
    monkeypatch.setattr(service, "tv_error_size", lambda *a, **k: calls.append(a[2]) or real(*a, **k))
    at = start("estimation", **QUICK_EST)
    first = len(calls)
    assert first == 3 * 2  # estimators x sizes, one cache entry each
    curves = {t["name"]: array(t["y"]) for t in figure(at, "est_curves")["data"] if t.get("name") and not t.get("fill")}
    at.multiselect(key="est_methods").unselect("distance").run()
    at.multiselect(key="est_methods").select("distance").run()
    assert_fine(at)
    assert len(calls) == first
    again = {t["name"]: array(t["y"]) for t in figure(at, "est_curves")["data"] if t.get("name") and not t.get("fill")}
    assert again.keys() == curves.keys()
    for name in curves:
        np.testing.assert_allclose(again[name], curves[name])


# --------------------------------------------------------------------------- presentation
def test_every_figure_saves_an_svg():
    for page in ("environment", "estimation", "robust", "experiments"):
        at = start(page, **QUICK_EST, **QUICK_EXP)
        charts = at.get("plotly_chart")
        assert charts, page
        for chart in charts:
            config = json.loads(chart.proto.config)
            assert config["toImageButtonOptions"]["format"] == "svg", page


def test_presentation_mode_enlarges_text_thickens_lines_and_draws_fewer_curves():
    at = start("experiments", exp_figure=3, exp_methods=["vanilla", "distance", "moment", "density_local",
                                                         "q_learning", "dro"], **QUICK_EXP)
    plain = figure(at, "exp_curves")
    at.sidebar.toggle(key="present").set_value(True).run()
    assert_fine(at)
    big = figure(at, "exp_curves")
    assert big["layout"]["font"]["size"] >= 20 > plain["layout"].get("font", {}).get("size", 12)
    # data curves only: the confidence bands (filled, no outline) are left as they are
    widths = [t["line"]["width"] for t in big["data"] if t.get("mode") in ("lines", "lines+markers")
              and "width" in t.get("line", {}) and not t.get("fill")]
    assert widths and min(widths) >= 4
    curves = lambda fig: {t.get("name") for t in fig["data"] if t.get("mode") == "lines+markers"}  # noqa: E731
    assert len(curves(big)) < len(curves(plain))
    assert any("Presentation mode draws the first 4" in c.value for c in at.caption)
    assert query_params(at)["present"] == "1"


def test_the_toolbar_has_no_deploy_button():
    import tomllib

    config = tomllib.loads((Path(APP).parent / ".streamlit" / "config.toml").read_text())
    assert config["client"]["toolbarMode"] == "viewer"


@pytest.mark.parametrize("compare", ["one", "side", "stacked"])
def test_policy_comparison_layouts(compare):
    at = start("policy", env="pendulum", policy_compare=compare)
    assert_fine(at)
    heats = [t for t in figure(at, "policy_grid")["data"] if t["type"] == "heatmap"]
    assert len(heats) == (1 if compare == "one" else 3)
    if compare == "one":
        at.radio(key="policy_panel").set_value(1).run()
        assert_fine(at)
        assert figure(at, "policy_grid")["layout"]["annotations"][0]["text"] == "Target-optimal"


def test_auto_comparison_keeps_pendulum_cells_readable_and_small_maps_side_by_side():
    at = start("policy", env="pendulum")
    assert len([t for t in figure(at, "policy_grid")["data"] if t["type"] == "heatmap"]) == 1
    at = start("policy")
    assert len([t for t in figure(at, "policy_grid")["data"] if t["type"] == "heatmap"]) == 3


# --------------------------------------------------------------------------- bounds and budgets
@pytest.mark.parametrize(
    "key, value",
    [("param_goal_reward", 1e308), ("param_goal_reward", -1e308), ("param_gamma", 1.0), ("param_r_t", 5.0),
     ("param_alpha", -0.5), ("seed", -1), ("seed", 2**40), ("n", 0), ("n", 10**9)],
)
def test_out_of_range_numbers_are_refused_and_the_page_stays_usable(key, value):
    at = start("policy")
    before = {label: metric(at, label) for label in ("Target-optimal", "Density IBE")}
    widget = at.sidebar.number_input(key=key)
    widget.set_value(value).run()
    assert not at.exception
    name = key.removeprefix("param_")
    wanted = "sample budget n must be a whole number in" if key == "n" else f"{name} must be"
    assert any(wanted in e and f"{value!r}" in e for e in errors(at)), errors(at)
    # refused, not used: the page shows the numbers of the default value again
    assert {label: metric(at, label) for label in before} == before
    assert at.sidebar.number_input(key=key).value != value


def test_huge_goal_reward_never_reaches_the_robust_page():
    at = start("robust")
    at.sidebar.number_input(key="param_goal_reward").set_value(1e308).run()
    assert not at.exception
    assert not any("inf" in e for e in errors(at)), errors(at)
    assert all(np.isfinite(array(figure(at, "robust_values")["data"][0]["x"])))


@pytest.mark.parametrize("env", ["frozen_lake", "cliff_walking", "taxi", "cart_pole"])
def test_every_numeric_control_is_bounded(env):
    at = start("environment", env=env)
    keys = [w.key for w in at.sidebar.number_input]
    assert "n" in keys and "seed" in keys
    for key in keys:
        huge = 2**50 if isinstance(at.sidebar.number_input(key=key).value, int) else 1e300
        at.sidebar.number_input(key=key).set_value(huge).run()
        assert not at.exception, key
        assert any("it is back at" in e for e in errors(at)), (key, errors(at))
        assert at.sidebar.number_input(key=key).value != huge


def test_every_built_in_world_fits_the_pages_limit():
    from ibe_core import service

    for env in service.env_names():
        prob = service.problem(env, service.default_params(env))
        assert prob.n_states * prob.n_actions <= ui_cache.MAX_PAIRS, env


def test_a_30_by_30_map_is_shown_but_not_computed_on():
    import time

    desc = "\n".join(["S" + "F" * 29] + ["F" * 30] * 28 + ["F" * 29 + "G"])
    at = start("environment", param_desc=desc)
    assert not at.exception and not errors(at)
    assert metric(at, "states") == "900"
    for page in ("side_information", "estimation", "policy", "robust", "experiments"):
        t0 = time.perf_counter()
        at.switch_page(f"pages/{page}.py").run()
        assert not at.exception
        assert any("at most 2400" in e and "3600 state-action pairs" in e for e in errors(at)), (page, errors(at))
        assert time.perf_counter() - t0 < 20, page
