"""The figure builders of :mod:`ibe_core.figures`, each distinct figure built once per server.

Once a page's numbers are cached, building its plotly figures (plotly
validates every property it is given) is most of what a visit costs, and a
class opens the same settings dozens of times.  The builders are pure, so
each distinct call is kept (``st.cache_resource``: the same object for every
session, never copied).  Nothing downstream may change a figure therefore:
``charts.show`` styles a copy for presentation mode, and the builders draw
their highlights on figures they have just created.

Pages import the builder modules from here (``from ui.figures import grid``)
instead of from :mod:`ibe_core.figures`; every function that returns a
figure is the cached one, every other function is passed through.
"""
from __future__ import annotations

import functools
import inspect
from collections.abc import Callable
from types import ModuleType

import streamlit as st

from ibe_core import figures as _figures
from ibe_core.figures import grid as _grid
from ibe_core.figures import kernels as _kernels
from ibe_core.figures import planning as _planning
from ibe_core.figures import robustness as _robustness
from ibe_core.figures import rollout as _rollout
from ibe_core.figures import simplex as _simplex

#: Figures kept per builder; a figure is tens of kilobytes, so this bounds the cache to a few MB.
MAX_FIGURES = 64


def builds_figure(fn: Callable) -> bool:
    """Whether ``fn`` is annotated to return a plotly figure."""
    return "Figure" in str(inspect.signature(fn).return_annotation)


def shared(builder: Callable) -> Callable:
    """``builder`` cached across sessions and reruns, keyed by its arguments."""
    return functools.wraps(builder)(st.cache_resource(show_spinner=False, max_entries=MAX_FIGURES)(builder))


class SharedBuilders:
    """A figure module whose figure builders are :func:`shared`; other attributes pass through."""

    def __init__(self, module: ModuleType):
        self._module = module
        self._cached: dict[str, Callable] = {}

    def __getattr__(self, name: str):
        if name in self._cached:
            return self._cached[name]
        value = getattr(self._module, name)
        if inspect.isfunction(value) and builds_figure(value):
            value = self._cached.setdefault(name, shared(value))
        return value


grid = SharedBuilders(_grid)
kernels = SharedBuilders(_kernels)
planning = SharedBuilders(_planning)
robustness = SharedBuilders(_robustness)
rollout = SharedBuilders(_rollout)
simplex = SharedBuilders(_simplex)
figure_for = shared(_figures.figure_for)
