"""How sweep cells travel: timed batches, contexts that ship without their problem, per-cell progress."""
from __future__ import annotations

import pickle

import numpy as np
import pytest

from ibe_core import baselines, experiments
from ibe_core.experiments import cells, tasks
from ibe_core.experiments.tasks import TaskQueue

ENV = "frozen_lake"


def groups(k: int) -> list[tuple]:
    return [(10, r, (("vanilla", "nonrobust"),)) for r in range(k)]


def test_batches_grow_to_the_target_time_and_hand_out_every_group_once():
    queue = TaskQueue(groups(200), workers=2)
    first = queue.take()
    assert len(first) == 1  # nothing measured yet
    queue.done(1, tasks.TARGET_TASK_SECONDS / 20)  # a group takes a twentieth of the target
    sizes = [len(first)]
    handed = list(first)
    for batch in queue.batches():
        sizes.append(len(batch))
        handed.extend(batch)
        queue.done(len(batch), len(batch) * tasks.TARGET_TASK_SECONDS / 20)
    assert handed == groups(200)  # in order, each once
    assert max(sizes) == 20
    # the tail: no batch takes more than a quarter of what is left (two per worker)
    # unless it would be shorter than the minimum task
    floor = int(tasks.MIN_TASK_SECONDS / (tasks.TARGET_TASK_SECONDS / 20))
    left = 200
    for size in sizes:
        assert size <= max(1, -(-left // 4), floor)
        left -= size
    assert queue.stats.as_dict() == {"tasks": len(sizes), "groups": 200,
                                     "task_seconds": pytest.approx(200 * tasks.TARGET_TASK_SECONDS / 20)}


def test_cheap_groups_never_travel_in_tasks_shorter_than_the_minimum():
    queue = TaskQueue(groups(1000), workers=2)
    queue.take()
    per_group = tasks.MIN_TASK_SECONDS / 50
    queue.done(1, per_group)
    sizes = [len(b) for b in queue.batches()]
    assert all(s >= 50 for s in sizes[:-1]) and sum(sizes) == 999


def test_slow_groups_travel_one_per_task():
    queue = TaskQueue(groups(10), workers=1)
    queue.take()
    queue.done(1, 3 * tasks.TARGET_TASK_SECONDS)
    assert [len(b) for b in queue.batches()] == [1] * 9


def context(env_params=None):
    params = experiments.engine.resolved_env_params(ENV, env_params)
    return cells.build_context(ENV, params, 0.1, 0, experiments.SweepConfig(), 7, {("dro", "robust")})


def test_a_context_ships_without_its_arrays_and_is_rebuilt_once_per_process():
    ctx = context()
    blob = pickle.dumps(ctx)
    arrays = ctx.problem.source.P.nbytes + ctx.problem.target.P.nbytes
    assert len(blob) < arrays / 4
    a, b = pickle.loads(blob), pickle.loads(blob)
    assert a.problem is b.problem  # built once, kept for later tasks
    assert cells.problem_digest(a.problem) == ctx.digest
    np.testing.assert_array_equal(a.problem.target.P, ctx.problem.target.P)
    assert a.planned == ctx.planned and a.metrics == ctx.metrics and a.env_id == ctx.env_id
    np.testing.assert_array_equal(a.v_star["robust"], ctx.v_star["robust"])


def test_a_worker_refuses_a_problem_that_builds_differently():
    ctx = context()
    fields = {**ctx.__reduce__()[1][0], "digest": "0" * 64}
    with pytest.raises(RuntimeError, match="construction must be deterministic"):
        cells._shipped_context(fields)


def test_a_context_without_parameters_carries_its_problem():
    ctx = cells.EnvContext(ENV, 1, context().problem, 0.0, 0, experiments.SweepConfig())
    copy = pickle.loads(pickle.dumps(ctx))
    np.testing.assert_array_equal(copy.problem.source.P, ctx.problem.source.P)


class Stop(Exception):
    pass


def test_progress_fires_once_per_cell_as_each_cell_finishes(monkeypatch):
    learned = []
    real = baselines.q_learning
    monkeypatch.setattr(baselines, "q_learning", lambda *a, **k: learned.append(1) or real(*a, **k))
    seen = []
    rows = experiments.sweep(ENV, ["vanilla", "q_learning"], sample_sizes=[10], runs=2,
                             setting=["nonrobust", "robust"], progress=lambda d, t: seen.append((d, t)))
    assert seen == [(k, 8) for k in range(9)]  # the cached count (0), then one call per cell
    assert rows.attrs["tasks"]["backend"] == "sequential" and rows.attrs["tasks"]["groups"] == 2
    learned.clear()

    def stop_after_first(done, total):
        if done == 1:
            raise Stop

    with pytest.raises(Stop):
        experiments.sweep(ENV, ["vanilla", "q_learning"], sample_sizes=[10], runs=1, progress=stop_after_first)
    assert learned == []  # stopped after the first cell: the next method of that group never ran
