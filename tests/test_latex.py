"""Every LaTeX string the app renders is free of control characters.

A non-raw ``"\\frac"`` is a form feed followed by ``rac``: KaTeX then shows the formula as red source.
Two checks: every string constant in the app's source that looks like LaTeX (static, after Python has
read the escapes), and the formulas the Robust page actually renders for its KL and χ² balls.
"""
from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest
from test_app import assert_fine, start

ROOT = Path(__file__).resolve().parents[1]
SOURCES = sorted([ROOT / "app.py", *(ROOT / "ui").glob("*.py"), *(ROOT / "pages").glob("*.py"),
                  *(ROOT / "ibe_core" / "figures").glob("*.py"), *(ROOT / "ibe_core" / "service").glob("*.py")])
# A TeX command, or what a TeX command becomes when Python reads its backslash as an escape.
LATEX_HINT = re.compile(r"\\[A-Za-z]|[\x07\x08\x0b\x0c]" r"(?:rac|eta|ilde|ext|ar|mathrm|egin|au|heta|imes)")
CONTROL = re.compile(r"[\x00-\x08\x0b-\x1f\x7f]")


def strings(path: Path):
    """(line, text) of every string constant, including the literal parts of f-strings."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Constant) and isinstance(node.value, str):
            yield node.lineno, node.value


def test_the_sources_are_free_of_raw_control_characters():
    bad = []
    for p in SOURCES:
        text = p.read_text(encoding="utf-8")  # not splitlines(): it splits at a form feed
        bad += [f"{p.relative_to(ROOT)}:{text.count(chr(10), 0, m.start()) + 1}" for m in CONTROL.finditer(text)]
    assert not bad, f"control characters in {bad}"


def test_no_latex_string_holds_a_control_character():
    bad = []
    for path in SOURCES:
        for line, text in strings(path):
            looks_latex = LATEX_HINT.search(text) or "$" in text
            if looks_latex and (CONTROL.search(text) or "\t" in text):
                bad.append(f"{path.relative_to(ROOT)}:{line}: {text[:60]!r}")
    assert not bad, "LaTeX with control characters (a non-raw string?):\n" + "\n".join(bad)


@pytest.mark.parametrize("uncertainty", ["kl", "chi2"])
def test_the_robust_page_renders_the_ball_formula_cleanly(uncertainty):
    at = start("robust", n=60, robust_uncertainty=uncertainty)
    assert_fine(at)
    formulas = [e.value for e in at.latex]
    ball = [f for f in formulas if "mathcal P_r" in f]
    assert ball, formulas
    assert r"\frac" in ball[0]
    for f in formulas:
        assert not CONTROL.search(f) and "\t" not in f, repr(f)
