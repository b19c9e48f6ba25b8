"""Shared pytest configuration.

Hypothesis runs derandomised by default, so a CI run is reproducible: the same
code always meets the same examples.  Set ``HYPOTHESIS_PROFILE=explore`` to
draw fresh random examples locally (failures are then saved in ``.hypothesis``).
"""
from __future__ import annotations

import json
import os
import re

import pytest
from hypothesis import settings

settings.register_profile("repeatable", derandomize=True, deadline=None, print_blob=True)
settings.register_profile("explore", deadline=None, print_blob=True)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "repeatable"))


def pytest_sessionstart(session):
    """Load (on a fresh clone: compile) every compiled kernel before the first test.

    A server defers compiled code until it is loaded, taking the numpy twins
    meanwhile; in the test process it is loaded first, so a page and the
    library call that checks it take the same path.  ``test_compile_ahead``
    tests the deferral itself.
    """
    from ibe_core import _numba

    _numba.warm_all()


def _figure_in_html(html: str) -> dict:
    """The figure a plotly HTML page draws, read back from its ``Plotly.newPlot`` call.

    The page's JSON is decoded, not searched as text: how plotly escapes non-ASCII text
    (``χ²`` or ``\\u03c7\\u00b2``) is its own business.
    """
    call = re.search(r"Plotly\.newPlot\(\s*\"[^\"]+\",\s*", html)
    assert call, "no Plotly.newPlot call in the page"
    decoder = json.JSONDecoder()
    data, end = decoder.raw_decode(html, call.end())
    layout, _ = decoder.raw_decode(html, re.match(r"\s*,\s*", html[end:]).end() + end)
    return {"data": data, "layout": layout}


@pytest.fixture
def figure_in_html():
    """Read back the figure of a plotly HTML page: ``figure_in_html(text) -> {"data", "layout"}``."""
    return _figure_in_html


# --------------------------------------------------------------------------- headless Chromium


@pytest.fixture(scope="module")
def browser():
    """Debian's Chromium driven by Playwright, one per test module; skips, saying why, where either is missing."""
    import shutil
    import sys
    from pathlib import Path

    chromium_path = shutil.which("chromium")
    if chromium_path is None:
        pytest.skip("Debian chromium is not installed (apt-get install -y chromium); the browser test needs it")
    sync_api = pytest.importorskip("playwright.sync_api", reason="playwright is not installed (pip install playwright)")
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
    from local_server import CHROMIUM_ARGS

    with sync_api.sync_playwright() as p:
        chromium = p.chromium.launch(executable_path=chromium_path, headless=True, args=CHROMIUM_ARGS)
        try:
            yield chromium
        finally:
            chromium.close()


@pytest.fixture(scope="module")
def server():
    """The address of a fresh ``streamlit run app.py`` on a loopback port, one per test module."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
    from local_server import streamlit_server

    with streamlit_server() as (url, _pid):
        yield url
