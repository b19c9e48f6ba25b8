"""Sweeps on a problem given by its arrays: the engine, the service and the Estimation and Experiments pages.

An uploaded problem has no name that rebuilds it, so the engine keys and
seeds its cells by its content (``ibe_core.experiments.worlds``): the same
arrays reuse the same cells, other arrays are another problem, and workers
get the arrays with the sweep's context.
"""
from __future__ import annotations

import base64
import io as pyio
import json
from pathlib import Path

import numpy as np
import pytest
import streamlit as st
from streamlit.testing.v1 import AppTest

from ibe_core import envs, experiments, io, service
from ibe_core.experiments import worlds
from ui import cache as ui_cache
from ui import uploads

APP = str(Path(__file__).resolve().parents[1] / "app.py")
METHODS = ["vanilla", "distance", "q_learning"]


@pytest.fixture(autouse=True)
def _fresh_caches(monkeypatch, tmp_path):
    st.cache_data.clear()
    monkeypatch.setattr(ui_cache, "cell_dir", lambda: str(tmp_path / "cells"))  # no cells of other tests
    yield


def saved(prob) -> bytes:
    buf = pyio.BytesIO()
    io.save_problem(prob, buf)
    return buf.getvalue()


LAKE = envs.make("frozen_lake", r_t=0.6)
LAKE_FILE = saved(LAKE)


def bare_file(support_gap: bool) -> bytes:
    """A 5-state problem without features or layout; with ``support_gap`` the target leaves the source's support."""
    rng = np.random.default_rng(4)
    Ps, Pt = rng.random((5, 2, 5)) + 0.05, rng.random((5, 2, 5)) + 0.05
    if support_gap:
        Ps[1, 0, 3] = 0.0
    buf = pyio.BytesIO()
    np.savez(buf, P_source=Ps / Ps.sum(axis=2, keepdims=True), P_target=Pt / Pt.sum(axis=2, keepdims=True),
             R=rng.random((5, 2)), gamma=np.array(0.8))
    return buf.getvalue()


def quiet(rows):
    return rows.drop(columns="seconds")


# --------------------------------------------------------------------------- the engine


def test_a_given_problem_is_keyed_by_its_content(tmp_path):
    first = experiments.sweep(io.load_problem(LAKE_FILE), METHODS, sample_sizes=[10, 50], runs=2, cache_dir=tmp_path)
    assert first.attrs["tasks"]["groups"] == 4 and set(first["env"]) == {"frozen_lake"}
    assert np.isfinite(first["performance"]).all()
    # the same arrays, loaded again (another object): every cell is read from the cache
    again = experiments.sweep(io.load_problem(LAKE_FILE), METHODS, sample_sizes=[10, 50], runs=2,
                              cache_dir=tmp_path)
    assert again.attrs["tasks"]["backend"] == "cache"
    assert quiet(again).equals(quiet(first))
    # one more size: only its cells are computed
    more = experiments.sweep(LAKE, METHODS, sample_sizes=[10, 50, 100], runs=2, cache_dir=tmp_path)
    assert more.attrs["tasks"]["groups"] == 2
    # other arrays are another problem, even under the same name
    other = experiments.sweep(envs.make("frozen_lake", r_t=0.7), METHODS, sample_sizes=[10], runs=2,
                              cache_dir=tmp_path)
    assert other.attrs["tasks"]["groups"] == 2
    # the built-in world of the same name is not the given problem: its own cells, its own seeds
    named = experiments.sweep("frozen_lake", METHODS, sample_sizes=[10], runs=2, env_params={"r_t": 0.6},
                              cache_dir=tmp_path)
    assert named.attrs["tasks"]["groups"] == 2


def test_a_given_problem_runs_the_same_on_worker_processes():
    prob = io.load_problem(LAKE_FILE)
    local = experiments.sweep(prob, ["vanilla", "fqi"], sample_sizes=[10, 50], runs=2)
    parallel = experiments.sweep(prob, ["vanilla", "fqi"], sample_sizes=[10, 50], runs=2, n_jobs=2)
    assert parallel.attrs["tasks"]["backend"] == "joblib"
    assert quiet(parallel).equals(quiet(local))


def test_cell_counts_and_studies_take_a_given_problem(tmp_path):
    counts = experiments.cell_counts(LAKE, 30, 1, seed=2)
    assert counts.shape == (16, 4, 16) and counts.sum() == 30
    assert np.array_equal(counts, experiments.cell_counts(io.load_problem(LAKE_FILE), 30, 1, seed=2))
    rows = experiments.study_rows("misspec", LAKE, ["distance"], sample_sizes=[5], runs=1, grid=[0.5, 1.0],
                                  cache_dir=tmp_path)
    assert set(rows["env"]) == {"frozen_lake"} and rows["performance"].notna().all()
    assert len(rows) == experiments.study_total("misspec", ["distance"], [5], 1, [0.5, 1.0])


def test_keywords_with_a_given_problem_are_refused():
    with pytest.raises(ValueError, match="env_params apply to an environment given by name"):
        experiments.sweep(LAKE, ["vanilla"], sample_sizes=[5], runs=1, env_params={"r_t": 0.5})
    with pytest.raises(ValueError, match="Unknown environment"):
        experiments.sweep(LAKE.source, ["vanilla"], sample_sizes=[5], runs=1)


def test_a_built_in_world_keeps_its_cache_key():
    world = worlds.resolve_world("taxi", {"r_t": 0.5})
    assert world.descriptor() == {"env": "taxi", "env_params": world.params} and world.given is None
    assert world.env_id == experiments.cells.stable_id(json.dumps({"env": "taxi", "env_params": world.params},
                                                                  sort_keys=True))
    given = worlds.resolve_world(LAKE)
    assert given.descriptor()["problem"] == experiments.cells.problem_digest(LAKE) and given.env_id != world.env_id


# --------------------------------------------------------------------------- the service


def test_the_service_sweeps_an_uploaded_problem_without_its_transitions():
    params = service.problem_params(service.register_problem(LAKE_FILE))
    key = service.register_transitions(b"s,a,s_next\n0,1,4\n", 16, 4)
    world, env_params = service.sweep_env(service.UPLOADED, service.with_transitions(params, key))
    assert env_params is None and experiments.cells.problem_digest(world) == experiments.cells.problem_digest(LAKE)
    rows = service.tv_error_size(service.UPLOADED, service.with_transitions(params, key), ("vanilla",), 20, 2, 0)
    assert len(rows) == 4 and rows["tv_error"].between(0, 1).all()
    assert rows.equals(service.tv_error_size(service.UPLOADED, params, ("vanilla",), 20, 2, 0))


def test_sweep_limits_name_what_a_problem_cannot_run():
    assert service.sweep_limits("frozen_lake", service.default_params("frozen_lake")) == {
        "unavailable": {}, "caveats": {}}
    params = service.problem_params(service.register_problem(bare_file(support_gap=True)))
    limits = service.sweep_limits(service.UPLOADED, params)
    assert set(limits["unavailable"]) == {"density_global", "density_local"}
    assert "Pt[1, 0, 3]" in limits["unavailable"]["density_local"]
    assert set(limits["caveats"]) == {"moment", "fqi", "iwfqi"}


# --------------------------------------------------------------------------- the pages


def start(**state) -> AppTest:
    at = AppTest.from_file(APP, default_timeout=120)
    for key, value in {"est_sizes": [10, 50], "est_runs": 2, "est_methods": ["vanilla", "distance"],
                       "exp_sizes": [10], "exp_runs": 2, "exp_figure": 3,
                       "exp_methods": ["vanilla", "moment"], **state}.items():
        at.session_state[key] = value
    at.run()
    at.switch_page("pages/environment.py").run()
    return at


def upload(at: AppTest, widget: str, name: str, data: bytes) -> AppTest:
    at.file_uploader(key=widget).set_value((name, data, "application/octet-stream")).run()
    assert not at.exception, at.exception
    return at


def fine(at: AppTest) -> None:
    assert not at.exception, at.exception
    assert not at.error, [e.value for e in at.error]
    assert not at.warning, [w.value for w in at.warning]


def curves(at: AppTest, key: str) -> list[float]:
    spec = json.loads(at.get_by_key(key).proto.spec)
    values = []
    for trace in spec["data"]:
        y = trace.get("y")
        if isinstance(y, dict) and "bdata" in y:
            y = np.frombuffer(base64.b64decode(y["bdata"]), dtype=y["dtype"]).tolist()
        values += [float(v) for v in (y or []) if v is not None]
    return values


def summary(at: AppTest) -> str:
    return next(c.value for c in at.caption if "computed now" in c.value)


def test_estimation_and_experiments_run_on_an_uploaded_problem():
    at = upload(start(), uploads.PROBLEM_WIDGET, "lake.npz", LAKE_FILE)
    upload(at, uploads.TRANSITIONS_WIDGET, "log.csv", b"s,a,s_next\n0,1,4\n4,1,8\n")
    assert at.query_params["data"] == "problem,transitions"
    at.switch_page("pages/estimation.py").run()
    fine(at)
    values = curves(at, "est_curves")
    assert values and all(0 <= v <= 1 for v in values)  # TV errors
    assert any("log.csv" in i.value and "not used here" in i.value for i in at.info)
    assert at.query_params["data"] == "problem,transitions"  # the link still says uploaded data are in use

    at.switch_page("pages/experiments.py").run()
    fine(at)
    assert any("not used here" in i.value for i in at.info)
    assert curves(at, "exp_curves")
    total = 4 * 1 * 2  # vanilla, moment and the two reference policies x one size x two runs
    assert summary(at).startswith(f"{total} cells: {total} computed now, 0 from earlier runs")
    # the same request again: nothing is computed
    at.run()
    fine(at)
    assert summary(at).startswith(f"{total} cells: 0 computed now, {total} from earlier runs")
    # one more method: only its cells
    at.multiselect(key="exp_methods").set_value(["vanilla", "moment", "distance"]).run()
    fine(at)
    assert summary(at).startswith(f"{total + 2} cells: 2 computed now, {total} from earlier runs")
    # Stop shows the finished cells of the uploaded problem (read back by its content)
    state = at.session_state
    params = service.problem_params(state[uploads.PROBLEM]["key"])
    at.session_state["exp_stopped"] = (service.UPLOADED, params, 3, ("vanilla", "moment", "distance"), (10,), 2, 0,
                                       state["exp_radius"])
    at.run()
    fine(at)
    assert any(i.value.startswith(f"Stopped after {total + 2} of {total + 2} cells") for i in at.info)


def test_a_problem_without_features_offers_what_works_and_says_why():
    at = upload(start(est_methods=["vanilla", "density_local"], exp_methods=["vanilla", "density_local", "fqi"]),
                uploads.PROBLEM_WIDGET, "bare.npz", bare_file(support_gap=True))
    for page, widget in (("estimation", "est_methods"), ("experiments", "exp_methods")):
        at.switch_page(f"pages/{page}.py").run()
        fine(at)
        assert "density_local" not in at.multiselect(key=widget).options
        assert "density_local" not in at.multiselect(key=widget).value
        shown = [c.value for c in at.caption]
        assert any(c.startswith("Not offered for this problem — Density IBE") and "Pt[1, 0, 3]" in c for c in shown)
        assert any("no features of its own" in c for c in shown)
        assert curves(at, "est_curves" if page == "estimation" else "exp_curves")
    # back on a built-in world, the methods set aside for the upload are chosen again
    at.sidebar.selectbox(key="env").set_value("frozen_lake").run()
    for page, widget in (("estimation", "est_methods"), ("experiments", "exp_methods")):
        at.switch_page(f"pages/{page}.py").run()
        assert not at.exception, at.exception
        assert "density_local" in at.multiselect(key=widget).value
