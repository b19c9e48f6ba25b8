"""Defects a lecture meets: a stopped sweep marks the sizes it left out; Planning's play keeps the slider in step."""
from __future__ import annotations

import json
import math
from pathlib import Path

import pandas as pd
import plotly.graph_objects as go
import pytest
import streamlit as st
from streamlit.testing.v1 import AppTest

from ibe_core import service
from ibe_core.figures import marks
from ui import cache as ui_cache

APP = str(Path(__file__).resolve().parents[1] / "app.py")


@pytest.fixture(autouse=True)
def _fresh_caches():
    st.cache_data.clear()
    yield


def start(page: str, **state) -> AppTest:
    at = AppTest.from_file(APP, default_timeout=180)
    for key, value in state.items():
        at.session_state[key] = value
    at.run()
    at.switch_page(f"pages/{page}.py").run()
    assert not at.exception, at.exception
    return at


def test_planning_play_ends_with_the_slider_on_the_iteration_the_metrics_show():
    at = start("planning")
    assert at.slider(key="plan_iter").value == 0
    at.button(key="plan_play").click().run()
    assert not at.exception
    last = at.slider(key="plan_iter").value
    assert last > 0
    assert any(m.label == f"Bellman residual at k = {last}" for m in at.metric)
    assert at.slider(key="plan_iter").max == last  # the last iteration: where the animation ends
    at.run()  # the next run (any widget) starts from there, not from the start k
    assert any(m.label == f"Bellman residual at k = {last}" for m in at.metric)


def test_a_stopped_sweep_marks_the_sizes_it_has_not_computed(monkeypatch, tmp_path):
    monkeypatch.setattr(ui_cache, "cell_dir", lambda: str(tmp_path))
    quick = {"exp_figure": 3, "exp_methods": ["vanilla"], "exp_runs": 1, "seed": 4}
    at = start("experiments", exp_sizes=[1000], **quick)
    # Stopped with only n = 1000 finished, while n = 10 and 100 are asked for too.
    state = at.session_state
    sizes = [10, 100, 1000]
    at.session_state["exp_sizes"] = sizes
    at.session_state["exp_stopped"] = (state["env"], service.default_params(state["env"]), 3, ("vanilla",),
                                       tuple(sizes), 1, 4, state["exp_radius"])
    at.run()
    assert not at.exception, at.exception
    assert any(i.value.startswith("Stopped after") for i in at.info)
    caption = [c.value for c in at.caption if c.value.startswith("Not finished")]
    assert len(caption) == 1 and "n = 10, 100 not computed" in caption[0], [c.value for c in at.caption]
    fig = json.loads(at.get_by_key("exp_curves").proto.spec)
    lines = [s for s in fig["layout"].get("shapes", []) if s.get("line", {}).get("dash") == "dot"]
    assert sorted(round(s["x0"], 6) for s in lines) == [1.0, 2.0]  # log10 of 10 and 100 on the log axis
    notes = [a["text"] for a in fig["layout"].get("annotations", [])]
    assert "n = 10: not computed" in notes and "n = 100: not computed" in notes


def test_unfinished_sizes_counts_cells_per_size():
    rows = pd.DataFrame({"n": [100, 100, 1000], "method": ["vanilla"] * 3})
    # figure 3 with one method and its two references: 3 cells per (n, run)
    got = service.unfinished_sizes(rows, 3, ["vanilla"], [10, 100, 1000], 1)
    assert got == {10: 0.0, 100: pytest.approx(2 / 3), 1000: pytest.approx(1 / 3)}
    assert service.unfinished_sizes(rows, 4, ["vanilla"], [10], 1) == {10: 0.0}


def test_marks_leave_the_shared_figure_alone_and_follow_a_linear_axis():
    fig = go.Figure(go.Scatter(x=[10, 20], y=[1, 2]))
    out = marks.mark_missing_sizes(fig, {30: 0.5})
    assert not fig.layout.shapes and out.layout.shapes[0].x0 == 30
    assert out.layout.annotations[0].text == "n = 30: 50% done"
    fig.update_xaxes(type="log")
    assert marks.mark_missing_sizes(fig, {30: 0}).layout.shapes[0].x0 == pytest.approx(math.log10(30))
