"""How a sweep's cells travel to workers: groups, batches sized by measured time, the worker side.

A *group* is ``(n, run, wanted)``: the cells of one sample size and run, which
share one target sample (:func:`~ibe_core.experiments.cells.task_rows`).  A
*task* sent to a worker is a batch of groups.  Sending one group per task
costs a round trip (scheduling, pickling the context and the rows) per few
milliseconds of work when the cells are cheap; sending a few big batches
leaves workers idle at the end.  :class:`TaskQueue` hands out batches whose
size follows the measured time per group, aiming at
:data:`TARGET_TASK_SECONDS` per task, and keeps the last batches small
enough for every worker to get some, down to :data:`MIN_TASK_SECONDS`.

The context (:class:`~ibe_core.experiments.cells.EnvContext`) pickles
without its problem's arrays; a worker builds the problem once and keeps it
(:func:`~ibe_core.experiments.cells.built_problem`).  Rows do not depend on
how groups are batched: each group's randomness is its own.
"""
from __future__ import annotations

import os
import threading
import time
from collections import deque
from dataclasses import dataclass

from ibe_core._planning.blas import single_threaded_blas
from ibe_core.experiments import cells

#: What one task should take: a per-task round trip of a few milliseconds is then about 1 %.
TARGET_TASK_SECONDS = 0.5
#: ...but no task shorter than this to spread the last ones: a 10 ms round trip stays under 5 %.
MIN_TASK_SECONDS = 0.2
#: Weight of the newest task in the running mean of the seconds per group.
_SMOOTHING = 0.3


@dataclass
class TaskStats:
    """What the tasks of one sweep did.

    Attributes
    ----------
    tasks : int
        Tasks finished.
    groups : int
        ``(n, run)`` groups they held.
    task_seconds : float
        Time spent computing inside the tasks, summed over tasks.
    """

    tasks: int = 0
    groups: int = 0
    task_seconds: float = 0.0

    def as_dict(self) -> dict:
        return {"tasks": self.tasks, "groups": self.groups, "task_seconds": self.task_seconds}


class TaskQueue:
    """The groups of a sweep, handed out in batches of about :data:`TARGET_TASK_SECONDS` each.

    Parameters
    ----------
    groups : list of (n, run, wanted)
        In the order to run them (heavy ones first).
    workers : int
        How many tasks run at once.
    """

    def __init__(self, groups: list[tuple], workers: int = 1) -> None:
        self.groups = list(groups)
        self.workers = max(1, int(workers))
        self.stats = TaskStats()
        self._queue = deque(self.groups)
        self._per_group: float | None = None

    def __len__(self) -> int:
        return len(self.groups)

    def take(self) -> list[tuple]:
        """The next batch (empty when every group was handed out)."""
        left = len(self._queue)
        if self._per_group is None:
            size = 1
        else:
            per_group = max(self._per_group, 1e-9)
            spread = -(-left // (2 * self.workers))  # the last tasks stay spread over the workers...
            size = min(int(TARGET_TASK_SECONDS / per_group), max(spread, int(MIN_TASK_SECONDS / per_group)))
        return [self._queue.popleft() for _ in range(min(max(size, 1), left))]

    def batches(self):
        """Iterate over batches until the queue is empty (sizes follow :meth:`done` reports)."""
        while batch := self.take():
            yield batch

    def done(self, n_groups: int, seconds: float) -> None:
        """Record a finished task of ``n_groups`` groups that computed for ``seconds``."""
        self.stats.tasks += 1
        self.stats.groups += n_groups
        self.stats.task_seconds += seconds
        per_group = seconds / max(n_groups, 1)
        if self._per_group is None:
            self._per_group = per_group
        else:
            self._per_group += _SMOOTHING * (per_group - self._per_group)


def run_batch(ctx: cells.EnvContext, batch: list[tuple]) -> tuple[list[dict], int, float]:
    """Compute every group of ``batch`` on one BLAS thread -> ``(rows, groups, seconds computing)``."""
    t0 = time.perf_counter()
    with single_threaded_blas():
        rows = [row for n, run, wanted in batch for row in cells.task_rows(ctx, n, run, wanted)]
    return rows, len(batch), time.perf_counter() - t0


#: How often a worker process checks that the sweep that started it is still alive.
PARENT_WATCH_SECONDS = 0.5
_watching: list[int] = []


def exit_with_parent() -> None:
    """In a worker: exit at once when the parent process dies (``kill -9`` leaves no one else to stop us).

    Idempotent per process.  The thread polls the parent pid: an orphan is
    re-parented, so a change means the sweep is gone.
    """
    if _watching:
        return
    parent = os.getppid()
    _watching.append(parent)

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(PARENT_WATCH_SECONDS)
        os._exit(1)

    threading.Thread(target=watch, name="ibe-parent-watch", daemon=True).start()


def run_batch_in_worker(ctx: cells.EnvContext, batch: list[tuple]) -> tuple[list[dict], int, float]:
    """:func:`run_batch` in a joblib worker process, which exits if the sweep dies."""
    exit_with_parent()
    return run_batch(ctx, batch)
