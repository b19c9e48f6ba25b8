"""Teaching scenarios: one table of named settings, each with what a student should see (pure data).

A scenario starts from every default (the paper's setting) and changes
only what it lists: ``env`` and environment parameters (``param_<name>``,
maps as text, one row per line) and any page control by its settings key.

Its caption is a lead sentence followed by its claims
(:class:`ibe_core.service.claims.Claim`): each claim names a quantity the
library measures at the scenario's settings and a bound, and a test checks
every bound (``tests/test_scenarios_claims.py``).  The bounds are rounded
below (or above) the measured values; ``docs/dashboard.md`` lists the
measured values of the physics scenarios.
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

from ibe_core.service.claims import Claim


@dataclass(frozen=True)
class Scenario:
    label: str
    lead: str  # what to look at, and where
    values: Mapping[str, object] = field(default_factory=dict)
    claims: tuple[Claim, ...] = ()

    @property
    def explanation(self) -> str:
        """The caption: the lead, then every claim's sentence with its bound."""
        return " ".join([self.lead, *(c.sentence for c in self.claims)])


def _gap(loss: float, share: float, method: str = "Density IBE (local)") -> tuple[Claim, Claim]:
    """The two claims of a scenario whose shift changes what to do: the source plan loses, the estimator recovers."""
    return (Claim("source_loss", "≥", loss, "On Policy the source-optimal plan scores {value} below the target "
                                            "optimum on the target;"),
            Claim("recovered", "≥", share, method + " closes {value} of that gap."))


def _changed(share: float) -> Claim:
    return Claim("changed_actions", "≥", share, "The target's best action differs from the source's in {value} "
                                                "of the states.")


# Physics scenarios: the shift changes the best action in many cells, and a budget of about a hundred samples
# per pair lets the estimator find it.  Every other constant stays gymnasium's (the worlds' default targets
# change one constant; a scenario puts that one back).
PHYSICS_N = 100_000

SCENARIOS: dict[str, Scenario] = {
    "paper": Scenario(
        "The paper's setting",
        "Frozen Lake with the paper's shift (r_s 0.3, r_t 0.8, α 0.7), n = 500 and R = R′ = 0.1: "
        "start on Environment and follow the pages in order.",
        claims=_gap(6.5, 0.8),
    ),
    "small_shift": Scenario(
        "Small shift",
        "Source and target nearly agree: nothing much to adapt, so 500 samples are too few to help.",
        {"param_r_s": 0.5, "param_r_t": 0.6, "param_alpha": 0.55},
        claims=(Claim("mean_tv", "≤", 0.11, "Mean TV(Ps, Pt) {value} (Environment);"),
                Claim("source_loss", "≤", 1.0, "on Policy the source-optimal plan trails the target "
                                               "optimum by {value},"),
                Claim("loss", "≥", 0.25, "and Density IBE (local), adding only noise here, ends {value} below "
                                         "the source plan.")),
    ),
    "large_shift": Scenario(
        "Large shift",
        "The worlds disagree almost everywhere.",
        {"param_r_s": 0.1, "param_r_t": 0.9, "param_alpha": 0.9},
        claims=(Claim("mean_tv", "≥", 0.79, "Mean TV(Ps, Pt) {value} (Environment)."),
                *_gap(19.0, 0.95)),
    ),
    "mis_specified": Scenario(
        "Mis-specified side information",
        "The distance bound is given at half its true size, n = 2000.",
        {"si_kind": "distance", "si_mode": "mis-specified", "si_factor": 0.5, "n": 2000},
        claims=(Claim("inside_share", "≤", 0.0, "On Side information the target breaks the halved bound "
                                                "on every pair (it meets it on {value} of them),"),
                Claim("excess_tv", "≥", 0.05, "and the constrained estimate's mean TV error is {value} above "
                                              "vanilla's: wrong side information is worse than none.")),
    ),
    "robustness_pays": Scenario(
        "Where robustness pays",
        "Taxi judged on a TV ball of radius R = 0.15: on Robust the IBE policies trained at R′ = R hold "
        "their value.",
        {"env": "taxi", "robust_train_radius": 0.15, "robust_eval_radius": 0.15, "policy_method": "distance"},
        claims=(Claim("robust_gain", "≥", 40.0, "Drag R′ to 0 and the Distance IBE policy's robust value "
                                                "drops by {value}."),),
    ),
    "hand_drawn_lake": Scenario(
        "A hand-drawn lake",
        "A 6 × 6 lake drawn by hand (edit it in the sidebar): on Policy see how the arrows route around "
        "the holes.",
        {"param_desc": "SFFHFF\nFHFFFH\nFFFHFF\nHFFFFF\nFFHFHF\nPFFFFG", "n": 1000},
        claims=_gap(4.5, 0.6),
    ),
    "stronger_push": Scenario(
        "A ten times stronger push (gymnasium's CartPole)",
        "CartPole simulated from gymnasium's own dynamics, the target's push 10 N → 100 N: each push now "
        f"throws the cart and pole much further, so the best action changes in many cells; n = {PHYSICS_N:,}.",
        {"env": "cart_pole_physics", "param_target_length": 0.5, "param_target_force_mag": 100.0,
         "n": PHYSICS_N},
        claims=(_changed(0.25), *_gap(0.3, 0.85)),
    ),
    "stronger_motor": Scenario(
        "A motor that can lift the bob (gymnasium's Pendulum)",
        "Pendulum simulated from gymnasium's dynamics, the target's maximum torque 2 → 12 N m, more than the "
        "bob's weight can resist (m g l = 10 N m): the target can lift the bob straight up where the source "
        f"must swing it; n = {PHYSICS_N:,}.",
        {"env": "pendulum_physics", "param_target_m": 1.0, "param_target_max_torque": 12.0, "n": PHYSICS_N},
        claims=(_changed(0.25), *_gap(2.5, 0.85)),
    ),
    "heavier_link": Scenario(
        "A lower link four times heavier (gymnasium's Acrobot)",
        "Acrobot simulated from gymnasium's dynamics, the target's lower link 1 → 4 kg: the same torque "
        f"swings it differently; n = {PHYSICS_N:,}.",
        {"env": "acrobot_physics", "param_target_link_mass_2": 4.0, "n": PHYSICS_N},
        claims=(_changed(0.4), *_gap(0.4, 0.85)),
    ),
    "stronger_engine": Scenario(
        "An engine that climbs the hill (gymnasium's MountainCar)",
        "MountainCar simulated from gymnasium's dynamics, the target's engine force 0.001 → 0.003, more than "
        "the slope's pull (at most 0.0025): the target can drive straight up where the source must rock back "
        f"and forth; γ = 0.99 so the flag is within the horizon; n = {PHYSICS_N:,}.",
        {"env": "mountain_car_physics", "param_target_force": 0.003, "param_gamma": 0.99, "n": PHYSICS_N},
        claims=(_changed(0.25), *_gap(2.0, 0.85)),
    ),
    "heavier_pole": Scenario(
        "Nothing to adapt: a heavier pole (gymnasium's CartPole)",
        "CartPole with the target's pole five times heavier (0.1 → 0.5 kg). The best action is the same as "
        "the source's almost everywhere, so there is nothing to adapt and IBE cannot "
        "help: 500 samples only add noise.",
        {"env": "cart_pole_physics", "param_target_length": 0.5, "param_target_masspole": 0.5},
        claims=(Claim("changed_actions", "≤", 0.01, "The target's best action differs from the source's in "
                                                    "{value} of the states;"),
                Claim("source_loss", "≤", 0.005, "on Policy the source-optimal plan trails the target "
                                                 "optimum by {value},"),
                Claim("loss", "≥", 0.3, "and Density IBE (local) ends {value} below the source plan.")),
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
