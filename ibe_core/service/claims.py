"""What a teaching scenario promises, as numbers the library computes.

A scenario's caption states what a student should see, with a bound
("Density IBE beats the source plan by ≥ 0.15 on the target").  Each such
sentence is a :class:`Claim`: a measured quantity (a name of
:data:`MEASURES`), a comparison and the bound.  :func:`measure` computes the
quantity from the same service calls the pages make, at the scenario's
settings, so a test can check every caption against the library.

Measures (all at the settings' environment, parameters, ``n`` and ``seed``; the
Policy page's numbers are state averages of values on the true target):

- ``mean_tv`` -- mean TV(Ps, Pt) over the pairs (Environment page);
- ``source_loss`` -- target-optimal minus source-optimal plan (Policy page);
- ``gain`` -- the Policy page's estimator (``policy_method``) minus the source plan;
- ``loss`` -- the source plan minus that estimator (where estimating only adds noise);
- ``recovered`` -- ``gain / source_loss``, the share of the gap the estimator closes;
- ``changed_actions`` -- share of states where the target-optimal action differs from the source-optimal one;
- ``inside_share`` -- share of pairs whose target satisfies the Side information page's side information;
- ``excess_tv`` -- mean TV error of that page's constrained estimate minus the vanilla estimate's;
- ``robust_gain`` -- robust value (ball of radius R around the target) of the estimator's policy
  trained at R′ minus the same estimator's policy trained at R′ = 0 (Robust page).
"""
from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np

from ibe_core.service.params import Params, method_label, problem
from ibe_core.service.policy import policy_view, robust_view
from ibe_core.service.side_information import side_info_view
from ibe_core.theory import tv_per_pair

#: Measures that are shares (shown as percentages in a caption).
SHARES = ("recovered", "changed_actions", "inside_share")
OPS = {"≥": lambda x, v: x >= v, "≤": lambda x, v: x <= v}


@dataclass(frozen=True)
class Claim:
    """``measure op value``, said in ``text`` (``{value}`` is replaced by the bound, as written)."""

    measure: str
    op: str
    value: float
    text: str

    def __post_init__(self) -> None:
        if self.measure not in MEASURES:
            raise ValueError(f"unknown measure {self.measure!r}; choose one of {', '.join(MEASURES)}")
        if self.op not in OPS:
            raise ValueError(f"unknown comparison {self.op!r}; choose one of {', '.join(OPS)}")

    @property
    def sentence(self) -> str:
        """``text`` with the bound: ``≥ 0.3``, or ``≥ 85 %`` for a share (:data:`SHARES`)."""
        bound = f"{self.value * 100:g} %" if self.measure in SHARES else f"{self.value:g}"
        return self.text.format(value=f"{self.op} {bound}")

    def holds(self, measured: float) -> bool:
        return bool(OPS[self.op](measured, self.value))


def _policy(env: str, params: Params, n: int, seed: int, settings: Mapping) -> tuple[float, float, float]:
    """(estimator, target-optimal, source-optimal) target performance, as the Policy page shows them."""
    view = policy_view(env, params, str(settings["policy_method"]), n, seed)
    est, best, source = (p["performance"] for p in view["panels"].values())
    return est, best, source


def _mean_tv(env, params, n, seed, settings) -> float:
    prob = problem(env, params)
    return float(tv_per_pair(prob.source.P, prob.target.P).mean())


def _source_loss(env, params, n, seed, settings) -> float:
    _, best, source = _policy(env, params, n, seed, settings)
    return best - source


def _gain(env, params, n, seed, settings) -> float:
    est, _, source = _policy(env, params, n, seed, settings)
    return est - source


def _loss(env, params, n, seed, settings) -> float:
    return -_gain(env, params, n, seed, settings)


def _recovered(env, params, n, seed, settings) -> float:
    est, best, source = _policy(env, params, n, seed, settings)
    return (est - source) / (best - source) if best - source > 1e-12 else float("nan")


def _changed_actions(env, params, n, seed, settings) -> float:
    panels = list(policy_view(env, params, str(settings["policy_method"]), n, seed)["panels"].values())
    return float(np.mean(panels[1]["policy"] != panels[2]["policy"]))


def _side_info(env, params, n, seed, settings) -> dict:
    mode = str(settings["si_mode"])
    amount = float(settings["si_slack"] if mode == "loosened" else settings["si_factor"] if mode == "mis-specified"
                   else 0.0)
    return side_info_view(env, params, str(settings["si_kind"]), str(settings["si_feature_map"]), mode, amount,
                          n, seed, int(settings["pair_state"]), int(settings["pair_action"]))


def _inside_share(env, params, n, seed, settings) -> float:
    return _side_info(env, params, n, seed, settings)["inside_share"]


def _excess_tv(env, params, n, seed, settings) -> float:
    view = _side_info(env, params, n, seed, settings)
    return view["mean_tv_constrained"] - view["mean_tv_vanilla"]


def _robust_gain(env, params, n, seed, settings) -> float:
    label = method_label(str(settings["policy_method"]))
    r_eval = float(settings["robust_eval_radius"])

    def value(r_train: float) -> float:
        rows = robust_view(env, params, n, seed, r_train, r_eval)
        return float(rows.loc[rows["policy"] == label, "value"].iloc[0])

    return value(float(settings["robust_train_radius"])) - value(0.0)


MEASURES: dict[str, Callable[..., float]] = {
    "mean_tv": _mean_tv,
    "source_loss": _source_loss,
    "gain": _gain,
    "loss": _loss,
    "recovered": _recovered,
    "changed_actions": _changed_actions,
    "inside_share": _inside_share,
    "excess_tv": _excess_tv,
    "robust_gain": _robust_gain,
}


def measure(name: str, env: str, params: Params, n: int, seed: int, settings: Mapping) -> float:
    """The quantity ``name`` of :data:`MEASURES` at these settings (``settings``: the page controls it reads)."""
    if name not in MEASURES:
        raise ValueError(f"unknown measure {name!r}; choose one of {', '.join(MEASURES)}")
    return float(MEASURES[name](env, params, int(n), int(seed), settings))


def outcome(env: str, params: Params, n: int, seed: int, method: str) -> dict[str, float]:
    """Target performance of the source-optimal plan, the estimator's plan and the target optimum (Policy page)."""
    est, best, source = _policy(env, params, int(n), int(seed), {"policy_method": method})
    return {"source": source, "estimator": est, "optimum": best}
