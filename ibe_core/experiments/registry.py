"""The method registry: every method a sweep can run, with its display name and colour.

IBE methods are the estimators of :data:`ibe_core.estimation.METHODS` (an
estimate of the target kernel, then (robust) planning on it).  Baselines are
the learners and planners of :mod:`ibe_core.baselines`.  The figures take
names, colours and dash styles from here so a method looks the same in every
figure, page and the CLI.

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
    color : str
        CSS colour.
    kind : {"estimator", "model_free", "planner"}
    dash : str
        Plotly line dash (``"solid"``, ``"dash"``, ``"dot"``, ``"dashdot"``).
    """

    name: str
    label: str
    color: str
    kind: str
    dash: str = "solid"


_ESTIMATOR_STYLE = {
    "vanilla": ("Vanilla IBE", "#7f7f7f", "solid"),
    "vanilla_source": ("Vanilla + source prior", "#8c564b", "solid"),
    "distance": ("Distance IBE", "#1f77b4", "solid"),
    "moment": ("Moment IBE", "#ff7f0e", "solid"),
    "density_global": ("Density IBE (global)", "#2ca02c", "solid"),
    "density_local": ("Density IBE (local)", "#d62728", "solid"),
}

BASELINES = (
    MethodInfo("q_learning", "Q-learning", "#9467bd", "model_free", "dashdot"),
    MethodInfo("fqi", "FQI", "#e377c2", "model_free", "dashdot"),
    MethodInfo("iwfqi", "IWFQI", "#bcbd22", "model_free", "dashdot"),
    MethodInfo("iwfqi_select", "IWFQI (select)", "#6b6ecf", "model_free", "dashdot"),
    MethodInfo("dro", "DRO (source)", "#17becf", "planner", "dash"),
    MethodInfo("dro_conservative", "Over-conservative DRO", "#393b79", "planner", "dash"),
    MethodInfo("source_optimal", "Source", "#000000", "planner", "dot"),
    MethodInfo("target_optimal", "Target", "#b8860b", "planner", "dot"),
)

#: Reference lines drawn in every performance figure.
REFERENCE_METHODS = ("source_optimal", "target_optimal")


def _estimators() -> tuple[MethodInfo, ...]:
    out = []
    for name in estimation.METHODS:
        label, color, dash = _ESTIMATOR_STYLE.get(name, (name.replace("_", " ").title(), "#444444", "solid"))
        out.append(MethodInfo(name, label, color, "estimator", dash))
    return tuple(out)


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
