"""The one Streamlit caching layer over :mod:`ibe_core.service`.

Pages call these functions, never ``ibe_core`` numerics directly.  Results
are cached with ``st.cache_data`` (each caller gets a copy, so a page can
never corrupt the cache).  Long computations are cached piece by piece
(one cell, one sample size) with the progress bar moved between pieces,
outside the cached functions: a return visit finds every piece cached and
finishes at once.
"""
from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import streamlit as st

from ibe_core import service

_data = st.cache_data(show_spinner=False, max_entries=256)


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


@_data
def kernel_rows(env: str, params: service.Params, s: int, a: int) -> dict:
    return service.kernel_rows(env, params, s, a)


@_data
def feature_maps(env: str, params: service.Params) -> list[str]:
    return service.feature_maps(env, params)


@_data
def side_info_view(env, params, kind, feature_map, mode, amount, n, seed, s, a) -> dict:
    return service.side_info_view(env, params, kind, feature_map, mode, amount, n, seed, s, a)


@_data
def _tv_error_cell(env, params, methods, n, run, seed):
    return service.tv_error_cell(env, params, methods, n, run, seed)


def tv_error_runs(env, params, methods, sizes, runs, seed, progress=None):
    # Cached cell by cell (not as a whole): a cached function must not touch page
    # elements such as the progress bar, and a new size or run reuses the others.
    return service.tv_error_runs(env, params, methods, sizes, runs, seed, progress=progress, cell=_tv_error_cell)


@_data
def cramer_rao_view(env, params, s, a, n) -> dict:
    return service.cramer_rao_view(env, params, s, a, n)


@_data
def fim_view(sizes, mean_bound) -> dict:
    return service.fim_view(sizes, mean_bound)


@st.cache_resource(show_spinner=False, max_entries=24)
def estimate(env, params, n, seed, method):
    # Shared, not copied (the arrays are read-only): one estimator's kernel for one
    # (env, params, n, seed) serves the Policy page and every radius of the Robust page.
    return service.estimate(env, params, n, seed, method)


@_data
def policy_view(env, params, method, n, seed) -> dict:
    return service.policy_view(env, params, method, n, seed, given=estimate(env, params, n, seed, method))


@_data
def robust_training(env, params, n, seed, train_radius) -> dict:
    given = service.estimates(env, params, n, seed, one=estimate)
    return service.robust_training(env, params, n, seed, train_radius, given=given)


@_data
def robust_evaluation(env, params, n, seed, train_radius, eval_radius):
    # The training stage is its own cache entry: an evaluation-radius move never re-plans.
    training = robust_training(env, params, n, seed, train_radius)
    return service.robust_evaluation(env, params, training, eval_radius)


@_data
def _sweep_size(env, params, figure, methods, n, runs, seed, radius):
    return service.sweep_size(env, params, figure, methods, n, runs, seed, radius)


def sweep_rows(env, params, figure, methods, sizes, runs, seed, radius, progress=None):
    # Cached size by size, for the same reasons as tv_error_runs.
    return service.sweep_rows(env, params, figure, methods, sizes, runs, seed, radius, progress=progress,
                              size_sweep=_sweep_size)


@contextmanager
def user_errors() -> Iterator[None]:
    """Show a core ``ValueError`` as ``st.error`` and stop this page run (no traceback)."""
    try:
        yield
    except ValueError as exc:
        st.error(str(exc))
        st.stop()
    except (ArithmeticError, LookupError, RuntimeError, TypeError) as exc:
        # Not the visitor's fault: say so plainly, still without a traceback.
        st.error(f"IBE Lab could not compute this ({type(exc).__name__}: {exc}). "
                 "Please report it with the settings in the sidebar.")
        st.stop()
