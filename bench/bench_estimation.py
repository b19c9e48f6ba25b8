"""Estimation benchmark: fast exact solvers against the cvxpy reference on a Pendulum-sized problem.

Run from the project root::

    python bench/bench_estimation.py

The problem is ``envs.make("pendulum")`` (240 states, 5 actions, the Table-4
kernels) with ``n = 10^4`` target samples.  For every method the fast
backend is timed on all pairs (median of several runs, oracle side
information built beforehand); the cvxpy backend is timed on a random subset
of sampled pairs and scaled to all of them.  Targets: every fast estimator at
least 500x the reference and under 50 ms.
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from ibe_core import envs, estimation, sampling, side_info

TARGET_RATIO = 500.0
TARGET_MS = 50.0


def _subset_counts(counts: np.ndarray, n_pairs: int, rng: np.random.Generator) -> tuple[np.ndarray, int]:
    """The counts of ``n_pairs`` random sampled pairs (others zeroed), and the number of sampled pairs."""
    sampled = np.argwhere(counts.sum(axis=2) > 0)
    chosen = sampled[rng.choice(len(sampled), size=min(n_pairs, len(sampled)), replace=False)]
    sub = np.zeros_like(counts)
    sub[chosen[:, 0], chosen[:, 1]] = counts[chosen[:, 0], chosen[:, 1]]
    return sub, len(sampled)


def _median_ms(fn, runs: int) -> float:
    times = []
    for _ in range(runs):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return 1e3 * float(np.median(times))


def main(n: int = 10_000, runs: int = 7, reference_pairs: int = 60, seed: int = 0) -> dict:
    """Time every estimator; print a table and return the numbers.

    Returns
    -------
    dict
        ``{method: {"fast_ms", "cvxpy_s", "ratio", "max_diff"}, "meta": {...}}``;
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
    print(f"{'method':<16}{'fast ms':>10}{'cvxpy s':>10}{'ratio':>10}{'max diff':>11}")
    for method in estimation.METHODS:
        info = None if method.startswith("vanilla") else side_info.oracle(method, Ps, Pt, features=prob.features)
        prior = "source" if method == "vanilla_source" else None
        fast_ms = _median_ms(lambda info=info, prior=prior: estimation.estimate(counts, Ps, info, prior=prior), runs)
        row = {"fast_ms": fast_ms, "cvxpy_s": None, "ratio": None, "max_diff": None}
        if info is not None:
            start = time.perf_counter()
            ref = estimation.estimate(sub, Ps, info, backend="cvxpy")
            row["cvxpy_s"] = (time.perf_counter() - start) * n_sampled / n_sub
            row["ratio"] = 1e3 * row["cvxpy_s"] / fast_ms
            fast = estimation.estimate(sub, Ps, info)
            row["max_diff"] = float(np.abs(fast - ref)[sub > 0].max())
        results[method] = row
        cvx = "-" if row["cvxpy_s"] is None else f"{row['cvxpy_s']:.2f}"
        ratio = "-" if row["ratio"] is None else f"{row['ratio']:.0f}x"
        diff = "-" if row["max_diff"] is None else f"{row['max_diff']:.1e}"
        print(f"{method:<16}{fast_ms:>10.1f}{cvx:>10}{ratio:>10}{diff:>11}")
    ibe = [results[m] for m in estimation.METHODS if results[m]["ratio"] is not None]
    met = all(r["ratio"] >= TARGET_RATIO and r["fast_ms"] < TARGET_MS for r in ibe)
    results["meta"]["targets_met"] = met
    print(f"targets (>= {TARGET_RATIO:.0f}x and < {TARGET_MS:.0f} ms for every IBE method): "
          f"{'met' if met else 'not met'}")
    return results


if __name__ == "__main__":
    main()
