"""Robust solves over TV, KL and chi-square balls on Pendulum (240 x 5, gamma = 0.9).

Reports, for each set, the best-of-``--repeat`` wall time of ``planning.solve``
and of a robust ``planning.evaluate`` of the resulting policy, the CPU time of
the solve (``time.process_time``; on a busy machine closer to what the solve
costs than wall time), ratios against the plain (non-robust) solve measured in
the same run, and the iteration counts.  Target: KL and chi-square solves
under 100 ms each.

    python bench/bench_uncertainty.py [--radius 0.1] [--repeat 5]

Timings on a shared machine are noisy; compare ratios, not absolute times.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from ibe_core import envs, planning  # noqa: E402


def best_of(fn, repeat: int, clock=time.perf_counter) -> float:
    times = []
    for _ in range(repeat):
        t0 = clock()
        fn()
        times.append(clock() - t0)
    return min(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--radius", type=float, default=0.1)
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    prob = envs.make("pendulum", seed=0)
    P, R = prob.target.P, prob.target.R
    gamma = 0.9
    plain = best_of(lambda: planning.solve(P, R, gamma), args.repeat)
    print(f"Pendulum {P.shape}, gamma = {gamma}, radius = {args.radius}")
    plain_cpu = best_of(lambda: planning.solve(P, R, gamma), args.repeat, time.process_time)
    print(f"{'set':6s} {'solve ms':>9s} {'cpu ms':>7s} {'x plain':>8s} {'eval ms':>8s} {'iters':>6s} "
          f"{'sweeps':>7s} {'solves':>7s}")
    print(f"{'none':6s} {plain * 1e3:9.1f} {plain_cpu * 1e3:7.1f} {1.0:8.1f}")
    for uncertainty in ("tv", "kl", "chi2"):
        res = planning.solve(P, R, gamma, radius=args.radius, uncertainty=uncertainty)
        def run(u=uncertainty):
            return planning.solve(P, R, gamma, radius=args.radius, uncertainty=u)

        t_solve = best_of(run, args.repeat)
        t_cpu = best_of(run, args.repeat, time.process_time)
        t_eval = best_of(lambda u=uncertainty, pi=res.policy: planning.evaluate(
            pi, P, R, gamma, radius=args.radius, uncertainty=u), args.repeat)
        print(f"{uncertainty:6s} {t_solve * 1e3:9.1f} {t_cpu * 1e3:7.1f} {t_solve / plain:8.1f} {t_eval * 1e3:8.1f} "
              f"{res.iterations:6d} {res.sweeps:7d} {res.solves:7d}")
        assert res.converged and np.isfinite(res.values).all()


if __name__ == "__main__":
    main()
