"""The command line: tiny grids end to end, outputs, help, clear errors with exit status 2."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

from ibe_core import cli, experiments

ROOT = Path(__file__).resolve().parents[1]
TINY = ["--runs", "2", "--sizes", "5,50", "--jobs", "1", "--quiet"]


def run(argv, capsys):
    code = cli.main(argv)
    out, err = capsys.readouterr()
    return code, out, err


def test_reproduce_figure_writes_csv_summary_and_html(tmp_path, capsys, figure_in_html):
    code, out, err = run(["reproduce", "--figure", "3", "--env", "frozen_lake", "--out", str(tmp_path),
                          "--no-cache", *TINY], capsys)
    assert code == 0, err
    rows = pd.read_csv(tmp_path / "fig3.csv")
    assert list(rows.columns) == list(experiments.ROW_COLUMNS)
    assert set(rows["method"]) == set(cli.FIGURES[3].methods)
    assert set(rows["setting"]) == {"nonrobust"} and sorted(set(rows["n"])) == [5, 50]
    assert len(rows) == len(cli.FIGURES[3].methods) * 2 * 2
    summary = pd.read_csv(tmp_path / "fig3_summary.csv")
    assert list(summary.columns) == list(experiments.SUMMARY_COLUMNS)
    figure = figure_in_html((tmp_path / "fig3.html").read_text())
    assert "Density IBE (local)" in {trace.get("name") for trace in figure["data"]}
    assert "Frozen Lake" in {note["text"] for note in figure["layout"]["annotations"]}  # the panel's title
    assert str(tmp_path / "fig3.csv") in out


def test_reproduce_robust_and_bound_figures(tmp_path, capsys):
    code, _, err = run(["reproduce", "--figure", "10", "--out", str(tmp_path), "--no-cache", *TINY], capsys)
    assert code == 0, err
    rows = pd.read_csv(tmp_path / "fig10.csv")
    assert set(rows["env"]) == {"frozen_lake"} and set(rows["setting"]) == {"robust"}
    assert (rows["eval_error"] <= rows["eval_bound"] + 1e-6).all()
    assert "EV error" in (tmp_path / "fig10.html").read_text()


def test_sweep_command_both_settings_with_cache_and_progress(tmp_path, capsys):
    argv = ["sweep", "--env", "frozen_lake", "--methods", "vanilla,q_learning", "--setting", "both",
            "--metric", "performance", "--param", "r_t=0.7", "--out", str(tmp_path / "o"),
            "--cache", str(tmp_path / "cache"), "--runs", "2", "--sizes", "10", "100", "--jobs", "1"]
    code, _, err = run(argv, capsys)
    assert code == 0, err
    assert "cells" in err and "16/16" in err  # progress bar on stderr
    rows = pd.read_csv(tmp_path / "o" / "sweep.csv")
    assert len(rows) == 2 * 2 * 2 * 2 and set(rows["setting"]) == {"nonrobust", "robust"}
    assert (tmp_path / "o" / "sweep.html").exists()
    assert list((tmp_path / "cache").glob("*/*.json"))
    code, _, _ = run(argv, capsys)  # second run reloads from the cache
    again = pd.read_csv(tmp_path / "o" / "sweep.csv")
    pd.testing.assert_frame_equal(rows, again)


def test_methods_command_lists_the_registry(capsys):
    code, out, _ = run(["methods"], capsys)
    assert code == 0
    for name in experiments.METHOD_NAMES:
        assert name in out
    assert "Over-conservative DRO" in out


@pytest.mark.parametrize(
    "argv, message",
    [
        (["reproduce", "--figure", "3", "--sizes", "0,10"], "sample size must be a whole number in [1, 10,000,000], got 0"),
        (["reproduce", "--figure", "3", "--env", "mars"], "unknown environment 'mars'; allowed: frozen_lake"),
        (["reproduce", "--figure", "3", "--runs", "0"], "runs must be a whole number ≥ 1, got 0"),
        (["reproduce", "--figure", "3", "--radius", "2"], "radius must be a number in [0, 1], got 2.0"),
        (["reproduce", "--figure", "3", "--env", "taxi", "--param", "r_t=3"], "r_t must be a number in [0, 1], got 3"),
        (["sweep", "--env", "taxi", "--methods", "magic"], "Unknown method 'magic'"),
        (["sweep", "--env", "taxi", "--scheduler", "nowhere"], "give a Dask scheduler address"),
    ],
)
def test_bad_values_exit_2_with_one_clear_line(argv, message, tmp_path, capsys):
    code, _, err = run([*argv, "--out", str(tmp_path), "--no-cache", "--quiet"], capsys)
    assert code == 2
    assert message in err and "Traceback" not in err
    assert err.strip().count("\n") == 0


@pytest.mark.parametrize(
    "argv, message",
    [
        (["reproduce", "--figure", "5"], "invalid choice: 5"),
        (["reproduce"], "the following arguments are required: --figure"),
        (["reproduce", "--figure", "3", "--sizes", "ten"], "is not a list of integers"),
        (["sweep", "--env", "taxi", "--param", "r_t"], "is not KEY=VALUE"),
        (["fly"], "invalid choice: 'fly'"),
    ],
)
def test_bad_syntax_is_an_argparse_error(argv, message, capsys):
    with pytest.raises(SystemExit) as info:
        cli.main(argv)
    assert info.value.code == 2
    assert message in capsys.readouterr().err


def test_out_must_be_a_directory(tmp_path, capsys):
    f = tmp_path / "file"
    f.write_text("")
    code, _, err = run(["reproduce", "--figure", "2", "--out", str(f), *TINY], capsys)
    assert code == 2 and "is not a directory" in err


def test_module_entry_point_help_and_errors():
    env = {"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"}
    help_ = subprocess.run([sys.executable, "-m", "ibe_core", "reproduce", "--help"], cwd=ROOT, env=env,
                           check=False, capture_output=True, text=True, timeout=120)
    assert help_.returncode == 0
    for word in ("--figure", "--runs", "--sizes", "--scheduler", "--jobs", "--out", "Robust target performance"):
        assert word in help_.stdout
    bad = subprocess.run([sys.executable, "-m", "ibe_core", "reproduce", "--figure", "3", "--sizes", "-4",
                          "--no-cache"], cwd=ROOT, env=env, check=False, capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and "sample size must be a whole number in [1, 10,000,000], got -4" in bad.stderr and "Traceback" not in bad.stderr


def test_progress_bar_draws_one_line(capsys):
    import io

    stream = io.StringIO()
    bar = cli.ProgressBar("fig2 taxi", stream=stream, width=10)
    bar(0, 4)
    bar(4, 4)
    text = stream.getvalue()
    assert "[##########] 4/4 cells" in text and text.endswith("\n")


def test_reproduce_figure_11_fim_trace(tmp_path, capsys):
    code, _, err = run(["reproduce", "--figure", "11", "--sizes", "1,10,100", "--out", str(tmp_path), "--quiet"],
                       capsys)
    assert code == 0, err
    rows = pd.read_csv(tmp_path / "fig11.csv")
    assert list(rows.columns) == ["n", "prior", "trace", "inverse_trace"]
    assert len(rows) == 6
    without = rows[rows["prior"] == "without prior"].set_index("n")["trace"]
    with_prior = rows[rows["prior"] == "with prior"].set_index("n")["trace"]
    assert without[10] == pytest.approx(10 * 10**2)  # n k^2 on the 10-point support
    assert (with_prior > without).all()  # the prior raises the worst-case information
    assert (tmp_path / "fig11.html").exists()


# --------------------------------------------------------------------------- paths and limits


@pytest.mark.parametrize("name", ["../escaped", "/abs/x", "sub/x", "..", ".", ""])
def test_name_must_be_a_plain_file_name(name, tmp_path, capsys):
    out = tmp_path / "out"
    code, _, err = run(["sweep", "--env", "frozen_lake", "--methods", "vanilla", "--name", name,
                        "--out", str(out), "--no-cache", *TINY], capsys)
    assert code == 2 and "error: --name" in err and "Traceback" not in err
    assert err.strip().count("\n") == 0
    assert not list(tmp_path.rglob("*.csv"))  # nothing written, inside --out or beside it


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--out", "/proc/ibe-out"], "--out '/proc/ibe-out' cannot be written"),
        (["--out", "/sys/ibe-out"], "--out '/sys/ibe-out' cannot be written"),
        (["--out", ""], "--out is empty"),
        (["--cache", "/proc/ibe-cache"], "cache directory '/proc/ibe-cache' cannot be written"),
        (["--cache", ""], "--cache is empty"),
        (["--cache", "  "], "--cache is empty"),
    ],
)
def test_unwritable_or_empty_paths_are_one_error_line(extra, message, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code, _, err = run(["sweep", "--env", "frozen_lake", "--methods", "vanilla", "--out", str(tmp_path / "o"),
                        *TINY, *extra], capsys)
    assert code == 2, err
    assert message in err and "error:" in err and "Traceback" not in err
    assert err.strip().count("\n") == 0
    assert not list(tmp_path.rglob("*.json"))  # no cache written anywhere (in particular not in the cwd)
    assert not (tmp_path / "o").exists()  # a refused command leaves no empty output directory behind


def test_cache_under_proc_exits_2_from_the_shell(tmp_path):
    env = {"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"}
    bad = subprocess.run([sys.executable, "-m", "ibe_core", "sweep", "--env", "frozen_lake", "--methods", "vanilla",
                          "--out", str(tmp_path), "--cache", "/proc/x", *TINY], cwd=tmp_path, env=env,
                         check=False, capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and "cannot be written" in bad.stderr and "Traceback" not in bad.stderr


@pytest.mark.parametrize("flag", ["--methods", "--env"])
@pytest.mark.parametrize("value", ["", ",", " "])
def test_empty_name_lists_are_refused(flag, value, capsys):
    argv = ["sweep", "--env", "taxi", flag, value] if flag == "--methods" else ["sweep", "--env", value]
    with pytest.raises(SystemExit) as info:
        cli.main([*argv, "--no-cache"])
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert "names nothing" in err and "Traceback" not in err


def test_jobs_capped_at_tasks_and_cores(tmp_path, capsys, monkeypatch):
    import joblib

    from ibe_core.experiments import engine

    seen = []
    real = engine._execute_joblib
    monkeypatch.setattr(engine, "_execute_joblib", lambda ctx, tasks, n: seen.append((len(tasks), n)) or
                        real(ctx, tasks, n))
    code, _, err = run(["sweep", "--env", "frozen_lake", "--methods", "vanilla", "--runs", "2", "--sizes", "10",
                        "--jobs", "16", "--quiet", "--no-cache", "--out", str(tmp_path)], capsys)
    assert code == 0, err
    assert seen == [(2, min(2, joblib.cpu_count()))]
    monkeypatch.setattr(joblib, "cpu_count", lambda: 8)
    assert engine.worker_count(16, 2) == 2
    assert engine.worker_count(16, 100) == 8
    assert engine.worker_count(-1, 3) == 3 and engine.worker_count(-2, 100) == 7
    assert engine.worker_count(1, 100) == 1 and engine.worker_count(-100, 5) == 1


def test_figure_2_computes_the_kernels_error_only_with_the_full_sweeps_numbers(tmp_path, capsys):
    code, _, err = run(["reproduce", "--figure", "2", "--env", "frozen_lake", "--out", str(tmp_path), "--no-cache",
                        *TINY], capsys)
    assert code == 0, err
    rows = pd.read_csv(tmp_path / "fig2.csv")
    assert rows["performance"].isna().all() and rows["tv_error"].notna().all()
    full = experiments.sweep("frozen_lake", list(cli.FIGURES[2].methods), sample_sizes=[5, 50], runs=2)
    pd.testing.assert_series_equal(rows["tv_error"], full["tv_error"], check_exact=False, rtol=1e-12)
