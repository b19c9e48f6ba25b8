"""The fidelity doc is generated: its claims as code, and the quick table the same everywhere.

The slow tests regenerate ``docs/fidelity_quick.md`` with ``python -m
ibe_core fidelity --quick`` (no cache) and compare it with the committed
file, byte for byte: as it is, with two BLAS threads and two worker
processes, and with the compiled kernels off on one BLAS thread.  A change
that moves a number fails here until the doc is regenerated.
"""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ibe_core import cli, envs, theory
from ibe_core.experiments import fidelity

ROOT = Path(__file__).resolve().parents[1]
QUICK_DOC = ROOT / "docs" / "fidelity_quick.md"


def test_plans_cover_the_papers_grid():
    for n in (1, 5, 10, 50, 100, 150, 10000):
        assert n in fidelity.FULL.sizes
    # the classic-control sweeps stop at 5000 (the doc says so): a subset of the grid, 10 to 5000
    assert set(fidelity.FULL.control_sizes) <= set(fidelity.FULL.sizes)
    assert min(fidelity.FULL.control_sizes) == 10 and max(fidelity.FULL.control_sizes) == 5000
    assert fidelity.FULL.runs == 20
    assert fidelity.QUICK.doc_name == "fidelity_quick.md" and fidelity.FULL.doc_name == "fidelity.md"
    assert set(fidelity.QUICK.sizes) <= set(fidelity.FULL.sizes)


def test_training_errors_within_the_scaled_bound():
    rows = fidelity.training_errors("cliff_walking", [10, 200], 2, 0.1)
    assert len(rows) == 2 * 2 * len(fidelity.ESTIMATORS) * 2
    assert (rows["error"] <= rows["bound"] + 1e-9).all()
    prob = envs.make("cliff_walking")
    np.testing.assert_allclose(rows["bound"], prob.gamma * theory.reward_span(prob.R) * rows["paper_bound"])


def test_cramer_rao_check():
    c = fidelity._crb_check()
    assert c["regular_diff"] < 1e-12 and c["moment_diff"] < 1e-12 and c["eq8"]
    assert 0 < c["printed_off"] <= c["entries"]
    assert c["trace_ratio_max"] <= 1.0 + 1e-12


def test_fim_priors_second_prior_binds_less():
    rows = fidelity.fim_rows(sizes=[1, 10], priors=fidelity.fim_second_priors())
    by = rows.pivot(index="n", columns="prior", values="trace")
    assert (by["with prior"] > by[fidelity.LOOSE_NAME]).all()
    assert (by[fidelity.LOOSE_NAME] > by["without prior"]).all()


def test_acrobot_boundary_states_are_counted():
    assert fidelity.acrobot_boundary_states() == 12


def test_helpers():
    assert fidelity.f2(-1.234) == "−1.23"
    assert fidelity.verdict([True, True]) == "agrees"
    assert fidelity.verdict([True, False]) == "partly"
    assert fidelity.verdict([False]) == "disagrees"
    import pandas as pd

    assert fidelity.sizes_where(pd.Series({10: True, 100: False})) == "n = 10"
    assert fidelity.sizes_where(pd.Series({10: True})) == "every n"
    assert fidelity.sizes_where(pd.Series({10: False})) == "no n"


def test_cli_refuses_an_empty_cache(capsys):
    assert cli.main(["fidelity", "--quick", "--cache", " "]) == 2
    assert "--cache is empty" in capsys.readouterr().err


def test_committed_quick_doc_has_every_claim():
    text = QUICK_DOC.read_text(encoding="utf-8")
    for key in ("Thm 1", "Thm 3", "Thm 4", "Thm 5", "Fig. 11", "Figs 7, 8", "Fig. 4", "Sec. 5"):
        assert key in text
    assert text.count("\n| ") > len(fidelity.CLAIMS)
    assert "/work/" not in text and "/tmp/" not in text


def _generate(tmp_path: Path, extra_env: dict, jobs: int) -> str:
    env = {**os.environ, "PYTHONPATH": str(ROOT), **extra_env}
    subprocess.run([sys.executable, "-m", "ibe_core", "fidelity", "--quick", "--no-cache", "--quiet",
                    "--out", str(tmp_path), "--jobs", str(jobs)], env=env, check=True, cwd=tmp_path,
                   capture_output=True, text=True)
    return (tmp_path / "fidelity_quick.md").read_text(encoding="utf-8")


@pytest.mark.slow
def test_quick_doc_is_regenerated_identically(tmp_path):
    before = os.times()
    text = _generate(tmp_path, {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}, 1)
    after = os.times()
    cpu = (after.children_user + after.children_system) - (before.children_user + before.children_system)
    assert cpu < 300, f"the quick run took {cpu:.0f} s of CPU; it must stay under 5 minutes"
    assert text == QUICK_DOC.read_text(encoding="utf-8"), (
        "docs/fidelity_quick.md is stale: run 'python -m ibe_core fidelity --quick' and commit it")


@pytest.mark.slow
@pytest.mark.parametrize("extra_env, jobs", [
    ({"OMP_NUM_THREADS": "2", "OPENBLAS_NUM_THREADS": "2", "MKL_NUM_THREADS": "2"}, 2),
    ({"IBE_LAB_NO_JIT": "1", "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}, 1),
], ids=["two-blas-threads-two-jobs", "no-jit-one-thread"])
def test_quick_doc_same_on_threads_jobs_and_without_jit(tmp_path, extra_env, jobs):
    text = _generate(tmp_path, extra_env, jobs)
    assert text == QUICK_DOC.read_text(encoding="utf-8")


def test_the_timing_sentence_states_only_what_was_measured(tmp_path):
    one = fidelity.timing_sentence(600.0, 540.0, 1, 0)
    assert "10.0 minutes of wall time and 9.0 minutes of CPU" in one and "`--jobs 1`, an empty cache" in one
    two = fidelity.timing_sentence(300.0, 20.0, 2, None)
    assert "of CPU" not in two and "`--jobs 2`, no cache" in two  # (the workers' CPU is not this process's)
    (tmp_path / "ab").mkdir()
    (tmp_path / "ab" / "cell.json").write_text("{}")
    assert fidelity._cells_in(tmp_path) == 1 and fidelity._cells_in(None) is None
    assert fidelity._cells_in(tmp_path / "missing") == 0
