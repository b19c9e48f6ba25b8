"""Core benchmark: every estimator on Pendulum (n = 10^4) and robust planning.

Run from the project root::

    python bench/bench_core.py

It runs ``bench_estimation.main()`` and ``bench_planning.main()`` in one
process, so the fast paths and their references are timed side by side on the
same machine state.
"""
from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import bench_estimation  # noqa: E402
import bench_planning  # noqa: E402


def main() -> dict:
    print("== Estimation (Pendulum, n = 10^4) ==")
    est = bench_estimation.main()
    print()
    print("== Robust planning (240 states, 5 actions, gamma 0.9, radius 0.1, tol 1e-8) ==")
    plan = bench_planning.main()
    return {"estimation": est, "planning": plan}


if __name__ == "__main__":
    main()
