"""Planning benchmark: Bellman sweeps and whole solves on Pendulum-sized MDPs.

Run from the project root::

    python bench/bench_planning.py            # 3 random dense MDPs + Pendulum
    python bench/bench_planning.py --repeats 50 --mdps 5

Cases: random dense 240 x 5 kernels (gamma 0.9, TV radius 0.1, tol 1e-8),
then the Pendulum problem's target kernel if ``envs.make("pendulum")`` is
available.  Per case it reports, as medians over the repeats (and minima,
which are what an idle machine shows), all in the same run:

- a plain sweep ``P.reshape(S*A, S) @ V``;
- robust sweeps (``sigma`` for every pair, the solvers' inner kernel) at the
  optimal values, each with its ratio to the plain sweep:
  *new ranking* (the ranking of ``V`` differs from the last sweep's: the
  top-K sweep from scratch, as :func:`planning.worst_case_tv` does),
  *ranking seen twice* (the same sweep, also building the worst kernel ``Q``),
  *unchanged ranking* (``Q @ V`` plus the ranking test);
  beside a careful full-depth numpy robust sweep (sort once, gather all
  ``S`` next states, cumsum, cap);
- robust value iteration (:func:`planning.value_iteration`, the paper's
  Algorithm 1) with its amortised time per sweep (whole call / sweeps, so
  validation and set-up included) and kernels built, against the same
  iteration with the cache switched off;
- the whole robust solve (:func:`planning.solve`, modified policy iteration) with its
  improvement steps, sweeps and linear solves;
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
sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np  # noqa: E402
from threadpoolctl import threadpool_limits  # noqa: E402
from timing import interleaved  # noqa: E402

from ibe_core import planning  # noqa: E402
from ibe_core._planning import TVModel, solvers  # noqa: E402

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


def other_ranking(V: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """``V`` moved by a thousandth of its span: a few ranks change, as between early iterates."""
    return V + rng.normal(size=V.size) * 1e-3 * (V.max() - V.min())


def time_sweeps(P2, worst, V, V_other, rounds: int) -> dict[str, list[float]]:
    """Per-call times (s) of plain and robust sweeps, interleaved so machine load hits all alike.

    A round runs a batch of plain sweeps, then the pattern ``V_other, V_other,
    V, V`` whose first call of each pair meets a new ranking and whose second
    builds the kernel, then a batch at the (now cached) ranking of ``V``.
    """
    batch, out = 20, {"plain": [], "new": [], "build": [], "same": []}
    for _ in range(rounds):
        t0 = time.perf_counter()
        for _ in range(batch):
            P2 @ V
        out["plain"].append((time.perf_counter() - t0) / batch)
        for _ in range(5):
            for X in (V_other, V_other, V, V):
                built, t0 = worst.builds, time.perf_counter()
                worst.sigma(X)
                out["build" if worst.builds > built else "new"].append(time.perf_counter() - t0)
        assert worst.same_ranking(V) and worst._built
        t0 = time.perf_counter()
        for _ in range(batch):
            worst.sigma(V)
        out["same"].append((time.perf_counter() - t0) / batch)
    return out


def uncached_value_iteration(P, R, gamma):
    """Robust value iteration exactly as :func:`planning.value_iteration`, every sweep from scratch."""
    S, A, _ = P.shape
    model = TVModel(P, R, gamma, np.full((S, A), RADIUS))
    model.sigma = lambda V, cached=True: model.worst.sweep(V)
    with threadpool_limits(1, user_api="blas"):
        return solvers.value_iteration(model, np.zeros(S), TOL * (1 - gamma), 10_000)


def bench_case(name: str, P: np.ndarray, R: np.ndarray, gamma: float, repeats: int) -> dict:
    S, A, _ = P.shape
    robust = planning.solve(P, R, gamma, RADIUS, tol=TOL)
    nominal = planning.solve(P, R, gamma, tol=TOL)
    V = robust.values
    P2 = P.reshape(S * A, S)
    worst = TVModel(P, R, gamma, np.full((S, A), RADIUS)).worst
    V_other = other_ranking(V, np.random.default_rng(1))
    sweeps = time_sweeps(P2, worst, V, V_other, max(repeats, 25))
    med = {k: float(np.median(v)) for k, v in sweeps.items()}
    assert not worst.same_ranking(V_other)
    PT = np.ascontiguousarray(P2.T)
    reference = numpy_robust_sweep(PT, V, RADIUS)
    assert np.allclose(reference, worst.sigma(V), atol=1e-12)  # cached
    assert np.allclose(reference, worst.sweep(V), atol=1e-12)  # from scratch
    numpy_t = _times(lambda: numpy_robust_sweep(PT, V, RADIUS), repeats)
    # kernels built inside a whole value iteration (the private loop on a model we can inspect)
    model = TVModel(P, R, gamma, np.full((S, A), RADIUS))
    solvers.value_iteration(model, np.zeros(S), TOL * (1 - gamma), 10_000)
    vi = planning.value_iteration(P, R, gamma, RADIUS, tol=TOL)
    V_unc, _, _, unc_sweeps = uncached_value_iteration(P, R, gamma)
    t = interleaved({
        "solve": lambda: planning.solve(P, R, gamma, RADIUS, tol=TOL),
        "vi": lambda: planning.value_iteration(P, R, gamma, RADIUS, tol=TOL),
        "vi_uncached": lambda: uncached_value_iteration(P, R, gamma),
        "nominal": lambda: planning.solve(P, R, gamma, tol=TOL),
    }, max(5, repeats // 2), warm_up=True)
    solve_t, vi_t, vi_uncached_t, nominal_t = t["solve"], t["vi"], t["vi_uncached"], t["nominal"]
    return {
        "case": name,
        "S": S,
        "A": A,
        "plain_sweep_us": med["plain"] * 1e6,
        "plain_sweep_min_us": float(np.min(sweeps["plain"]) * 1e6),
        "new_ranking_sweep_us": med["new"] * 1e6,
        "new_ranking_sweep_min_us": float(np.min(sweeps["new"]) * 1e6),
        "new_ranking_ratio": med["new"] / med["plain"],
        "build_sweep_us": med["build"] * 1e6,
        "build_sweep_min_us": float(np.min(sweeps["build"]) * 1e6),
        "build_ratio": med["build"] / med["plain"],
        "same_ranking_sweep_us": med["same"] * 1e6,
        "same_ranking_sweep_min_us": float(np.min(sweeps["same"]) * 1e6),
        "same_ranking_ratio": med["same"] / med["plain"],
        "depth_K": int(worst._K),
        "folded_f": int(worst._f),
        "numpy_sweep_us": numpy_t[0] * 1e6,
        "robust_vi_ms": vi_t[0] * 1e3,
        "robust_vi_min_ms": vi_t[1] * 1e3,
        "robust_vi_sweeps": vi.sweeps,
        "robust_vi_builds": model.worst.builds,
        "robust_vi_per_sweep_us": vi_t[0] / vi.sweeps * 1e6,
        "robust_vi_per_sweep_ratio": vi_t[0] / vi.sweeps / med["plain"],
        "uncached_vi_ms": vi_uncached_t[0] * 1e3,
        "uncached_vi_min_ms": vi_uncached_t[1] * 1e3,
        "uncached_vi_per_sweep_us": vi_uncached_t[0] / unc_sweeps * 1e6,
        "vi_cached_vs_uncached_max_diff": float(np.abs(vi.values - V_unc).max()),
        "robust_solve_ms": solve_t[0] * 1e3,
        "robust_solve_min_ms": solve_t[1] * 1e3,
        "robust_iterations": robust.iterations,
        "robust_sweeps": robust.sweeps,
        "robust_linear_solves": robust.solves,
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
    def sweep_line(label: str, key: str, note: str) -> str:
        low = f"(min {r[key + '_min_us']:.1f})" if key + "_min_us" in r else ""
        ratio = f"= {r[key + '_us'] / r['plain_sweep_us']:.2f} x plain" if key != "plain_sweep" else ""
        return f"  {label:<22} {r[key + '_us']:8.1f} us   {low:<12} {ratio:<16} {note}".rstrip()

    print(f"== {r['case']}  (S={r['S']}, A={r['A']}, gamma={GAMMA}, radius={RADIUS}, tol={TOL:g})")
    print(sweep_line("plain sweep", "plain_sweep", ""))
    print(sweep_line("robust, new ranking", "new_ranking_sweep",
                     f"[depth K = {r['depth_K']} of {r['S']}, top {r['folded_f']} folded]"))
    print(sweep_line("robust, seen twice", "build_sweep", "(the same sweep, also building Q)"))
    print(sweep_line("robust, same ranking", "same_ranking_sweep", "(Q @ V and the ranking test)"))
    print(sweep_line("numpy sweep", "numpy_sweep", "(full-depth numpy sweep, for reference)"))
    print(f"  {'robust VI':<22} {r['robust_vi_ms']:8.2f} ms   (min {r['robust_vi_min_ms']:.2f})  "
          f"{r['robust_vi_sweeps']} sweeps, {r['robust_vi_builds']} kernel(s) built: "
          f"{r['robust_vi_per_sweep_us']:.1f} us per sweep = {r['robust_vi_per_sweep_ratio']:.2f} x plain")
    print(f"  {'robust VI, no cache':<22} {r['uncached_vi_ms']:8.2f} ms   (min {r['uncached_vi_min_ms']:.2f})  "
          f"{r['uncached_vi_per_sweep_us']:.1f} us per sweep  (cache speed-up "
          f"{r['uncached_vi_ms'] / r['robust_vi_ms']:.1f}x; max |difference| = "
          f"{r['vi_cached_vs_uncached_max_diff']:.1e})")
    print(f"  {'robust solve':<22} {r['robust_solve_ms']:8.2f} ms   (min {r['robust_solve_min_ms']:.2f})  "
          f"{r['robust_iterations']} improvements, {r['robust_sweeps']} sweeps, {r['robust_linear_solves']} solves"
          f"  (VI / solve {r['robust_vi_ms'] / r['robust_solve_ms']:.1f}x; "
          f"max |V_VI - V| = {r['vi_vs_solve_max_diff']:.1e})")
    print(f"  {'nominal solve':<22} {r['nominal_solve_ms']:8.2f} ms   {r['nominal_iterations']} improvements"
          f"   certified: {r['certified']}")


if __name__ == "__main__":
    main()
