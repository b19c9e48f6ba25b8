"""The entry page's lesson: the paper's story in six steps, each opening the page that shows it.

A step's button loads a small scenario into the shared settings (in an
``on_click`` callback, before any widget of the next run exists) and then
opens its page.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import streamlit as st

_GO = "_lesson_go"


@dataclass(frozen=True)
class Step:
    title: str
    text: str
    page: str
    scenario: dict = field(default_factory=dict)


STEPS = (
    Step("1 · Two worlds", "A source world we know and a target world that moves the agent differently.",
         "pages/environment.py", {"env": "frozen_lake", "pair_state": 1, "pair_action": 0}),
    Step("2 · A few samples", "Seen only through a few transitions, the target's estimate is noisy.",
         "pages/side_information.py",
         {"si_world": "teaching", "si_kind": "distance", "si_mode": "loosened", "si_slack": 2.0, "n": 60}),
    Step("3 · Side information", "What we know about the shift carves a set out of the simplex.",
         "pages/side_information.py",
         {"si_world": "teaching", "si_kind": "distance", "si_mode": "oracle", "n": 60}),
    Step("4 · The estimate", "The constrained estimate beats the plain one, and more so with few samples.",
         "pages/estimation.py", {"env": "frozen_lake"}),
    Step("5 · The plan", "Value iteration turns an estimate into a policy, one contraction at a time.",
         "pages/planning.py", {"plan_kernel": "density_local", "plan_method": "vi", "plan_radius": 0.0,
                               "plan_iter": 0}),
    Step("6 · Robustness", "Planning against the worst kernel nearby protects against estimation error.",
         "pages/robust.py", {"robust_train_radius": 0.1, "robust_eval_radius": 0.1, "adv_kernel": "density_local"}),
)


def _load(step: Step) -> None:
    state = st.session_state
    for key, value in step.scenario.items():
        state[key] = value
    state[_GO] = step.page


def show() -> None:
    """Six buttons, two rows of three; pressing one opens its page with its scenario."""
    page = st.session_state.pop(_GO, None)
    if page is not None:
        st.switch_page(page)
    st.subheader("The story in six steps")
    for row in (STEPS[:3], STEPS[3:]):
        cols = st.columns(3)
        for col, step in zip(cols, row):
            with col:
                st.markdown(f"**{step.title}**  \n{step.text}")
                st.button("open", key=f"lesson_{step.title[0]}", on_click=_load, args=(step,),
                          use_container_width=True)
