"""Interleaved wall-clock timing shared by the benchmarks."""
from __future__ import annotations

import time
from collections.abc import Callable
from typing import NamedTuple

import numpy as np


class Times(NamedTuple):
    median: float
    minimum: float


def interleaved(calls: dict[str, Callable[[], object]], repeats: int, warm_up: bool = False) -> dict[str, Times]:
    """Seconds of each call over ``repeats`` rounds, the calls interleaved so that load hits all alike.

    ``warm_up`` runs every call once first, untimed (caches, compiled code).
    """
    if warm_up:
        for fn in calls.values():
            fn()
    seconds: dict[str, list[float]] = {name: [] for name in calls}
    for _ in range(repeats):
        for name, fn in calls.items():
            t0 = time.perf_counter()
            fn()
            seconds[name].append(time.perf_counter() - t0)
    return {name: Times(float(np.median(s)), float(np.min(s))) for name, s in seconds.items()}
