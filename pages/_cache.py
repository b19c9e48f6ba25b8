"""The one Streamlit caching layer over :mod:`ibe_core.service`.

Pages call these functions, never ``ibe_core`` numerics directly.  Results
are cached with ``st.cache_data`` (each caller gets a copy, so a page can
never corrupt the cache); ``_``-prefixed arguments (progress callbacks) are
not part of the cache key, so a progress bar only moves while the work
actually runs and a return visit is instant.
"""
from __future__ import annotations

from contextlib import contextmanager
from typing import Iterator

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
def tv_error_runs(env, params, methods, sizes, runs, seed, _progress=None):
    return service.tv_error_runs(env, params, methods, sizes, runs, seed, progress=_progress)


@_data
def cramer_rao_view(env, params, s, a, n) -> dict:
    return service.cramer_rao_view(env, params, s, a, n)


@_data
def fim_view(sizes, mean_bound, second_moment_bound=None) -> dict:
    return service.fim_view(sizes, mean_bound, second_moment_bound)


@_data
def policy_view(env, params, method, n, seed) -> dict:
    return service.policy_view(env, params, method, n, seed)


@_data
def robust_training(env, params, n, seed, train_radius) -> dict:
    return service.robust_training(env, params, n, seed, train_radius)


@_data
def robust_evaluation(env, params, n, seed, train_radius, eval_radius):
    # The training stage is its own cache entry: an evaluation-radius move never re-plans.
    training = robust_training(env, params, n, seed, train_radius)
    return service.robust_evaluation(env, params, training, eval_radius)


@_data
def sweep_rows(env, params, figure, methods, sizes, runs, seed, radius, _progress=None):
    return service.sweep_rows(env, params, figure, methods, sizes, runs, seed, radius, progress=_progress)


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
