"""numba for the compiled fast paths, or ``None`` where they must not run.

numba is a requirement, but the library must still work where it is missing
or cannot compile, and ``IBE_LAB_NO_JIT=1`` in the environment turns every
compiled path off (each keeps its numpy twin).  Importing numba costs about
half a second, so it is imported on first use, not with the library.

Compiled code is built once per process (:class:`Kernels`): a library call
compiles on first use and numba keeps the machine code on disk for later
processes; ``python -m ibe_core warm`` (:func:`warm_all`) builds everything
ahead; the dashboard calls :func:`warm_in_background`, so that no page waits
for the compiler — until the code is loaded, every call takes its numpy twin.
"""
from __future__ import annotations

import importlib
import importlib.util
import os
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from types import ModuleType


def disabled() -> bool:
    """Whether ``IBE_LAB_NO_JIT`` turns the compiled paths off (any value but empty or ``0``)."""
    return os.environ.get("IBE_LAB_NO_JIT", "") not in ("", "0")


def numba_or_none() -> ModuleType | None:
    """The ``numba`` module, or ``None`` if it is turned off or not installed."""
    if disabled():
        return None
    try:
        import numba
    except ImportError:  # pragma: no cover - numba is installed with the requirements
        return None
    return numba


# --------------------------------------------------------------------------- compile ahead, or in the background

#: The modules holding compiled code; each has ``warm()``, which loads (or compiles) all of it.
FAMILIES = ("ibe_core._ibe.moment_jit", "ibe_core._planning.dense_tv_jit", "ibe_core._planning.sparse_tv",
            "ibe_core._extra_trees")

_deferring = False
_warmed = False  # every family loaded in this process: nothing left to defer
_lock = threading.Lock()


def deferring() -> bool:
    """Whether compiled code not yet loaded must wait: callers take their numpy twin meanwhile.

    A library call compiles on first use (the default); an interactive server
    calls :func:`warm_in_background` first, and from then until the compiled
    code is loaded every call takes the numpy twin instead of waiting.
    """
    return _deferring


class Kernels:
    """Compiled code built once per process: on first use, or ahead by :meth:`warm`.

    ``build()`` returns the kernels, or ``None`` where they cannot run
    (numba missing or turned off, a failed compilation).  While the process
    defers (:func:`deferring`), :meth:`get` answers ``None`` until a warm
    has finished, so nobody waits for the compiler.
    """

    _UNSET = object()

    def __init__(self, build: Callable[[], object]):
        self._build = build
        self._value = Kernels._UNSET
        self._lock = threading.Lock()

    def get(self):
        """The kernels, or ``None`` (numpy twin): not available, or not loaded while deferring."""
        if self._value is Kernels._UNSET:
            if _deferring:
                return None
            return self.warm()
        return self._value

    def warm(self):
        """Build (or load from numba's disk cache) now; the kernels or ``None``."""
        with self._lock:
            if self._value is Kernels._UNSET:
                self._value = self._build()
        return self._value


def warm_all(report: Callable[[str, float], None] | None = None) -> dict[str, float]:
    """Load or compile every family of :data:`FAMILIES` now; seconds per family.

    ``report(name, seconds)`` is called after each.  A fresh install compiles
    for about two minutes of CPU; later processes load from numba's disk cache
    (``__pycache__`` beside the sources, or ``NUMBA_CACHE_DIR``) in a second or two.
    """
    global _warmed
    seconds = {}
    for name in FAMILIES:
        start = time.perf_counter()
        importlib.import_module(name).warm()
        seconds[name] = time.perf_counter() - start
        if report is not None:
            report(name, seconds[name])
    _warmed = True
    return seconds


def warm_in_background() -> threading.Thread | None:
    """Defer compiled code in this process until it is loaded; build it meanwhile in another process.

    The compilation runs in a child process (``python -m ibe_core warm``), so
    it neither holds this process's GIL nor delays a page; once the child has
    filled numba's disk cache, a thread loads the code here (about a second)
    and the deferral ends.  Calls in between take the numpy twins, which the
    tests hold to the compiled paths' answers.  Returns the thread, or
    ``None`` if there is nothing to compile (numba missing or off, or the
    machine code already on disk: :func:`compiled_on_disk`), everything is
    loaded already, or it has started already.
    """
    global _deferring
    if _warmed or disabled() or importlib.util.find_spec("numba") is None:  # (find_spec: numba not imported)
        return None
    if compiled_on_disk():  # loading takes a second at first use: nothing worth a child process
        return None
    with _lock:
        if _deferring:
            return None
        _deferring = True
    thread = threading.Thread(target=_load_after_child, name="ibe-lab-compile", daemon=True)
    thread.start()
    return thread


def _load_after_child() -> None:
    global _deferring
    try:
        # (a failed child is not fatal: warm_all below then compiles here, still deferred)
        subprocess.run([sys.executable, "-m", "ibe_core", "warm", "--quiet"], check=False,
                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=_PROJECT_ROOT,
                       preexec_fn=_lower_priority if os.name == "posix" else None)
        warm_all()
    finally:
        _deferring = False


def compiled_on_disk() -> bool:
    """Whether numba's cache beside the sources holds every family, newer than its source.

    Then a first use loads the machine code (0.2-0.7 s a family) instead of
    compiling it.  ``False`` where the cache lives under ``NUMBA_CACHE_DIR``
    (its layout there is numba's own) or any family has no index yet.
    """
    if os.environ.get("NUMBA_CACHE_DIR", ""):
        return False
    for name in FAMILIES:
        source = os.path.join(_PROJECT_ROOT, *name.split(".")) + ".py"
        stem = os.path.splitext(os.path.basename(source))[0]
        folder = os.path.join(os.path.dirname(source), "__pycache__")
        try:
            built = os.path.getmtime(source)
            indexes = [e for e in os.scandir(folder) if e.name.startswith(stem + ".") and e.name.endswith(".nbi")]
        except OSError:
            return False
        if not indexes or min(e.stat().st_mtime for e in indexes) < built:
            return False
    return True


def _lower_priority() -> None:  # pragma: no cover - runs in the child
    os.nice(10)  # a visitor's page on the other core goes first
    try:  # Linux: the child ends with the server (prctl PR_SET_PDEATHSIG = 1, SIGTERM)
        import ctypes
        import signal

        ctypes.CDLL(None).prctl(1, int(signal.SIGTERM))
    except (OSError, AttributeError):
        pass


_PROJECT_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
_PACKAGE = os.path.dirname(os.path.abspath(__file__))


def cache_location() -> str | None:
    """Where numba keeps this library's machine code, or ``None`` if nowhere is writable.

    ``NUMBA_CACHE_DIR`` when set; otherwise the ``__pycache__`` folders beside
    the sources (numba's own default) when the install directory is writable.
    """
    chosen = os.environ.get("NUMBA_CACHE_DIR", "")
    if chosen:
        return chosen if _writable(chosen) else None
    return os.path.join(_PACKAGE, "**", "__pycache__") if _writable(_PACKAGE) else None


def cache_advice() -> str:
    """One line on where the cache goes and how to move it."""
    chosen = os.environ.get("NUMBA_CACHE_DIR", "")
    if chosen:
        return f"NUMBA_CACHE_DIR={chosen} is not a writable directory; point it at one"
    return (f"the install directory {_PACKAGE} is read-only; set NUMBA_CACHE_DIR to a writable directory "
            "(e.g. NUMBA_CACHE_DIR=$HOME/.cache/ibe-lab)")


def _writable(path: str) -> bool:
    """Whether ``path`` is (or can be made as) a directory this process may write in."""
    probe = path
    while not os.path.exists(probe):
        parent = os.path.dirname(probe)
        if parent == probe:
            return False
        probe = parent
    return os.path.isdir(probe) and os.access(probe, os.W_OK | os.X_OK)
