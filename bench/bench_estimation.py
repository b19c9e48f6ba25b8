"""Estimation benchmark: fast exact solvers against the cvxpy reference on a Pendulum-sized problem.

Run from the project root::

    python bench/bench_estimation.py

The problem is ``envs.make("pendulum")`` (240 states, 5 actions, the Table-4
kernels) with ``n = 10^4`` target samples.  For every method the fast
backend is timed on all pairs (median of several runs, oracle side
information built beforehand); the cvxpy backend is timed on a random subset
of sampled pairs and scaled to all of them.  Targets: every fast estimator at
least 500x the reference and under 50 ms, and moment IBE within 3x of the
distance estimator in the same run.

Moment IBE runs compiled (numba); the script also reports the compiled code's
one-off costs, each in a fresh process: compiling it with an empty cache, and
loading it from the cache that compilation left.
"""
from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from ibe_core import envs, estimation, sampling, side_info

TARGET_RATIO = 500.0
TARGET_MS = 50.0
TARGET_MOMENT_VS_DISTANCE = 3.0
ROOT = Path(__file__).resolve().parents[1]
# one moment estimate on a tiny problem: the time is the compiled code's compilation or cache load
_FIRST_CALL = """
import time, numpy as np
from ibe_core import estimation, side_info
q = np.full((3, 1, 3), 1 / 3); n = np.zeros((3, 1, 3)); n[0, 0, 2] = 5
info = side_info.Moment(np.array([[0.0], [1.0], [2.0]]), np.full((3, 1, 1), 0.1))
start = time.perf_counter(); estimation.estimate(n, q, info); print(time.perf_counter() - start)
"""


def _subset_counts(counts: np.ndarray, n_pairs: int, rng: np.random.Generator) -> tuple[np.ndarray, int]:
    """The counts of ``n_pairs`` random sampled pairs (others zeroed), and the number of sampled pairs."""
    sampled = np.argwhere(counts.sum(axis=2) > 0)
    chosen = sampled[rng.choice(len(sampled), size=min(n_pairs, len(sampled)), replace=False)]
    sub = np.zeros_like(counts)
    sub[chosen[:, 0], chosen[:, 1]] = counts[chosen[:, 0], chosen[:, 1]]
    return sub, len(sampled)


def _median_ms(fn, runs: int, clock=time.perf_counter) -> float:
    times = []
    for _ in range(runs):
        start = clock()
        fn()
        times.append(clock() - start)
    return 1e3 * float(np.median(times))


def first_call_seconds() -> dict:
    """Seconds of the first moment estimate in a fresh process: with an empty cache, then with that cache."""
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        times = [float(subprocess.run([sys.executable, "-c", _FIRST_CALL], cwd=ROOT, env=env, check=True,
                                      capture_output=True, text=True).stdout) for _ in range(2)]
    return {"compile_s": times[0], "cached_s": times[1]}


def main(n: int = 10_000, runs: int = 7, reference_pairs: int = 60, seed: int = 0) -> dict:
    """Time every estimator; print a table and return the numbers.

    Returns
    -------
    dict
        ``{method: {"fast_ms", "fast_cpu_ms", "cvxpy_s", "cvxpy_cpu_s", "ratio", "cpu_ratio", "max_diff"},
        "meta": {...}}``;
        ``cvxpy_s`` is the scaled time for all sampled pairs (``None`` for the
        closed-form vanilla methods), ``max_diff`` the largest difference of
        observed coordinates on the timed subset.
    """
    rng = np.random.default_rng(seed)
    prob = envs.make("pendulum")
    Ps, Pt = prob.source.P, prob.target.P
    counts = sampling.sample_counts(Pt, n, rng)
    sub, n_sampled = _subset_counts(counts, reference_pairs, rng)
    n_sub = int((sub.sum(axis=2) > 0).sum())

    results: dict = {"meta": {"n_states": prob.n_states, "n_actions": prob.n_actions, "samples": n,
                              "sampled_pairs": n_sampled, "reference_pairs": n_sub, "runs": runs}}
    print(f"Pendulum: {prob.n_states} states x {prob.n_actions} actions, n = {n} samples, "
          f"{n_sampled} sampled pairs; cvxpy timed on {n_sub} pairs and scaled")
    print("wall: elapsed time; cpu: this process's CPU time (less sensitive to a busy machine)")
    print(f"{'method':<16}{'fast ms':>9}{'cpu ms':>8}{'cvxpy s':>9}{'cpu s':>8}{'ratio':>8}{'cpu ratio':>10}"
          f"{'max diff':>10}")
    for method in estimation.METHODS:
        info = None if method.startswith("vanilla") else side_info.oracle(method, Ps, Pt, features=prob.features)
        prior = "source" if method == "vanilla_source" else None
        call = lambda info=info, prior=prior: estimation.estimate(counts, Ps, info, prior=prior)  # noqa: E731
        call()  # (moment: the compiled code is loaded or compiled here, not timed)
        row = {"fast_ms": _median_ms(call, runs), "fast_cpu_ms": _median_ms(call, runs, time.process_time),
               "cvxpy_s": None, "cvxpy_cpu_s": None, "ratio": None, "cpu_ratio": None, "max_diff": None}
        if info is not None:
            start, start_cpu = time.perf_counter(), time.process_time()
            ref = estimation.estimate(sub, Ps, info, backend="cvxpy")
            row["cvxpy_s"] = (time.perf_counter() - start) * n_sampled / n_sub
            row["cvxpy_cpu_s"] = (time.process_time() - start_cpu) * n_sampled / n_sub
            row["ratio"] = 1e3 * row["cvxpy_s"] / row["fast_ms"]
            row["cpu_ratio"] = 1e3 * row["cvxpy_cpu_s"] / row["fast_cpu_ms"]
            fast = estimation.estimate(sub, Ps, info)
            row["max_diff"] = float(np.abs(fast - ref)[sub > 0].max())
        results[method] = row

        def cell(key, fmt, width, row=row):
            return f"{'-' if row[key] is None else format(row[key], fmt):>{width}}"

        print(f"{method:<16}{cell('fast_ms', '.1f', 9)}{cell('fast_cpu_ms', '.1f', 8)}{cell('cvxpy_s', '.2f', 9)}"
              f"{cell('cvxpy_cpu_s', '.2f', 8)}{cell('ratio', '.0f', 7)}x{cell('cpu_ratio', '.0f', 9)}x"
              f"{cell('max_diff', '.1e', 10)}")
    ibe = [results[m] for m in estimation.METHODS if results[m]["ratio"] is not None]
    vs_distance = results["moment"]["fast_ms"] / results["distance"]["fast_ms"]
    vs_distance_cpu = results["moment"]["fast_cpu_ms"] / results["distance"]["fast_cpu_ms"]
    met = all(r["ratio"] >= TARGET_RATIO and r["fast_ms"] < TARGET_MS for r in ibe)
    met = met and vs_distance <= TARGET_MOMENT_VS_DISTANCE
    results["meta"].update(targets_met=met, moment_vs_distance=vs_distance, moment_vs_distance_cpu=vs_distance_cpu,
                           **first_call_seconds())
    print(f"moment / distance: {vs_distance:.2f}x wall, {vs_distance_cpu:.2f}x cpu (same run)")
    print(f"moment's compiled code, first call in a fresh process: {results['meta']['compile_s']:.1f} s "
          f"compiling (empty cache), {results['meta']['cached_s']:.2f} s loading it from the cache")
    print(f"targets (>= {TARGET_RATIO:.0f}x and < {TARGET_MS:.0f} ms for every IBE method, moment within "
          f"{TARGET_MOMENT_VS_DISTANCE:.0f}x of distance): {'met' if met else 'not met'}")
    return results


if __name__ == "__main__":
    main()
