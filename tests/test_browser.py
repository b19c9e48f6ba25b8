"""End to end in a real headless Chromium: deep links, every page renders, the radius slider changes the value.

Starts ``streamlit run app.py`` on free loopback ports (a fresh server for
each deep link, since the first request of a server is the special one), drives Debian's
``chromium`` through Playwright with every non-loopback request blocked, and
saves one screenshot per page to a temporary folder (printed with ``-s``).
"""
from __future__ import annotations

import re
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.browser

ROOT = Path(__file__).resolve().parents[1]
# The server launcher is shared with the load benchmark.
sys.path.insert(0, str(ROOT / "bench"))
from local_server import IDLE, LOOPBACK, keep_local, streamlit_server  # noqa: E402

PAGES = ["Environment", "Side information", "Estimation", "Policy", "Planning", "Robust", "Experiments"]
# URL path of each page (folder mode: the file name) and its title; "" is the lesson.
DEEP_LINKS = [("", "IBE Lab")] + [(title.lower().replace(" ", "_"), title) for title in PAGES]


def _new_page(browser, width: int = 1400, height: int = 1000):
    page = browser.new_page(viewport={"width": width, "height": height})
    page.route("**/*", keep_local)
    return page


def _nav(page, title: str):
    return page.locator('[data-testid="stSidebar"] [data-testid="stPageLink"]').filter(has_text=title).first


def _wait_idle(page, timeout: float = 120_000) -> None:
    # A rerun first flips the state to "running"; give it a moment to do so.
    page.wait_for_timeout(300)
    page.wait_for_selector(IDLE, timeout=timeout)


def _changed_metric(page, label: str, before: str, timeout_s: float = 90.0) -> str:
    """The metric's value once a rerun has changed it (or its last value at the timeout).

    The slider sends its value after a short debounce, so a single idle check
    can still see the page of the previous run on a loaded machine.
    """
    deadline = time.monotonic() + timeout_s
    value = before
    while time.monotonic() < deadline:
        _wait_idle(page)
        value = _metric_value(page, label)
        if value != before:
            break
    return value


def _metric_value(page, label: str) -> str:
    metric = page.locator('[data-testid="stMetric"]').filter(has_text=label).first
    return metric.locator('[data-testid="stMetricValue"]').inner_text()


@pytest.mark.parametrize("path, title", DEEP_LINKS)
def test_deep_link_as_a_fresh_servers_first_request(browser, path, title):
    # Folder mode runs the page file alone on a fresh server's first request: it must draw the sidebar itself.
    with streamlit_server() as (url, _pid):
        page = _new_page(browser)
        try:
            page.goto(f"{url}/{path}")
            _wait_idle(page)
            page.wait_for_selector('[data-testid="stSidebar"] [data-testid="stSelectbox"]', timeout=120_000)
            assert page.locator("h1").filter(has_text=title).count() == 1, f"no title on /{path}"
            assert page.locator('[data-testid="stException"]').count() == 0, f"exception on /{path}"
            # An info note is page content (e.g. a flat TV map said in words); an error or warning is not.
            problems = page.locator('[data-testid="stAlertContentError"], [data-testid="stAlertContentWarning"]')
            assert problems.count() == 0, f"deep link to /{path} shows an error or a warning"
            assert _nav(page, "Experiments").count() == 1, "navigation links missing"
            if path:
                page.wait_for_selector('[data-testid="stPlotlyChart"] .main-svg', timeout=120_000)
        finally:
            page.close()


def test_every_page_and_the_radius_slider(browser, server, tmp_path_factory):
    shots = tmp_path_factory.mktemp("screenshots")
    page = _new_page(browser)
    try:
        page.goto(server)
        _wait_idle(page)
        for title in PAGES:
            _nav(page, title).click()
            _wait_idle(page)
            assert page.locator('[data-testid="stException"]').count() == 0, f"exception on {title}"
            assert page.locator("h1").filter(has_text=title).count() == 1, f"no title on {title}"
            page.wait_for_selector('[data-testid="stPlotlyChart"] .main-svg', timeout=120_000)
            page.screenshot(path=str(shots / f"{title.lower().replace(' ', '_')}.png"), full_page=True)

        _nav(page, "Robust").click()
        _wait_idle(page)
        before = _metric_value(page, "robust optimum on the target")
        slider = page.get_by_role("slider").nth(1)  # the evaluation radius R
        start = slider.input_value()
        slider.focus()
        for _ in range(10):
            page.keyboard.press("ArrowRight")
        assert slider.input_value() != start, "the radius slider did not move"
        after = _changed_metric(page, "robust optimum on the target", before)
        page.screenshot(path=str(shots / "robust_moved.png"), full_page=True)
        assert before != after, f"the robust value stayed at {before} after moving R"
    finally:
        page.close()
    print(f"screenshots in {shots}")


def _slider_right(page, index: int, steps: int) -> None:
    slider = page.get_by_role("slider").nth(index)
    slider.focus()
    for _ in range(steps):
        page.keyboard.press("ArrowRight")


def test_a_link_round_trip_in_a_new_context_and_a_reload(browser, server):
    page = _new_page(browser)
    try:
        page.goto(f"{server}/robust")
        _wait_idle(page)
        before = _metric_value(page, "robust optimum on the target")
        _slider_right(page, 1, 10)  # the evaluation radius R: 0.10 -> 0.20
        # The slider may send an intermediate value first; the URL follows the last one.
        deadline = time.monotonic() + 60
        while "reval=0.2" not in page.url and time.monotonic() < deadline:
            page.wait_for_timeout(200)
        _wait_idle(page)
        after = _metric_value(page, "robust optimum on the target")
        assert after != before
        link = page.url
        assert "/robust?" in link and "reval=0.2" in link, link
        page.reload()
        _wait_idle(page)
        page.wait_for_selector('[data-testid="stMetric"]', timeout=120_000)
        assert _metric_value(page, "robust optimum on the target") == after, "a reload lost the setting"
        assert float(page.get_by_role("slider").nth(1).input_value()) == pytest.approx(0.2)
    finally:
        page.close()
    other = browser.new_context(viewport={"width": 1400, "height": 1000})
    try:
        fresh = other.new_page()
        fresh.route("**/*", keep_local)
        fresh.goto(link)
        _wait_idle(fresh)
        fresh.wait_for_selector('[data-testid="stMetric"]', timeout=120_000)
        assert _metric_value(fresh, "robust optimum on the target") == after
        assert fresh.locator("h1").filter(has_text="Robust").count() == 1
    finally:
        other.close()


def test_a_hostile_link_warns_and_an_unknown_page_falls_back_to_the_lesson(browser, server):
    page = _new_page(browser)
    try:
        page.goto(f"{server}/robust?n=-3&reval=0.2&evil=%3Cscript%3E")
        _wait_idle(page)
        page.wait_for_selector('[data-testid="stMetric"]', timeout=120_000)
        alerts = page.locator('[data-testid="stAlert"]')
        text = " ".join(alerts.all_inner_texts())
        assert "n=-3" in text and "evil" in text, text
        assert page.locator('[data-testid="stException"]').count() == 0
        page.goto(f"{server}/no_such_page?env=taxi")
        _wait_idle(page)
        assert page.locator("h1").filter(has_text="IBE Lab").count() == 1
        text = " ".join(page.locator('[data-testid="stAlert"]').all_inner_texts())
        assert "no_such_page" in text, text
    finally:
        page.close()


ATTACKER = "attacker.example"
LINK_PAYLOADS = [f"![x](http://{ATTACKER}/p.png)", f"[Log in again](http://{ATTACKER})"]
# Every URL key whose value the link's warning quotes (fig=2 makes "methods" a setting of this view).
QUOTED_KEYS = ["est", "data", "sizes", "xsizes", "methods"]


@pytest.mark.slow
@pytest.mark.browser
@pytest.mark.parametrize("payload", LINK_PAYLOADS, ids=["image", "link"])
def test_a_markdown_payload_in_a_link_is_shown_as_text_and_fetches_nothing(browser, server, payload):
    from urllib.parse import urlencode

    page = _new_page(browser)
    asked: list[str] = []
    page.on("request", lambda request: asked.append(request.url))  # (fired before the route blocks it)
    try:
        page.goto(f"{server}/?{urlencode({**{key: payload for key in QUOTED_KEYS}, 'fig': '2'})}")
        _wait_idle(page)
        page.wait_for_selector('[data-testid="stAlertContentWarning"]', timeout=120_000)
        page.wait_for_timeout(1000)  # (an image would be requested as soon as it is drawn)
        # (read as the visitor reads it: the invisible word joiners that break autolinks left out)
        warnings = [w.replace("\u2060", "") for w in
                    page.locator('[data-testid="stAlertContentWarning"]').all_inner_texts()]
        for key in QUOTED_KEYS:
            assert any(f"Link: {key}={payload}:" in w for w in warnings), (key, warnings)
        assert page.locator(f'img[src*="{ATTACKER}"]').count() == 0
        assert page.locator(f'a[href*="{ATTACKER}"]').count() == 0
        assert page.locator('[data-testid="stAlertContentWarning"] a, [data-testid="stAlertContentWarning"] img'
                            ).count() == 0
        outside = [url for url in asked if not url.startswith(LOOPBACK)]
        assert not outside, outside
    finally:
        page.close()


def _caption_with(page, text: str, timeout_s: float = 180.0) -> str:
    """The first caption containing ``text`` once the page has finished running."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        _wait_idle(page)
        found = page.locator('[data-testid="stCaptionContainer"]').filter(has_text=text)
        if found.count():
            return found.first.inner_text()
        page.wait_for_timeout(300)
    raise AssertionError(f"no caption with {text!r}")


def test_stop_mid_sweep_keeps_cells_and_only_new_cells_are_computed(browser, server):
    # Robust performance (Fig. 4) on Taxi, n = 5000 and 10000: 7 curves, about 0.1 s per cell on a
    # quiet machine -- long enough to press Stop mid-sweep (Frozen Lake finishes before the click).
    page = _new_page(browser)
    try:
        page.goto(f"{server}/experiments?env=taxi&fig=4&xsizes=5000,10000&xruns=1")
        _caption_with(page, "computed now")
        runs = page.get_by_role("slider").nth(0)
        runs.focus()
        for _ in range(11):  # 12 runs: 168 cells, the first run's 14 already finished
            page.keyboard.press("ArrowRight")
        bar = page.locator('[data-testid="stProgress"]')
        text, deadline = "", time.monotonic() + 120
        while time.monotonic() < deadline:
            text = bar.first.inner_text() if bar.count() else ""
            # (the slider may send an intermediate number of runs first)
            if "of 168 cells done" in text and int(text.split(" ")[0]) > 20:
                break
            page.wait_for_timeout(100)
        assert "from earlier runs" in text and "left" in text, text
        page.get_by_role("button").filter(has_text="keeps the finished cells").click()
        _wait_idle(page)
        info = page.locator('[data-testid="stAlert"]').filter(has_text="Stopped after").first.inner_text()
        kept = int(info.split("Stopped after ")[1].split(" ")[0])
        assert 14 < kept < 168, info
        page.wait_for_selector('[data-testid="stPlotlyChart"] .main-svg', timeout=60_000)

        radius = page.get_by_role("slider").nth(1)
        radius.focus()
        page.keyboard.press("ArrowRight")  # R = 0.11: every cell is new
        assert "168 cells: 168 computed now, 0 from earlier runs" in _caption_with(page, "168 computed now")
        radius.focus()
        page.keyboard.press("ArrowLeft")  # back to R = 0.10: only the cells the Stop cut off are computed
        deadline, done, summary = time.monotonic() + 180, None, ""
        while time.monotonic() < deadline:  # until the caption of the R = 0.10 run replaces R = 0.11's
            summary = _caption_with(page, "from earlier runs")
            done = re.search(r"168 cells: (\d+) computed now, ([1-9]\d*) from earlier runs", summary)
            if done:
                break
            page.wait_for_timeout(300)
        assert done, summary
        # Cells already running when Stop was pressed may finish after the message was drawn.
        computed, reused = int(done.group(1)), int(done.group(2))
        assert computed + reused == 168 and kept <= reused < 168, summary
    finally:
        page.close()


SHOTS = [("policy", "/policy?env=pendulum"), ("environment", "/environment?env=cliff_walking"),
         ("experiments", "/experiments"), ("lesson", "/")]


def test_screenshots_for_the_docs_at_desktop_and_phone_width(browser, server):
    docs = ROOT / "docs"
    for width, height in ((1400, 1800), (390, 2400)):
        page = _new_page(browser, width, height)
        try:
            for name, path in SHOTS:
                page.goto(f"{server}{path}")
                _wait_idle(page)
                if path != "/":
                    page.wait_for_selector('[data-testid="stPlotlyChart"] .main-svg', timeout=120_000)
                assert page.locator('[data-testid="stException"]').count() == 0, f"exception on {path}"
                if name == "policy" and width == 1400:
                    # Pendulum's 12 x 20 policy cells are at least 28 px wide on a 1400-px window.
                    box = page.locator('[data-testid="stPlotlyChart"] .nsewdrag').first.bounding_box()
                    assert box["width"] / 20 >= 28 and box["height"] / 12 >= 28, box
                page.wait_for_timeout(500)
                page.screenshot(path=str(docs / f"screenshot_{name}_{width}.png"))
        finally:
            page.close()


def test_clicking_a_map_cell_selects_its_state(browser, server):
    page = _new_page(browser, 1400, 1400)
    try:
        page.goto(f"{server}/environment?env=cliff_walking")
        _wait_idle(page)
        page.wait_for_selector('[data-testid="stPlotlyChart"] .main-svg', timeout=120_000)
        box = page.locator('[data-testid="stPlotlyChart"] .nsewdrag').first.bounding_box()
        # Cliff Walking is 4 x 12: the centre of cell (row 1, column 5) is state 17.
        page.mouse.click(box["x"] + box["width"] * 5.5 / 12, box["y"] + box["height"] * 1.5 / 4)
        deadline = time.monotonic() + 60
        while "s=17" not in page.url and time.monotonic() < deadline:
            page.wait_for_timeout(200)
        _wait_idle(page)
        state = page.locator('[data-testid="stSelectbox"]').filter(has_text="state s").first.locator("input")
        assert state.input_value().startswith("s17 (1,5)"), state.input_value()
        assert "s=17" in page.url
    finally:
        page.close()


def test_uploading_a_problem_and_a_bad_file_in_the_browser(browser, server, tmp_path):
    """The Environment page's uploader in Chromium: a good .npz becomes the environment, a bad file an error."""
    from ibe_core import envs, io

    good, bad = tmp_path / "lake.npz", tmp_path / "broken.npz"
    io.save_problem(envs.make("frozen_lake", r_t=0.6), good)
    bad.write_bytes(b"not an archive")
    page = _new_page(browser)
    page.goto(f"{server}/environment")
    _wait_idle(page)
    page.get_by_text("Your own problem").first.click()
    chooser = page.locator('.st-key-upload_problem_file input[type="file"]')
    chooser.set_input_files(str(bad))
    page.get_by_text("the problem file is not an .npz archive").first.wait_for(timeout=60_000)
    chooser.set_input_files(str(good))
    _wait_idle(page)
    page.wait_for_function("() => new URL(location.href).searchParams.get('data') === 'problem'", timeout=60_000)
    env_box = page.locator('[data-testid="stSidebar"] [data-testid="stSelectbox"]').filter(has_text="Environment")
    assert "lake.npz" in env_box.locator("input").input_value()
    assert _metric_value(page, "states |S|") == "16"
    page.close()
