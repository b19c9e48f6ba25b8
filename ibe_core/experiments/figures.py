"""The figure registry: what each of the paper's figures shows, for the CLI and the app alike.

A :class:`FigureSpec` names the figure's metric, setting, methods and the
environments it is meant for; :data:`FIGURES` holds the paper's figures 2, 3,
4, 7, 8, 9, 10 (sweeps, :func:`ibe_core.experiments.sweep`) and 11 (the
FIM-trace program of App. E.3, :func:`fim_rows`).  :data:`STUDIES` holds the
sensitivity studies the paper does not run, named by strings (``"misspec"``,
``"iwfqi-source"``, ``"ties"``, ``"uncertainty"``; their runs are in
:mod:`ibe_core.experiments.studies`).  The plot of a figure or study is
chosen in one place, :func:`ibe_core.figures.figure_for`.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from types import MappingProxyType

import pandas as pd

from ibe_core import checks
from ibe_core import envs as _envs
from ibe_core.checks import check_choice
from ibe_core.experiments.engine import DEFAULT_RADIUS
from ibe_core.experiments.registry import ESTIMATOR_METHODS, REFERENCE_METHODS

TOY_TEXT = ("frozen_lake", "cliff_walking", "taxi")
CONTROL = ("cart_pole", "acrobot", "pendulum")
_FAMILIES = {TOY_TEXT: "toy text", CONTROL: "classic control"}

_PERFORMANCE_METHODS = (*ESTIMATOR_METHODS, "q_learning", "fqi", "iwfqi", "dro", *REFERENCE_METHODS)
_ROBUST_METHODS = (*ESTIMATOR_METHODS, "q_learning", "fqi", "iwfqi", "dro_conservative", *REFERENCE_METHODS)


@dataclass(frozen=True)
class FigureSpec:
    """What one paper figure shows.

    Attributes
    ----------
    number : int or str
        The paper's figure number, or a study's name (:data:`STUDIES`).
    title : str
        What the figure shows, without its environments or radius
        (``"Target performance, non-robust setting"``).
    envs : tuple of str
        The environments the figure is meant for (the CLI's default panels;
        empty for Fig. 11, which has none).
    setting : {"nonrobust", "robust"}
    metric : str
        Column drawn (``"bound"``: error and bound panels; ``"fim"``: Fig. 11).
    methods : tuple of str
        Every method the figure runs, its reference lines included.
    references : tuple of str
        Methods drawn as horizontal lines.
    radius : float or None
        Default TV radius of a robust figure (``None`` for a non-robust one).
    source : str
        Where in the paper the figure's data come from, if not a sweep.
    x : str
        The column on the horizontal axis (``"n"`` for the paper's curves; a
        study's own axis such as ``"factor"`` or ``"radius"``).
    panels : tuple of str
        A study's default environments on the command line (a study is meant
        for no environment in particular, so ``envs`` is empty).
    beyond : str
        For a study: the one-line question the paper leaves open.
    """

    number: int | str
    title: str
    envs: tuple[str, ...]
    setting: str
    metric: str
    methods: tuple[str, ...]
    references: tuple[str, ...] = REFERENCE_METHODS
    radius: float | None = None
    source: str = ""
    x: str = "n"
    panels: tuple[str, ...] = ()
    beyond: str = ""

    @property
    def is_study(self) -> bool:
        """Whether this is one of :data:`STUDIES` (beyond the paper) rather than a paper figure."""
        return isinstance(self.number, str)

    @property
    def label(self) -> str:
        """``"Fig. 3"`` or ``"Study 'misspec'"``."""
        return f"Study '{self.number}'" if self.is_study else f"Fig. {self.number}"

    @property
    def default_envs(self) -> tuple[str, ...]:
        """The environments the command line runs by default: the figure's own, or a study's panels."""
        return self.envs or self.panels

    @property
    def is_sweep(self) -> bool:
        """Whether the figure is drawn from sweep rows (all but Fig. 11)."""
        return self.metric != "fim"

    @property
    def curve_methods(self) -> tuple[str, ...]:
        """The figure's own curves: its methods without the reference lines."""
        return tuple(m for m in self.methods if m not in self.references)

    @property
    def envs_label(self) -> str:
        """``"toy text"``, ``"classic control"``, an environment's title, or ``""``."""
        envs = self.default_envs
        if envs in _FAMILIES:
            return _FAMILIES[envs]
        return ", ".join(_envs.title(e) for e in envs)

    @property
    def caption(self) -> str:
        """The full caption: title, default radius and the environments or source in brackets."""
        text = self.title + (f" R = {self.radius}" if self.radius is not None else "")
        where = self.envs_label or self.source
        return f"{text} ({where})" if where else text


FIGURES: Mapping[int, FigureSpec] = MappingProxyType({
    2: FigureSpec(2, "Mean TV distance between the estimated and the target kernels", TOY_TEXT, "nonrobust",
                  "tv_error", tuple(m for m in ESTIMATOR_METHODS if m != "vanilla_source") + ("source_optimal",),
                  references=("source_optimal",)),
    3: FigureSpec(3, "Target performance, non-robust setting", TOY_TEXT, "nonrobust", "performance",
                  _PERFORMANCE_METHODS),
    4: FigureSpec(4, "Robust target performance, robust setting", TOY_TEXT, "robust", "robust_performance",
                  _ROBUST_METHODS, radius=DEFAULT_RADIUS),
    7: FigureSpec(7, "Target performance, non-robust setting", CONTROL, "nonrobust", "performance",
                  _PERFORMANCE_METHODS),
    8: FigureSpec(8, "Robust target performance, robust setting", CONTROL, "robust", "robust_performance",
                  _ROBUST_METHODS, radius=DEFAULT_RADIUS),
    9: FigureSpec(9, "Evaluation error and its bound, non-robust setting", ("frozen_lake",), "nonrobust", "bound",
                  ESTIMATOR_METHODS, references=()),
    10: FigureSpec(10, "Evaluation error and its bound, robust setting", ("frozen_lake",), "robust", "bound",
                   ESTIMATOR_METHODS, references=(), radius=DEFAULT_RADIUS),
    11: FigureSpec(11, "Trace of the Fisher information vs n, without and with a moment prior", (), "nonrobust",
                   "fim", (), references=(), source="App. E.3"),
})

_IBE_KINDS = tuple(m for m in ESTIMATOR_METHODS if m not in ("vanilla", "vanilla_source"))
_TIES_METHODS = ("vanilla", "distance", "density_local", "q_learning", "dro", "dro_conservative",
                 *REFERENCE_METHODS)

STUDIES: Mapping[str, FigureSpec] = MappingProxyType({
    "misspec": FigureSpec(
        "misspec", "Target performance vs the side-information factor", (), "nonrobust", "performance",
        (*_IBE_KINDS, "vanilla", *REFERENCE_METHODS), references=("vanilla", *REFERENCE_METHODS), x="factor",
        panels=("frozen_lake",),
        beyond="When does side information start to hurt? Factor > 1 loosens the oracle bounds (slack = "
               "factor − 1), factor < 1 mis-specifies them (the target may fall outside)."),
    "iwfqi-source": FigureSpec(
        "iwfqi-source", "IWFQI (weighted and select) vs IBE for 1, 3 and 10 source transitions per pair", (),
        "nonrobust", "performance",
        ("vanilla", "distance", "density_local", "iwfqi", "iwfqi_select", *REFERENCE_METHODS), panels=TOY_TEXT,
        beyond="The paper gives IWFQI no source sample size; how much does its comparison with IBE depend on it?"),
    "ties": FigureSpec(
        "ties", "Fig. 3 and 4 under first and random tie-breaking", (), "both", "performance", _TIES_METHODS,
        radius=DEFAULT_RADIUS, panels=TOY_TEXT,
        beyond="Greedy policies send ties to the first action; which of Fig. 3/4's conclusions hinge on it?"),
    "uncertainty": FigureSpec(
        "uncertainty", "Robust target value vs radius for TV, KL and χ² balls", (), "robust", "robust_performance",
        ("vanilla", "density_local", "target_optimal"), references=(), x="radius", panels=("frozen_lake",),
        beyond="The paper's robust setting uses TV balls only; how do KL and χ² balls of the same radius compare?"),
})

#: The sample sizes of Fig. 11.
FIM_SIZES = (1, 2, 5, 10, 20, 50, 100, 200, 500, 1000)
#: Fig. 11's prior: bounds on the first two moments of the next state on
#: ``theory.DEFAULT_SUPPORT`` (the paper gives no values; E[x] <= 0.4 binds, the uniform law has 0.5).
FIM_MEAN_BOUND = 0.4
FIM_SECOND_MOMENT_BOUND = 0.25


def figure_spec(number: int | str) -> FigureSpec:
    """The :class:`FigureSpec` of figure ``number`` or of study ``number`` (a name); unknown ids: ``ValueError``."""
    key = check_choice(number, [*FIGURES, *STUDIES], "figure")
    return STUDIES[key] if isinstance(key, str) else FIGURES[key]


def figure_id(text) -> int | str:
    """A figure number or a study name as typed (``"3"`` -> 3, ``"misspec"`` -> ``"misspec"``), checked."""
    value = int(text) if isinstance(text, str) and text.strip().isdigit() else text
    return check_choice(value, [*FIGURES, *STUDIES], "figure")


def sweep_figure_numbers() -> list[int]:
    """The figures drawn from sweeps (every one but Fig. 11), in order."""
    return [k for k, spec in FIGURES.items() if spec.is_sweep]


def fim_priors(mean_bound: float = FIM_MEAN_BOUND,
               second_moment_bound: float = FIM_SECOND_MOMENT_BOUND) -> tuple[tuple[str, dict], ...]:
    """The two scenarios of App. E.3 as ``(name, theory.fim_trace keywords)``: no prior, and the moment prior.

    The defaults are Fig. 11's; the Estimation page moves the bound on the mean.
    """
    return (("without prior", {}), ("with prior", {"moments_bound": (mean_bound, second_moment_bound)}))


def fim_rows(sizes: Sequence[int] = FIM_SIZES, priors: Sequence[tuple[str, dict]] | None = None) -> pd.DataFrame:
    """Fig. 11 data: ``theory.fim_trace`` per ``n`` and prior (default :func:`fim_priors`).

    Returns
    -------
    pandas.DataFrame
        Columns ``n, prior, trace, inverse_trace``, by increasing ``n`` (repeats dropped).
    """
    from ibe_core import theory

    priors = fim_priors() if priors is None else priors
    out = []
    for n in checks.check_sizes(sizes, "sizes"):
        for prior, kwargs in priors:
            trace = float(theory.fim_trace(int(n), **kwargs))
            out.append({"n": int(n), "prior": prior, "trace": trace, "inverse_trace": 1.0 / trace})
    return pd.DataFrame(out, columns=["n", "prior", "trace", "inverse_trace"])
