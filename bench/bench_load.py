"""Load on the dashboard server: N concurrent headless Chromium sessions touring every page.

Run: ``python bench/bench_load.py [--env taxi] [--sessions 1 5 10 20] [--soak-rounds 5]``, or
``python bench/bench_load.py --hostile`` (below).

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

``--hostile`` measures what one visitor's uploads cost everyone else.  After
the cold tour, ``--hostile-sessions`` ordinary sessions tour the app
``--hostile-rounds`` times calm and as many times while one more session
uploads (calm and hostile tours alternate, so a change in the machine's other
load falls on both), every ``--hostile-every`` seconds, the worst file the
limits allow, a new one each time (so no cache helps): by turns a transitions CSV of the largest size the
app takes (64 MB, 10^6 transitions of Taxi, each line padded by an ignored
column) in the sidebar, and a problem ``.npz`` as large as a page computes on
(1,200 states x 2 actions = 2,400 pairs, 256 random features, 46 MB, not
compressible) on the Environment page, whose page then draws it.  Printed:
the ordinary sessions' p50 / p95 calm and during, their ratio (goal: p95
during <= 1.5 x calm), the uploads done and how long each took to be
accepted, and the server's peak RSS sampled every 0.5 s against
:func:`rss_budget_mb`.
"""
from __future__ import annotations

import argparse
import asyncio
import contextlib
import io
import os
import shutil
import statistics
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

from local_server import CHROMIUM_ARGS, IDLE, ROOT, keep_local, streamlit_server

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


# --------------------------------------------------------------------------- hostile visitor
#: Uploads the service keeps (ibe_core.service.uploads.MAX_KEPT of each kind) and the largest file (MB).
UPLOAD_MB = 64


def rss_budget_mb(calm_rss: float) -> float:
    """The server's memory budget under uploads: the calm server, plus every upload it may keep.

    The service keeps the validated arrays of at most ``MAX_KEPT`` problems and ``MAX_KEPT`` count
    tensors (each at most 64 MB), and the uploading session holds the bytes of its current problem
    and transitions (64 MB each at most).
    """
    if str(ROOT) not in sys.path:
        sys.path.insert(0, str(ROOT))
    from ibe_core.service.uploads import MAX_KEPT, MAX_UPLOAD_MB

    return calm_rss + (MAX_KEPT + 2) * MAX_UPLOAD_MB


def hostile_files(folder: Path, count: int) -> list[tuple[str, Path]]:
    """``count`` distinct worst-case uploads, alternating ``("csv", path)`` and ``("npz", path)``."""
    import numpy as np

    files = []
    for k in range(count):
        rng = np.random.default_rng(1000 + k)
        if k % 2 == 0:
            n, size = 10**6, UPLOAD_MB * 2**20
            s, a, s_next = rng.integers(108, size=n), rng.integers(6, size=n), rng.integers(108, size=n)
            body = np.char.add(np.char.add(np.char.add(s.astype(str), ","), np.char.add(a.astype(str), ",")),
                               s_next.astype(str))
            head = b"s,a,s_next,pad\n"
            plain = len(head) + int(np.char.str_len(body).sum()) + 2 * n  # each line's ",", "\n"
            pad = (size - 1 - plain) // n  # ignored column: every line padded to fill the 64 MB
            text = head + b"".join(f"{line},{'x' * pad}\n".encode() for line in body.tolist())
            path = folder / f"hostile_{k}.csv"
            path.write_bytes(text)
            files.append(("csv", path))
        else:
            S, A, M = 1200, 2, 256
            Ps, Pt = rng.random((S, A, S)), rng.random((S, A, S))
            buf = io.BytesIO()
            np.savez(buf, P_source=Ps / Ps.sum(axis=2, keepdims=True), P_target=Pt / Pt.sum(axis=2, keepdims=True),
                     R=rng.random((S, A)), gamma=np.array(0.9), features=rng.random((S, M)),
                     name=np.array(f"hostile {k}"))
            path = folder / f"hostile_{k}.npz"
            path.write_bytes(buf.getvalue())
            files.append(("npz", path))
    return files


async def _upload(page, selector: str, path: Path) -> float:
    """Put one file into an uploader and wait until the app has taken it in (or refused it)."""
    t0 = time.perf_counter()
    await page.locator(selector).first.set_input_files(str(path))
    await _idle(page)
    return time.perf_counter() - t0


async def hostile(browser, url: str, files: list[tuple[str, Path]], every: float, stop: asyncio.Event,
                  log: list[tuple[str, float, str]]) -> None:
    """One visitor uploading ``files`` in turn, one every ``every`` seconds, until ``stop`` is set."""
    context = await browser.new_context(viewport={"width": 1280, "height": 900})
    context.set_default_timeout(STEP_TIMEOUT_MS)
    # Streamlit's uploader counts a MB as 10**6 bytes except on Windows, where it is 2**20 bytes, as the
    # server's limit is: a Windows browser sends the largest file the server takes.
    await context.add_init_script("Object.defineProperty(navigator, 'platform', {get: () => 'Win32'})")
    try:
        page = await context.new_page()
        await page.route("**/*", keep_local)
        k = 0
        while not stop.is_set():
            kind, path = files[k % len(files)]
            k += 1
            t_next = time.perf_counter() + every
            try:
                if kind == "csv":  # the sidebar's transitions uploader, checked against Taxi
                    await page.goto(f"{url}/?env=taxi")
                    await _idle(page)
                    took = await _upload(page, '[data-testid="stSidebar"] input[type="file"]', path)
                else:  # the Environment page's problem uploader; the page then draws the problem
                    link = page.locator('[data-testid="stSidebar"] [data-testid="stPageLink"]')
                    await link.filter(has_text="Environment").first.click()
                    await _idle(page)
                    took = await _upload(page, '[data-testid="stMain"] input[type="file"]', path)
                area = '[data-testid="stSidebar"]' if kind == "csv" else '[data-testid="stMain"]'
                text = await page.locator(area).inner_text()
                refused = next((line for line in text.splitlines() if "Error:" in line or "Not used" in line), None)
                log.append((kind, took, f"refused: {refused[:80]}" if refused else "accepted"))
            except Exception as exc:  # noqa: BLE001 -- a failed upload is reported, the run goes on
                log.append((kind, float("nan"), f"{type(exc).__name__}: {str(exc).splitlines()[0][:120]}"))
            with contextlib.suppress(asyncio.TimeoutError):
                await asyncio.wait_for(stop.wait(), max(0.0, t_next - time.perf_counter()))
    finally:
        await context.close()


async def _sample_rss(pid: int, stop: asyncio.Event, peak: list[float]) -> None:
    while not stop.is_set():
        peak[0] = max(peak[0], rss_mb(pid))
        with contextlib.suppress(asyncio.TimeoutError):
            await asyncio.wait_for(stop.wait(), 0.5)


async def _tours(browser, url: str, env: str, n: int, rounds: int) -> list[TourResult]:
    results: list[TourResult] = []
    for _ in range(rounds):
        results += await asyncio.gather(*(tour(browser, url, env) for _ in range(n)))
    return results


async def hostile_async(args) -> int:
    from playwright.async_api import async_playwright

    chromium = shutil.which("chromium")
    if chromium is None:
        print("Debian chromium is not installed (apt-get install -y chromium)", file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory(prefix="ibe_hostile_") as tmp:
        files = hostile_files(Path(tmp), args.hostile_files)
        sizes = ", ".join(f"{kind} {path.stat().st_size / 2**20:.1f} MB" for kind, path in files[:2])
        with streamlit_server() as (url, pid):
            async with async_playwright() as p:
                browser = await p.chromium.launch(executable_path=chromium, headless=True, args=CHROMIUM_ARGS)
                try:
                    n, rounds = args.hostile_sessions, args.hostile_rounds
                    print(f"IBE Lab hostile-visitor bench: {args.env}, {n} ordinary sessions x {rounds} tours, "
                          f"one upload every {args.hostile_every:g} s ({sizes}), server pid {pid}, "
                          f"{os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f}")
                    c0 = cpu_seconds(pid)
                    bad, _ = _report("cold tour (1 session)", await round_of(browser, url, args.env, 1, pid),
                                     cpu_seconds(pid) - c0)
                    # calm and hostile rounds alternate, so a change in the machine's other load falls
                    # on both alike
                    calm, during, log, cpu = [], [], [], [0.0, 0.0]
                    calm_peak, peak = [rss_mb(pid)], [rss_mb(pid)]
                    for k in range(rounds):
                        stop = asyncio.Event()
                        sampler = asyncio.create_task(_sample_rss(pid, stop, calm_peak if k == 0 else peak))
                        c0 = cpu_seconds(pid)
                        calm += await _tours(browser, url, args.env, n, 1)
                        cpu[0] += cpu_seconds(pid) - c0
                        stop.set()
                        await sampler
                        stop = asyncio.Event()
                        sampler = asyncio.create_task(_sample_rss(pid, stop, peak))
                        uploader = asyncio.create_task(hostile(browser, url, files, args.hostile_every, stop, log))
                        c0 = cpu_seconds(pid)
                        during += await _tours(browser, url, args.env, n, 1)
                        cpu[1] += cpu_seconds(pid) - c0
                        stop.set()
                        await asyncio.gather(sampler, uploader)
                    calm_bad, _ = _report(f"calm, N = {n}", calm, cpu[0])
                    during_bad, _ = _report(f"during uploads, N = {n}", during, cpu[1])
                    calm_rss = calm_peak[0]  # (the first calm round, before any upload; later ones hold uploads)
                    print(f"    load average at the end {os.getloadavg()[0]:.1f}")
                finally:
                    await browser.close()
    p95 = [_pct([t for r in results for t in r.ready], 95) for results in (calm, during)]
    ratio = p95[1] / p95[0]
    budget = rss_budget_mb(calm_rss)
    for kind in ("csv", "npz"):
        took = [t for k, t, _ in log if k == kind and t == t]
        states = sorted({what for k, _, what in log if k == kind})
        if took:
            print(f"uploads {kind}: {len(took)}, accepted in p50 {statistics.median(took):.1f} s, "
                  f"max {max(took):.1f} s ({', '.join(states)})")
    print(f"ordinary sessions' p95: calm {p95[0]:.2f} s, during uploads {p95[1]:.2f} s, ratio {ratio:.2f} "
          f"(goal <= 1.5: {'met' if ratio <= 1.5 else 'NOT met'})")
    print(f"server RSS peak: calm, before any upload {calm_rss:.0f} MB; with uploads {peak[0]:.0f} MB; "
          f"budget {budget:.0f} MB ({'within' if peak[0] <= budget else 'OVER'})")
    failures = bad + calm_bad + during_bad
    print(f"errors + exceptions of the ordinary sessions: {failures} (target 0)")
    return 1 if failures or ratio > 1.5 or peak[0] > budget else 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="taxi")
    parser.add_argument("--sessions", type=int, nargs="+", default=[1, 5, 10, 20])
    parser.add_argument("--soak-rounds", type=int, default=5)
    parser.add_argument("--soak-sessions", type=int, default=5)
    parser.add_argument("--settle", type=float, default=SESSION_TTL_S + 10,
                        help="seconds to wait before reading the server's memory (default: past the session TTL)")
    parser.add_argument("--hostile", action="store_true",
                        help="measure ordinary sessions calm and while one visitor uploads worst-case files")
    parser.add_argument("--hostile-sessions", type=int, default=10)
    parser.add_argument("--hostile-rounds", type=int, default=2, help="tours of each ordinary session per phase")
    parser.add_argument("--hostile-every", type=float, default=5.0, help="seconds between two uploads")
    parser.add_argument("--hostile-files", type=int, default=20, help="distinct files uploaded in turn")
    args = parser.parse_args(argv)
    if args.hostile:
        if not 1 <= args.hostile_sessions <= MAX_SESSIONS or not 1 <= args.hostile_rounds <= 10:
            parser.error(f"--hostile-sessions must be between 1 and {MAX_SESSIONS}, --hostile-rounds 1 to 10")
        if not 2 <= args.hostile_files <= 40 or not args.hostile_every > 0:
            parser.error("--hostile-files must be between 2 and 40 and --hostile-every positive")
        return asyncio.run(hostile_async(args))
    if any(not 1 <= n <= MAX_SESSIONS for n in [*args.sessions, args.soak_sessions]):
        parser.error(f"sessions must be between 1 and {MAX_SESSIONS}")
    if not 0 <= args.soak_rounds <= 50:
        parser.error("--soak-rounds must be between 0 and 50")
    return asyncio.run(main_async(args))


if __name__ == "__main__":
    sys.exit(main())
