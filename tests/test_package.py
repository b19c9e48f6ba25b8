"""The package: pyproject.toml, its console script ``ibe-lab`` and the requirements."""
from __future__ import annotations

import importlib
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name
from packaging.version import Version

from ibe_core import cli

ROOT = Path(__file__).resolve().parents[1]


def pyproject() -> dict:
    return tomllib.loads((ROOT / "pyproject.toml").read_text())


def run(*command) -> subprocess.CompletedProcess:
    return subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=120)


def test_console_script_points_at_the_cli():
    target = pyproject()["project"]["scripts"]["ibe-lab"]
    module, func = target.split(":")
    assert getattr(importlib.import_module(module), func) is cli.main


def _ranges(lines) -> dict[str, Requirement]:
    reqs = [Requirement(line) for line in lines if line.strip() and not line.lstrip().startswith("#")]
    return {canonicalize_name(r.name): r for r in reqs}


def test_the_ranges_are_the_same_in_pyproject_and_requirements_in():
    project = pyproject()["project"]
    declared = _ranges(project["dependencies"] + project["optional-dependencies"]["test"])
    listed = _ranges((ROOT / "requirements.in").read_text().splitlines())
    assert {k: str(r) for k, r in declared.items()} == {k: str(r) for k, r in listed.items()}


def test_the_lock_pins_every_requirement_within_its_range():
    pins = {}
    for line in (ROOT / "requirements.txt").read_text().splitlines():
        if line.strip() and not line.startswith("#"):
            name, _, version = line.partition("==")
            assert version and ";" not in version, f"requirements.txt line {line!r} is not an exact pin"
            pins[canonicalize_name(name)] = Version(version)
    for name, requirement in _ranges((ROOT / "requirements.in").read_text().splitlines()).items():
        assert name in pins, f"{name} is required but not locked"
        assert requirement.specifier.contains(pins[name]), f"{name}=={pins[name]} is outside {requirement}"


def test_methods_through_python_m_and_the_console_script():
    listed = run(sys.executable, "-m", "ibe_core", "methods")
    assert listed.returncode == 0 and "density_local" in listed.stdout
    script = shutil.which("ibe-lab")
    if script is None:
        pytest.skip("ibe-lab is not installed here (pip install -e . installs it)")
    same = run(script, "methods")
    assert same.returncode == 0 and same.stdout == listed.stdout


def test_app_command_runs_streamlit_on_the_checkouts_app(capsys):
    assert cli.main(["app", "--dry-run", "--port", "8600"]) == 0
    out = capsys.readouterr().out.split()
    assert out[1:4] == ["-m", "streamlit", "run"] and Path(out[4]) == ROOT / "app.py"
    assert out[5:] == ["--server.port", "8600"]
