"""An estimated (or any) tabular kernel as a gymnasium environment, for any RL library.

>>> import gymnasium, numpy as np
>>> import ibe_core.gym_env                      # registers "ibe_lab/Tabular-v0"
>>> P = np.full((3, 2, 3), 1 / 3); R = np.zeros((3, 2))
>>> env = gymnasium.make("ibe_lab/Tabular-v0", P=P, R=R, gamma=0.9)
>>> obs, info = env.reset(seed=0)
>>> obs in range(3)
True

Importing this module registers the id ``ibe_lab/Tabular-v0`` (once), so
``gymnasium.make("ibe_lab/Tabular-v0", P=..., R=...)`` works after
``import ibe_core.gym_env``; ``gymnasium.make`` then adds its usual wrappers
(a ``TimeLimit`` of ``max_episode_steps`` when given).  The environment never
terminates by itself -- an absorbing state simply loops -- so an episode ends
by truncation.

The discount is not part of gymnasium's API; it is kept as ``env.gamma`` and
in ``info["gamma"]`` for the learner to use.
"""
from __future__ import annotations

import gymnasium
import numpy as np
from gymnasium import spaces

from ibe_core.checks import as_float_array, check_gamma, check_kernel, check_rewards, show

ENV_ID = "ibe_lab/Tabular-v0"

__all__ = ["TabularEnv", "ENV_ID"]


class TabularEnv(gymnasium.Env):
    """A finite MDP ``(P, R)`` stepping by sampling ``s' ~ P[s, a]``.

    Parameters
    ----------
    P : array_like of shape (S, A, S)
        Row-stochastic kernel (validated).
    R : array_like of shape (S, A)
        Reward paid on leaving ``s`` with action ``a``.
    gamma : float in [0, 1)
        Kept for the learner (``env.gamma``); gymnasium does not discount.
    initial : int or array_like of shape (S,), optional
        Start state, or start distribution; default uniform over the states.
    render_mode : None or "ansi"

    Notes
    -----
    Observations and actions are ``Discrete(S)`` and ``Discrete(A)``; ``reset(seed=...)``
    seeds the environment's generator (``self.np_random``), which draws both the
    start state and every next state.  ``terminated`` is always ``False``.
    """

    metadata = {"render_modes": ["ansi"], "render_fps": 4}

    def __init__(self, P, R, gamma: float = 0.9, initial=None, render_mode: str | None = None) -> None:
        self.P = check_kernel(P, "P")
        S, A, _ = self.P.shape
        self.R = check_rewards(R, S, A, "R")
        self.gamma = check_gamma(gamma)
        self.initial = _initial(initial, S)
        if render_mode not in (None, "ansi"):
            raise ValueError(f"render_mode must be None or 'ansi', got {show(render_mode)}")
        self.render_mode = render_mode
        self.observation_space = spaces.Discrete(S)
        self.action_space = spaces.Discrete(A)
        self._cdf = np.cumsum(self.P, axis=2)
        self.state: int | None = None

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self.state = int(self.np_random.choice(self.P.shape[0], p=self.initial))
        return self.state, {"gamma": self.gamma}

    def step(self, action):
        if self.state is None:
            raise RuntimeError("call reset() before step()")
        if not self.action_space.contains(action):
            raise ValueError(f"action {show(action)} is outside Discrete({self.action_space.n})")
        s, a = self.state, int(action)
        cdf = self._cdf[s, a]
        # inverse CDF; the clip guards against a last cumulative sum a hair below 1
        nxt = int(min(np.searchsorted(cdf, self.np_random.random(), side="right"), cdf.size - 1))
        self.state = nxt
        return nxt, float(self.R[s, a]), False, False, {"gamma": self.gamma}

    def render(self):
        if self.render_mode == "ansi":
            return f"state {self.state}\n"
        return None


def _initial(initial, S: int) -> np.ndarray:
    """The start distribution, shape ``(S,)``."""
    if initial is None:
        return np.full(S, 1.0 / S)
    try:
        arr = np.asarray(initial)
    except (TypeError, ValueError):  # (ragged lists)
        arr = np.asarray(None)
    if arr.ndim == 0:
        if not np.issubdtype(arr.dtype, np.integer) or not 0 <= int(arr) < S:
            raise ValueError(f"initial = {show(initial)}; a start state must be an integer in [0, {S})")
        out = np.zeros(S)
        out[int(arr)] = 1.0
        return out
    if arr.shape != (S,):
        raise ValueError(f"initial has shape {arr.shape}; a start distribution must have shape ({S},)")
    p = as_float_array(arr, "initial", ndim=1)  # (refuses text, objects, complex parts, NaN and inf in one line)
    if (p < 0).any() or abs(p.sum() - 1.0) > 1e-9:
        raise ValueError(f"initial must be a start state or a probability vector of shape ({S},): nonnegative, "
                         "summing to 1")
    return p


def register() -> None:
    """Register :data:`ENV_ID` with gymnasium (idempotent)."""
    if ENV_ID not in gymnasium.registry:
        gymnasium.register(id=ENV_ID, entry_point=f"{__name__}:TabularEnv")


register()
