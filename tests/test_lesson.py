"""Predict, then reveal: the lesson's questions, their computed answers, the instructor view, no silent settings.

Each expected answer is checked against the library itself (kernels,
estimates and plans recomputed here), not against written text.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import streamlit as st
from streamlit.testing.v1 import AppTest

from ibe_core import estimation, planning, service, side_info
from ibe_core.service import lesson
from ibe_core.service import maths as views
from ui import lesson as lesson_ui

APP = str(Path(__file__).resolve().parents[1] / "app.py")
N, SEED = 500, 0


@pytest.fixture(autouse=True)
def _fresh_caches():
    st.cache_data.clear()
    yield


def mean_tv(P, Q) -> float:
    return float(0.5 * np.abs(P - Q).sum(axis=-1).mean())


def expected(step: int, env: str) -> str:
    """The answer recomputed from the library's primitives."""
    params = service.default_params(env)
    prob = service.problem(env, params)
    Ps, Pt, R, gamma = prob.source.P, prob.target.P, prob.source.R, prob.source.gamma
    options = lesson.QUESTIONS[step].options
    counts = service.target_counts(prob, N, SEED)
    vanilla = estimation.estimate(counts, Ps, None)
    if step == 0:
        return options[0] if mean_tv(Ps, Pt) > lesson.GAP else options[1]
    if step == 1:
        return options[0] if mean_tv(vanilla, Pt) < mean_tv(Ps, Pt) else options[1]
    if step == 2:
        fitted = estimation.estimate(counts, Ps, side_info.oracle("distance", Ps, Pt))
        return options[0] if mean_tv(fitted, Pt) < mean_tv(vanilla, Pt) else options[1]
    if step == 3:
        ibe = estimation.estimate(counts, Ps, side_info.oracle("density_local", Ps, Pt))
        return options[0] if mean_tv(vanilla, Pt) < mean_tv(ibe, Pt) else options[1]
    if step == 4:
        K = len(views.trace_view(env, params, N, SEED, lesson.IBE, 0.0, "vi")["residuals"])
        return options[0] if K < lesson.SWEEPS else options[1]
    ibe = estimation.estimate(counts, Ps, side_info.oracle("density_local", Ps, Pt))
    values = []
    for radius in (0.0, lesson.R_PRIME):
        _, pi = planning.solve(ibe, R, gamma, radius=radius) if radius else planning.solve(ibe, R, gamma)
        values.append(float(planning.evaluate(pi, Pt, R, gamma, radius=0.1).mean()))
    return options[0] if values[1] > values[0] else options[1]


@pytest.mark.parametrize("env", ["frozen_lake", "cliff_walking"])
@pytest.mark.parametrize("step", range(6))
def test_each_questions_answer_is_the_librarys(step, env):
    got = lesson.answer(step, env, service.default_params(env), N, SEED, 0.1)
    assert got["answer"] in lesson.QUESTIONS[step].options
    assert got["answer"] == expected(step, env)
    for value in got["numbers"].values():
        assert f"{value:.3f}" in got["why"] or str(value) in got["why"] or f"{value:g}" in got["why"]


def test_an_unknown_question_is_refused():
    with pytest.raises(ValueError, match="questions 0 to 5"):
        lesson.answer(6, "frozen_lake", service.default_params("frozen_lake"), N, SEED)


def start(**query) -> AppTest:
    at = AppTest.from_file(APP, default_timeout=180)
    for key, value in query.items():
        at.query_params[key] = value
    at.run()
    assert not at.exception, at.exception
    return at


def test_a_question_shows_no_answer_until_the_student_picks_one():
    at = start()
    radio = at.radio(key="lesson_answer_5")
    assert radio.value is None
    assert not at.success and not [w for w in at.warning if "answer is" in w.value]
    wanted = lesson.answer(5, "frozen_lake", service.default_params("frozen_lake"), N, SEED, 0.1)["answer"]
    wrong = next(o for o in lesson.QUESTIONS[5].options if o != wanted)
    radio.set_value(wrong).run()
    assert not at.exception
    told = [w.value for w in at.warning if "answer is" in w.value]
    assert len(told) == 1 and f"**{wanted}**" in told[0]
    at.radio(key="lesson_answer_5").set_value(wanted).run()
    assert any(f"**{wanted}**" in s.value for s in at.success)


def test_the_instructor_view_shows_every_expected_answer():
    at = start(teacher="1")
    notes = [i.value for i in at.info if i.value.startswith("**Instructor**")]
    assert len(notes) == 6
    for i, note in enumerate(notes):
        want = lesson.answer(i, "frozen_lake", service.default_params("frozen_lake"), N, SEED, 0.1)["answer"]
        assert f"**{want}**" in note
    assert not start().info or not [i for i in start().info if i.value.startswith("**Instructor**")]


def test_the_lesson_keeps_the_shared_settings_and_says_what_it_sets():
    at = start(env="taxi", n="120")
    for i in range(6):
        at.button(key=f"lesson_{i + 1}").click().run()
        assert not at.exception
        assert at.session_state["env"] == "taxi" and at.session_state["n"] == 120
        at.switch_page("app.py").run()
    shared = {"env", "n", "seed", "scenario"} | {k for step in lesson_ui.STEPS for k in step.scenario
                                                 if k.startswith("param_")}
    for step in lesson_ui.STEPS:
        assert not shared & step.scenario.keys()
        for key in step.scenario:
            assert lesson_ui.LABELS[key] in lesson_ui.sets(step)
    captions = [c.value for c in at.caption if c.value.startswith("Sets ")]
    assert len(captions) == 6 and "R′ = 0.1" in captions[5]
