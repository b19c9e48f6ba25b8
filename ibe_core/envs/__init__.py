"""The paper's six environments (Appendix D) as source/target shift problems.

>>> from ibe_core import envs
>>> envs.names()
['frozen_lake', 'cliff_walking', 'taxi', 'cart_pole', 'acrobot', 'pendulum']
>>> prob = envs.make("taxi", r_t=0.9)
>>> prob.n_states, prob.n_actions
(108, 6)

Toy text (:mod:`.frozen_lake`, :mod:`.cliff_walking`, :mod:`.taxi`) use the
Table-3 kernel of :mod:`.grid` and accept a custom map ``desc``; classic
control (:mod:`.cart_pole`, :mod:`.acrobot`, :mod:`.pendulum`) use the Table-4
kernel of :mod:`.control` and a ``seed`` for its random states.  Each
module's docstring lists its modelling choices where the paper is silent.

``seed`` is also accepted (validated, then ignored) by the toy-text
environments, whose kernels are deterministic, so that a caller may pass one
uniformly; it is not among their :func:`parameters`.
"""
from __future__ import annotations

import inspect
from types import MappingProxyType, ModuleType

from ibe_core.checks import check_choice
from ibe_core.envs import acrobot, cart_pole, cliff_walking, frozen_lake, pendulum, taxi
from ibe_core.envs.params import check_seed
from ibe_core.mdp import ShiftProblem

_MODULES = MappingProxyType({
    "frozen_lake": frozen_lake,
    "cliff_walking": cliff_walking,
    "taxi": taxi,
    "cart_pole": cart_pole,
    "acrobot": acrobot,
    "pendulum": pendulum,
})
_GRID = frozenset({"frozen_lake", "cliff_walking", "taxi"})

__all__ = ["names", "title", "parameters", "make", "is_grid"]


def names() -> list[str]:
    """Registered environment names, in the paper's order."""
    return list(_MODULES)


def _module(name: str) -> ModuleType:
    return _MODULES[check_choice(name, tuple(_MODULES), "environment")]


def title(name: str) -> str:
    """Display name of environment ``name``, its module's ``TITLE`` (``"frozen_lake"`` -> ``"Frozen Lake"``)."""
    return str(_module(name).TITLE)


def parameters(name: str) -> dict[str, object]:
    """Keyword -> default of :func:`make` for environment ``name``.

    The defaults are the paper's values (``gamma = 0.9`` where it gives
    none); a map ``desc`` is returned as a fresh list of strings.
    """
    signature = inspect.signature(_module(name).make)
    defaults = {key: p.default for key, p in signature.parameters.items()}
    if "desc" in defaults:
        defaults["desc"] = list(defaults["desc"])
    return defaults


def is_grid(name: str) -> bool:
    """Whether environment ``name`` accepts a custom map ``desc``."""
    _module(name)
    return name in _GRID


def make(name: str, **params) -> ShiftProblem:
    """Build the shift problem ``name`` with the given shift parameters.

    Parameters
    ----------
    name : str
        One of :func:`names`.
    **params
        Any of :func:`parameters` (``name``); the rest keep their defaults.

    Returns
    -------
    ShiftProblem
        ``params`` records every keyword used (defaults included), so
        ``make(name, **prob.params)`` rebuilds the same problem.

    Raises
    ------
    ValueError
        Unknown environment or keyword, or a value out of range.
    """
    module = _module(name)
    allowed = tuple(parameters(name))
    if name in _GRID and "seed" in params:
        check_seed(params.pop("seed"))
    for key in params:
        check_choice(key, allowed, f"{name} parameter")
    return module.make(**params)
