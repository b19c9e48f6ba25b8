"""What a sweep runs on: a built-in environment named with its parameters, or a problem given as it is.

A built-in environment is ``(name, envs.make keywords)``: every process that
needs it builds it from those (:func:`~ibe_core.experiments.cells.built_problem`),
and its cells are keyed and seeded by the name and the resolved keywords.

A given problem -- a :class:`~ibe_core.mdp.ShiftProblem` that no name
rebuilds, such as ``io.load_problem`` of a visitor's file -- is keyed and
seeded by its content: :func:`~ibe_core.experiments.cells.problem_digest` of
its kernels, rewards, discount and features.  The same arrays under any file
name or in any session reuse the same cached cells; a changed array is
another problem.

Worker processes receive a given problem's arrays with the sweep's context
(the context pickles with them when it has no ``env_params``), rather than
reading a file written by digest into the cache directory: the arrays are
already validated and in memory, a sweep without ``cache_dir`` runs on
workers too, nothing is left on disk to clean up or to trust when read back,
and the cost is small -- the dashboard caps a problem at a few megabytes,
joblib memory-maps large arrays for its workers, Dask scatters the context to
each worker once, and each task carries at least a fifth of a second of work.
"""
from __future__ import annotations

import json
import threading
import weakref
from collections.abc import Mapping
from dataclasses import dataclass, field

from ibe_core import envs
from ibe_core.checks import check_choice
from ibe_core.experiments.cache import canonical
from ibe_core.experiments.cells import built_problem, problem_digest, stable_id
from ibe_core.mdp import ShiftProblem

#: The rows' ``env`` of a given problem that has no name.
UNNAMED = "problem"

_digests: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
_lock = threading.Lock()


def content_digest(prob: ShiftProblem) -> str:
    """:func:`~ibe_core.experiments.cells.problem_digest` of ``prob``, hashed once per object (arrays are read-only)."""
    with _lock:
        known = _digests.get(prob)
    if known is None:
        known = problem_digest(prob)
        with _lock:
            _digests[prob] = known
    return known


@dataclass(frozen=True, eq=False)
class World:
    """The environment of one sweep.

    Attributes
    ----------
    env : str
        The rows' ``env`` column: the environment's name, or a given problem's
        ``name`` (:data:`UNNAMED` if it has none).
    params : dict
        The resolved ``envs.make`` keywords (empty for a given problem).
    given : ShiftProblem or None
        The problem itself when it is not built by name.
    digest : str
        Its :func:`content_digest` (empty for a built-in environment).
    """

    env: str
    params: dict = field(default_factory=dict)
    given: ShiftProblem | None = None
    digest: str = ""

    @property
    def problem(self) -> ShiftProblem:
        """The problem: the given one, or the built-in one built once per process."""
        return self.given if self.given is not None else built_problem(self.env, self.params)

    def descriptor(self) -> dict:
        """What names this world in a cell's cache key (a built-in environment's keys are as they always were)."""
        out = {"env": self.env, "env_params": self.params}
        if self.given is not None:
            out["problem"] = self.digest
        return out

    @property
    def env_id(self) -> int:
        """Stable id of the world (it seeds the cells)."""
        named = {"env": self.env, "env_params": self.params} if self.given is None else {"problem": self.digest}
        return stable_id(json.dumps(named, sort_keys=True))


def resolved_env_params(env: str, env_params: Mapping | None) -> dict:
    """Defaults of ``env`` updated by ``env_params``, checked by building the problem once."""
    check_choice(env, envs.names(), "environment")
    if env_params is None:
        env_params = {}
    if not isinstance(env_params, Mapping):
        raise ValueError(
            f"env_params must be a mapping of keyword -> value, got {type(env_params).__name__}")
    try:
        resolved = canonical({**envs.parameters(env), **dict(env_params)})
    except ValueError:
        envs.make(env, **dict(env_params))  # its message names the bad parameter
        raise
    sparse = resolved.pop("sparse", False)  # a physics world's storage option (False: keyed as without it)
    if sparse is True:
        raise ValueError(f"{env}: sweeps draw and estimate dense (S, A, S) counts; sparse=True worlds are for "
                         "the library's functions (estimation, planning, sampling), not for sweeps yet")
    if sparse is not False:
        envs.make(env, sparse=sparse)  # its message says what sparse may be
    built_problem(env, resolved)  # raises ValueError on a bad parameter; the sweep's own build, once per process
    return resolved


def resolve_world(env, env_params: Mapping | None = None) -> World:
    """``env`` (a name of ``envs.names()`` or a ``ShiftProblem``) and its keywords as a checked :class:`World`.

    Raises
    ------
    ValueError
        An unknown name, a bad keyword, or keywords given with a problem
        (a given problem is swept as it is).
    """
    if isinstance(env, ShiftProblem):
        if env_params:
            raise ValueError(f"env_params apply to an environment given by name, got {env_params!r} with a "
                             "ShiftProblem, which is swept as it is")
        return World(env.name or UNNAMED, {}, env, content_digest(env))
    if not isinstance(env, str):
        check_choice(env, envs.names(), "environment (a name, or a ShiftProblem)")
    return World(env, resolved_env_params(env, env_params))
