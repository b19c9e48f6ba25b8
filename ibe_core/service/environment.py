"""The Environment page: the registered environments, maps typed by a visitor, one problem's picture."""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ibe_core import envs
from ibe_core.checks import check_choice
from ibe_core.mdp import ShiftProblem
from ibe_core.service import uploads
from ibe_core.service.params import Params, check_pair, problem
from ibe_core.theory import tv_per_pair

# What the slices of a layout mean where the features alone do not say it plainly.
SLICE_NOTES: dict[str, str] = {
    "taxi": "passenger 1/3 = waiting at the pick-up P, 2/3 = riding in the taxi, 3/3 = delivered at the drop-off D",
}

#: What ends an episode in each world, where a visitor (used to gymnasium, where holes and goals end it)
#: would guess wrong.  The paper's toy-text kernels (Table 3) give every cell the same kind of row.
TERMINAL_NOTES: dict[str, str] = {
    "frozen_lake": "Holes and the goal are not terminal here: as in the paper's Table 3 they have rows like any "
                   "other cell, so an episode goes on from them (in gymnasium's FrozenLake it ends there). A move "
                   "towards a hole costs −1, towards the prize pays +5 and towards the goal its goal reward.",
    "cliff_walking": "The goal is not terminal here: as in the paper's Table 3 it has a row like any other cell, so "
                     "an episode goes on from it (in gymnasium's CliffWalking it ends there). A move into the cliff "
                     "costs −100 and sends the agent back to the start, as in gymnasium.",
    "taxi": "Delivering the passenger does not end the episode here: as in the paper's Table 3 the delivered "
            "states have rows like any other, so the taxi drives on (in gymnasium's Taxi it ends there).",
}


def env_names() -> list[str]:
    """The environments the dashboard offers: every registered one (``envs.names``), in its order."""
    return list(envs.names())


def env_title(env: str) -> str:
    """Display name of an environment, ``envs.title`` (``"frozen_lake"`` -> ``"Frozen Lake"``)."""
    if env == uploads.UPLOADED:
        return "Uploaded problem"
    return envs.title(env)


def is_grid(env: str) -> bool:
    """Whether the environment takes a custom map (``desc``)."""
    return env != uploads.UPLOADED and bool(envs.is_grid(env))


def is_physics(env: str) -> bool:
    """Whether the environment is simulated from gymnasium's physics (``envs.is_physics``)."""
    return env != uploads.UPLOADED and bool(envs.is_physics(env))


def parse_map(text: str) -> tuple[str, ...]:
    """A map typed in a text area -> rows for ``desc``.

    Rows are the non-blank lines with spaces removed (so ``S F F F`` and
    ``SFFF`` both work); whether the map is valid is for ``envs.make`` to say.
    """
    if not isinstance(text, str):
        raise ValueError(f"the map must be text, one row per line, got {type(text).__name__}")
    rows = tuple(line.replace(" ", "").replace("\t", "") for line in text.splitlines())
    rows = tuple(row for row in rows if row)
    if not rows:
        raise ValueError("the map is empty; type one row of cells per line, e.g. SFFF")
    return rows


def format_map(desc: Sequence[str]) -> str:
    """Rows of a map -> the text shown in a text area."""
    return "\n".join(desc)


def cell_meanings(env: str) -> dict[str, str]:
    """What each map character means in this environment (its ``ALPHABET``; empty if none)."""
    if env == uploads.UPLOADED:
        return {}
    check_choice(env, envs.names(), "environment")
    return dict(getattr(getattr(envs, env, None), "ALPHABET", {}) or {})


def slice_names(prob: ShiftProblem) -> list[str]:
    """Names of the layout's slices (states sharing a cell, see ``mdp.Layout.slice_states``).

    A slice is named by the features that are not drawn as grid axes, as the
    level of each among its distinct values (``passenger 2/3``), when that
    level is the same for every state of the slice; otherwise ``slice k``.
    """
    layout = prob.layout
    if layout is None:
        return []
    hidden = [m for m, name in enumerate(prob.feature_names) if name not in layout.axis_names]
    names = []
    for k in range(layout.n_slices()):
        states = layout.slice_states(k)
        parts = []
        for m in hidden:
            levels = np.unique(prob.features[:, m])
            here = np.unique(prob.features[states, m])
            if here.size != 1:
                parts = []
                break
            parts.append(f"{prob.feature_names[m]} {int(np.searchsorted(levels, here[0])) + 1}/{levels.size}")
        names.append(", ".join(parts) if parts else f"slice {k + 1}")
    return names


def state_labels(prob: ShiftProblem) -> list[str]:
    """Readable state names (``mdp.Layout.state_labels`` with :func:`slice_names`; ``s5`` without a grid)."""
    if prob.layout is None:
        return [f"s{s}" for s in range(prob.n_states)]
    return prob.layout.state_labels(slice_names=slice_names(prob) or None)


def action_names(prob: ShiftProblem) -> tuple[str, ...]:
    """The layout's action names (``a0, a1, ...`` without a grid)."""
    if prob.layout is not None:
        return tuple(prob.layout.action_names)
    return tuple(f"a{a}" for a in range(prob.n_actions))


def start_state(prob: ShiftProblem) -> int | None:
    """The state of the layout's start cell ``S`` (the first state placed there), ``None`` without one."""
    layout = prob.layout
    if layout is None:
        return None
    drawn = (layout.cells >= 0).all(axis=1)  # (a state the map leaves out has no cell)
    labels = np.asarray(layout.labels, dtype=object)[layout.cells[:, 0], layout.cells[:, 1]]
    starts = np.flatnonzero((labels == "S") & drawn)
    return int(starts[0]) if starts.size else None


def terminal_note(env: str) -> str:
    """What ends an episode in ``env``, where that needs saying (:data:`TERMINAL_NOTES`; empty otherwise).

    The physics worlds say it themselves (their ``terminal`` state, ``envs.describe_shift``).
    """
    return TERMINAL_NOTES.get(env, "")


def environment_view(env: str, params: Params) -> dict:
    """Everything the Environment page draws.

    Returns
    -------
    dict with
        ``layout`` (Layout or None), ``state_labels`` (list of S str),
        ``action_names`` (tuple of A str), ``tv`` (ndarray (S, A): TV(Ps, Pt)),
        ``state_reward`` (ndarray (S,): R averaged over actions),
        ``n_states``, ``n_actions``, ``gamma``, ``reward_min``, ``reward_max``,
        ``mean_tv``, ``max_tv``, ``min_tv`` (floats), ``meanings`` (dict char -> meaning),
        ``slices`` (list of str: names of the layout's slices, see :func:`slice_names`),
        ``slice_note`` (str: what the slices mean, where that needs saying),
        ``changes`` (list of str: what changed physically, ``envs.describe_shift``; empty but for
        the physics worlds), ``name`` (str: the problem's name), ``start`` (int or None: the state of
        the map's start cell, :func:`start_state`), ``terminal_note`` (str: what ends an episode,
        where a visitor would guess wrong, :func:`terminal_note`).
    """
    prob = problem(env, params)
    tv = tv_per_pair(prob.source.P, prob.target.P)
    return {
        "layout": prob.layout,
        "state_labels": state_labels(prob),
        "action_names": action_names(prob),
        "tv": tv,
        "n_states": prob.n_states,
        "n_actions": prob.n_actions,
        "gamma": prob.gamma,
        "state_reward": prob.R.mean(axis=1),
        "reward_min": float(prob.R.min()),
        "reward_max": float(prob.R.max()),
        "mean_tv": float(tv.mean()),
        "max_tv": float(tv.max()),
        "min_tv": float(tv.min()),
        "meanings": cell_meanings(env),
        "slices": slice_names(prob),
        "slice_note": SLICE_NOTES.get(env, ""),
        "changes": envs.describe_shift(prob) if is_physics(env) else [],
        "name": str(prob.name),
        "start": start_state(prob),
        "terminal_note": terminal_note(env),
    }


def kernel_rows(env: str, params: Params, s: int, a: int) -> dict:
    """Source and target next-state distributions of one pair.

    Returns
    -------
    dict with ``source``, ``target`` (ndarray (S,)) and ``reward`` (float).
    """
    prob = problem(env, params)
    s, a = check_pair(prob, s, a)
    return {"source": prob.source.P[s, a].copy(), "target": prob.target.P[s, a].copy(),
            "reward": float(prob.R[s, a])}
