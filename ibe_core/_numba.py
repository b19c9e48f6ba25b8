"""numba for the compiled fast paths, or ``None`` where they must not run.

numba is a requirement, but the library must still work where it is missing
or cannot compile, and ``IBE_LAB_NO_JIT=1`` in the environment turns every
compiled path off (each keeps its numpy twin).  Importing numba costs about
half a second, so it is imported on first use, not with the library.
"""
from __future__ import annotations

import os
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
