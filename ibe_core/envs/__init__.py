"""The paper's six environments (Appendix D) as source/target shift problems.

>>> from ibe_core import envs
>>> envs.names()[:6]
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
from ibe_core.envs.physics_worlds import FAMILIES as _PHYSICS
from ibe_core.mdp import ShiftProblem

_MODULES = MappingProxyType({
    "frozen_lake": frozen_lake,
    "cliff_walking": cliff_walking,
    "taxi": taxi,
    "cart_pole": cart_pole,
    "acrobot": acrobot,
    "pendulum": pendulum,
    # physics-based shift from gymnasium's dynamics (see physics.py, physics_worlds.py)
    **_PHYSICS,
})
_GRID = frozenset({"frozen_lake", "cliff_walking", "taxi"})

__all__ = ["names", "title", "parameters", "make", "is_grid", "is_physics", "describe_shift", "from_gymnasium"]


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


def is_physics(name: str) -> bool:
    """Whether ``name`` is simulated from gymnasium's dynamics (source and target physical constants)."""
    _module(name)
    return name in _PHYSICS


def describe_shift(prob: ShiftProblem) -> list[str]:
    """What changed physically between source and target, one line per constant.

    ``["pole half-length 0.5 → 1 m (2×)"]`` for the default ``cart_pole_physics``;
    an empty list when nothing physical changed or ``prob`` is not a physics problem.
    """
    if not isinstance(prob, ShiftProblem):
        raise ValueError(f"prob must be a ShiftProblem (from envs.make), got {type(prob).__name__}")
    if prob.name not in _PHYSICS:
        return []
    from ibe_core.envs.physics import changes

    return [str(c) for c in changes(_PHYSICS[prob.name].SPEC, prob.params)]


def from_gymnasium(env_id: str, source_kwargs=None, target_kwargs=None, **options) -> ShiftProblem:
    """Two configurations of one gymnasium toy-text world; see :mod:`.gymnasium_worlds`."""
    from ibe_core.envs.gymnasium_worlds import from_gymnasium as build

    return build(env_id, source_kwargs, target_kwargs, **options)


def make(name: str, **params) -> ShiftProblem:
    """Build the shift problem ``name`` with the given shift parameters.

    Parameters
    ----------
    name : str
        One of :func:`names`.
    **params
        Any of :func:`parameters` (``name``); the rest keep their defaults.
        The physics worlds also take ``sparse=True`` (CSR kernels; see
        :mod:`ibe_core.envs.physics`), which is not among their parameters.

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
    # a family's OPTIONS (the physics worlds' ``sparse``) choose how the problem is stored, not what it is
    allowed = (*parameters(name), *getattr(module, "OPTIONS", ()))
    if name in _GRID and "seed" in params:
        check_seed(params.pop("seed"))
    for key in params:
        check_choice(key, allowed, f"{name} parameter")
    return module.make(**params)
