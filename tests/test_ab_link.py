"""A pinned A setting travels in the shareable link: round trips on both pages, hostile pin values refused."""
from __future__ import annotations

import re

import pytest
import streamlit as st
from test_app import assert_fine, from_link, query_params, start

from ibe_core import service
from ui import pins


@pytest.fixture(autouse=True)
def _fresh_caches():
    st.cache_data.clear()
    yield


def _ab(at) -> dict[str, str]:
    return {m.label: m.value for m in at.metric if m.label.startswith(("A:", "B:"))}


def test_robust_pin_round_trip_shows_the_same_two_sets_of_metrics():
    at = start("robust", env="cliff_walking")
    at.sidebar.number_input(key="param_alpha").set_value(0.4).run()
    at.button(key="ab_robust_pin").click().run()
    at.radio(key="robust_uncertainty").set_value("chi2").run()
    at.slider(key="robust_train_radius").set_value(0.3).run()
    assert_fine(at)
    params = query_params(at)
    assert params["ra"].startswith("env:cliff_walking,") and "alpha:0.4" in params["ra"]
    again = from_link("robust", params)
    assert_fine(again)
    assert not again.warning
    assert again.session_state["ab_robust"] == at.session_state["ab_robust"]
    shown = _ab(at)
    assert set(shown) == {"A: best trained policy", "B: best trained policy"}
    assert _ab(again) == shown and shown["A: best trained policy"] != shown["B: best trained policy"]
    assert {m.label: m.value for m in again.metric} == {m.label: m.value for m in at.metric}
    at.button(key="ab_robust_unpin").click().run()
    assert "ra" not in query_params(at)


def test_policy_pin_round_trip_with_a_custom_map():
    at = start("environment")
    at.text_area(key="param_desc").set_value("SFFH\nFHFG").run()
    at.switch_page("pages/policy.py").run()
    at.button(key="ab_policy_pin").click().run()
    at.selectbox(key="policy_method").set_value("vanilla").run()
    at.sidebar.number_input(key="n").set_value(120).run()
    assert_fine(at)
    params = query_params(at)
    assert "map:SFFH/FHFG" in params["pa"] and "m:density_local" in params["pa"] and "n:500" in params["pa"]
    again = from_link("policy", params)
    assert_fine(again)
    shown = _ab(at)
    assert len(shown) == 4 and _ab(again) == shown


def test_encode_decode_are_inverse():
    params = dict(service.default_params("frozen_lake"))
    params.update(alpha=0.3, desc=service.parse_map("SFH\nFFG"))
    pin = {"env": "frozen_lake", "params": service.params_key(params), "n": 77, "seed": 5, "method": "moment",
           "R_train": 0.25, "R_eval": 0.05, "set": "kl", "delta": None}
    text = pins.encode(pin, "robust")
    assert "delta" not in text and "map:SFH/FFG" in text
    assert pins.decode(text, "robust") == pin
    assert pins.decode(pins.encode({**pin, "set": "tv", "delta": 0.1}, "robust"), "robust")["delta"] == 0.1
    policy_pin = {k: pin[k] for k in ("env", "params", "n", "seed", "method")}
    assert pins.decode(pins.encode(policy_pin, "policy"), "policy") == policy_pin


@pytest.mark.parametrize("key, value, why", [
    ("pa", "garbage", "not key:value"),
    ("pa", "env:mars,n:5,seed:0,m:vanilla", "env: not one of the choices"),
    ("pa", "env:frozen_lake,n:-5,seed:0,m:vanilla", "n: out of range"),
    ("pa", "env:frozen_lake,n:5,seed:0", "m is missing"),
    ("pa", "env:frozen_lake,n:5,seed:0,m:vanilla,x:1", "x is not an item"),
    ("pa", "env:frozen_lake,n:5,n:6,seed:0,m:vanilla", "n is repeated"),
    ("pa", "env:frozen_lake,n:5,seed:0,m:vanilla,map:SFX/FFG", "refuses the pinned parameters"),
    ("ra", "env:frozen_lake,n:5,seed:0,m:vanilla,rtrain:0.1,reval:0.1,set:l2", "set: not one of the choices"),
    ("ra", "env:frozen_lake,n:5,seed:0,m:vanilla,rtrain:9,reval:0.1,set:tv", "rtrain: out of range"),
    ("ra", "env:frozen_lake,n:5,seed:0,m:vanilla,rtrain:0.1,reval:nan,set:tv", "reval: not a finite number"),
    ("ra", "env:frozen_lake,n:5,seed:0,m:vanilla,rtrain:0.1,reval:0.1,set:tv,delta:0.7", "delta"),
])
def test_hostile_pins_are_warned_and_dropped(key, value, why):
    page = "policy" if key == "pa" else "robust"
    at = from_link(page, {key: value, "n": "300"})
    assert not at.exception
    # (the warning shows the link's text literally, markdown-escaped: compare what a visitor reads)
    warned = [re.sub(r"\\(.)", r"\1", w.value) for w in at.warning if w.value.startswith(f"Link: {key}=")]
    assert len(warned) == 1 and why in warned[0], [w.value for w in at.warning]
    assert at.session_state["n"] == 300  # the rest of the link still applies
    assert f"ab_{page}" not in at.session_state
    assert not [m for m in at.metric if m.label.startswith("A:")]
