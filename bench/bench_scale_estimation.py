"""Scale benchmark, estimation section: every estimator from 10^3 to 10^5 pairs, dense and sparse.

Run from the project root::

    python bench/bench_scale_estimation.py                 # 10^3, 10^4, 10^5 pairs
    python bench/bench_scale_estimation.py --pairs 1000 10000 --repeats 3

Problems are Garnet-like: ``A = 5`` actions, ``S = pairs / 5`` states, each
source row on 5 random next states (masses a Dirichlet(1) draw), the target
the source with a quarter of each row's mass moved to other states of the same
support, two Gaussian state features, oracle side information, and ``n = 10``
samples per pair on average (``sampling.sample_counts``).  For every estimator
the table gives the time of one ``estimation.estimate`` (minimum of the
repeats, oracle side information built beforehand) and its peak traced memory
(``tracemalloc``) in units of the kernel's own memory (dense: ``8 S A S``
bytes; sparse: values and indices), dense up to the largest size the dense
limits allow (``S <= MAX_STATES``; 10^4 pairs is a 160 MB kernel) and sparse at
every size, then the growth exponent ``log(t₂/t₁) / log(P₂/P₁)`` between the
two largest sizes of each kind (1 = linear in the pairs).  The machine may be
shared: times are noisy, ratios within one run less so.

:func:`section_estimation` takes the parsed arguments, like the other sections
of ``bench/bench_scale.py``.
"""
from __future__ import annotations

import argparse
import sys
import time
import tracemalloc
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402
import scipy.sparse as sp  # noqa: E402

from ibe_core import estimation, kernels, sampling, side_info  # noqa: E402
from ibe_core.limits import MAX_STATES  # noqa: E402

PAIRS = (1_000, 10_000, 100_000)
ACTIONS, WIDTH, PER_PAIR = 5, 5, 10


def garnet_pair(pairs: int, seed: int = 0):
    """Sparse source and target kernels (CSR ``(S·A, S)``) and features ``(S, 2)`` for ``pairs`` pairs."""
    rng = np.random.default_rng(seed)
    S = pairs // ACTIONS
    rows = S * ACTIONS
    cols = np.sort(np.stack([rng.choice(S, size=WIDTH, replace=False) for _ in range(rows)]), axis=1).ravel()
    where = (np.repeat(np.arange(rows), WIDTH), cols)
    source = rng.dirichlet(np.ones(WIDTH), size=rows)
    target = 0.75 * source + 0.25 * rng.dirichlet(np.ones(WIDTH), size=rows)
    Ps = sp.coo_array((source.ravel(), where), shape=(rows, S)).tocsr()
    Pt = sp.coo_array((target.ravel(), where), shape=(rows, S)).tocsr()
    return Ps, Pt, rng.normal(size=(S, 2))


def _measure(call, repeats: int) -> tuple[float, float]:
    call()  # (compiled code loaded, caches warm)
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        call()
        times.append(time.perf_counter() - start)
    tracemalloc.start()
    call()
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return min(times), float(peak)


def run(pairs=PAIRS, repeats: int = 3) -> dict:
    """``{(kind, pairs, method): (seconds, peak / kernel bytes)}`` for every estimator."""
    out = {}
    for P in pairs:
        Ps, Pt, phi = garnet_pair(P)
        kinds = {"sparse": (Ps, Pt)}
        if P // ACTIONS <= MAX_STATES:
            kinds["dense"] = (kernels.to_dense(Ps), kernels.to_dense(Pt))
        for kind, (source, target) in kinds.items():
            counts = sampling.sample_counts(target, PER_PAIR * P, np.random.default_rng(1))
            size = kernels.kernel_bytes(source)
            for method in estimation.METHODS:
                info = None if method.startswith("vanilla") else side_info.oracle(method, source, target, features=phi)
                prior = "source" if method == "vanilla_source" else None
                def call(c=counts, s=source, i=info, p=prior):
                    return estimation.estimate(c, s, i, prior=p)

                seconds, peak = _measure(call, repeats)
                out[(kind, P, method)] = (seconds, peak / size)
    return out


def _exponent(table: dict, kind: str, method: str) -> str:
    sizes = sorted(P for k, P, m in table if k == kind and m == method)
    if len(sizes) < 2:
        return "-"
    (P1, P2) = sizes[-2:]
    return f"{np.log(table[(kind, P2, method)][0] / table[(kind, P1, method)][0]) / np.log(P2 / P1):.2f}"


def section_estimation(args) -> None:
    pairs = tuple(getattr(args, "pairs", None) or PAIRS)
    table = run(pairs, getattr(args, "repeats", 3))
    print("## Estimation at scale\n")
    print(f"Garnet-like problems, A = {ACTIONS}, {WIDTH} next states per row, n = {PER_PAIR} samples per pair; "
          "time of one estimate (ms, minimum of the repeats) and peak traced memory / kernel memory.\n")
    for kind in ("dense", "sparse"):
        sizes = sorted({P for k, P, _ in table if k == kind})
        if not sizes:
            continue
        print(f"### {kind.capitalize()}\n")
        print("| method | " + " | ".join(f"{P:,} pairs: ms, peak" for P in sizes) + " | growth exponent |")
        print("|---|" + "---|" * (len(sizes) + 1))
        for method in estimation.METHODS:
            cells = [f"{1e3 * table[(kind, P, method)][0]:.1f}, {table[(kind, P, method)][1]:.2f}x" for P in sizes]
            print(f"| {method} | " + " | ".join(cells) + f" | {_exponent(table, kind, method)} |")
        print()


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--pairs", type=int, nargs="+", help="numbers of state-action pairs (multiples of 5)")
    parser.add_argument("--repeats", type=int, default=3)
    section_estimation(parser.parse_args(argv))


if __name__ == "__main__":
    main()
