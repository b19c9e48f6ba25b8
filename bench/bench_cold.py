"""What a newcomer waits for: the install from the lock, and each page's first visit with no compiled code.

Run: ``python bench/bench_cold.py [--ref REV] [--pages estimation policy] [--no-install]
[--no-browser] [--markdown]``.

The benchmark clones the repository (``--ref``, default ``HEAD``) into a
temporary folder, so there is no ``__pycache__`` and no numba cache, and then
measures

(a) ``pip install -r requirements.txt`` into a new virtual environment
    (``--no-install`` skips it and runs the rest with this interpreter);
(b) the first visit of each page in a fresh process under Streamlit's
    ``AppTest``: from the process's start (imports included) to the page's
    script finished;
(c) the same in a real headless Chromium: from ``streamlit run`` to the
    page's script finished and its widgets drawn, the page's URL being the
    server's first request.

Before every visit the clone's ``__pycache__`` folders are removed, so each
page is the first thing a fresh install does; each visit runs in its own
process group, stopped afterwards (with any compilation it started).

``--warm [--envs frozen_lake cart_pole_physics ...]`` measures instead the
first visit of a fresh server with the compiled code on disk (after
``python -m ibe_core warm``), per page and world: from the page's request to
its script finished and widgets drawn, the server already up (its start is
not counted), the page being the server's first.
"""
from __future__ import annotations

import argparse
import contextlib
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import venv
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))
from local_server import CHROMIUM_ARGS, IDLE, free_port, keep_local  # noqa: E402

PAGES = ("lesson", "environment", "side_information", "estimation", "policy", "planning", "robust", "experiments")
VISIT_TIMEOUT_S = 600

# One page's first visit in AppTest, timed from the process's start (the imports are part of the wait).
_APPTEST_VISIT = """
import json, sys, time
start = time.perf_counter()
from streamlit.testing.v1 import AppTest
page = sys.argv[1]
import os
at = AppTest.from_file(os.path.join(os.getcwd(), "app.py"), default_timeout={timeout})
if page != "lesson":
    at.switch_page(f"pages/{{page}}.py")
at.run()
print(json.dumps({{"seconds": time.perf_counter() - start, "error": str(at.exception[0].message) if at.exception
                  else None}}))
"""


def clone(ref: str, where: Path) -> Path:
    """A clone of this repository at ``ref``: the committed files, no caches."""
    target = where / "clone"
    subprocess.run(["git", "clone", "--quiet", "--no-hardlinks", str(ROOT), str(target)], check=True)
    subprocess.run(["git", "-C", str(target), "checkout", "--quiet", ref], check=True)
    return target


def install(clone_dir: Path, where: Path) -> tuple[Path, float]:
    """A new virtual environment with the clone's locked requirements; its python and the install's seconds."""
    env_dir = where / "venv"
    venv.create(env_dir, with_pip=True)
    python = env_dir / "bin" / "python"
    start = time.perf_counter()
    subprocess.run([str(python), "-m", "pip", "install", "--quiet", "--disable-pip-version-check", "-r",
                    "requirements.txt"], cwd=clone_dir, check=True)
    return python, time.perf_counter() - start


def _empty_caches(clone_dir: Path) -> None:
    for folder in clone_dir.rglob("__pycache__"):
        shutil.rmtree(folder, ignore_errors=True)


def _clean_env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CACHE_DIR", "IBE_LAB_NO_JIT", "PYTHONPATH")}
    env["PYTHONDONTWRITEBYTECODE"] = "1"  # (bytecode would still be written by numba's own cache, not by imports)
    return env


def apptest_visit(python: Path, clone_dir: Path, page: str) -> dict:
    """Seconds from a fresh process's start to ``page``'s first run finished, on empty caches."""
    _empty_caches(clone_dir)
    proc = subprocess.Popen([str(python), "-c", _APPTEST_VISIT.format(timeout=VISIT_TIMEOUT_S), page],
                            cwd=clone_dir, env=_clean_env(), stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                            text=True, start_new_session=True)
    try:
        out, _ = proc.communicate(timeout=VISIT_TIMEOUT_S + 60)
    finally:
        _stop_group(proc)
    lines = [line for line in out.splitlines() if line.startswith("{")]
    return json.loads(lines[-1]) if lines else {"seconds": float("nan"), "error": "no result"}


def browser_visit(python: Path, clone_dir: Path, page: str, chromium: str, env: str | None = None) -> dict:
    """Seconds to ``page`` idle with its widgets drawn, the page being the server's first request.

    Cold (``env`` None): from ``streamlit run`` on empty caches.  Warm (``env`` a world's name):
    the compiled code on disk, the clock started once the server answers its health check.
    """
    from playwright.sync_api import sync_playwright

    if env is None:
        _empty_caches(clone_dir)
    port = free_port()
    start = time.perf_counter()
    proc = subprocess.Popen([str(python), "-m", "streamlit", "run", "app.py", "--server.headless", "true",
                             "--server.port", str(port), "--server.address", "127.0.0.1",
                             "--browser.gatherUsageStats", "false", "--server.fileWatcherType", "none"],
                            cwd=clone_dir, env=_clean_env(), stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=chromium, headless=True, args=CHROMIUM_ARGS)
            tab = browser.new_page(viewport={"width": 1400, "height": 900})
            tab.route("**/*", keep_local)
            url = f"http://127.0.0.1:{port}/" + ("" if page == "lesson" else page)
            if env is not None:
                _wait_healthy(f"http://127.0.0.1:{port}")
                start = time.perf_counter()
                url += f"?env={env}"
            _open_when_up(tab, url)
            tab.wait_for_selector(IDLE, timeout=VISIT_TIMEOUT_S * 1000)
            # (the first element may be an invisible one, a style or a hidden container: wait for any shown)
            tab.locator('[data-testid="stMainBlockContainer"] [data-testid="stElementContainer"]:visible').first \
                .wait_for(timeout=VISIT_TIMEOUT_S * 1000)
            seconds = time.perf_counter() - start
            errors = tab.locator('[data-testid="stException"]').count()
            browser.close()
        return {"seconds": seconds, "error": f"{errors} exception box(es)" if errors else None}
    finally:
        _stop_group(proc)


def _measured(visit, *args) -> dict:
    """``visit(*args)``, or its failure as the row's error (one failed visit does not end the run)."""
    try:
        return visit(*args)
    except Exception as exc:  # noqa: BLE001 - any failure of the browser or the page is a result here
        return {"seconds": float("nan"), "error": f"{type(exc).__name__}: {str(exc).splitlines()[0][:120]}"}


def _wait_healthy(base: str) -> None:
    import urllib.request

    deadline = time.monotonic() + 120
    while True:
        try:
            with urllib.request.urlopen(f"{base}/_stcore/health", timeout=5) as answer:
                if answer.status == 200:
                    return
        except OSError:
            pass
        if time.monotonic() > deadline:
            raise TimeoutError("the server did not answer its health check in 120 s")
        time.sleep(0.2)


def warm_visits(python: Path, clone_dir: Path, pages, envs, chromium: str) -> list[dict]:
    """Each page on each world, a fresh server per visit, the compiled code built ahead."""
    subprocess.run([str(python), "-m", "ibe_core", "warm", "--quiet"], cwd=clone_dir, env=_clean_env(), check=True)
    rows = []
    for env in envs:
        for page in pages:
            row = {"page": page, "env": env, "browser": _measured(browser_visit, python, clone_dir, page, chromium,
                                                                  env)}
            print(json.dumps(row), flush=True)
            rows.append(row)
    return rows


def _print_warm_table(rows: list[dict], ref: str) -> None:
    envs = list(dict.fromkeys(r["env"] for r in rows))
    pages = list(dict.fromkeys(r["page"] for r in rows))
    cell = {(r["page"], r["env"]): r["browser"] for r in rows}
    print(f"\nFirst visit of a fresh server, compiled code on disk, Chromium (`{ref}`), seconds:\n")
    print("| page | " + " | ".join(envs) + " |\n|---|" + "---:|" * len(envs))
    for page in pages:
        texts = [f"{cell[page, e]['seconds']:.1f}" + (" (error)" if cell[page, e]["error"] else "") for e in envs]
        print(f"| {page} | " + " | ".join(texts) + " |")


def _open_when_up(tab, url: str) -> None:
    deadline = time.monotonic() + 60
    while True:
        try:
            tab.goto(url, wait_until="domcontentloaded", timeout=10_000)
            return
        except Exception:  # the server is still starting
            if time.monotonic() > deadline:
                raise
            time.sleep(0.2)


def _stop_group(proc: subprocess.Popen) -> None:
    with contextlib.suppress(ProcessLookupError):
        os.killpg(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ref", default="HEAD", help="the commit to measure (default HEAD)")
    parser.add_argument("--pages", nargs="+", choices=PAGES, default=list(PAGES))
    parser.add_argument("--no-install", action="store_true", help="skip (a); run with this interpreter")
    parser.add_argument("--no-browser", action="store_true", help="skip (c)")
    parser.add_argument("--markdown", action="store_true", help="print a markdown table")
    parser.add_argument("--warm", action="store_true",
                        help="first visits of a fresh server with the compiled code on disk, per world")
    parser.add_argument("--envs", nargs="+", default=["frozen_lake", "cliff_walking", "taxi", "cart_pole",
                                                      "cart_pole_physics", "pendulum_physics"])
    args = parser.parse_args(argv)
    chromium = shutil.which("chromium")
    with tempfile.TemporaryDirectory(prefix="ibe-cold-") as tmp:
        where = Path(tmp)
        clone_dir = clone(args.ref, where)
        python, seconds = (Path(sys.executable), None) if args.no_install else install(clone_dir, where)
        if seconds is not None:
            print(f"(a) pip install -r requirements.txt into a new venv: {seconds:.1f} s", flush=True)
        if args.warm:
            if not chromium:
                raise SystemExit("--warm needs Debian's chromium (apt-get install -y chromium)")
            _print_warm_table(warm_visits(python, clone_dir, args.pages, args.envs, chromium), args.ref)
            return
        rows = []
        for page in args.pages:
            row = {"page": page, "apptest": apptest_visit(python, clone_dir, page)}
            print(json.dumps(row), flush=True)
            if not args.no_browser and chromium:
                row["browser"] = _measured(browser_visit, python, clone_dir, page, chromium)
                print(json.dumps(row), flush=True)
            rows.append(row)
    _print_table(rows, args.ref, args.markdown)


def _print_table(rows: list[dict], ref: str, markdown: bool) -> None:
    def cell(result):
        if result is None:
            return "—"
        text = f"{result['seconds']:.1f} s"
        return text + (f" ({result['error']})" if result["error"] else "")

    head = ("page", "(b) AppTest, fresh process", "(c) Chromium, from streamlit run")
    lines = [head] + [(r["page"], cell(r["apptest"]), cell(r.get("browser"))) for r in rows]
    if markdown:
        print(f"\nFirst visits on a fresh clone of `{ref}` (empty numba cache):\n")
        print("| " + " | ".join(head) + " |\n|" + "---|" * len(head))
        for line in lines[1:]:
            print("| " + " | ".join(line) + " |")
    else:
        for line in lines:
            print(f"{line[0]:<18} {line[1]:<30} {line[2]}")


if __name__ == "__main__":
    main()
