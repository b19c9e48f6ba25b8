"""What the pages and docs say in words: the A/B caption in labels, the page order, what ends an episode."""
from __future__ import annotations

import re
from pathlib import Path

import pytest
import streamlit as st
from test_app import assert_fine, start

from ibe_core import service
from ui import maths, sidebar

ROOT = Path(__file__).resolve().parents[1]
PAGE_LABELS = [label for _, label, _ in sidebar.PAGES[1:]]


@pytest.fixture(autouse=True)
def _fresh_caches():
    st.cache_data.clear()
    yield


def test_a_pinned_setting_is_described_in_the_pages_words():
    setting = {"env": "frozen_lake", "params": service.default_params("frozen_lake"), "n": 500, "seed": 0,
               "method": "density_local", "set": "chi2", "R_train": 0.1, "R_eval": 0.25, "delta": None}
    assert maths._describe(setting) == ("Frozen Lake, n = 500, seed 0, estimator = Density IBE (local), set = χ², "
                                        "R′ = 0.1, R = 0.25")


def test_the_policy_pages_ab_caption_shows_labels_not_internal_names():
    at = start("policy")
    at.button(key="ab_policy_pin").click().run()
    assert_fine(at)
    caption = next(c.value for c in at.caption if c.value.startswith("A: "))
    assert "estimator = Density IBE (local)" in caption and "Frozen Lake" in caption
    assert not re.search(r"density_local|frozen_lake|method =", caption), caption


def test_the_docs_and_the_lesson_list_the_pages_in_the_sidebars_order():
    text = (ROOT / "docs" / "dashboard.md").read_text()
    listed = re.search(r"lesson order \(([^)]*)\)", text.replace("\n", " ")).group(1)
    assert [p.strip() for p in listed.split(",")] == PAGE_LABELS
    app = (ROOT / "app.py").read_text()
    closing = app[app.rindex("st.caption("):]
    named = sorted(PAGE_LABELS, key=lambda label: closing.index(f"{label}:"))
    assert named == PAGE_LABELS


@pytest.mark.parametrize("env, words", [
    ("frozen_lake", "Holes and the goal are not terminal here"),
    ("cliff_walking", "The goal is not terminal here"),
    ("taxi", "Delivering the passenger does not end the episode here"),
])
def test_the_environment_page_says_holes_and_goals_are_not_terminal(env, words):
    at = start("environment", env=env)
    assert_fine(at)
    assert any(c.value.startswith(words) and "gymnasium" in c.value for c in at.caption)


def test_the_docs_say_holes_and_goals_are_not_terminal():
    text = (ROOT / "docs" / "dashboard.md").read_text().replace("\n", " ")
    assert "Holes and goals do not end an episode" in text
