"""The query-string codec (``ui.query``): round trips, compactness, and hostile input that never raises."""
from __future__ import annotations

import re
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from ui import query

FIELDS = [
    query.choice("env", "env", ["frozen_lake", "taxi"]),
    query.integer("n", "n", 1, 1000),
    query.number("reval", "robust_eval_radius", 0.0, 0.5),
    query.number("alpha", "param_alpha"),
    query.flag("slip", "param_slip"),
    query.choices("est", "est_methods", ["vanilla", "distance", "moment"]),
    query.choices("sizes", "est_sizes", [10, 100, 1000]),
    query.choice("crb", "crb_n", [1, 10, 100]),
    query.grid_map("map", "param_desc"),
]
DEFAULTS = {"env": "frozen_lake", "n": 500, "robust_eval_radius": 0.1, "param_alpha": 0.7, "param_slip": False,
            "est_methods": ["vanilla"], "est_sizes": [10, 100], "crb_n": 100, "param_desc": "SF\nFG"}


def test_the_codec_is_pure():
    source = Path(query.__file__).read_text()
    assert "import streamlit" not in source and "ibe_core" not in source


def test_defaults_give_an_empty_query():
    assert query.encode(DEFAULTS, DEFAULTS, FIELDS) == {}


def test_only_changed_values_are_written_readably():
    values = dict(DEFAULTS, env="taxi", robust_eval_radius=0.2, est_methods=["distance", "moment"],
                  param_desc="SFH\nFFG")
    assert query.encode(values, DEFAULTS, FIELDS) == {"env": "taxi", "reval": "0.2", "est": "distance,moment",
                                                      "map": "SFH/FFG"}


@given(n=st.integers(1, 1000), r=st.floats(0.0, 0.5), alpha=st.floats(-1e6, 1e6), slip=st.booleans(),
       est=st.lists(st.sampled_from(["vanilla", "distance", "moment"]), unique=True),
       sizes=st.lists(st.sampled_from([10, 100, 1000]), unique=True), crb=st.sampled_from([1, 10, 100]),
       rows=st.integers(1, 30), cols=st.integers(1, 30), env=st.sampled_from(["frozen_lake", "taxi"]))
def test_round_trip_gives_back_every_value(n, r, alpha, slip, est, sizes, crb, rows, cols, env):
    values = {"env": env, "n": n, "robust_eval_radius": r, "param_alpha": alpha, "param_slip": slip,
              "est_methods": est, "est_sizes": sizes, "crb_n": crb,
              "param_desc": "\n".join("S" + "F" * (cols - 1) for _ in range(rows))}
    encoded = query.encode(values, DEFAULTS, FIELDS)
    decoded, warnings = query.decode(encoded, FIELDS)
    assert warnings == []
    assert {**{k: v for k, v in DEFAULTS.items() if k not in decoded}, **decoded} == values


@pytest.mark.parametrize("key, text, fragment", [
    ("n", "abc", "n=abc: not an integer"),
    ("n", "0", "n=0: out of range"),
    ("n", "1e3", "not an integer"),
    ("reval", "nan", "reval=nan: not a finite number"),
    ("reval", "0.9", "out of range (allowed: a number from 0 to 0.5)"),
    ("alpha", "inf", "not a finite number"),
    ("slip", "yes", "not 0 or 1"),
    ("env", "mars", "env=mars: not one of the choices (allowed: one of frozen_lake, taxi)"),
    ("est", "vanilla,vanilla", "repeated"),
    ("est", "vanilla,magic", "unknown choice 'magic'"),
    ("crb", "7", "not one of the choices"),
    ("map", "SF/F", "equal length"),
    ("map", "SF//FG", "non-empty"),
    ("map", "S<F", "letters and digits"),
    ("map", "/".join(["F" * 31] * 2), "larger than 30 x 30"),
])
def test_a_bad_value_is_named_and_left_out(key, text, fragment):
    values, warnings = query.decode({key: text}, FIELDS)
    assert values == {}
    assert len(warnings) == 1 and fragment in warnings[0], warnings
    assert warnings[0].endswith(f"{key} keeps its default")


def test_unknown_keys_are_named_but_known_ones_of_another_step_are_not():
    values, warnings = query.decode({"zzz": "1", "other": "2", "n": "3"}, FIELDS, known={"other"})
    assert values == {"n": 3}
    assert warnings == ["zzz is not a setting of this dashboard; ignored"]


def test_hostile_text_is_shortened_and_cannot_format_the_warning():
    _, warnings = query.decode({"**[x](javascript:alert(1))**" * 5: "1", "env": "<b>" + "x" * 5000}, FIELDS)
    assert len(warnings) == 2
    shown = [query.markdown(w) for w in warnings]
    assert all("**" not in w and "[x](" not in w and "<b>" not in w for w in shown)
    assert all(len(w) < 400 and "\n" not in w for w in warnings)


# remark-gfm's autolink literals, matched on the rendered text (escapes already resolved)
GFM_AUTOLINK = re.compile(r"(?i)(https?://|www(?=\.))[-.\w]+|[-.\w+]+@[-\w]+(\.[-\w]+)+")


@pytest.mark.parametrize("text", ["![x](http://attacker/p.png)", "[Log in again](http://attacker)",
                                  "http://attacker", "www.attacker.example", "me@attacker.example",
                                  "<img src=x>", ":red[x] :material/home: $x$", "- a\n# b", "1. c", "&lt;"])
def test_markdown_leaves_no_live_markup(text):
    shown = query.markdown(text)
    bare = re.sub(r"\\.", "", shown)  # what is left once every backslash escape is taken out
    assert not set(bare) & set("\\`*_{}[]()<>#+!|~$:@&"), shown
    assert not re.search(r"(?i)www\.", shown) and not re.match(r"[-=]|\d+\.", shown) and "\n" not in shown
    rendered = re.sub(r"\\(.)", r"\1", shown)  # the text the renderer searches for autolinks
    assert not GFM_AUTOLINK.search(rendered), rendered
    # Escapes and invisible word joiners only: the text reads the same once they are undone.
    assert rendered.replace(query.WORD_JOINER, "") == " ".join(text.split())


@given(st.dictionaries(st.text(max_size=20), st.text(max_size=60), max_size=8))
def test_any_query_decodes_without_raising(raw):
    values, warnings = query.decode(raw, FIELDS)
    assert len(values) + len(warnings) == len(raw)
    by_key = {f.key: f for f in FIELDS}
    for key, value in values.items():
        # Whatever was accepted writes back to text that reads the same.
        assert by_key[key].parse(by_key[key].format(value)) == value
