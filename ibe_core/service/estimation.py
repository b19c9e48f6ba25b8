"""The Estimation page: TV error vs sample size (Fig. 2), the Cramér–Rao view (Thm 3), the FIM trace (Fig. 11).

The TV-error curves are sweep rows (:func:`ibe_core.experiments.sweep` with
the metric ``tv_error`` only, so nothing is planned): cell ``(n, run)`` draws
the very sample it draws on the Experiments page, and Fig. 2 is the same on
both pages for the same seed.
"""
from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
import pandas as pd

from ibe_core import _numba, estimation, experiments, sampling, side_info, theory
from ibe_core.checks import check_choice, check_seed
from ibe_core.experiments.figures import FIGURES, FIM_SECOND_MOMENT_BOUND
from ibe_core.service.environment import state_labels
from ibe_core.service.params import (
    MAX_RUNS,
    Params,
    Progress,
    check_budget,
    check_count,
    check_pair,
    check_sizes,
    problem,
    size_by_size,
    sweep_env,
)


def warm_up() -> None:
    """Build the compiled code without making a visitor wait (:func:`ibe_core._numba.warm_in_background`).

    Until it is loaded every page takes the numpy twins, which give the same answers
    within their tested tolerance; a server started after ``python -m ibe_core warm``
    loads it in about a second.
    """
    _numba.warm_in_background()

#: Fig. 11 (``experiments.FIGURES[11]``), drawn from :func:`fim_view`'s rows.
FIM_FIGURE = FIGURES[11]

TV_COLUMNS = ("env", "method", "setting", "n", "run", "seed", "tv_error")
#: The line "use the source, ignore the samples" drawn beside the estimators.
TV_REFERENCE = "source_optimal"


def tv_error_size(env: str, params: Params, methods: Sequence[str], n: int, runs: int, seed: int) -> pd.DataFrame:
    """Every estimator's TV error at one sample size, for runs ``0..runs-1`` (one sweep, TV only).

    A sweep's cells do not depend on which other sizes are swept, so the sizes
    of :func:`tv_error_runs` can be run (and cached) one at a time.

    Returns
    -------
    DataFrame with columns :data:`TV_COLUMNS`, one row per (method, run) plus
    the :data:`TV_REFERENCE` rows holding TV(Ps, Pt), the error of using the source.
    """
    world, env_params = sweep_env(env, params)
    rows = experiments.sweep(world, methods=[*methods, TV_REFERENCE], sample_sizes=[check_budget(n)],
                             runs=check_count(runs, "runs", 1, MAX_RUNS), setting="nonrobust", seed=seed,
                             env_params=env_params, metrics=("tv_error",))
    return rows[list(TV_COLUMNS)]


def tv_error_runs(
    env: str,
    params: Params,
    methods: Sequence[str],
    sizes: Sequence[int],
    runs: int,
    seed: int,
    progress: Progress | None = None,
    size_run: Callable[..., pd.DataFrame] = tv_error_size,
) -> pd.DataFrame:
    """Average TV error of each estimator vs sample size over independent runs (paper Fig. 2).

    The rows have the sweep's column names, so ``experiments.summarize`` and
    the curve builders take them.

    Parameters
    ----------
    progress : callable(fraction, text), optional
        Called after each sample size.
    size_run : callable
        Runs one size, with :func:`tv_error_size`'s signature; the app passes
        a cached version, so sizes already computed are not redone.

    Returns
    -------
    DataFrame, one row per (method, n, run) plus the :data:`TV_REFERENCE`
    rows (see :func:`tv_error_size`), size-major.
    """
    problem(env, params)
    methods = tuple(check_choice(m, estimation.METHODS, "method") for m in methods)
    if not methods:
        raise ValueError("choose at least one estimator")
    runs = check_count(runs, "runs", 1, MAX_RUNS)
    return size_by_size(sizes, lambda n: size_run(env, params, methods, n, runs, seed), progress)


#: The sample sizes of one pair the Estimation page's scrubber steps through.
PAIR_SIZES = (1, 2, 5, 10, 20, 50, 100, 200, 500, 1000, 2000, 5000, 10000)


def pair_convergence(env: str, params: Params, method: str, s: int, a: int, seed: int,
                     sizes: Sequence[int] = PAIR_SIZES) -> dict:
    """One pair's estimate as its samples grow: ``method`` and vanilla from the first ``n`` draws of Pt[s, a].

    The draws are nested: ``max(sizes)`` next states are drawn from ``Pt[s, a]`` once (by inversion,
    ``default_rng(seed)``) and size ``n`` uses the first ``n``, so moving from one size to the next
    adds samples instead of drawing new ones.  Only pair ``(s, a)`` has samples; the estimators see
    the whole problem (``method``'s oracle side information is the problem's).

    Returns
    -------
    dict with ``sizes`` (ndarray (K,)), ``target``, ``source`` (ndarray (S,): the pair's rows),
    ``counts`` (ndarray (K, S): the pair's counts at each size), ``estimates`` (dict method -> ndarray
    (K, S), vanilla first), ``tv`` (dict method -> ndarray (K,): TV to the target row) and
    ``tv_source`` (float: TV of the source row, the error of ignoring the samples).
    """
    prob = problem(env, params)
    s, a = check_pair(prob, s, a)
    method = check_choice(method, estimation.METHODS, "method")
    sizes = check_sizes(sizes)
    rng = np.random.default_rng(check_seed(seed, "sampling seed"))
    Ps, Pt = prob.source.P, prob.target.P
    F = sampling.cumulative_rows(Pt[s, a][None, None, :])
    draws = sampling.inverse_cdf(F, np.zeros(sizes[-1], dtype=np.int64), rng.random(sizes[-1]))
    counts = np.zeros((len(sizes), prob.n_states), dtype=np.int64)
    estimates = {label: np.empty((len(sizes), prob.n_states)) for label in dict.fromkeys(("vanilla", method))}
    infos = {m: None if m in estimation.VANILLA else side_info.oracle(m, Ps, Pt, features=prob.features)
             for m in estimates}
    pair_counts = np.zeros(Pt.shape, dtype=np.int64)
    for k, n in enumerate(sizes):
        counts[k] = np.bincount(draws[:n], minlength=prob.n_states)
        pair_counts[s, a] = counts[k]
        for m, info in infos.items():
            estimates[m][k] = estimation.estimate_with(m, pair_counts, Ps, info)[s, a]
    tv = {m: 0.5 * np.abs(rows - Pt[s, a]).sum(axis=1) for m, rows in estimates.items()}
    return {"sizes": np.array(sizes), "target": Pt[s, a].copy(), "source": Ps[s, a].copy(), "counts": counts,
            "estimates": estimates, "tv": tv, "tv_source": float(0.5 * np.abs(Ps[s, a] - Pt[s, a]).sum())}


def cramer_rao_view(env: str, params: Params, s: int, a: int, n: int, max_states: int = 24) -> dict:
    """Thm 3 at one pair: Cramér–Rao diagonals with and without a moment constraint.

    The moment constraint uses the first feature of the next state as the
    scalar ``s_i`` of the theorem.  Traces are over all next states; the
    returned entries are the next states worth drawing
    (``figures.kernels.shown_states`` of Pt[s, a], at most ``max_states``).

    Returns
    -------
    dict with ``states`` (list of str: labels of the entries shown),
    ``plain`` and ``moment`` (ndarray (k,): the diagonals there),
    ``trace_plain``, ``trace_moment`` (float), ``feature`` (str: the feature used).
    """
    from ibe_core.figures.kernels import shown_states

    prob = problem(env, params)
    s, a = check_pair(prob, s, a)
    n = check_budget(n)
    p = prob.target.P[s, a].copy()
    plain = np.asarray(theory.cramer_rao_diagonal(p, n))
    moment = np.asarray(theory.cramer_rao_diagonal(p, n, features=prob.features[:, 0]))
    keep = shown_states({"p": p}, max_states=max_states)
    labels = state_labels(prob)
    return {
        "states": [labels[j] for j in keep],
        "plain": plain[keep],
        "moment": moment[keep],
        "trace_plain": float(plain.sum()),
        "trace_moment": float(moment.sum()),
        "feature": prob.feature_names[0],
    }


def fim_view(sizes: Sequence[int], mean_bound: float,
             second_moment_bound: float = FIM_SECOND_MOMENT_BOUND) -> dict:
    """App. E.3 / Fig. 11: worst-case FIM trace vs n, without and with a moment prior.

    The rows are ``experiments.fim_rows`` with the prior
    ``experiments.fim_priors(mean_bound, second_moment_bound)``: the next state
    takes ``theory.DEFAULT_SUPPORT`` (10 points on [0, 1]) and the prior says
    ``E[x] <= mean_bound``, ``E[x²] <= second_moment_bound``.  At Fig. 11's
    bounds this is Fig. 11.  The uniform law has ``E[x] = 0.5`` and
    ``E[x²] ≈ 0.35``: bounds below those bind.

    Returns
    -------
    dict with ``rows`` (DataFrame of ``experiments.fim_rows``), ``sizes`` (ndarray (K,)),
    ``without prior`` and ``with prior`` (ndarray (K,): optimal values of the program
    at each n) and ``gain`` (float: their ratio, the same for every n since both grow like n).
    """
    sizes = check_sizes(sizes)
    rows = experiments.fim_rows(sizes, experiments.fim_priors(mean_bound, second_moment_bound))
    without, with_prior = (rows.loc[rows["prior"] == p, "trace"].to_numpy() for p in ("without prior", "with prior"))
    return {"rows": rows, "sizes": np.array(sizes, dtype=float), "without prior": without,
            "with prior": with_prior, "gain": float(with_prior[0] / without[0])}
