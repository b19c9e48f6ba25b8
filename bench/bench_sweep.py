"""Sweep benchmark: every method, both settings, the default grid, 20 runs.

Run from the project root::

    python bench/bench_sweep.py                 # the three toy-text environments
    python bench/bench_sweep.py --all           # all six environments
    python bench/bench_sweep.py --envs taxi --runs 5 --jobs 2

No cache is used, so every cell is computed.  It prints the wall time per
environment and, from the rows' ``seconds`` column (the time of each cell as
if computed alone, summed over both settings), which methods dominate.
Targets on a 2-core machine: toy text under 5 minutes, all six under 15.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import pandas as pd

from ibe_core import envs, experiments

TOY_TEXT = ["frozen_lake", "cliff_walking", "taxi"]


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


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--envs", nargs="+", default=None, help="environments (default: the toy-text three)")
    p.add_argument("--all", action="store_true", help="all six environments")
    p.add_argument("--runs", type=int, default=experiments.DEFAULT_RUNS)
    p.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    p.add_argument("--sizes", type=int, nargs="+", default=list(experiments.DEFAULT_SIZES))
    p.add_argument("--json", help="also write the numbers to this JSON file")
    args = p.parse_args(argv)
    env_names = envs.names() if args.all else (args.envs or TOY_TEXT)
    print(f"sweep benchmark: {len(experiments.METHOD_NAMES)} methods x 2 settings x {len(args.sizes)} sizes x "
          f"{args.runs} runs, n_jobs={args.jobs}, cpu_count={os.cpu_count()}")
    res = run(env_names, args.runs, args.jobs, args.sizes)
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
            "per_method": res["per_method"].to_dict(), "jobs": args.jobs, "runs": args.runs, "sizes": args.sizes,
        }, indent=2))
    return res


if __name__ == "__main__":
    main()
