"""BLAS thread control for the small dense solves of planning.

The linear systems of policy iteration are at most a few thousand wide:
threading them gains little, and on a busy machine an oversubscribed BLAS
makes a small solve far slower (``docs/speed.md`` has the measurement).  So
planning runs its algebra on one BLAS thread, through :func:`single_threaded_blas`.
"""
from __future__ import annotations

import contextlib
import functools


@functools.cache
def _controller():
    """Read-only handle on the loaded BLAS libraries (None without threadpoolctl)."""
    try:
        from threadpoolctl import ThreadpoolController
    except ImportError:  # pragma: no cover - threadpoolctl ships with scikit-learn
        return None
    return ThreadpoolController()


def single_threaded_blas(active: bool = True):
    """Context manager: BLAS on one thread inside it (a no-op when not ``active`` or without threadpoolctl)."""
    controller = _controller()
    if controller is None or not active:
        return contextlib.nullcontext()
    return controller.limit(limits=1, user_api="blas")
