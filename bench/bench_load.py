"""Load on the dashboard server: N concurrent headless Chromium sessions touring every page.

Run: ``python bench/bench_load.py [--env taxi] [--sessions 1 5 10 20] [--soak-rounds 5]``.

Starts ``streamlit run app.py`` on a free loopback port and drives Debian's
``chromium`` through Playwright (every non-loopback request is blocked).  A
*tour* opens the app on ``--env``, visits every page from the sidebar and
moves the first slider of each page that has one (one key press), waiting
after each step until the script run is over and the page is idle.

Printed per N: p50 / p95 time to ready (page switch or slider move until
idle), errors (``st.error`` boxes, timeouts, browser-side failures) and
exceptions (tracebacks shown by Streamlit), and server CPU seconds per
tour.  The first tour of the run is *cold* (empty caches, reported on its
own); every later tour asks for the same results and is *warm*.  Then
``--soak-rounds`` rounds of ``--soak-sessions`` tours measure the server's
resident memory before and after, each time read once Streamlit has let go
of the closed sessions (``--settle``).

Every session visits the same settings, so the warm numbers show what the
server spends on a visit that computes nothing new: the script runs, the
figures and their serialisation.  The machine is shared and has 2 cores:
timings are noisy, compare ratios within one run.
"""
from __future__ import annotations

import argparse
import asyncio
import contextlib
import os
import shutil
import statistics
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from local_server import CHROMIUM_ARGS, IDLE, keep_local, streamlit_server

PAGES = ["Environment", "Side information", "Estimation", "Policy", "Robust", "Planning", "Experiments"]
STEP_TIMEOUT_MS = 240_000
#: Sessions opened at once at most: the browser itself must not starve the server of the 2 cores.
MAX_SESSIONS = 40
#: How long Streamlit keeps a closed session (its MemorySessionStorage default).
SESSION_TTL_S = 120


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process, from ``/proc`` (Linux)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


@dataclass
class TourResult:
    ready: list[float] = field(default_factory=list)  # seconds per step
    errors: list[str] = field(default_factory=list)
    exceptions: list[str] = field(default_factory=list)
    step_cpu: dict[str, float] = field(default_factory=dict)  # server CPU per step (single sessions only)


async def _idle(page) -> float:
    t0 = time.perf_counter()
    await page.wait_for_timeout(300)  # a rerun first flips the state to "running"
    await page.wait_for_selector(IDLE, timeout=STEP_TIMEOUT_MS)
    return time.perf_counter() - t0


async def _check(page, where: str, result: TourResult) -> None:
    for box in await page.locator('[data-testid="stException"]').all():
        result.exceptions.append(f"{where}: {(await box.inner_text())[:200]}")
    for box in await page.locator('[data-testid="stAlertContentError"]').all():
        result.errors.append(f"{where}: {(await box.inner_text())[:200]}")


async def tour(browser, url: str, env: str, pid: int | None = None) -> TourResult:
    """One session: open the app, visit every page, move one slider per page.

    With ``pid`` (a session alone on the server), the server's CPU time of every step is recorded.
    """
    result = TourResult()
    last = [cpu_seconds(pid) if pid else 0.0]

    def step(name: str) -> None:
        if pid:
            now = cpu_seconds(pid)
            result.step_cpu[name] = now - last[0]
            last[0] = now
    context = await browser.new_context(viewport={"width": 1280, "height": 900})
    # Many renderers on two shared cores: the browser, not the server, is the slow side; a
    # click that waits long is slowness (counted in the times), only a step past this is an error.
    context.set_default_timeout(STEP_TIMEOUT_MS)
    try:
        page = await context.new_page()
        await page.route("**/*", keep_local)
        page.on("pageerror", lambda exc: result.errors.append(f"browser: {exc}"))
        t0 = time.perf_counter()
        await page.goto(f"{url}/?env={env}")
        await _idle(page)
        result.ready.append(time.perf_counter() - t0)
        step("open")
        for title in PAGES:
            t0 = time.perf_counter()
            link = page.locator('[data-testid="stSidebar"] [data-testid="stPageLink"]').filter(has_text=title).first
            await link.click()
            await _idle(page)
            result.ready.append(time.perf_counter() - t0)
            step(title)
            with contextlib.suppress(Exception):  # pages draw their charts last; a page may have none
                await page.wait_for_selector('[data-testid="stPlotlyChart"] .main-svg', timeout=10_000)
            await _check(page, title, result)
            sliders = page.locator('[data-testid="stMain"] [data-testid="stSlider"] input[type="range"]:not(:disabled)')
            if await sliders.count():
                t0 = time.perf_counter()
                await sliders.first.focus()
                await sliders.first.press("ArrowRight")
                await _idle(page)
                result.ready.append(time.perf_counter() - t0)
                step(f"{title} slider")
                await _check(page, f"{title} (slider)", result)
    except Exception as exc:  # noqa: BLE001 -- a failed session is counted, the bench goes on
        result.errors.append(f"session: {type(exc).__name__}: {str(exc).splitlines()[0][:200]}")
    finally:
        await context.close()
    return result


async def round_of(browser, url: str, env: str, n: int, pid: int) -> list[TourResult]:
    if n == 1:
        return [await tour(browser, url, env, pid)]
    return list(await asyncio.gather(*(tour(browser, url, env) for _ in range(n))))


def _pct(values: list[float], q: float) -> float:
    if not values:
        return float("nan")
    if len(values) == 1:
        return values[0]
    return statistics.quantiles(values, n=100, method="inclusive")[int(q) - 1]


def _report(label: str, results: list[TourResult], cpu: float) -> tuple[int, float]:
    ready = [t for r in results for t in r.ready]
    errors = [e for r in results for e in r.errors]
    exceptions = [e for r in results for e in r.exceptions]
    per_tour = cpu / max(len(results), 1)
    print(f"{label:<22s} ready p50 {_pct(ready, 50):6.2f} s  p95 {_pct(ready, 95):6.2f} s   "
          f"errors {len(errors):3d}  exceptions {len(exceptions):3d}   server CPU {per_tour:6.2f} s/tour")
    for line in (errors + exceptions)[:5]:
        print(f"    {line}")
    if len(results) == 1 and results[0].step_cpu:
        print("    server CPU by step: " + ", ".join(f"{k} {v:.2f}" for k, v in results[0].step_cpu.items()))
    return len(errors) + len(exceptions), per_tour


async def _settled_rss(pid: int, settle: float) -> float:
    """The server's RSS once the closed sessions are gone.

    Streamlit keeps a disconnected session for two minutes (a reconnecting
    browser gets it back), so memory read at once still holds the last round's
    sessions.
    """
    await asyncio.sleep(settle)
    return rss_mb(pid)


async def main_async(args) -> int:
    from playwright.async_api import async_playwright

    chromium = shutil.which("chromium")
    if chromium is None:
        print("Debian chromium is not installed (apt-get install -y chromium)", file=sys.stderr)
        return 2
    failures = 0
    with streamlit_server() as (url, pid):
        async with async_playwright() as p:
            browser = await p.chromium.launch(executable_path=chromium, headless=True, args=CHROMIUM_ARGS)
            try:
                print(f"IBE Lab load bench: {args.env}, server pid {pid}, {os.cpu_count()} cores "
                      "(shared machine: timings are noisy)")
                rss0 = rss_mb(pid)
                c0 = cpu_seconds(pid)
                cold = await round_of(browser, url, args.env, 1, pid)
                bad, _ = _report("cold tour (1 session)", cold, cpu_seconds(pid) - c0)
                failures += bad
                warm_cpu = None
                for n in args.sessions:
                    c0 = cpu_seconds(pid)
                    results = await round_of(browser, url, args.env, n, pid)
                    bad, per_tour = _report(f"N = {n:2d} warm", results, cpu_seconds(pid) - c0)
                    failures += bad
                    warm_cpu = per_tour if warm_cpu is None else warm_cpu
                rss1 = await _settled_rss(pid, args.settle)
                for k in range(args.soak_rounds):
                    c0 = cpu_seconds(pid)
                    results = await round_of(browser, url, args.env, args.soak_sessions, pid)
                    bad, _ = _report(f"soak round {k + 1}/{args.soak_rounds}", results, cpu_seconds(pid) - c0)
                    print(f"    server RSS {rss_mb(pid):.0f} MB")
                    failures += bad
                rss2 = await _settled_rss(pid, args.settle)
            finally:
                await browser.close()
    print(f"server RSS: {rss0:.0f} MB at start, {rss1:.0f} MB after the rounds above, "
          f"{rss2:.0f} MB after {args.soak_rounds} soak rounds of {args.soak_sessions} "
          f"(each read {args.settle:.0f} s after the last session closed) "
          f"(growth over the soak {rss2 - rss1:+.0f} MB; target < 50 MB)")
    if warm_cpu is not None:
        print(f"server CPU per warm tour ({args.sessions[0]} session(s)): {warm_cpu:.2f} s (target < 1 s)")
    print(f"errors + exceptions: {failures} (target 0)")
    return 1 if failures else 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="taxi")
    parser.add_argument("--sessions", type=int, nargs="+", default=[1, 5, 10, 20])
    parser.add_argument("--soak-rounds", type=int, default=5)
    parser.add_argument("--soak-sessions", type=int, default=5)
    parser.add_argument("--settle", type=float, default=SESSION_TTL_S + 10,
                        help="seconds to wait before reading the server's memory (default: past the session TTL)")
    args = parser.parse_args(argv)
    if any(not 1 <= n <= MAX_SESSIONS for n in [*args.sessions, args.soak_sessions]):
        parser.error(f"sessions must be between 1 and {MAX_SESSIONS}")
    if not 0 <= args.soak_rounds <= 50:
        parser.error("--soak-rounds must be between 0 and 50")
    return asyncio.run(main_async(args))


if __name__ == "__main__":
    sys.exit(main())
