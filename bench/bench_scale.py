"""Scale benchmark: sparse kernels of up to 10^5 states, in sections.

Run from the project root::

    python bench/bench_scale.py                     # every section
    python bench/bench_scale.py --only planning     # one section
    python bench/bench_scale.py --only planning --sizes 500 2000 --repeats 3

Sections (each prints markdown tables; ratios are taken within one run, the
machine may be shared, so absolute times are noisy):

``planning``
    Garnet MDPs (``A = 5`` actions, 5 next states per row, masses a uniform
    split of [0, 1], rewards uniform in [0, 1], ``gamma = 0.9``, ``tol =
    1e-8``) as CSR ``(S·A, S)`` kernels: our plain solve against QuantEcon's
    ``DiscreteDP(...).solve("modified_policy_iteration", epsilon=tol)`` on
    the same sparse matrix (its stopping rule bounds the error by
    ``epsilon / 2``, a little stricter than ours), and our robust solve (TV
    0.1) against our plain one; at the largest size, peak memory of each
    solve (tracemalloc) and of the process (peak RSS).  Then dense random
    kernels ``(S, A, S)``: plain against QuantEcon's modified policy
    iteration on the dense array, and robust against a straightforward numpy
    robust value iteration written below (sort ``V`` once per sweep, gather
    all ``S`` next states of every pair, cumulative sums, caps); above
    ``--full-reference`` states that reference is timed on a few sweeps and
    scaled to the number of sweeps robust value iteration needs (it runs the
    same iteration), which the table says.

``estimation``
    Every estimator from 10^3 to 10^5 pairs, dense and sparse: time, peak
    traced memory against the kernel's, growth exponents
    (``bench/bench_scale_estimation.py``; ``--pairs`` sets the sizes).

QuantEcon is for this benchmark only (it is not a requirement of the
library): ``pip install quantecon``.  Without it its columns are skipped.

Everything runs with one BLAS thread (:mod:`ibe_core._planning.blas`).
"""
from __future__ import annotations

import argparse
import resource
import sys
import time
import tracemalloc
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np  # noqa: E402
import scipy.sparse as sp  # noqa: E402
from timing import interleaved  # noqa: E402

from ibe_core import kernels, planning  # noqa: E402
from ibe_core._planning import single_threaded_blas  # noqa: E402

GAMMA, TOL, RADIUS = 0.9, 1e-8, 0.1
SPARSE_SIZES = (500, 2000, 10_000, 100_000)
DENSE_SIZES = (500, 1000, 2000)
QUANTECON_HINT = "QuantEcon is not installed: its columns are skipped (pip install quantecon to compare)"


# --------------------------------------------------------------------------- problems


def garnet(S: int, A: int = 5, width: int = 5, seed: int = 0):
    """A Garnet MDP as a CSR ``(S*A, S)`` kernel and ``(S, A)`` rewards: ``width`` distinct next states per row."""
    rng = np.random.default_rng(seed)
    N = S * A
    cols = np.sort(rng.integers(0, S, size=(N, width)), axis=1)
    repeat = (np.diff(cols, axis=1) == 0).any(axis=1)
    while repeat.any():
        cols[repeat] = np.sort(rng.integers(0, S, size=(int(repeat.sum()), width)), axis=1)
        repeat = (np.diff(cols, axis=1) == 0).any(axis=1)
    cuts = np.sort(rng.random((N, width - 1)), axis=1)
    p = np.diff(np.concatenate([np.zeros((N, 1)), cuts, np.ones((N, 1))], axis=1), axis=1)
    P = sp.csr_array((p.ravel(), cols.ravel(), np.arange(0, N * width + 1, width)), shape=(N, S))
    return kernels.check_kernel(P), rng.random((S, A))


def dense_mdp(S: int, A: int = 5, seed: int = 0):
    """A random dense kernel ``(S, A, S)`` (uniform entries, normalised) and uniform rewards."""
    rng = np.random.default_rng(seed)
    P = rng.random((S, A, S))
    P /= P.sum(axis=2, keepdims=True)
    return P, rng.random((S, A))


# --------------------------------------------------------------------------- references


def quantecon_solver(P, R):
    """QuantEcon's modified policy iteration on the same problem (None without QuantEcon)."""
    try:
        from quantecon.markov import DiscreteDP
    except ImportError:
        return None
    if kernels.is_sparse(P):
        S, A = R.shape
        ddp = DiscreteDP(R.ravel(), sp.csr_matrix(P), GAMMA, np.repeat(np.arange(S), A), np.tile(np.arange(A), S))
    else:
        ddp = DiscreteDP(R, P, GAMMA)
    return lambda: ddp.solve("modified_policy_iteration", epsilon=TOL).v


def numpy_robust_sweep(P2: np.ndarray, V: np.ndarray, rho: float) -> np.ndarray:
    """sigma of every pair the plain way: full-depth gather in V order, cumulative sums, caps."""
    order = np.argsort(-V)
    G = P2[:, order]
    before = np.cumsum(G, axis=1) - G
    w = np.clip(rho - before, 0.0, G)
    return P2 @ V - w @ (V[order] - V.min())


def numpy_robust_vi(P: np.ndarray, R: np.ndarray, sweeps: int | None = None):
    """Robust value iteration from 0 to the residual rule (or ``sweeps`` sweeps); returns (V, sweeps)."""
    S, A, _ = P.shape
    P2 = P.reshape(S * A, S)
    V = np.zeros(S)
    eps = TOL * (1 - GAMMA)
    n = 0
    while True:
        Tv = (R.reshape(S * A) + GAMMA * numpy_robust_sweep(P2, V, RADIUS)).reshape(S, A).max(axis=1)
        n += 1
        done = float(np.abs(Tv - V).max()) <= eps
        V = Tv
        if done or (sweeps is not None and n >= sweeps):
            return V, n


# --------------------------------------------------------------------------- timing


def our_solves(P, R) -> dict:
    """Our plain and robust (TV 0.1) solves of one problem, as calls to time."""
    return {"plain": lambda: planning.solve(P, R, GAMMA, tol=TOL),
            "robust": lambda: planning.solve(P, R, GAMMA, RADIUS, tol=TOL)}


def peak_memory(fn) -> tuple[float, float]:
    """``(seconds, peak bytes traced)`` of one call under tracemalloc."""
    tracemalloc.start()
    t0 = time.perf_counter()
    fn()
    seconds = time.perf_counter() - t0
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return seconds, float(peak)


def peak_rss_mib() -> float:
    """Peak resident memory of this process so far (MiB; Linux reports KiB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def fmt_ms(seconds: float) -> str:
    return f"{seconds * 1e3:.1f}" if seconds < 10 else f"{seconds * 1e3:.0f}"


# --------------------------------------------------------------------------- sections


def planning_sparse(sizes, repeats: int) -> None:
    print("\n### Sparse Garnet MDPs (A = 5, 5 next states per row, gamma 0.9, tol 1e-8, one BLAS thread)\n")
    print("| S | nonzeros | ours plain (ms) | QuantEcon MPI (ms) | plain / QuantEcon | ours robust TV 0.1 (ms) "
          "| robust / plain | ours: steps, sweeps, policy sweeps (plain; robust) | max diff vs QuantEcon |")
    print("|---|---|---|---|---|---|---|---|---|")
    largest = max(sizes)
    for S in sizes:
        P, R = garnet(S)
        plain = planning.solve(P, R, GAMMA, tol=TOL)
        robust = planning.solve(P, R, GAMMA, RADIUS, tol=TOL)
        assert plain.converged and robust.converged
        calls = our_solves(P, R)
        qe = quantecon_solver(P, R)
        diff = "–"
        if qe is not None:
            calls["qe"] = qe
            diff = f"{np.abs(qe() - plain.values).max():.1e}"
        t = interleaved(calls, repeats if S < largest else max(1, repeats // 2))
        qe_ms = fmt_ms(t["qe"].minimum) if qe else "–"
        ratio_qe = f"{t['plain'].minimum / t['qe'].minimum:.2f}" if qe else "–"
        counts = (f"{plain.iterations}, {plain.sweeps}, {plain.policy_sweeps}; "
                  f"{robust.iterations}, {robust.sweeps}, {robust.policy_sweeps}")
        plain_s, robust_s = t["plain"].minimum, t["robust"].minimum
        print(f"| {S:,} | {P.nnz:,} | {fmt_ms(plain_s)} | {qe_ms} | {ratio_qe} | {fmt_ms(robust_s)} "
              f"| {robust_s / plain_s:.2f} | {counts} | {diff} |")
    P, R = garnet(largest)
    kernel_mib = kernels.kernel_bytes(P) / 2**20
    print(f"\nMemory at S = {largest:,} (kernel: {kernel_mib:.0f} MiB of values and indices):\n")
    print("| solve | time (ms, traced) | peak traced (MiB) | peak / kernel |")
    print("|---|---|---|---|")
    for name, radius in (("plain", 0.0), ("robust TV 0.1", RADIUS)):
        seconds, peak = peak_memory(lambda r=radius: planning.solve(P, R, GAMMA, r, tol=TOL))
        print(f"| {name} | {fmt_ms(seconds)} | {peak / 2**20:.0f} | {peak / 2**20 / kernel_mib:.1f} |")
    print(f"\nPeak RSS of the whole benchmark process so far: {peak_rss_mib():.0f} MiB.")


def planning_dense(sizes, repeats: int, full_reference: int) -> None:
    print("\n### Dense random MDPs (A = 5, gamma 0.9, tol 1e-8, one BLAS thread)\n")
    print("| S | ours plain (ms) | QuantEcon MPI (ms) | plain / QuantEcon | ours robust TV 0.1 (ms) "
          "| numpy robust VI (ms) | numpy VI / ours robust | ours: solves (plain; robust) |")
    print("|---|---|---|---|---|---|---|---|")
    for S in sizes:
        P, R = dense_mdp(S)
        plain = planning.solve(P, R, GAMMA, tol=TOL)
        robust = planning.solve(P, R, GAMMA, RADIUS, tol=TOL)
        calls = our_solves(P, R)
        qe = quantecon_solver(P, R)
        if qe is not None:
            calls["qe"] = qe
            assert np.abs(qe() - plain.values).max() <= 2 * TOL
        t = interleaved(calls, repeats)
        if S <= full_reference:
            t0 = time.perf_counter()
            V_ref, _ = numpy_robust_vi(P, R)
            ref, how = time.perf_counter() - t0, ""
            assert np.abs(V_ref - robust.values).max() <= 2 * TOL
        else:  # a few sweeps, scaled to the sweeps robust value iteration takes
            sweeps = planning.value_iteration(P, R, GAMMA, RADIUS, tol=TOL).sweeps
            t0 = time.perf_counter()
            numpy_robust_vi(P, R, sweeps=5)
            ref, how = (time.perf_counter() - t0) / 5 * sweeps, f" (5 of {sweeps} sweeps, scaled)"
        qe_ms = fmt_ms(t["qe"].minimum) if qe else "–"
        ratio_qe = f"{t['plain'].minimum / t['qe'].minimum:.2f}" if qe else "–"
        print(f"| {S:,} | {fmt_ms(t['plain'].minimum)} | {qe_ms} | {ratio_qe} | {fmt_ms(t['robust'].minimum)} "
              f"| {fmt_ms(ref)}{how} | {ref / t['robust'].minimum:.1f} | {plain.solves}; {robust.solves} |")


def section_planning(args) -> None:
    print("## Planning at scale")
    sparse_sizes = args.sizes or SPARSE_SIZES
    planning_sparse(sparse_sizes, args.repeats)
    planning_dense(tuple(s for s in (args.dense_sizes or DENSE_SIZES)), args.repeats, args.full_reference)


def section_estimation(args) -> None:  # (its own module: bench_scale_estimation.py)
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import bench_scale_estimation

    bench_scale_estimation.section_estimation(args)


SECTIONS = {"planning": section_planning, "estimation": section_estimation}


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--only", choices=sorted(SECTIONS), action="append", help="run only this section")
    parser.add_argument("--sizes", type=int, nargs="+", help="sparse state counts (planning)")
    parser.add_argument("--dense-sizes", type=int, nargs="+", help="dense state counts (planning)")
    parser.add_argument("--pairs", type=int, nargs="+", help="state-action pairs (estimation)")
    parser.add_argument("--repeats", type=int, default=5, help="timed repeats per call (minimum reported)")
    parser.add_argument("--full-reference", type=int, default=500,
                        help="run the numpy robust value iteration in full up to this many states")
    args = parser.parse_args(argv)
    try:
        import quantecon  # noqa: F401
    except ImportError:
        print(QUANTECON_HINT)
    with single_threaded_blas():
        for name in args.only or list(SECTIONS):
            SECTIONS[name](args)


if __name__ == "__main__":
    main()
