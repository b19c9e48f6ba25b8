"""Every view as code: the "Reproduce in Python" script of each page prints the numbers the page shows.

Each test opens a page from a link (a scenario, small budgets), takes the
script the page shows, runs it in a fresh namespace and compares every
number it prints with the page's metric of the same label.
"""
from __future__ import annotations

import contextlib
import io
import re
from pathlib import Path

import pytest
import streamlit as st
from streamlit.testing.v1 import AppTest

from ibe_core import service
from ibe_core.service import snippets

APP = str(Path(__file__).resolve().parents[1] / "app.py")
PAGES = ["environment", "side_information", "estimation", "policy", "planning", "robust", "experiments"]
SCENARIOS = ["paper", "small_shift", "robustness_pays"]
# Small budgets where a page sweeps, so each case runs in a few seconds.
SMALL = {"estimation": {"sizes": "10,100", "runs": "2"}, "experiments": {"xsizes": "10,100", "xruns": "2"}}
SET = {"planning": {"k": "3", "alg": "pi"}, "side_information": {"mode": "loosened", "slack": "0.5"}}


@pytest.fixture(autouse=True)
def _fresh_caches():
    st.cache_data.clear()
    yield


def open_link(page: str, query: dict[str, str]) -> AppTest:
    at = AppTest.from_file(APP, default_timeout=240)
    for key, value in query.items():
        at.query_params[key] = value
    at.switch_page(f"pages/{page}.py").run()
    assert not at.exception, at.exception
    return at


def shown_snippet(at: AppTest) -> str:
    codes = [c.value for c in at.code if c.value.startswith('"""IBE Lab')]
    assert len(codes) == 1, "the page shows no Reproduce-in-Python script"
    return codes[0]


def run(code: str) -> dict[str, str]:
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(code, "<snippet>", "exec"), {"__name__": "__snippet__"})
    return snippets.page_numbers(out.getvalue())


@pytest.mark.parametrize("scenario", SCENARIOS)
@pytest.mark.parametrize("page", PAGES)
def test_the_pages_script_prints_the_pages_numbers(page, scenario):
    query = {**({"scenario": scenario} if scenario != "paper" else {}), **SMALL.get(page, {}), **SET.get(page, {})}
    at = open_link(page, query)
    printed = run(shown_snippet(at))
    metrics = {m.label: m.value for m in at.metric}
    if page == "experiments":
        caption = next(c.value for c in at.caption if " rows, one per cell" in c.value)
        assert printed["cells"] == re.match(r"(\d+) rows", caption).group(1)
        return
    compared = {label: value for label, value in printed.items() if label in metrics}
    assert compared, f"no printed label matches a metric: {list(printed)} vs {list(metrics)}"
    assert compared == {label: metrics[label] for label in compared}
    if page not in ("estimation",):
        # every number of the script is one the page shows
        assert set(printed) <= set(metrics), set(printed) - set(metrics)


def test_a_snippet_says_what_it_cannot_name():
    params = service.with_transitions(service.default_params("frozen_lake"), "abc")
    with pytest.raises(ValueError, match="uploaded data"):
        snippets.snippet("policy", "frozen_lake", params, 10, 0, {"method": "vanilla"})
    with pytest.raises(ValueError, match="Unknown page"):
        snippets.snippet("lesson", "frozen_lake", (), 10, 0, {})
    with pytest.raises(ValueError, match="needs the control"):
        snippets.snippet("policy", "frozen_lake", service.default_params("frozen_lake"), 10, 0, {})
