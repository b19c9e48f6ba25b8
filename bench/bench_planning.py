"""Planning benchmark: Bellman sweeps and whole solves on Pendulum-sized MDPs.

Run from the project root::

    python bench/bench_planning.py            # 3 random dense MDPs + Pendulum
    python bench/bench_planning.py --repeats 50 --mdps 5

Cases: random dense 240 x 5 kernels (gamma 0.9, TV radius 0.1, tol 1e-8),
then the Pendulum problem's target kernel if ``envs.make("pendulum")`` is
available.  Per case it reports, as medians over the repeats (and minima,
which are what an idle machine shows):

- a plain sweep ``P.reshape(S*A, S) @ V``;
- a robust sweep (``worst_case_tv`` for every pair, the solver's inner
  kernel) and its ratio to the plain sweep, beside a careful full-depth
  numpy robust sweep (sort once, gather all ``S`` next states, cumsum, cap);
- the whole robust solve (:func:`planning.solve`) with its improvement
  steps, sweeps and linear solves, against plain robust value iteration
  (:func:`planning.value_iteration`, the paper's Algorithm 1) in the same run;
- the non-robust solve.

Targets: robust solve under 50 ms, robust sweep within 3x of a plain sweep.
BLAS runs on one thread (as inside the solvers): the systems are small and a
shared machine punishes threads.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402
from threadpoolctl import threadpool_limits  # noqa: E402

from ibe_core import planning  # noqa: E402

GAMMA, RADIUS, TOL = 0.9, 0.1, 1e-8


def _times(fn, repeats: int) -> tuple[float, float]:
    """(median, min) wall time of ``fn()`` in seconds, after one warm-up call."""
    fn()
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts)), float(np.min(ts))


def random_dense_mdp(rng: np.random.Generator, S: int = 240, A: int = 5):
    P = rng.random((S, A, S))
    P /= P.sum(axis=2, keepdims=True)
    return P, rng.random((S, A))


def numpy_robust_sweep(PT: np.ndarray, V: np.ndarray, rho: float) -> np.ndarray:
    """A careful full-depth numpy TV worst case: gather all next states in V order, cumsum, cap, one product.

    ``PT`` is the kernel next-state-major, shape (S, S*A).  Summation by parts:
    the removed value is ``sum_k min(C_k, rho) (u_k - u_{k+1})``.
    """
    order = np.argsort(-V)
    u = V[order]
    C = np.cumsum(PT[order], axis=0)
    np.minimum(C, rho, out=C)
    du = np.append(u[:-1] - u[1:], 0.0)
    return V @ PT - du @ C


def bench_case(name: str, P: np.ndarray, R: np.ndarray, gamma: float, repeats: int) -> dict:
    S, A, _ = P.shape
    robust = planning.solve(P, R, gamma, RADIUS, tol=TOL)
    nominal = planning.solve(P, R, gamma, tol=TOL)
    V = robust.values
    P2 = P.reshape(S * A, S)
    model = planning._TVModel(P, R, gamma, np.full((S, A), RADIUS))
    model.sigma(V)  # settle the depth hint as inside a solve
    # sweeps are short: time them in interleaved batches so load hits both alike
    batch = 20
    plain_t, robust_t = [], []
    for _ in range(max(repeats, 25)):
        t0 = time.perf_counter()
        for _ in range(batch):
            P2 @ V
        t1 = time.perf_counter()
        for _ in range(batch):
            model.sigma(V)
        t2 = time.perf_counter()
        plain_t.append((t1 - t0) / batch)
        robust_t.append((t2 - t1) / batch)
    PT = np.ascontiguousarray(P2.T)
    assert np.allclose(numpy_robust_sweep(PT, V, RADIUS), model.sigma(V), atol=1e-12)
    numpy_t = _times(lambda: numpy_robust_sweep(PT, V, RADIUS), repeats)
    vi = planning.value_iteration(P, R, gamma, RADIUS, tol=TOL)
    solve_t = _times(lambda: planning.solve(P, R, gamma, RADIUS, tol=TOL), repeats)
    vi_t = _times(lambda: planning.value_iteration(P, R, gamma, RADIUS, tol=TOL), max(3, repeats // 5))
    nominal_t = _times(lambda: planning.solve(P, R, gamma, tol=TOL), repeats)
    return {
        "case": name,
        "S": S,
        "A": A,
        "plain_sweep_us": float(np.median(plain_t) * 1e6),
        "plain_sweep_min_us": float(np.min(plain_t) * 1e6),
        "robust_sweep_us": float(np.median(robust_t) * 1e6),
        "robust_sweep_min_us": float(np.min(robust_t) * 1e6),
        "sweep_ratio": float(np.median(robust_t) / np.median(plain_t)),
        "depth_K": int(model._k_hint),
        "numpy_sweep_us": numpy_t[0] * 1e6,
        "robust_solve_ms": solve_t[0] * 1e3,
        "robust_solve_min_ms": solve_t[1] * 1e3,
        "robust_iterations": robust.iterations,
        "robust_sweeps": robust.sweeps,
        "robust_linear_solves": robust.solves,
        "robust_vi_ms": vi_t[0] * 1e3,
        "robust_vi_sweeps": vi.sweeps,
        "vi_vs_solve_max_diff": float(np.abs(vi.values - robust.values).max()),
        "nominal_solve_ms": nominal_t[0] * 1e3,
        "nominal_iterations": nominal.iterations,
        "certified": bool(robust.converged and nominal.converged and vi.converged),
    }


def cases(n_random: int):
    rng = np.random.default_rng(0)
    for i in range(n_random):
        P, R = random_dense_mdp(rng)
        yield f"random dense #{i}", P, R, GAMMA
    try:
        from ibe_core import envs

        prob = envs.make("pendulum")
    except (ImportError, ValueError) as exc:  # pragma: no cover - only while envs is missing
        print(f"(pendulum skipped: {exc})")
        return
    yield "pendulum target", prob.target.P, prob.R, GAMMA


def main(argv=None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=20, help="timed repeats per measurement (median)")
    parser.add_argument("--mdps", type=int, default=3, help="random dense MDPs to time")
    args = parser.parse_args(argv)
    rows = []
    with threadpool_limits(1, user_api="blas"):
        for name, P, R, gamma in cases(args.mdps):
            rows.append(bench_case(name, P, R, gamma, args.repeats))
            _print(rows[-1])
    return rows


def _print(r: dict) -> None:
    print(f"== {r['case']}  (S={r['S']}, A={r['A']}, gamma={GAMMA}, radius={RADIUS}, tol={TOL:g})")
    print(f"  plain sweep   {r['plain_sweep_us']:8.1f} us   (min {r['plain_sweep_min_us']:.1f})")
    print(f"  robust sweep  {r['robust_sweep_us']:8.1f} us   (min {r['robust_sweep_min_us']:.1f})  "
          f"= {r['sweep_ratio']:.2f} x plain   [depth K = {r['depth_K']} of {r['S']}]")
    print(f"  numpy sweep   {r['numpy_sweep_us']:8.1f} us   (full-depth numpy sweep, for reference)")
    print(f"  robust solve  {r['robust_solve_ms']:8.2f} ms   (min {r['robust_solve_min_ms']:.2f})  "
          f"{r['robust_iterations']} improvements, {r['robust_sweeps']} sweeps, {r['robust_linear_solves']} solves")
    print(f"  robust VI     {r['robust_vi_ms']:8.2f} ms   {r['robust_vi_sweeps']} sweeps  "
          f"(speed-up {r['robust_vi_ms'] / r['robust_solve_ms']:.1f}x; max |V_VI - V| = {r['vi_vs_solve_max_diff']:.1e})")
    print(f"  nominal solve {r['nominal_solve_ms']:8.2f} ms   {r['nominal_iterations']} improvements"
          f"   certified: {r['certified']}")


if __name__ == "__main__":
    main()
