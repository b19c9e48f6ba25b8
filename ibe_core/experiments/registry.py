"""The method registry: every method a sweep can run, with its display name and colour.

IBE methods are the estimators of :data:`ibe_core.estimation.METHODS` (an
estimate of the target kernel, then (robust) planning on it).  Baselines are
the learners and planners of :mod:`ibe_core.baselines`.  The figures take
names, colours, dash styles and markers from here (the styles themselves are
written once, in :mod:`ibe_core.figures.palette`) so a method looks the same
in every figure, page and the CLI.

Kinds
-----
``"estimator"``
    Estimates a kernel from the target counts and plans on it.
``"model_free"``
    Learns a policy from transitions; has no kernel (``tv_error`` and
    ``eval_bound`` are "not applicable", stored as NaN).
``"planner"``
    Plans on a known kernel without target samples; its rows do not depend on
    ``n`` or the run (drawn as horizontal reference lines).
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType

from ibe_core import estimation
from ibe_core.checks import check_choice, check_choices
from ibe_core.figures.palette import method_style

KINDS = ("estimator", "model_free", "planner")


@dataclass(frozen=True)
class MethodInfo:
    """Display facts of one method.

    Parameters
    ----------
    name : str
        Identifier used in data frames, the CLI and the cache key.
    label : str
        Display name.
    kind : {"estimator", "model_free", "planner"}

    The colour, dash and marker are the palette's (:func:`ibe_core.figures.palette.method_style`).
    """

    name: str
    label: str
    kind: str

    @property
    def color(self) -> str:
        """``#rrggbb``."""
        return method_style(self.name).color

    @property
    def dash(self) -> str:
        """Plotly line dash (``"solid"``, ``"dash"``, ``"dot"``, ``"dashdot"``): the method's kind."""
        return method_style(self.name).dash

    @property
    def symbol(self) -> str:
        """Plotly marker symbol, the second channel beside colour."""
        return method_style(self.name).symbol


_ESTIMATOR_LABELS = {
    "vanilla": "Vanilla IBE",
    "vanilla_source": "Vanilla + source prior",
    "distance": "Distance IBE",
    "moment": "Moment IBE",
    "density_global": "Density IBE (global)",
    "density_local": "Density IBE (local)",
}

BASELINES = (
    MethodInfo("q_learning", "Q-learning", "model_free"),
    MethodInfo("fqi", "FQI", "model_free"),
    MethodInfo("iwfqi", "IWFQI", "model_free"),
    MethodInfo("iwfqi_select", "IWFQI (select)", "model_free"),
    MethodInfo("dro", "DRO (source)", "planner"),
    MethodInfo("dro_conservative", "Over-conservative DRO", "planner"),
    MethodInfo("source_optimal", "Source", "planner"),
    MethodInfo("target_optimal", "Target", "planner"),
)

#: Reference lines drawn in every performance figure.
REFERENCE_METHODS = ("source_optimal", "target_optimal")


def _estimators() -> tuple[MethodInfo, ...]:
    return tuple(MethodInfo(name, _ESTIMATOR_LABELS.get(name, name.replace("_", " ").title()), "estimator")
                 for name in estimation.METHODS)


REGISTRY: Mapping[str, MethodInfo] = MappingProxyType({m.name: m for m in (*_estimators(), *BASELINES)})
METHOD_NAMES: tuple[str, ...] = tuple(REGISTRY)
ESTIMATOR_METHODS: tuple[str, ...] = tuple(m for m in METHOD_NAMES if REGISTRY[m].kind == "estimator")


def method_info(name: str) -> MethodInfo:
    """The :class:`MethodInfo` of ``name``; unknown names raise ``ValueError``."""
    return REGISTRY[check_choice(name, METHOD_NAMES, "method")]


def check_methods(methods) -> tuple[str, ...]:
    """Validate a list of method names (``None`` -> every method), keeping order, dropping repeats."""
    if methods is None:
        return METHOD_NAMES
    return check_choices(methods, METHOD_NAMES, "methods", "method")
