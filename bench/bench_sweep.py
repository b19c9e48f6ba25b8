"""Sweep benchmark: cells per second per method on each backend, task overhead, whole sweeps.

Run from the project root::

    python bench/bench_sweep.py                      # backends table on taxi (a few minutes)
    python bench/bench_sweep.py --env pendulum --runs 2
    python bench/bench_sweep.py --whole              # the three toy-text environments, whole sweeps
    python bench/bench_sweep.py --whole --all        # all six environments
    python bench/bench_sweep.py --whole --envs taxi --runs 5 --jobs 2

The backends table runs one sweep per method (both settings, ``--sizes`` x
``--runs``, no cache) in this process, on 2 joblib workers and on a 2-worker
Dask ``LocalCluster`` (one thread each; every task runs on one BLAS thread),
then all methods together, and prints cells per second.  Workers are warmed
up first (process start, imports, the compiled trees), so the numbers are
the steady state of a long sweep.  Per-method rows include each sweep's
fixed cost (the target optimum and the planner rows), which dominates for
the cheap methods.

Task overhead: the round trip of an empty batch (same context, same code
path) in worker-seconds, against the mean computing time of a task
(``attrs["tasks"]``) -- and, for comparison, against one ``(n, run)``
group, what a task held before batches -- in the all-methods sweep and in a
sweep of cheap cells (three estimators, TV error only, 40 runs).  Also the idle share,
``1 - task seconds / (workers x wall)``, which adds start-up and the last
tasks' imbalance.

The machine's free capacity is measured before and after (two CPU-bound
processes at once against one alone): on a shared machine two workers can
only be as fast as the cores they get.

``--whole`` times every method on the default grid per environment and says
which methods dominate.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
import pickle
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import pandas as pd

from ibe_core import envs, experiments
from ibe_core.experiments import cells, engine, tasks

TOY_TEXT = ["frozen_lake", "cliff_walking", "taxi"]
WORKERS = 2
#: A sweep of cheap cells (TV error only, nothing planned): many groups of a few milliseconds.
CHEAP_METHODS = ["vanilla", "distance", "density_local"]
CHEAP_RUNS = 40


def run(env_names, runs: int, jobs: int, sizes) -> dict:
    """Time one sweep per environment; return wall times and per-method cell seconds."""
    walls, frames = {}, []
    for env in env_names:
        t0 = time.perf_counter()
        rows = experiments.sweep(env, None, sample_sizes=sizes, runs=runs, setting=list(experiments.SETTINGS),
                                 n_jobs=jobs)
        walls[env] = time.perf_counter() - t0
        frames.append(rows)
        print(f"{env:<14} {walls[env]:7.1f} s wall  ({len(rows)} cells)", flush=True)
    rows = pd.concat(frames, ignore_index=True)
    per_method = rows.groupby("method")["seconds"].sum().sort_values(ascending=False)
    per_env_method = rows.pivot_table(index="method", columns="env", values="seconds", aggfunc="sum")
    return {"walls": walls, "total_wall": sum(walls.values()), "per_method": per_method,
            "per_env_method": per_env_method, "cells": len(rows)}


def _sweep(env, methods, sizes, runs, **kw) -> tuple[pd.DataFrame, float]:
    t0 = time.perf_counter()
    rows = experiments.sweep(env, methods, sample_sizes=sizes, runs=runs, setting=list(experiments.SETTINGS), **kw)
    return rows, time.perf_counter() - t0


def _noop_joblib(ctx, k: int) -> float:
    from joblib import Parallel, delayed

    t0 = time.perf_counter()
    empty = (delayed(tasks.run_batch_in_worker)(ctx, []) for _ in range(k))
    Parallel(n_jobs=WORKERS, backend="loky", batch_size=1)(empty)
    return (time.perf_counter() - t0) * WORKERS / k


def _noop_dask(client, ctx, k: int) -> float:
    t0 = time.perf_counter()
    future = client.scatter(ctx, broadcast=True)
    client.gather([client.submit(tasks.run_batch, future, [], pure=False) for _ in range(k)])
    return (time.perf_counter() - t0) * WORKERS / k


def _spin(_=None) -> float:
    t0 = time.perf_counter()
    total = 0
    for i in range(3_000_000):
        total += i * i
    return time.perf_counter() - t0


def free_cores() -> float:
    """How many cores two CPU-bound processes get at once right now (2.0 on an idle 2-core machine)."""
    import multiprocessing

    alone = _spin()
    with multiprocessing.get_context("spawn").Pool(WORKERS) as pool:
        together = pool.map(_spin, range(WORKERS))
    return WORKERS * alone / max(together)


def backends(env: str, sizes, runs: int) -> dict:
    """Cells per second per method and backend, and the task overhead of each backend."""
    from dask.distributed import Client, LocalCluster

    methods = list(experiments.METHOD_NAMES)
    backends_kw = {"1 process": {"n_jobs": 1}, f"joblib, {WORKERS} workers": {"n_jobs": WORKERS}}
    table, logs = {}, {}
    with LocalCluster(n_workers=WORKERS, threads_per_worker=1, processes=True, dashboard_address=None,
                      host="127.0.0.1") as cluster, Client(cluster) as client:
        backends_kw[f"Dask, {WORKERS} workers"] = {"scheduler": client}
        for kw in backends_kw.values():  # warm-up: start workers, import, load the compiled kernels
            _sweep(env, methods, [10, 1000], WORKERS, **kw)
        for method in [*methods, "all methods"]:
            chosen = methods if method == "all methods" else [method]
            table[method] = {}
            for name, kw in backends_kw.items():
                rows, wall = _sweep(env, chosen, sizes, runs, **kw)
                table[method][name] = len(rows) / wall
                if method == "all methods":
                    logs[f"{name}, all methods"] = {**rows.attrs["tasks"], "wall": wall, "noop": name}
            print(f"  {method:<18} " + "  ".join(f"{v:8.1f}" for v in table[method].values()), flush=True)
        for name, kw in backends_kw.items():  # cheap cells (the Estimation page's kind): batches matter
            rows, wall = _sweep(env, CHEAP_METHODS, sizes, CHEAP_RUNS, metrics=("tv_error",), **kw)
            logs[f"{name}, TV error only"] = {**rows.attrs["tasks"], "wall": wall, "noop": name}
        params = engine.resolved_env_params(env, None)
        ctx = cells.build_context(env, params, experiments.DEFAULT_RADIUS, 0, experiments.SweepConfig(), 0,
                                  {(m, s) for m in methods for s in experiments.SETTINGS})
        noop = {"1 process": 0.0, f"joblib, {WORKERS} workers": _noop_joblib(ctx, 200),
                f"Dask, {WORKERS} workers": _noop_dask(client, ctx, 200)}
    sizes_bytes = {"shipped": len(pickle.dumps(ctx)),
                   "with arrays": len(pickle.dumps(dataclasses.replace(ctx, env_params=None)))}
    overhead = {}
    for name, log in logs.items():
        per_task = log["task_seconds"] / max(log["tasks"], 1)
        per_group = log["task_seconds"] / max(log["groups"], 1)
        capacity = max(log["workers"], 1) * log["wall"]
        overhead[name] = {"tasks": log["tasks"], "groups": log["groups"], "mean task s": per_task,
                          "round trip s": noop[log["noop"]], "overhead / task": noop[log["noop"]] / per_task,
                          "overhead / group": noop[log["noop"]] / per_group,
                          "idle share": 1 - log["task_seconds"] / capacity}
    return {"cells_per_second": pd.DataFrame(table).T, "overhead": pd.DataFrame(overhead).T,
            "context_bytes": sizes_bytes}


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--whole", action="store_true", help="whole sweeps per environment instead of the backends")
    p.add_argument("--env", default="taxi", help="environment of the backends table")
    p.add_argument("--envs", nargs="+", default=None, help="--whole: environments (default: the toy-text three)")
    p.add_argument("--all", action="store_true", help="--whole: all six environments")
    p.add_argument("--runs", type=int, default=None, help="runs (default 4 for the backends, 20 for --whole)")
    p.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="--whole: worker processes")
    p.add_argument("--sizes", type=int, nargs="+", default=None,
                   help="sample sizes (default 10 100 1000 5000 for the backends, the paper's grid for --whole)")
    p.add_argument("--json", help="also write the numbers to this JSON file")
    args = p.parse_args(argv)
    if not args.whole:
        sizes, runs = args.sizes or [10, 100, 1000, 5000], args.runs or 4
        print(f"backends: {args.env}, sizes {sizes}, {runs} runs, both settings; cpu_count={os.cpu_count()}")
        print(f"free cores before: {free_cores():.2f} of {WORKERS} (two CPU-bound processes at once)")
        print("cells per second:  " + "  ".join(["1 process", "joblib x2", "Dask x2"]))
        res = backends(args.env, sizes, runs)
        print(f"free cores after: {free_cores():.2f} of {WORKERS}")
        pd.set_option("display.width", 160)
        print("\ncells per second:\n" + res["cells_per_second"].round(1).to_string())
        print("\ntask overhead:\n" + res["overhead"].round(4).to_string())
        print(f"\ncontext pickle: {res['context_bytes']['shipped']:,} bytes shipped "
              f"({res['context_bytes']['with arrays']:,} with the problem's arrays)")
        if args.json:
            Path(args.json).write_text(json.dumps({k: (v.to_dict() if hasattr(v, "to_dict") else v)
                                                   for k, v in res.items()}, indent=2))
        return res
    sizes, runs = args.sizes or list(experiments.DEFAULT_SIZES), args.runs or experiments.DEFAULT_RUNS
    env_names = envs.names() if args.all else (args.envs or TOY_TEXT)
    print(f"sweep benchmark: {len(experiments.METHOD_NAMES)} methods x 2 settings x {len(sizes)} sizes x "
          f"{runs} runs, n_jobs={args.jobs}, cpu_count={os.cpu_count()}")
    res = run(env_names, runs, args.jobs, sizes)
    total_cell = res["per_method"].sum()
    print(f"\ntotal wall {res['total_wall']:.1f} s for {res['cells']} cells")
    print("\ncell seconds by method (as if alone; shared work counted in both settings):")
    for method, sec in res["per_method"].items():
        print(f"  {method:<18} {sec:8.1f} s  {100 * sec / total_cell:5.1f} %")
    print("\nby environment:")
    print(res["per_env_method"].round(1).to_string())
    if args.json:
        Path(args.json).write_text(json.dumps({
            "walls": res["walls"], "total_wall": res["total_wall"], "cells": res["cells"],
            "per_method": res["per_method"].to_dict(), "jobs": args.jobs, "runs": runs, "sizes": sizes,
        }, indent=2))
    return res


if __name__ == "__main__":
    main()
