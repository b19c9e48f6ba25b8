"""The package: pyproject.toml, its console script ``ibe-lab`` and the requirements."""
from __future__ import annotations

import importlib
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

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


def test_dependencies_match_the_requirements():
    declared = {d.split(">")[0].split("<")[0].split("[")[0] for d in pyproject()["project"]["dependencies"]}
    runtime = (ROOT / "requirements.txt").read_text().split("# Tests")[0]
    required = {line.split(">")[0].split("[")[0] for line in runtime.splitlines()
                if line and not line.startswith("#")}
    assert declared == required
    assert "gymnasium>=1.0,<2" in (ROOT / "requirements.txt").read_text()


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
