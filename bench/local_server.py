"""A private dashboard server and the browser settings shared by the browser test and the load bench.

``streamlit_server()`` starts ``streamlit run app.py`` on a free loopback
port in its own process group and stops exactly that group afterwards, so a
test or a benchmark never leaves a server behind.  Chromium is driven with
every non-loopback request blocked (``LOOPBACK``): nothing leaves the machine.
"""
from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from collections.abc import Iterator
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync"]
# The app is idle when its websocket is up and no script run is in progress.
IDLE = ('[data-testid="stApp"][data-test-connection-state="CONNECTED"]'
        '[data-test-script-state="notRunning"]')
LOOPBACK = ("http://127.0.0.1", "ws://127.0.0.1", "data:", "blob:")
START_TIMEOUT_S = 60


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def keep_local(route) -> None:
    """Playwright route handler: let loopback requests through, abort every other one."""
    if route.request.url.startswith(LOOPBACK):
        return route.continue_()
    return route.abort()


def _wait_healthy(proc: subprocess.Popen, url: str) -> None:
    deadline = time.monotonic() + START_TIMEOUT_S
    while True:
        with contextlib.suppress(OSError), urllib.request.urlopen(f"{url}/_stcore/health", timeout=1) as r:
            if r.status == 200:
                return
        if proc.poll() is not None or time.monotonic() > deadline:
            err = proc.stderr.read().decode(errors="replace") if proc.poll() is not None else ""
            raise RuntimeError(f"streamlit did not become healthy on {url}: {err[-2000:]}")
        time.sleep(0.2)


def _stop(proc: subprocess.Popen) -> None:
    # The server runs in its own session, so the group holds its children too.
    with contextlib.suppress(ProcessLookupError):
        os.killpg(proc.pid, signal.SIGTERM)
    try:
        proc.wait(timeout=15)
    except subprocess.TimeoutExpired:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=15)


@contextlib.contextmanager
def streamlit_server() -> Iterator[tuple[str, int]]:
    """A fresh ``streamlit run app.py`` on a free loopback port; yields ``(url, pid)``."""
    port = free_port()
    cmd = [sys.executable, "-m", "streamlit", "run", "app.py", "--server.headless", "true",
           "--server.port", str(port), "--server.address", "127.0.0.1",
           "--browser.gatherUsageStats", "false", "--server.fileWatcherType", "none"]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            start_new_session=True)
    url = f"http://127.0.0.1:{port}"
    try:
        _wait_healthy(proc, url)
        yield url, proc.pid
    finally:
        _stop(proc)
