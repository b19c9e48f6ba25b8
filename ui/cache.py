"""The one Streamlit caching layer over :mod:`ibe_core.service`.

Pages call these functions, never ``ibe_core`` numerics directly.  Results
are cached with ``st.cache_data`` (each caller gets a copy, so a page can
never corrupt the cache).  Long computations are cached piece by piece
(one cell, one sample size) with the progress bar moved between pieces,
outside the cached functions: a return visit finds every piece cached and
finishes at once.
"""
from __future__ import annotations

import functools
import tempfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager

import pandas as pd
import streamlit as st

from ibe_core import service
from ibe_core.service import lesson as service_lesson
from ui import query

_data = st.cache_data(show_spinner=False, max_entries=256)

# numba compiles for minutes on a fresh install and loads in a second after: on a fresh install the server
# builds it in another process and pages take the numpy twins until it is loaded
service.warm_up()

#: The most state-action pairs a page estimates, plans or sweeps on: a little above the largest
#: built-in problem (Pendulum from gymnasium's physics, 441 states x 5 actions = 2205 pairs).  One
#: visitor's 30 x 30 map (3,600 pairs) would otherwise hold the shared server's cores for minutes;
#: the Environment page still shows it.
MAX_PAIRS = 2400


@st.cache_resource(show_spinner=False)
def env_names() -> list[str]:
    return service.env_names()


@st.cache_resource(show_spinner=False)
def default_params(env: str) -> service.Params:
    return service.default_params(env)


@st.cache_resource(show_spinner=False)
def is_grid(env: str) -> bool:
    return service.is_grid(env)


@_data
def environment_view(env: str, params: service.Params) -> dict:
    return service.environment_view(env, params)


def check_size(env: str, params: service.Params) -> None:
    """``ValueError`` if the problem is larger than a page may compute on (:data:`MAX_PAIRS`)."""
    view = environment_view(env, params)
    pairs = view["n_states"] * view["n_actions"]
    if pairs > MAX_PAIRS:
        raise ValueError(
            f"this problem has {view['n_states']} states x {view['n_actions']} actions = {pairs} state-action pairs; "
            f"this page computes on at most {MAX_PAIRS} (the server is shared). Use a smaller map or problem, or the "
            "command line (python -m ibe_core) for larger problems."
        )


def _budgeted(fn: Callable) -> Callable:
    """Check the problem size (:func:`check_size`) before ``fn(env, params, ...)`` computes anything."""

    @functools.wraps(fn)
    def checked(env, params, *args, **kwargs):
        check_size(env, params)
        return fn(env, params, *args, **kwargs)

    return checked


@_data
def kernel_rows(env: str, params: service.Params, s: int, a: int) -> dict:
    return service.kernel_rows(env, params, s, a)


@_data
def feature_maps(env: str, params: service.Params) -> list[str]:
    return service.feature_maps(env, params)


@_budgeted
@_data
def side_info_view(env, params, kind, feature_map, mode, amount, n, seed, s, a) -> dict:
    return service.side_info_view(env, params, kind, feature_map, mode, amount, n, seed, s, a)


@_data
def sweep_limits(env: str, params: service.Params) -> dict:
    return service.sweep_limits(env, params)


@_data
def _tv_error_size(env, params, methods, n, runs, seed):
    return service.tv_error_size(env, params, methods, n, runs, seed)


def _tv_error_methods(env, params, methods, n, runs, seed):
    # One cache entry per estimator: taking an estimator away, or putting it back, computes nothing.
    rows = pd.concat([_tv_error_size(env, params, (method,), n, runs, seed) for method in methods],
                     ignore_index=True)
    # Every entry also carries the source's reference rows; keep one copy.
    return rows.drop_duplicates(["method", "n", "run"], ignore_index=True)


@_budgeted
def tv_error_runs(env, params, methods, sizes, runs, seed, progress=None):
    # Cached size by size and estimator by estimator (not as a whole): a cached function must not
    # touch page elements such as the progress bar, and a new size or estimator reuses the others.
    return service.tv_error_runs(env, params, methods, sizes, runs, seed, progress=progress,
                                 size_run=_tv_error_methods)


@_data
def cramer_rao_view(env, params, s, a, n) -> dict:
    return service.cramer_rao_view(env, params, s, a, n)


@_data
def fim_view(sizes, mean_bound) -> dict:
    return service.fim_view(sizes, mean_bound)


@_budgeted
@st.cache_resource(show_spinner=False, max_entries=24)
def estimate(env, params, n, seed, method):
    # Shared, not copied (the arrays are read-only): one estimator's kernel for one
    # (env, params, n, seed) serves the Policy page and every radius of the Robust page.
    return service.estimate(env, params, n, seed, method)


@_budgeted
@_data
def policy_view(env, params, method, n, seed) -> dict:
    return service.policy_view(env, params, method, n, seed, given=estimate(env, params, n, seed, method))


@_budgeted
@_data
def rollout_view(env, params, method, n, seed, plan, start, steps, episode_seed) -> dict:
    # The plan is the page's own (cached) policy number ``plan``: walking it never plans again.
    panels = list(policy_view(env, params, method, n, seed)["panels"].values())
    if not 0 <= plan < len(panels):
        raise ValueError(f"plan must be one of 0 to {len(panels) - 1}, got {plan!r}")
    return service.rollout_view(env, params, panels[plan]["policy"], start, steps, episode_seed)


@_budgeted
@_data
def pair_convergence(env, params, method, s, a, seed) -> dict:
    return service.pair_convergence(env, params, method, s, a, seed)


@_budgeted
@_data
def robust_training(env, params, n, seed, train_radius, uncertainty, delta) -> dict:
    # No defaults: st.cache_data keys on the arguments as passed, so every caller spells them all out
    # and shares one entry.
    given = service.estimates(env, params, n, seed, one=estimate)
    return service.robust_training(env, params, n, seed, train_radius, given=given, uncertainty=uncertainty,
                                   delta=delta)


@_budgeted
@_data
def robust_evaluation(env, params, n, seed, train_radius, eval_radius, uncertainty, delta):
    # The training stage is its own cache entry: an evaluation-radius move never re-plans.
    training = robust_training(env, params, n, seed, train_radius, uncertainty, delta)
    return service.robust_evaluation(env, params, training, eval_radius, uncertainty)


@_data
def _sweep_size(env, params, figure, methods, n, runs, seed, radius):
    return service.sweep_size(env, params, figure, methods, n, runs, seed, radius)


@_budgeted
def sweep_rows(env, params, figure, methods, sizes, runs, seed, radius, progress=None):
    # Cached size by size, for the same reasons as tv_error_runs.
    return service.sweep_rows(env, params, figure, methods, sizes, runs, seed, radius, progress=progress,
                              size_sweep=_sweep_size)


@st.cache_resource(show_spinner=False)
def cell_dir() -> str:
    """This server's directory of finished sweep cells (the engine's on-disk cell cache)."""
    return tempfile.mkdtemp(prefix="ibe-lab-cells-")


#: The steerable sweep lives in the service; these are its names for the pages.
sweep_total = service.sweep_total
cell_count = service.cell_count
SweepProgress = service.SweepProgress


@_budgeted
def sweep_cells(env, params, figure, methods, sizes, runs, seed, radius, progress=None, only_cached=False):
    """:func:`ibe_core.service.sweep_cells` on this server's cell cache (:func:`cell_dir`)."""
    return service.sweep_cells(env, params, figure, methods, sizes, runs, seed, radius, cache_dir=cell_dir(),
                               progress=progress, only_cached=only_cached)


@contextmanager
def user_errors() -> Iterator[None]:
    """Show a core ``ValueError`` as ``st.error`` and stop this page run (no traceback)."""
    try:
        yield
    except ValueError as exc:
        st.error(query.markdown(str(exc)))  # (it may quote an uploaded name: shown literally)
        st.stop()
    except (ArithmeticError, LookupError, RuntimeError, TypeError) as exc:
        # Not the visitor's fault: say so plainly, still without a traceback.
        st.error(f"IBE Lab could not compute this ({type(exc).__name__}: {query.markdown(str(exc))}). "
                 "Please report it with the settings in the sidebar.")
        st.stop()


@_budgeted
@_data
def lesson_answer(env, params, step, n, seed, eval_radius) -> dict:
    """The lesson's question ``step``, answered by the library for these settings."""
    return service_lesson.answer(step, env, params, n, seed, eval_radius)
