"""The entry page's lesson: the paper's story in six steps, each a question to answer before the answer shows.

A step asks one question (``ibe_core.service.lesson``); the student picks an
answer (no answer is preselected), and only then the page reveals the answer
the library computes for the settings in use, the numbers behind it and why.
``?teacher=1`` opens the instructor view: every step's expected answer and
notes, without answering.

A step's "open" button goes to its page and sets only that page's own
controls, listed beside the button; the shared settings (environment,
parameters, budget, seed) stay as the visitor chose them.  The settings are
put in an ``on_click`` callback, before any widget of the next run exists.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import streamlit as st

from ibe_core.figures.text import number
from ibe_core.service import lesson as questions
from ui import cache, sidebar

_GO = "_lesson_go"
TEACHER = "teacher"


@dataclass(frozen=True)
class Step:
    title: str
    text: str
    page: str
    scenario: dict = field(default_factory=dict)  # the page's own controls only


STEPS = (
    Step("1 · Two worlds", "A source world we know and a target world that moves the agent differently.",
         "pages/environment.py"),
    Step("2 · A few samples", "Seen only through a few transitions, the target's estimate is noisy.",
         "pages/side_information.py",
         {"si_world": "teaching", "si_kind": "distance", "si_mode": "loosened", "si_slack": 2.0}),
    Step("3 · Side information", "What we know about the shift carves a set out of the simplex.",
         "pages/side_information.py", {"si_world": "teaching", "si_kind": "distance", "si_mode": "oracle"}),
    Step("4 · The estimate", "The constrained estimate beats the plain one, and more so with few samples.",
         "pages/estimation.py"),
    Step("5 · The plan", "Value iteration turns an estimate into a policy, one contraction at a time.",
         "pages/planning.py", {"plan_kernel": "density_local", "plan_method": "vi", "plan_radius": 0.0,
                               "plan_iter": 0}),
    Step("6 · Robustness", "Planning against the worst kernel nearby protects against estimation error.",
         "pages/robust.py", {"robust_train_radius": 0.1, "robust_eval_radius": 0.1, "adv_kernel": "density_local"}),
)

#: How the "open" buttons name the controls they set.
LABELS = {"si_world": "drawing", "si_kind": "side information", "si_mode": "bound", "si_slack": "slack",
          "plan_kernel": "plan on", "plan_method": "algorithm", "plan_radius": "R′", "plan_iter": "k",
          "robust_train_radius": "R′", "robust_eval_radius": "R", "adv_kernel": "adversary planned on"}


def sets(step: Step) -> str:
    """What a step's button sets, in words (empty when it sets nothing)."""
    return ", ".join(f"{LABELS.get(k, k)} = {v}" for k, v in step.scenario.items())


def _load(step: Step) -> None:
    state = st.session_state
    for key, value in step.scenario.items():
        state[key] = value
    state[_GO] = step.page


def _answer(i: int) -> dict | None:
    """The library's answer to question ``i`` for the sidebar's settings (``None`` and an error if it fails)."""
    state = st.session_state
    try:
        cfg = sidebar.settings()
        return cache.lesson_answer(cfg.env, cfg.params, i, cfg.n, cfg.seed, float(state["robust_eval_radius"]))
    except ValueError as exc:
        st.error(f"This question cannot be answered for these settings: {exc}")
        return None


def _reveal(i: int, guess: str) -> None:
    res = _answer(i)
    if res is None:
        return
    right = guess == res["answer"]
    (st.success if right else st.warning)(
        f"{'Right' if right else 'Not this time'}: the answer is **{res['answer']}**. {res['why']}")
    cols = st.columns(len(res["numbers"]))
    for col, (label, value) in zip(cols, res["numbers"].items()):
        col.metric(label, number(value) if isinstance(value, float) else str(value))


def _teacher(i: int) -> None:
    res = _answer(i)
    q = questions.QUESTIONS[i]
    if res is not None:
        st.info(f"**Instructor** — expected answer: **{res['answer']}**. {res['why']}  \n*Note:* {q.note}")


def show() -> None:
    """Six steps, one below the other: a question, the student's answer, then the page that shows it."""
    page = st.session_state.pop(_GO, None)
    if page is not None:
        st.switch_page(page)
    teacher = bool(st.session_state.get(TEACHER))
    st.subheader("The story in six steps")
    st.caption("Each step asks a question about the settings in the sidebar: pick your answer, then read what the "
               "library computes and open the page that shows it." + (
                   " Instructor view: the expected answers and notes are shown." if teacher else ""))
    for i, step in enumerate(STEPS):
        q = questions.QUESTIONS[i]
        with st.container(border=True):
            st.markdown(f"**{step.title}** — {step.text}")
            guess = st.radio(q.prompt, list(q.options), index=None, key=f"lesson_answer_{i}", horizontal=True)
            if teacher:
                _teacher(i)
            if guess is not None:
                _reveal(i, guess)
            c1, c2 = st.columns([1, 3])
            c1.button("open the page", key=f"lesson_{i + 1}", on_click=_load, args=(step,),
                      use_container_width=True)
            what = sets(step)
            c2.caption(f"Sets on that page: {what}." if what else "Sets nothing: the page opens as it is.")
