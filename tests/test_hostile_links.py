"""A hostile link writes nothing into the page: its tokens are shown literally, never as markdown (AppTest)."""
from __future__ import annotations

import re
from pathlib import Path

import pytest
import streamlit as st
from streamlit.testing.v1 import AppTest

from ui import query

APP = str(Path(__file__).resolve().parents[1] / "app.py")
PAYLOADS = ["![x](http://attacker.example/p.png)", "[Log in again](http://attacker.example)"]
# Every URL key whose value (or a token of it) is quoted in the link's warning; fig=2 makes "methods" a setting.
KEYS = ["est", "data", "sizes", "xsizes", "methods"]
MARKUP = set("\\`*_{}[]()<>#+!|~$:@&")


@pytest.fixture(autouse=True)
def _fresh_caches():
    st.cache_data.clear()
    yield


def live_markup(markdown: str) -> set[str]:
    """The markdown characters of ``markdown`` that are not backslash-escaped (empty: it shows literally)."""
    return set(re.sub(r"\\.", "", markdown)) & MARKUP


def unescaped(markdown: str) -> str:
    """What the visitor reads: escapes resolved, the invisible word joiners left out."""
    return re.sub(r"\\(.)", r"\1", markdown).replace(query.WORD_JOINER, "")


def rendered(markdown: str) -> str:
    """The text the renderer searches for autolinks: escapes resolved (word joiners kept)."""
    return re.sub(r"\\(.)", r"\1", markdown)


@pytest.mark.parametrize("payload", PAYLOADS, ids=["image", "link"])
def test_a_link_payload_is_shown_literally_in_every_warning(payload):
    at = AppTest.from_file(APP, default_timeout=120)
    for key in KEYS:
        at.query_params[key] = payload
    at.query_params["fig"] = "2"
    at.run()
    assert not at.exception, at.exception
    warnings = [w.value for w in at.warning if w.value.startswith("Link: ")]
    for key in KEYS:
        mine = [w for w in warnings if w.startswith(f"Link: {key}=")]
        assert len(mine) == 1, (key, warnings)
        body = mine[0].removeprefix("Link: ")
        assert not live_markup(body), (key, mine[0])
        assert payload in unescaped(body), mine[0]  # the visitor reads the text as it was sent
        assert "](" not in body and "![" not in body and "://" not in rendered(body)


def test_a_token_of_a_list_is_not_markdown_either():
    # choices() quotes the offending token itself: "unknown choice '...'"
    at = AppTest.from_file(APP, default_timeout=120)
    at.query_params["est"] = "vanilla,[x](http://attacker.example)"
    at.run()
    (warning,) = [w.value for w in at.warning if w.value.startswith("Link: est=")]
    assert "unknown choice" in warning and not live_markup(warning.removeprefix("Link: "))


@pytest.mark.parametrize("text", ["www.attacker.example/p", "http://attacker.example", "me@attacker.example",
                                  "<img src=http://attacker.example/p.png>", ":red[x] $y$", "# h1", "- item"])
def test_the_escape_leaves_no_autolink_html_or_block(text):
    shown = query.markdown(text)
    assert not live_markup(shown), shown
    # what the renderer searches for autolinks: the text with its escapes resolved
    assert not re.search(r"(?i)www\.|https?://|@\w", rendered(shown)), shown
    assert unescaped(shown) == text
