"""Soak of the fast moment-IBE backend: many random instances, every one must be solved.

Run from the project root::

    python bench/bench_moment_soak.py [n_instances] [n_compared]

Each instance is a small estimation problem (``S`` from 2 to 40, one or two
actions, a few sampled pairs with sparse counts) with moment side
information: 1–4 features of several styles (Gaussian, grid-like ties,
duplicated, a constant column, one-hot, wide-range, small integers), bounds
that are zero, binding (the oracle), tight, loose, mixed per feature,
absurdly large or nearly zero (slivers of the oracle's width), and
sometimes samples on states outside the source support.  A few instances
are extreme: counts near the largest accepted (``2^53``), features scaled
by up to ``1e200`` (bounds alike, up to the accepted ``1e150``) or down to
``1e-200``.  The script prints how many instances the fast backend solved,
the failures by message, and, on a subset, the largest deviation from the
cvxpy reference (observed coordinates and objective).  Target: no failure in
``10^4`` instances.  Timings depend on the machine's load.
"""
from __future__ import annotations

import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))  # the suite's comparison helpers

from ibe_core import estimation, side_info
from ibe_core.limits import MAX_MAGNITUDE

BOUND_STYLES = ("zero", "binding", "tight", "loose", "mixed", "huge", "sliver")
FEATURE_STYLES = ("normal", "ties", "duplicate", "constant", "one_hot", "wide", "integer")


def instance(seed: int) -> tuple[np.ndarray, np.ndarray, side_info.Moment, str]:
    """One random moment-IBE problem.

    Returns
    -------
    counts : ndarray of shape (S, A, S)
    Ps : ndarray of shape (S, A, S)
    info : side_info.Moment
    tag : str
        The instance's styles, e.g. ``"S=7 M=2 ties/zero off-model"``.
    """
    rng = np.random.default_rng([seed, 20261215])
    S = int(rng.choice([2, 3, 4, 5, 8, 12, 20, 40], p=[0.12, 0.16, 0.12, 0.12, 0.16, 0.12, 0.1, 0.1]))
    A = int(rng.integers(1, 3))
    M = int(rng.integers(1, 5))
    Ps = rng.dirichlet(np.full(S, rng.choice([0.1, 0.3, 1.0, 5.0])), size=(S, A))
    if rng.random() < 0.5:  # a source with zeros (at least one state kept per row)
        Ps = np.where(rng.random(Ps.shape) < rng.uniform(0.2, 0.9), 0.0, Ps)
        keep = rng.integers(0, S, size=(S, A))
        Ps[np.arange(S)[:, None], np.arange(A)[None, :], keep] += (Ps.sum(axis=2) == 0)
        Ps /= Ps.sum(axis=2, keepdims=True)
    off_model = rng.random() < 0.25
    base = Pt_support = Ps > 0
    if off_model:  # the target (and so the samples) may reach states the source never does
        Pt_support = base | (rng.random(Ps.shape) < 0.5)
    mix = rng.choice([0.0, 0.5, 0.9])
    Pt = mix * Ps + (1.0 - mix) * rng.dirichlet(np.ones(S), size=(S, A)) * Pt_support
    Pt /= Pt.sum(axis=2, keepdims=True)

    counts = np.zeros((S, A, S))
    n_sampled = int(rng.integers(1, 4))
    for k in rng.choice(S * A, size=min(n_sampled, S * A), replace=False):
        s, a = divmod(int(k), A)
        size = int(rng.choice([1, 1, 2, 3, 6, 20, 200]))
        counts[s, a] = rng.multinomial(size, Pt[s, a])
        if off_model and rng.random() < 0.5:  # a sample where neither kernel goes
            counts[s, a, rng.integers(0, S)] += 1

    style = FEATURE_STYLES[rng.integers(len(FEATURE_STYLES))]
    phi = _features(rng, S, M, style)
    bound = BOUND_STYLES[rng.integers(len(BOUND_STYLES))]
    delta = _bounds(rng, np.abs((Pt - Ps) @ phi), bound)

    tag = f"S={S} M={phi.shape[1]} {style}/{bound}" + (" off-model" if off_model else "")
    extreme = rng.random()
    if extreme < 0.03:  # counts near the largest accepted (2^53; sums of them lose integrality)
        counts = np.floor(counts * (2.0**53 / max(counts.max(), 1.0)))
        tag += " huge-counts"
    elif extreme < 0.06:  # features scaled by 1e150–1e200 (bounds alike, up to the accepted 1e150)
        factor = 10.0 ** rng.uniform(150, 200)
        factor = min(factor, 0.5 * MAX_MAGNITUDE / max(float(delta.max()), 1e-300))
        phi, delta = phi * factor, delta * factor
        tag += " huge-features"
    elif extreme < 0.08:  # tiny features
        factor = 10.0 ** rng.uniform(-200, -150)
        phi, delta = phi * factor, delta * factor
        tag += " tiny-features"
    return counts, Ps, side_info.Moment(phi, delta), tag


def _features(rng: np.random.Generator, S: int, M: int, style: str) -> np.ndarray:
    phi = rng.normal(size=(S, M))
    if style == "ties":  # grid coordinates: many states share a value
        side = max(2, int(np.ceil(np.sqrt(S))))
        grid = np.stack([np.arange(S) % side, np.arange(S) // side], axis=1).astype(float)
        phi = np.concatenate([grid, phi], axis=1)[:, :M]
    elif style == "duplicate" and M >= 2:
        phi[:, -1] = phi[:, 0] * rng.choice([1.0, -2.0]) + (phi[:, 1] if M >= 3 else 0.0)
    elif style == "constant":
        phi[:, -1] = 3.0
    elif style == "one_hot":
        phi = np.eye(S)[:, rng.choice(S, size=min(M, S), replace=False)]
    elif style == "wide":  # features of very different magnitudes
        phi = phi * 10.0 ** rng.uniform(-6, 6, size=M)
    elif style == "integer":
        phi = rng.integers(-2, 3, size=(S, M)).astype(float)
    return phi


def _bounds(rng: np.random.Generator, oracle: np.ndarray, style: str) -> np.ndarray:
    factor = {"zero": 0.0, "binding": 1.0, "tight": 0.2, "loose": 3.0, "huge": 1e3}.get(style)
    if factor is not None:
        return oracle * factor
    if style == "sliver":  # nearly closed: boxes 1e-9 to 1e-14 of the oracle's width, around the solver's threshold
        return oracle * 10.0 ** rng.uniform(-14, -9, size=oracle.shape)
    per_feature = rng.choice([0.0, 0.2, 1.0, 3.0], size=oracle.shape[-1])
    return oracle * per_feature


def run(seeds, compare: set[int] = frozenset()) -> dict:
    """Solve the instances ``seeds``; compare with the cvxpy backend on those in ``compare``.

    Returns
    -------
    dict
        ``solved``, ``failures`` (list of (seed, tag, message)), ``compared``,
        ``max_gap`` (observed coordinates), ``max_objective_loss`` (relative,
        fast below reference), ``reference_outside`` (rows), ``max_violation``
        (scaled), ``seconds``.
    """
    out = {"solved": 0, "failures": [], "compared": 0, "max_gap": 0.0, "max_objective_loss": 0.0,
           "max_violation": 0.0, "seconds": 0.0, "reference_failures": [], "reference_outside": 0}
    for seed in seeds:
        counts, Ps, info, tag = instance(seed)
        start = time.perf_counter()
        try:
            fast = estimation.estimate(counts, Ps, info)
        except (RuntimeError, ValueError, FloatingPointError, np.linalg.LinAlgError) as exc:
            out["failures"].append((seed, tag, f"{type(exc).__name__}: {exc}"))
            continue
        finally:
            out["seconds"] += time.perf_counter() - start
        out["solved"] += 1
        sampled = counts.sum(axis=2) > 0
        scale = max(1.0, float(np.abs(info.features).max()))
        out["max_violation"] = max(out["max_violation"],
                                   float(side_info.violation(info, Ps, fast)[sampled].max()) / scale)
        if seed not in compare:
            continue
        try:
            ref = estimation.estimate(counts, Ps, info, backend="cvxpy")
        except RuntimeError as exc:
            out["reference_failures"].append((seed, tag, str(exc)))
            continue
        gap, loss, outside = deviation(counts, Ps, info, fast, ref)
        out["compared"] += 1
        out["reference_outside"] += outside
        out["max_gap"] = max(out["max_gap"], gap)
        out["max_objective_loss"] = max(out["max_objective_loss"], loss)
    return out


def deviation(counts, Ps, info, fast, ref) -> tuple[float, float, int]:
    """The fast answer against the reference, as the test suite compares them.

    Returns the largest gap on the observed, allowed coordinates; the fast
    objective's largest relative shortfall against the reference moved
    towards the fast answer until it exceeds no bound by more than the fast
    one does (DESIGN.md: never worse than what the reference's slack can
    buy); and the number of sampled rows where the reference itself is
    outside the set by more than ``1e-9`` (times the feature scale).
    """
    from test_estimation import _allowed, _objective, _project

    weights = counts / np.maximum(counts.max(axis=2, keepdims=True), 1.0)  # (huge counts: finite objectives)
    allowed = _allowed(info, Ps)
    sampled = counts.sum(axis=2) > 0
    f_obj = _objective(weights, fast, allowed)
    p_obj = _objective(weights, _project(info, Ps, ref, fast), allowed)
    scale = np.maximum(1.0, np.abs(_objective(weights, ref, allowed)))
    loss = float(np.max(np.where(sampled, (p_obj - f_obj) / scale, 0.0), initial=0.0))
    gap = float(np.abs(fast - ref).max(where=(counts > 0) & allowed, initial=0.0))
    outside = side_info.violation(info, Ps, ref) > 1e-9 * max(1.0, float(np.abs(info.features).max()))
    return gap, loss, int((sampled & outside).sum())


def main(n_instances: int = 10_000, n_compared: int = 300) -> dict:
    seeds = range(n_instances)
    compare = set(np.random.default_rng(1).choice(n_instances, size=min(n_compared, n_instances), replace=False))
    out = run(seeds, {int(s) for s in compare})
    print(f"moment soak: {n_instances} instances, {out['solved']} solved, {len(out['failures'])} failed "
          f"({out['seconds']:.1f} s in the fast backend; the machine is shared, timings are noisy)")
    for message, count in Counter(m.split(";")[0][:90] for _, _, m in out["failures"]).most_common():
        print(f"  {count:5d} x {message}")
    for seed, tag, message in out["failures"][:10]:
        print(f"  seed {seed} ({tag}): {message[:160]}")
    print(f"largest constraint violation (relative to max |features|): {out['max_violation']:.3g}")
    print(f"against cvxpy on {out['compared']} instances: observed coordinates within {out['max_gap']:.3g}, "
          f"objective shortfall at most {out['max_objective_loss']:.3g} (relative, against the reference made "
          f"no less feasible); cvxpy outside the set by > 1e-9 on {out['reference_outside']} rows, "
          f"failed on {len(out['reference_failures'])} instances")
    for seed, tag, message in out["reference_failures"][:5]:
        print(f"  reference seed {seed} ({tag}): {message[:160]}")
    return out


if __name__ == "__main__":
    main(*(int(a) for a in sys.argv[1:3]))
