"""Presentation mode: larger fonts and thicker data curves, bands untouched, headline metrics larger.

Figures: ``charts.present_style`` on real builders' figures, compared trace by trace with the
figure as drawn without it.  Metrics: the presentation CSS must enlarge the metric value's own
paragraph over the body-text rule (which, matched alone, would shrink a 36-px metric to 20 px);
checked on the CSS rules, and in Chromium where it is installed.
"""
from __future__ import annotations

import json
import re
import shutil
import sys
from pathlib import Path

import numpy as np
import plotly.graph_objects as go
import pytest

from ibe_core import envs, experiments, service
from ibe_core.figures import curves, grid, simplex
from ibe_core.figures import planning as planning_figures
from ibe_core.service import maths as service_maths
from ui import charts, sidebar

ROOT = Path(__file__).resolve().parents[1]
STREAMLIT_METRIC_PX = 36  # Streamlit's own metric value size


@pytest.fixture(scope="module")
def figures() -> dict[str, go.Figure]:
    rows = experiments.sweep("frozen_lake", ["vanilla", "distance", "source_optimal", "target_optimal"],
                             sample_sizes=[5, 50], runs=3, setting="nonrobust", seed=0)
    layout = envs.make("frozen_lake", seed=0).layout
    S = layout.cells.shape[0]
    residuals = np.array([1.0, 0.5, 0.2, 0.05])
    view = service_maths.simplex_view("frozen_lake", service.default_params("frozen_lake"), "distance",
                                      service.ALL_FEATURES, "oracle", 0.0, 90, 0, 0, 0, (0, 1, 2), world="teaching")
    return {
        "curves": curves.curves_figure(rows, "tv_error"),
        "performance": curves.curves_figure(rows, "performance"),
        "residual": planning_figures.residual_figure(residuals, residuals, np.array([3, 1, 0, 0]), 1, 1e-8),
        "policy": grid.policy_figure(layout, [{"title": "a", "values": np.arange(S, dtype=float),
                                               "policy": np.zeros(S, dtype=int)}]),
        "simplex": simplex.simplex_figure(view),
    }


def plain(obj) -> dict:
    """A figure or trace as plain JSON data (arrays as lists), to compare two of them."""
    return json.loads(obj.to_json())


def styled(fig: go.Figure) -> go.Figure:
    return charts.present_style(go.Figure(fig))


def test_bands_and_regions_keep_their_style(figures):
    bands = 0
    for name, fig in figures.items():
        after = styled(fig)
        for old, new in zip(fig.data, after.data):
            if charts.is_band(old):
                bands += 1
                assert new.line.to_plotly_json() == old.line.to_plotly_json(), name
                assert new.fillcolor == old.fillcolor, name
    assert bands >= 2  # the sweep's 95 % bands and the simplex's feasible region


def test_data_curves_get_thicker_and_their_markers_larger(figures):
    curves_seen = 0
    for name, fig in figures.items():
        after = styled(fig)
        for old, new in zip(fig.data, after.data):
            if not charts.is_data_line(old):
                # bars, heat maps, glyph layers, marker-only traces: unchanged
                assert plain(new) == plain(old), (name, old.type, old.name)
                continue
            curves_seen += 1
            before = old.line.width if old.line.width is not None else 2
            assert new.line.width >= max(charts.PRESENT_LINE, before), (name, old.name)
            assert new.line.width > before
            if "markers" in (old.mode or "") and isinstance(old.marker.size, (int, float)):
                assert new.marker.size > old.marker.size
    assert curves_seen >= 4


def test_figure_text_gets_larger(figures):
    for name, fig in figures.items():
        after = styled(fig)
        assert after.layout.font.size == charts.PRESENT_FONT > (fig.layout.font.size or 12), name
        for old, new in zip(fig.layout.annotations, after.layout.annotations):
            assert new.font.size >= (old.font.size or 12), name


def test_present_style_never_changes_the_figure_it_was_given(figures):
    fig = figures["curves"]
    before = plain(fig)
    styled(fig)
    assert plain(fig) == before


def _rules(css: str) -> list[tuple[str, float]]:
    """(selector, font size in rem) of every ``selector { font-size: Xrem }`` rule."""
    out = []
    for selectors, size in re.findall(r"([^{}]+)\{\s*font-size:\s*([\d.]+)rem;?\s*\}", css.replace("<style>", "")):
        out += [(sel.strip(), float(size)) for sel in selectors.split(",")]
    return out


def _specificity(selector: str) -> tuple[int, int, int]:
    ids = selector.count("#")
    classes = len(re.findall(r"\.[\w-]+|\[[^\]]+\]|:(?!:)[\w-]+", selector))
    tags = len(re.findall(r"(?:^|[\s>+~])([a-z][\w-]*)", selector))
    return ids, classes, tags


def _metric_value_size(css: str) -> float | None:
    """The rem size the cascade gives the metric value's paragraph (``… stMetricValue … p``), if any rule does."""
    matching = [(sel, size) for sel, size in _rules(css)
                if re.search(r"(^|\s)p$", sel) and ("stMetricValue" in sel or "stMetric" not in sel)]
    if not matching:
        return None
    return max(matching, key=lambda r: _specificity(r[0]))[1]


def test_presentation_css_makes_the_metric_values_larger_not_smaller():
    size = _metric_value_size(sidebar.PRESENT_CSS)
    assert size is not None and 16 * size > STREAMLIT_METRIC_PX, sidebar.PRESENT_CSS
    # and the body text still grows
    assert any(sel.endswith(" p") and "stMetric" not in sel and s > 1 for sel, s in _rules(sidebar.PRESENT_CSS))


def test_the_old_rule_set_is_caught():
    old = """<style>
[data-testid="stMetricValue"] { font-size: 3rem; }
.stMainBlockContainer p, .stMainBlockContainer li { font-size: 1.25rem; }
</style>"""
    assert 16 * _metric_value_size(old) < STREAMLIT_METRIC_PX


@pytest.mark.browser
@pytest.mark.slow
def test_metric_values_are_larger_in_chromium():
    if shutil.which("chromium") is None:
        pytest.skip("Debian chromium is not installed")
    sync_api = pytest.importorskip("playwright.sync_api")
    sys.path.insert(0, str(ROOT / "bench"))
    from local_server import CHROMIUM_ARGS, IDLE, keep_local, streamlit_server

    js = """() => Array.from(document.querySelectorAll('[data-testid="stMetricValue"] p'))
                 .map(e => parseFloat(getComputedStyle(e).fontSize))"""
    sizes = {}
    with streamlit_server() as (url, _pid), sync_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=shutil.which("chromium"), headless=True, args=CHROMIUM_ARGS)
        try:
            for query in ("", "?present=1"):
                page = browser.new_page(viewport={"width": 1400, "height": 1000})
                page.route("**/*", keep_local)
                page.goto(f"{url}/policy{query}")
                page.wait_for_timeout(300)
                page.wait_for_selector(IDLE, timeout=120_000)
                page.wait_for_selector('[data-testid="stMetricValue"] p', timeout=60_000)
                sizes[query] = page.evaluate(js)
        finally:
            browser.close()
    assert sizes[""] and sizes["?present=1"]
    assert min(sizes["?present=1"]) > max(sizes[""]) >= STREAMLIT_METRIC_PX - 1
