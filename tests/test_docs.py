"""The examples a reader copies run: the README's and the docs' Python blocks, and every docstring example."""
from __future__ import annotations

import doctest
import importlib
import pkgutil
import re
from pathlib import Path

import pytest

import ibe_core

ROOT = Path(__file__).resolve().parents[1]
# Documents whose Python blocks form a runnable script, top to bottom.
DOCUMENTS = ["README.md", "docs/library.md"]


def python_blocks(path: Path) -> list[str]:
    return re.findall(r"^```python\n(.*?)^```", path.read_text(encoding="utf-8"), flags=re.S | re.M)


def test_the_readme_has_the_library_in_ten_lines():
    assert any("planning.solve" in block for block in python_blocks(ROOT / "README.md"))


@pytest.mark.parametrize("document", DOCUMENTS)
def test_python_blocks_run(document, capsys):
    namespace: dict = {}
    for i, block in enumerate(python_blocks(ROOT / document)):
        exec(compile(block, f"{document} block {i + 1}", "exec"), namespace)


def _modules() -> list[str]:
    names = ["ibe_core"]
    for info in pkgutil.walk_packages(ibe_core.__path__, "ibe_core."):
        if not info.name.endswith("__main__"):
            names.append(info.name)
    return names


def _examples(name: str) -> list[doctest.DocTest]:
    module = importlib.import_module(name)
    return [t for t in doctest.DocTestFinder().find(module, name) if t.examples]


WITH_EXAMPLES = [name for name in _modules() if _examples(name)]


def test_the_solvers_carry_examples():
    names = {t.name for m in WITH_EXAMPLES for t in _examples(m)}
    assert {"ibe_core.planning.solve", "ibe_core.estimation.estimate"} <= names


@pytest.mark.parametrize("name", WITH_EXAMPLES)
def test_docstring_examples_run(name):
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    for test in _examples(name):
        runner.run(test)
    assert runner.failures == 0, f"{runner.failures} docstring example(s) of {name} failed (output above)"


_SUPERSCRIPTS = str.maketrans("⁰¹²³⁴⁵⁶⁷⁸⁹", "0123456789")


def _table_value(text: str) -> float:
    """The number a limits-table cell states: ``2²⁷ = 134,217,728 (1 GiB of float64)``, ``10⁷``, ``2⁶³ − 1``."""
    text = re.sub(r"\(.*?\)", "", text).split("=")[-1]
    text = re.sub(r"\s*(bytes|[KMG]iB)\s*$", "", text.strip()).replace(",", "").replace("−", "-")
    text = re.sub(r"(\d+)([⁰¹²³⁴⁵⁶⁷⁸⁹]+)", lambda m: f"{m[1]}**{m[2].translate(_SUPERSCRIPTS)}", text)
    if not re.fullmatch(r"[\d.e+\-* ]+", text):
        raise ValueError(f"not a number: {text!r}")
    return float(eval(text))  # (digits, powers and signs only: checked just above)


def test_the_limits_doc_states_every_limit_with_its_value():
    from ibe_core import limits

    rows = re.findall(r"^\| `([A-Z_]+)`(?:, `([A-Z_]+)`)? \| ([^|]+) \|", (ROOT / "docs/limits.md").read_text(
        encoding="utf-8"), flags=re.M)
    stated = {}
    for first, second, value in rows:
        if second:  # "5,000 and 100", "1e-150, 1e150"
            values = re.split(r" and |, (?=\d)", value.strip())
            stated[first], stated[second] = (_table_value(v) for v in values)
        else:
            stated[first] = _table_value(value)
    names = {n for n in dir(limits) if n.isupper() and n not in ("MEMORY_BYTES", "MAX_ARRAY_BYTES")}
    assert names <= set(stated), f"docs/limits.md does not list {sorted(names - set(stated))}"
    for name in names:
        assert stated[name] == pytest.approx(float(getattr(limits, name))), (name, stated[name])
