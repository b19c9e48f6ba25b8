"""What every page family shares: hashable parameters, the problem they build, the page-level checks.

A page passes an environment as its name and its parameters as a tuple of
``(name, value)`` items (:func:`params_key`), so that every entry point can
be cached on its arguments.
"""
from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence

import numpy as np
import pandas as pd

from ibe_core import checks, envs, estimation, experiments, sampling
from ibe_core.experiments.cells import built_problem
from ibe_core.mdp import ShiftProblem
from ibe_core.service import uploads

Params = tuple[tuple[str, object], ...]
Progress = Callable[[float, str], None]

ESTIMATORS: tuple[str, ...] = tuple(estimation.METHODS)

MAX_BUDGET = 1_000_000
MAX_RUNS = 100
MAX_SIZES = 30


def method_label(method: str) -> str:
    """Display name of a method, from the experiments registry (shared by every figure)."""
    return experiments.method_info(method).label


def method_color(method: str) -> str:
    """Colour of a method in every figure, from the experiments registry."""
    return experiments.method_info(method).color


def params_key(params: Mapping[str, object]) -> Params:
    """Hashable form of ``envs.make`` keywords: sorted items, maps as tuples of rows.

    Parameters
    ----------
    params : mapping keyword -> value

    Returns
    -------
    tuple of (str, value) pairs, sorted by name; values are floats, ints,
    strings or tuples of strings.
    """
    items = []
    for name, value in sorted(params.items()):
        if isinstance(value, (list, tuple)):
            value = tuple(value)
        elif isinstance(value, np.generic):
            value = value.item()
        items.append((str(name), value))
    return tuple(items)


def default_params(env: str) -> Params:
    """The environment's default parameters as a :func:`params_key` (none for an uploaded problem)."""
    if env == uploads.UPLOADED:
        return ()
    return params_key(envs.parameters(env))


def make_kwargs(params: Params) -> dict[str, object]:
    """A :func:`params_key` back to ``envs.make`` keywords (maps as lists of rows)."""
    return {name: (list(value) if isinstance(value, tuple) else value) for name, value in params}


def problem(env: str, params: Params) -> ShiftProblem:
    """The shift problem ``envs.make(env, **params)`` (which validates both), built once per process.

    ``env`` may also be ``uploads.UPLOADED`` with ``uploads.problem_params``, and
    ``params`` may carry uploaded transitions (``uploads.with_transitions``):
    :func:`target_counts` then returns them.
    """
    params, sample = uploads.split_transitions(params)
    if env == uploads.UPLOADED:
        key = dict(params).get(uploads.PROBLEM_KEY)
        if not isinstance(key, str) or len(params) != 1:
            raise ValueError("an uploaded problem is named by its parameter 'problem' alone (uploads.problem_params)")
        prob = uploads.uploaded_problem(key)
    else:
        # built once per process: a page asks for it several times per visit, and problems are read-only
        prob = built_problem(env, make_kwargs(params))
    return prob if sample is None else uploads.attach(prob, sample)


def sweep_env(env: str, params: Params) -> tuple[str | ShiftProblem, dict | None]:
    """What the experiment engine sweeps for a page's ``(env, params)``: ``(env, envs.make keywords)``,
    or for an uploaded problem ``(the problem itself, None)`` (its cells are keyed by its content).

    Uploaded transitions in ``params`` are dropped: a sweep over ``n`` draws its own samples of
    every size from the target kernel.
    """
    params, _ = uploads.split_transitions(params)
    if env == uploads.UPLOADED:
        return problem(env, params), None
    return env, make_kwargs(params)


def check_budget(n) -> int:
    """A sample budget: a whole number of transitions in [1, MAX_BUDGET]."""
    return checks.check_budget(n, "sample budget n", 1, MAX_BUDGET)


def check_count(value, name: str, low: int, high: int) -> int:
    """A whole number in ``[low, high]`` (runs, a state, an action)."""
    return checks.check_int(value, name, low, high)


def check_pair(prob: ShiftProblem, s, a) -> tuple[int, int]:
    """A state-action pair of ``prob``."""
    s = check_count(s, "state s", 0, prob.n_states - 1)
    a = check_count(a, "action a", 0, prob.n_actions - 1)
    return s, a


def check_sizes(sizes: Sequence[int]) -> tuple[int, ...]:
    """A grid of sample budgets: 1 to MAX_SIZES distinct budgets, each valid, sorted."""
    return checks.check_sizes(sizes, "sample sizes", 1, MAX_BUDGET, MAX_SIZES, item="sample budget n")


def check_tv_radius(value, name: str) -> float:
    """A scalar TV radius in [0, 1], named as the page names it."""
    return checks.check_scalar_radius(value, name)


def target_counts(prob: ShiftProblem, n: int, seed: int) -> np.ndarray:
    """The page's target samples: ``sample_counts(Pt, n, default_rng(seed))``, shape (S, A, S).

    For a problem built with uploaded transitions (:func:`problem`), their counts instead
    (a copy; ``n`` and ``seed`` do not apply).
    """
    given = uploads.attached_counts(prob)
    if given is not None:
        return given.copy()
    rng = np.random.default_rng(checks.check_seed(seed, "sampling seed"))
    return sampling.sample_counts(prob.target.P, check_budget(n), rng)


def size_by_size(sizes: Sequence[int], one_size: Callable[[int], pd.DataFrame],
                 progress: Progress | None = None) -> pd.DataFrame:
    """``one_size(n)`` for each of the valid ``sizes`` (:func:`check_sizes`), concatenated, size-major.

    A caller caches ``one_size`` so that a size already computed is not redone;
    ``progress(fraction, text)`` is called after each size, outside that cache.
    """
    sizes = check_sizes(sizes)
    frames = []
    for done, n in enumerate(sizes, start=1):
        frames.append(one_size(n))
        if progress is not None:
            progress(done / len(sizes), f"n = {n} done ({done} of {len(sizes)} sizes)")
    return pd.concat(frames, ignore_index=True)
