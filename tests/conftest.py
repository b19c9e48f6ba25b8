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
