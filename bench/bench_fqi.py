"""FQI and IWFQI: the compiled trees against scikit-learn's, curves and speed in one run.

Run from the project root::

    python bench/bench_fqi.py                       # 4 environments x 3 sizes x 10 runs
    python bench/bench_fqi.py --envs taxi --sizes 100 1000 --runs 20

Both backends run the same sweep cells (same target samples, same learner
streams; only the forests' random numbers differ), in this process with one
BLAS thread.  For every environment, method and sample size it prints the
mean target performance of each backend, their difference, the 95 %
confidence half-width of the reference curve over the runs (what a figure's
band shows) and of the paired difference, and flags a difference outside
the paired interval.  Then the time the cells spent learning, per backend,
and the ratio.  The first call of the compiled trees (compilation, or
loading numba's cache) is timed separately.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np
import pandas as pd

from ibe_core import experiments
from ibe_core._extra_trees import forest_predict
from ibe_core._planning.blas import single_threaded_blas
from ibe_core.baselines import FQIConfig

BACKENDS = ("pairs", "fast")  # reference first
METHODS = ["fqi", "iwfqi"]
METRICS = ("performance", "robust_performance")


def first_call_seconds() -> float:
    t0 = time.perf_counter()
    forest_predict(np.zeros((2, 1)), np.array([0.0, 1.0]), np.ones(2), np.ones((1, 1)), 1, 0)
    return time.perf_counter() - t0


def run(envs, sizes, runs: int) -> pd.DataFrame:
    frames = []
    for env in envs:
        for backend in BACKENDS:
            config = experiments.SweepConfig(fqi=FQIConfig(backend=backend))
            t0 = time.perf_counter()
            rows = experiments.sweep(env, METHODS, sample_sizes=sizes, runs=runs, config=config)
            print(f"{env:<14} {backend:<6} {time.perf_counter() - t0:6.1f} s", flush=True)
            frames.append(rows.assign(backend=backend))
    return pd.concat(frames, ignore_index=True)


def half_width(x: np.ndarray) -> float:
    """95 % normal half-width of the mean of ``x``."""
    return float(1.96 * x.std(ddof=1) / np.sqrt(len(x))) if len(x) > 1 else float("nan")


def compare(rows: pd.DataFrame, metric: str) -> pd.DataFrame:
    """One line per (env, method, n): both curves, their difference and its intervals."""
    out = []
    for (env, method, n), g in rows.groupby(["env", "method", "n"], sort=False):
        ref = g[g.backend == "pairs"].sort_values("run")[metric].to_numpy()
        new = g[g.backend == "fast"].sort_values("run")[metric].to_numpy()
        diff = new - ref
        out.append({"env": env, "method": method, "n": n, "reference": ref.mean(), "fast": new.mean(),
                    "diff": diff.mean(), "curve_ci": half_width(ref), "paired_ci": half_width(diff),
                    "outside": abs(diff.mean()) > half_width(diff)})
    return pd.DataFrame(out)


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--envs", nargs="+", default=["frozen_lake", "cliff_walking", "taxi", "pendulum"])
    p.add_argument("--sizes", type=int, nargs="+", default=[10, 100, 1000])
    p.add_argument("--runs", type=int, default=10)
    args = p.parse_args(argv)
    print(f"first call of the compiled trees: {first_call_seconds():.2f} s (numba cache load or compile)")
    with single_threaded_blas():
        rows = run(args.envs, args.sizes, args.runs)
    pd.set_option("display.width", 160)
    tables = {}
    for metric in METRICS:
        tables[metric] = table = compare(rows, metric)
        print(f"\n{metric}: mean over {args.runs} runs; diff = fast - reference "
              "(95 % half-widths: curve over runs, paired difference)")
        print(table.round(4).to_string(index=False))
        print(f"differences outside the paired interval: {int(table.outside.sum())} of {len(table)} "
              f"(about {0.05 * len(table):.1f} expected by chance)")
    seconds = rows.groupby(["env", "method", "backend"])["seconds"].sum().unstack("backend")
    seconds["speed-up"] = seconds["pairs"] / seconds["fast"]
    print("\ncell seconds (learning and the two evaluations; summed over sizes and runs):")
    print(seconds.round(3).to_string())
    totals = rows.groupby(["method", "backend"])["seconds"].sum().unstack("backend")
    print("\nall environments:", ", ".join(
        f"{m} {totals.loc[m, 'pairs']:.1f} s -> {totals.loc[m, 'fast']:.1f} s "
        f"({totals.loc[m, 'pairs'] / totals.loc[m, 'fast']:.1f}x)" for m in totals.index))
    return {"tables": tables, "seconds": seconds}


if __name__ == "__main__":
    main()
