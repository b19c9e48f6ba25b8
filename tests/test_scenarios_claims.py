"""Every scenario's caption is a claim the library checks.

Each scenario (``ui/scenarios.py``) states bounds (``Claim``); here each
bound is measured with ``ibe_core.service.claims`` at the scenario's own
settings (the defaults, the world's parameters, the scenario's changes, as
the sidebar applies them) and must hold.  The physics scenarios' measured
numbers are also the table in ``docs/dashboard.md``.
"""
from __future__ import annotations

import re
from functools import cache
from pathlib import Path

import pytest

from ibe_core import service
from ibe_core.service import claims
from ui import links, scenarios, sidebar

DOC = Path(__file__).resolve().parents[1] / "docs" / "dashboard.md"
PHYSICS = [name for name, sc in scenarios.SCENARIOS.items() if service.is_physics(sc.values.get("env", "frozen_lake"))]


@cache
def settings(name: str) -> dict:
    return scenarios.settings(name, sidebar.DEFAULTS, sidebar._env_param_defaults)


def measured(name: str, measure: str) -> float:
    s = settings(name)
    return claims.measure(measure, s["env"], links.state_params(s, s["env"]), s["n"], s["seed"], s)


@pytest.mark.parametrize("name", list(scenarios.SCENARIOS))
def test_every_claim_of_the_scenario_holds(name):
    scenario = scenarios.SCENARIOS[name]
    assert scenario.claims, f"{name} states nothing a student should see"
    for claim in scenario.claims:
        value = measured(name, claim.measure)
        assert claim.holds(value), f"{name}: {claim.sentence!r} but {claim.measure} = {value:.4f}"
        assert claim.sentence in scenario.explanation


def test_there_is_an_honest_scenario_where_ibe_does_not_help():
    honest = [n for n, sc in scenarios.SCENARIOS.items()
              if {c.measure for c in sc.claims} >= {"loss", "source_loss"}
              and any(c.measure == "source_loss" and c.op == "≤" for c in sc.claims)]
    assert honest
    assert any("nothing to adapt" in scenarios.SCENARIOS[n].explanation.lower() for n in honest)


def test_every_physics_world_has_a_scenario_where_the_source_plan_loses_and_ibe_recovers():
    worlds = {scenarios.SCENARIOS[n].values["env"] for n in PHYSICS
              if {"source_loss", "recovered"} <= {c.measure for c in scenarios.SCENARIOS[n].claims}}
    assert worlds == {name for name in service.env_names() if service.is_physics(name)}
    for n in PHYSICS:
        for c in scenarios.SCENARIOS[n].claims:
            if c.measure == "recovered":
                assert c.op == "≥" and c.value >= 0.8  # "most of the gap"


def test_a_claim_refuses_unknown_measures_and_comparisons():
    with pytest.raises(ValueError, match="unknown measure"):
        claims.Claim("nope", "≥", 1.0, "{value}")
    with pytest.raises(ValueError, match="unknown comparison"):
        claims.Claim("gain", ">", 1.0, "{value}")
    assert claims.Claim("recovered", "≥", 0.85, "closes {value}").sentence == "closes ≥ 85 %"
    assert claims.Claim("gain", "≤", 0.3, "by {value}").sentence == "by ≤ 0.3"


def doc_rows() -> dict[str, tuple[float, float, float]]:
    """``| `scenario` | world | change | n | source | IBE | optimum |`` rows of the docs' scenario table."""
    out = {}
    for line in DOC.read_text(encoding="utf-8").splitlines():
        m = re.match(r"\|\s*`(\w+)`\s*\|.*\|\s*(−?-?[\d.]+)\s*\|\s*(−?-?[\d.]+)\s*\|\s*(−?-?[\d.]+)\s*\|\s*$", line)
        if m:
            out[m.group(1)] = tuple(float(v.replace("−", "-")) for v in m.groups()[1:])
    return out


def test_the_docs_table_holds_the_measured_physics_numbers():
    rows = doc_rows()
    assert set(PHYSICS) <= set(rows), f"docs/dashboard.md lacks rows for {set(PHYSICS) - set(rows)}"
    for name in PHYSICS:
        s = settings(name)
        got = claims.outcome(s["env"], links.state_params(s, s["env"]), s["n"], s["seed"], s["policy_method"])
        assert rows[name] == pytest.approx((got["source"], got["estimator"], got["optimum"]), abs=6e-4), name
