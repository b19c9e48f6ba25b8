"""Teaching scenarios: one table of named settings, each with one line on what to look for (pure data).

A scenario starts from every default (the paper's setting) and changes
only what it lists: ``env`` and environment parameters (``param_<name>``,
maps as text, one row per line) and any page control by its settings key.
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field


@dataclass(frozen=True)
class Scenario:
    label: str
    explanation: str  # one line: what to look at, and where
    values: Mapping[str, object] = field(default_factory=dict)


SCENARIOS: dict[str, Scenario] = {
    "paper": Scenario(
        "The paper's setting",
        "Frozen Lake with the paper's shift (r_s 0.3, r_t 0.8, α 0.7), n = 500 and R = R′ = 0.1: "
        "start on Environment and follow the pages in order.",
    ),
    "small_shift": Scenario(
        "Small shift",
        "Source and target nearly agree (mean TV ≈ 0.10): on Policy the source-optimal plan is already "
        "close to the optimum, so side information has little to add.",
        {"param_r_s": 0.5, "param_r_t": 0.6, "param_alpha": 0.55},
    ),
    "large_shift": Scenario(
        "Large shift",
        "The worlds disagree almost everywhere (mean TV ≈ 0.80): on Estimation the source line stays far "
        "above every estimator, and on Policy the source-optimal plan falls well short.",
        {"param_r_s": 0.1, "param_r_t": 0.9, "param_alpha": 0.9},
    ),
    "mis_specified": Scenario(
        "Mis-specified side information",
        "The distance bound is given at half its true size: on Side information the target falls "
        "outside the constraint set and the constrained estimate can end up worse than vanilla.",
        {"si_kind": "distance", "si_mode": "mis-specified", "si_factor": 0.5, "n": 2000},
    ),
    "robustness_pays": Scenario(
        "Where robustness pays",
        "Taxi judged on a TV ball of radius R = 0.15: on Robust the IBE policies trained at R′ = R hold "
        "their value; drag R′ to 0 and the distance IBE policy loses about 45.",
        {"env": "taxi", "robust_train_radius": 0.15, "robust_eval_radius": 0.15, "policy_method": "distance"},
    ),
    "hand_drawn_lake": Scenario(
        "A hand-drawn lake",
        "A 6 × 6 lake drawn by hand (edit it in the sidebar): on Policy see how the arrows route around "
        "the holes, and how many samples the estimators need on a larger map.",
        {"param_desc": "SFFHFF\nFHFFFH\nFFFHFF\nHFFFFF\nFFHFHF\nPFFFFG", "n": 1000},
    ),
    "heavier_pole": Scenario(
        "A heavier pole (gymnasium's physics)",
        "CartPole simulated from gymnasium's own dynamics, the target's pole five times heavier "
        "(0.1 → 0.5 kg): on Environment read what changed and where the next cells differ most; on Policy "
        "see how close a few hundred samples bring the estimators' plans to the heavier pole's optimum.",
        {"env": "cart_pole_physics", "param_target_length": 0.5, "param_target_masspole": 0.5},
    ),
}

DEFAULT_SCENARIO = "paper"


def settings(name: str, defaults: Mapping[str, object], env_defaults) -> dict[str, object]:
    """Every setting of scenario ``name``: the defaults, the chosen environment's parameters, its changes.

    ``env_defaults(env)`` gives the environment's default widget values (``param_<name>`` keys).
    """
    if name not in SCENARIOS:
        raise ValueError(f"unknown scenario {name!r}; choose one of {', '.join(SCENARIOS)}")
    changes = dict(SCENARIOS[name].values)
    env = changes.get("env", defaults["env"])
    out = {key: (list(value) if isinstance(value, list) else value) for key, value in defaults.items()}
    out.update(env_defaults(env))
    out.update(changes)
    out["env"] = env
    out["scenario"] = name
    return out
