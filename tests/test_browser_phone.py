"""Phone width in a real headless Chromium: every page at 390 px, no horizontal scroll, no overlapping titles.

The Policy page draws its maps twice, side by side for a wide screen and
stacked for a phone, and the page's CSS shows the one that fits; this checks
that a 390-px screen gets the stacked one and a 1400-px screen the other.
"""
from __future__ import annotations

import sys
from pathlib import Path

import pytest

pytestmark = [pytest.mark.browser, pytest.mark.slow]

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))
from local_server import IDLE, keep_local  # noqa: E402

PHONE = {"width": 390, "height": 844}
PATHS = ["", "environment", "side_information", "estimation", "policy", "planning", "robust", "experiments"]

# Widths in px: the page, its main column, and every drawn chart (hidden ones have no box).
MEASURE = """() => {
  const main = document.querySelector('[data-testid="stMain"]');
  const charts = [...document.querySelectorAll('[data-testid="stPlotlyChart"]')]
    .map(c => c.getBoundingClientRect()).filter(r => r.width > 0).map(r => Math.round(r.right));
  return {scroll: document.documentElement.scrollWidth, inner: window.innerWidth,
          mainScroll: main.scrollWidth, mainClient: main.clientWidth, charts: charts};
}"""
# Pairs of text boxes (titles, annotations) that overlap inside one drawn chart.
OVERLAPS = """() => {
  const out = [];
  for (const chart of document.querySelectorAll('[data-testid="stPlotlyChart"]')) {
    if (chart.getBoundingClientRect().width === 0) continue;
    const boxes = [...chart.querySelectorAll('.infolayer .annotation-text, .infolayer .gtitle')]
      .map(e => [e.textContent, e.getBoundingClientRect()]).filter(([t, r]) => t && r.width > 0);
    for (let i = 0; i < boxes.length; i++) for (let j = i + 1; j < boxes.length; j++) {
      const a = boxes[i][1], b = boxes[j][1];
      if (a.left < b.right - 1 && b.left < a.right - 1 && a.top < b.bottom - 1 && b.top < a.bottom - 1)
        out.push(boxes[i][0] + ' / ' + boxes[j][0]);
    }
  }
  return out;
}"""


def open_page(browser, url: str, path: str, viewport: dict):
    page = browser.new_page(viewport=viewport)
    page.route("**/*", keep_local)
    page.goto(f"{url}/{path}")
    page.wait_for_timeout(300)
    page.wait_for_selector(IDLE, timeout=180_000)
    page.wait_for_timeout(800)  # plotly lays out after the script run ends
    return page


@pytest.mark.parametrize("path", PATHS, ids=[p or "lesson" for p in PATHS])
def test_every_page_fits_a_phone(browser, server, path):
    page = open_page(browser, server, path, PHONE)
    try:
        m = page.evaluate(MEASURE)
        assert m["scroll"] <= m["inner"], m
        assert m["mainScroll"] <= m["mainClient"], m
        assert all(right <= m["inner"] for right in m["charts"]), m
        assert page.evaluate(OVERLAPS) == []
    finally:
        page.close()


def test_the_policy_maps_stack_on_a_phone_and_sit_side_by_side_on_a_wide_screen(browser, server):
    for viewport, shown, hidden in ((PHONE, "phone_only_policy", "wide_only_policy"),
                                    ({"width": 1400, "height": 1000}, "wide_only_policy", "phone_only_policy")):
        page = open_page(browser, server, "policy", viewport)
        try:
            assert page.locator(f".st-key-{hidden}").evaluate("e => getComputedStyle(e).display") == "none"
            box = page.locator(f".st-key-{shown} [data-testid='stPlotlyChart']").bounding_box()
            assert box and box["width"] > 0
            titles = page.locator(f".st-key-{shown} .infolayer .annotation-text")
            tops = sorted({round(t.bounding_box()["y"]) for t in titles.all() if t.bounding_box()})
            if shown == "phone_only_policy":
                assert len(tops) >= 3  # three titles, one above the other
        finally:
            page.close()
