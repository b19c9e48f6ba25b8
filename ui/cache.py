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
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager

import pandas as pd
import streamlit as st

from ibe_core import experiments, service

_data = st.cache_data(show_spinner=False, max_entries=256)

#: The most state-action pairs a page estimates, plans or sweeps on: the largest built-in
#: problem (Pendulum, 240 states x 5 actions).  One visitor's 30 x 30 map (3,600 pairs) would
#: otherwise hold the shared server's cores for minutes; the Environment page still shows it.
MAX_PAIRS = 1200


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
            f"this map gives {view['n_states']} states x {view['n_actions']} actions = {pairs} state-action pairs; "
            f"this page computes on at most {MAX_PAIRS} (the server is shared). Use a smaller map, or the "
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
def robust_training(env, params, n, seed, train_radius, uncertainty="tv", delta=None) -> dict:
    given = service.estimates(env, params, n, seed, one=estimate)
    return service.robust_training(env, params, n, seed, train_radius, given=given, uncertainty=uncertainty,
                                   delta=delta)


@_budgeted
@_data
def robust_evaluation(env, params, n, seed, train_radius, eval_radius, uncertainty="tv", delta=None):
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


def _sweep_methods(figure: int, methods) -> tuple[str, ...]:
    if not list(methods):
        raise ValueError("choose at least one method to draw")
    return tuple(dict.fromkeys([*methods, *service.figure_spec(figure).references]))


def sweep_total(figure: int, methods, sizes, runs: int) -> int:
    """How many cells the sweep of ``figure`` has (chosen methods and the figure's references)."""
    return len(_sweep_methods(figure, methods)) * len(service.check_sizes(sizes)) * int(runs)


def cell_count(rows) -> int:
    return len(rows)


@_budgeted
def sweep_cells(env, params, figure, methods, sizes, runs, seed, radius, progress=None, only_cached=False):
    """The sweep behind ``figure`` through the engine's cell cache: only missing cells are computed.

    ``progress(done, total)`` is called as cells finish (the cached ones count at once); if it
    raises (a Stop or a new widget value interrupts the run) the finished cells stay cached.
    ``only_cached`` computes nothing and returns the finished cells.
    """
    spec = service.figure_spec(figure)
    return experiments.sweep(
        env, methods=list(_sweep_methods(figure, methods)), sample_sizes=list(service.check_sizes(sizes)),
        runs=runs, setting=spec.setting, radius=radius, seed=seed,
        env_params={name: (list(v) if isinstance(v, tuple) else v) for name, v in params},
        cache_dir=cell_dir(), progress=progress, only_cached=only_cached,
    )


class SweepProgress:
    """A sweep's ``progress(done, total)`` as a bar text with the cell count and an ETA.

    The first call tells how many cells came from the cache; the ETA divides
    the time so far by the cells computed so far.
    """

    def __init__(self, show, clock=time.perf_counter):
        self._show, self._clock = show, clock
        self.cached = self.done = self.total = 0
        self._start = None

    def __call__(self, done: int, total: int) -> None:
        if self._start is None:
            self._start, self.cached = self._clock(), done
        self.done, self.total = done, total
        self._show(done / max(total, 1), self.text())

    @property
    def computed(self) -> int:
        return self.done - self.cached

    def eta(self) -> float | None:
        """Seconds left at the pace so far (``None`` before the first computed cell)."""
        if self.computed <= 0 or self._start is None:
            return None
        return (self._clock() - self._start) / self.computed * (self.total - self.done)

    def text(self) -> str:
        left = self.eta()
        pace = "estimating the time left…" if left is None else f"about {_duration(left)} left"
        earlier = f" ({self.cached} from earlier runs)" if self.cached else ""
        return f"{self.done} of {self.total} cells done{earlier} · {pace}"

    def summary(self) -> str:
        return (f"{self.total} cells: {self.computed} computed now, {self.cached} from earlier runs "
                "(finished cells are kept on this server).")


def _duration(seconds: float) -> str:
    return f"{seconds:.0f} s" if seconds < 90 else f"{seconds / 60:.0f} min"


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
