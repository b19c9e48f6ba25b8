r"""Choosing the side information from the data: k-fold held-out log-likelihood.

For candidate side informations ``C_1, ..., C_K`` (``None`` stands for the
vanilla estimator), :func:`select_side_info` splits the target transitions
into ``folds`` parts at random, fits the IBE estimate of every candidate on
all parts but one and scores it on the held-out part by

.. math:: \frac{1}{n_{\text{held}}} \sum_{(s, a, s') \text{ held out}}
          \log \tilde P[s, a, s'],\qquad
          \tilde P = (1 - \varepsilon) \hat P + \varepsilon / S .

Smoothing.  An estimate may put zero mass on a next state the training part
never showed (a held-out transition would score ``-inf`` and one surprise
would decide everything); mixing with the uniform row at weight
``smoothing`` (``1e-3`` by default) caps the penalty of one transition at
``log(S / smoothing)``.  The same mixture is used for every candidate, so
the comparison stays fair.  The candidate with the highest mean score over
the folds is chosen (the first one listed on an exact tie).

:func:`selection_study` measures how often that choice is also the best
candidate by the true mean TV error of the estimate on all the data.
"""
from __future__ import annotations

import numbers
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import pandas as pd

from ibe_core import envs, estimation, sampling, side_info
from ibe_core.checks import check_kernel, check_rng, show

DEFAULT_SMOOTHING = 1e-3


@dataclass(frozen=True, eq=False)
class Selection:
    """Result of :func:`select_side_info`.

    Attributes
    ----------
    best : str
        Name of the chosen candidate.
    scores : dict of str to float
        Mean held-out log-likelihood per transition, per candidate.
    fold_scores : dict of str to ndarray of shape (folds,)
    """

    best: str
    scores: dict
    fold_scores: dict


def _check_candidates(candidates, shape) -> dict:
    if not isinstance(candidates, Mapping) or not candidates:
        raise ValueError("candidates must be a non-empty mapping of names to side information (or None for vanilla)")
    out = {}
    for name, info in candidates.items():
        if not isinstance(name, str):
            raise ValueError(f"candidate names must be strings, got {name!r}")
        out[name] = None if info is None else side_info.check_side_info(info, shape)
    return out


def _check_folds(folds, n: int) -> int:
    if isinstance(folds, bool) or not isinstance(folds, numbers.Integral) or folds < 2:
        raise ValueError(f"folds = {show(folds)}; it must be an integer >= 2")
    if folds > n:
        raise ValueError(f"folds = {folds} but there are only {n} transitions; folds must be at most the sample size")
    return int(folds)


def _check_smoothing(smoothing) -> float:
    if isinstance(smoothing, bool) or not isinstance(smoothing, numbers.Real) or not (0.0 < smoothing < 1.0):
        raise ValueError(f"smoothing = {show(smoothing)}; it must lie strictly between 0 and 1")
    return float(smoothing)


def select_side_info(transitions, Ps, candidates, folds: int = 5, rng=None,
                     smoothing: float = DEFAULT_SMOOTHING) -> Selection:
    """Pick the candidate side information with the best k-fold held-out log-likelihood.

    Parameters
    ----------
    transitions : sampling.Transitions
        Target transitions.
    Ps : array_like of shape (S, A, S)
        Source kernel.
    candidates : mapping of str to side information or None
        ``None`` is the vanilla estimator (uniform prior).
    folds : int >= 2
    rng : numpy.random.Generator
        Shuffles the transitions into folds (one ``rng.permutation(n)``).
    smoothing : float in (0, 1)
        Weight of the uniform row in the scored mixture (module docstring).

    Returns
    -------
    Selection
    """
    Ps = check_kernel(Ps, "Ps")
    S, A, _ = Ps.shape
    if not isinstance(transitions, sampling.Transitions):
        raise ValueError(f"transitions must be a sampling.Transitions, got {type(transitions).__name__}")
    cands = _check_candidates(candidates, Ps.shape)
    n = len(transitions)
    folds = _check_folds(folds, n)
    rng = check_rng(rng)
    smoothing = _check_smoothing(smoothing)
    flat = (transitions.s * A + transitions.a) * S + transitions.s_next
    if flat.size and (flat.min() < 0 or flat.max() >= S * A * S):
        raise ValueError(f"transitions hold states or actions outside the kernel's (S, A) = ({S}, {A})")
    part = np.empty(n, dtype=np.int64)
    part[rng.permutation(n)] = np.arange(n) % folds
    fold_scores = {name: np.empty(folds) for name in cands}
    for k in range(folds):
        train = np.bincount(flat[part != k], minlength=S * A * S).reshape(S, A, S)
        held = flat[part == k]
        for name, info in cands.items():
            P_hat = estimation.estimate(train, Ps, info)
            mixed = (1.0 - smoothing) * P_hat.reshape(-1)[held] + smoothing / S
            fold_scores[name][k] = float(np.log(mixed).mean())
    scores = {name: float(v.mean()) for name, v in fold_scores.items()}
    best = max(scores, key=lambda name: scores[name])  # first listed wins an exact tie
    return Selection(best, scores, fold_scores)


#: The selection study's default environments and sample sizes (``reproduce --figure selection``).
DEFAULT_ENVS = ("frozen_lake", "cliff_walking", "taxi")
DEFAULT_SIZES = (50, 200, 1000, 5000)
DEFAULT_KINDS = ("distance", "moment", "density_global", "density_local")


def selection_study(env: str, sizes, runs: int, seed: int = 0, kinds=DEFAULT_KINDS, folds: int = 5,
                    env_params: Mapping | None = None, progress=None) -> list[dict]:
    """How often the held-out choice is the best candidate by true mean TV error.

    Candidates: vanilla and the oracle side information of each kind in
    ``kinds``.  Draw ``(n, run)`` samples ``n`` target transitions (pairs
    uniform) from ``SeedSequence(seed, spawn_key=(n, run))``; the same stream
    then splits them into folds.

    Parameters
    ----------
    env : str
    sizes : list of int
    runs : int >= 1
    seed : int
    kinds : list of str
    folds : int >= 2
    env_params : mapping, optional
        Keywords of ``envs.make``.
    progress : callable(done, total), optional
        Called after each ``(n, run)``.

    Returns
    -------
    list of dict
        One row per ``(n, run)``: ``env, n, run, chosen, best_by_tv, hit``,
        ``tv_chosen`` and ``tv_best`` (mean TV error of the estimates of the
        chosen and of the best candidate, from all ``n`` transitions).
    """
    from ibe_core import checks

    prob = envs.make(env, **dict(env_params or {}))
    Ps, Pt = prob.source.P, prob.target.P
    S, A, _ = Ps.shape
    sizes = checks.check_sizes(sizes, "sizes")
    runs = checks.check_positive_int(runs, "runs", 10_000)
    seed = checks.check_seed(seed)
    progress = checks.check_callable(progress, "progress")
    candidates = {"vanilla": None}
    for kind in kinds:
        features = prob.features if kind == "moment" else None
        candidates[kind] = side_info.oracle(kind, Ps, Pt, features=features)
    rows = []
    for n in sizes:
        for run in range(runs):
            rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(int(n), run)))
            tr = sampling.sample_transitions(Pt, int(n), rng)
            choice = select_side_info(tr, Ps, candidates, folds=min(folds, int(n)), rng=rng)
            counts = sampling.counts_from_transitions(tr, S, A)
            tv = {name: float(0.5 * np.abs(estimation.estimate(counts, Ps, info) - Pt).sum(axis=2).mean())
                  for name, info in candidates.items()}
            best = min(tv, key=lambda name: tv[name])
            rows.append({"env": env, "n": int(n), "run": run, "chosen": choice.best, "best_by_tv": best,
                         "hit": choice.best == best, "tv_chosen": tv[choice.best], "tv_best": tv[best]})
            if progress is not None:
                progress(len(rows), len(sizes) * runs)
    return rows


def study_frame(env: str, sizes, runs: int, seed: int = 0, env_params: Mapping | None = None,
                progress=None, **kwargs) -> pd.DataFrame:
    """:func:`selection_study` as a DataFrame (same columns)."""
    return pd.DataFrame(selection_study(env, sizes, runs, seed, env_params=env_params, progress=progress, **kwargs))


def hit_rates(rows: pd.DataFrame) -> pd.DataFrame:
    """Per environment and ``n``: how often the choice was the best candidate by true TV.

    Returns
    -------
    pandas.DataFrame
        Columns ``env, n, runs, hits, hit_rate, ci_low, ci_high`` (Wilson 95 %
        interval), ``tv_regret`` (mean ``tv_chosen - tv_best``),
        ``chosen_most`` and ``best_most`` (the candidate chosen most often, and
        the one most often best).
    """
    out = []
    for (env, n), part in rows.groupby(["env", "n"], sort=False):
        k, m = int(part["hit"].sum()), len(part)
        low, high = _wilson(k, m)
        out.append({"env": env, "n": int(n), "runs": m, "hits": k, "hit_rate": k / m, "ci_low": low,
                    "ci_high": high, "tv_regret": float((part["tv_chosen"] - part["tv_best"]).mean()),
                    "chosen_most": part["chosen"].mode().iloc[0], "best_most": part["best_by_tv"].mode().iloc[0]})
    return pd.DataFrame(out)


def _wilson(k: int, m: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion ``k / m`` (95 % by default)."""
    p = k / m
    centre = (p + z * z / (2 * m)) / (1 + z * z / m)
    half = z * np.sqrt(p * (1 - p) / m + z * z / (4 * m * m)) / (1 + z * z / m)
    return float(max(0.0, centre - half)), float(min(1.0, centre + half))
