"""The studies beyond the paper: consistent with the sweep's cells, cached, on the command line and the page."""
from __future__ import annotations

import json
import re

import numpy as np
import pandas as pd
import pytest

from ibe_core import cli, experiments, service
from ibe_core.experiments import studies
from ibe_core.figures import figure_for

ENV = "frozen_lake"
TINY = {"sample_sizes": [5, 50], "runs": 2}


def rows_of(study, **kwargs):
    return studies.study_rows(study, ENV, **{**TINY, **kwargs})


def cell(rows, **where) -> pd.DataFrame:
    mask = np.ones(len(rows), dtype=bool)
    for k, v in where.items():
        mask &= (rows[k] == v).to_numpy()
    return rows[mask].sort_values(["n", "run"]).reset_index(drop=True)


# --------------------------------------------------------------------------- each study against the sweep


def test_misspec_at_factor_one_is_the_sweeps_cell_and_low_factors_are_flagged():
    rows = rows_of("misspec", methods=["distance", "density_local"], grid=[0.25, 1.0, 2.0])
    sweep = experiments.sweep(ENV, ["distance", "density_local"], **TINY)
    for method in ("distance", "density_local"):
        mine = cell(rows, method=method, factor=1.0)
        ref = cell(sweep, method=method)
        np.testing.assert_allclose(mine["performance"], ref["performance"], rtol=1e-9)
        np.testing.assert_allclose(mine["tv_error"], ref["tv_error"], rtol=1e-9)
        loose = cell(rows, method=method, factor=2.0)
        assert (loose["contains_target"] == 1).all() and (loose["feasible"] == 1).all()
    # a density set at a quarter of its oracle caps is empty: flagged, no numbers
    empty = cell(rows, method="density_local", factor=0.25)
    assert (empty["feasible"] == 0).all() and empty["performance"].isna().all()
    # a distance ball a quarter of the oracle's leaves the target outside on some pair, yet is estimated
    tight = cell(rows, method="distance", factor=0.25)
    assert (tight["contains_target"] == 0).all() and tight["performance"].notna().all()
    # the references come from the sweep engine, one curve each
    assert set(rows.loc[rows["factor"].isna(), "method"]) == {"vanilla", "source_optimal", "target_optimal"}
    assert len(rows) == studies.study_total("misspec", ["distance", "density_local"], [5, 50], 2, [0.25, 1.0, 2.0])


def test_iwfqi_source_rows_are_the_sweeps_with_that_source_size():
    rows = rows_of("iwfqi-source", methods=["vanilla", "iwfqi"], grid=[1, 3])
    for k in (1, 3):
        ref = experiments.sweep(ENV, ["iwfqi"], config=experiments.SweepConfig(iwfqi_source_per_pair=k), **TINY)
        np.testing.assert_allclose(cell(rows, method="iwfqi", source_per_pair=float(k))["performance"],
                                   cell(ref, method="iwfqi")["performance"], rtol=1e-12)
    one, three = (cell(rows, method="iwfqi", source_per_pair=k)["performance"] for k in (1.0, 3.0))
    assert not np.allclose(one, three)  # the source size matters, so the column is not decoration
    assert rows.loc[rows["method"] == "vanilla", "source_per_pair"].isna().all()


def test_ties_study_holds_fig_3_and_4_under_both_rules():
    methods = ["vanilla", "dro_conservative"]
    rows = rows_of("ties", methods=methods)
    first = experiments.sweep(ENV, [*methods, *experiments.REFERENCE_METHODS], setting=["nonrobust", "robust"],
                              **TINY)
    mine = rows[rows["ties"] == "first"].drop(columns=["ties", "seconds"]).reset_index(drop=True)
    pd.testing.assert_frame_equal(mine, first.drop(columns=["seconds"]))
    assert set(rows["setting"]) == {"nonrobust", "robust"}
    # over-conservative DRO's policy is greedy on reward: the tie rule changes it
    conservative = rows[rows["method"] == "dro_conservative"].groupby("ties")["performance"].mean()
    assert conservative["first"] != pytest.approx(conservative["random"])


def test_uncertainty_tv_rows_are_the_sweeps_robust_setting():
    rows = rows_of("uncertainty", methods=["density_local", "target_optimal"], grid=[0.0, 0.1])
    robust = experiments.sweep(ENV, ["density_local"], setting="robust", radius=0.1, **TINY)
    tv = cell(rows, method="density_local", uncertainty="tv", radius=0.1)
    np.testing.assert_allclose(tv["robust_performance"], cell(robust, method="density_local")["robust_performance"],
                               rtol=1e-7)
    # radius 0: every set is the nominal model
    zero = rows[rows["radius"] == 0.0]
    assert (zero.groupby(["method", "n", "run"])["performance"].nunique() == 1).all()
    np.testing.assert_allclose(zero["performance"], zero["robust_performance"], rtol=1e-9)
    # the target's robust optimum: one run per size, the best robust value there is in its ball
    best = rows[(rows["method"] == "target_optimal") & (rows["radius"] == 0.1)]
    assert len(best) == 3 * 2  # sets x sizes
    for u in studies.UNCERTAINTY_SETS:
        top = best.loc[best["uncertainty"] == u, "robust_performance"].iloc[0]
        assert (rows.loc[(rows["uncertainty"] == u) & (rows["radius"] == 0.1), "robust_performance"] <= top + 1e-7).all()
    kl = best[best["uncertainty"] == "kl"]
    np.testing.assert_allclose(kl["tv_radius"], np.sqrt(0.1 / 2))


# --------------------------------------------------------------------------- cache, progress, stop


class Stop(Exception):
    pass


@pytest.mark.parametrize("study, methods", [("misspec", ["distance"]), ("uncertainty", ["vanilla"]),
                                            ("ties", ["vanilla"])])
def test_a_stopped_study_keeps_its_cells_and_a_rerun_computes_only_the_rest(study, methods, tmp_path):
    args = {"methods": methods, "cache_dir": tmp_path, **TINY}
    total = studies.study_total(study, methods, TINY["sample_sizes"], TINY["runs"])

    def stop_after_some(done, total_):
        assert total_ == total
        if done >= 3:
            raise Stop

    with pytest.raises(Stop):
        rows_of(study, progress=stop_after_some, **args)
    kept = rows_of(study, only_cached=True, **args)
    assert 0 < len(kept) < total
    seen = []
    full = rows_of(study, progress=lambda d, t: seen.append((d, t)), **args)
    assert len(full) == total and seen[0] == (len(kept), total) and seen[-1] == (total, total)
    seen.clear()
    again = rows_of(study, progress=lambda d, t: seen.append((d, t)), **args)
    assert seen == [(total, total)] or seen[0] == (total, total)
    pd.testing.assert_frame_equal(again.drop(columns="seconds"), full.drop(columns="seconds"))


@pytest.mark.parametrize(
    "kwargs, message",
    [({"study": "magic"}, "Unknown study 'magic'"),
     ({"study": "misspec", "grid": [0.0]}, "side-information factor 0.0 in the grid"),
     ({"study": "misspec", "methods": ["q_learning"]}, "Unknown method of study 'misspec' 'q_learning'"),
     ({"study": "ties", "grid": ["sometimes"]}, "Unknown tie rule 'sometimes'"),
     ({"study": "iwfqi-source", "grid": [0]}, "source transitions per pair must be a whole number"),
     ({"study": "uncertainty", "grid": "0.1"}, "must be a non-empty list"),
     ({"study": "uncertainty", "grid": [0.1, 1.5]}, "radius 1.5 in the grid of study 'uncertainty' must be a number in [0, 1]"),
     ({"study": "uncertainty", "methods": ["fqi"]}, "Unknown method of study 'uncertainty' 'fqi'"),
     ({"study": "misspec", "runs": 0}, "runs must be a whole number in [1, ")],
)
def test_bad_study_arguments_are_one_clear_error(kwargs, message):
    study = kwargs.pop("study")
    with pytest.raises(ValueError, match=re.escape(message)):
        studies.study_rows(study, ENV, **{**TINY, **kwargs})


def test_study_summary_keeps_the_study_axis():
    rows = rows_of("misspec", methods=["distance"], grid=[0.5, 1.0])
    summary = studies.summarize_study(rows, "misspec")
    perf = summary[(summary["metric"] == "performance") & (summary["method"] == "distance")]
    assert sorted(perf["factor"].unique()) == [0.5, 1.0] and set(perf["count"]) == {2}
    assert summary.loc[summary["method"] == "vanilla", "factor"].isna().all()


# --------------------------------------------------------------------------- command line and figures


@pytest.mark.parametrize("study, grid", [("misspec", "0.5,1"), ("iwfqi-source", "1,3"), ("ties", "first,random"),
                                         ("uncertainty", "0,0.1")])
def test_reproduce_writes_a_study_as_csv_and_html(study, grid, tmp_path, capsys, figure_in_html):
    argv = ["reproduce", "--figure", study, "--env", ENV, "--grid", grid, "--sizes", "5,50", "--runs", "2",
            "--jobs", "1", "--quiet", "--no-cache", "--out", str(tmp_path)]
    code = cli.main(argv)
    out, err = capsys.readouterr()
    assert code == 0, err
    rows = pd.read_csv(tmp_path / f"{study}.csv")
    assert set(rows["env"]) == {ENV} and sorted(set(rows["n"])) == [5, 50]
    for col in studies.STUDY_COLUMNS[study]:
        assert col in rows.columns
    summary = pd.read_csv(tmp_path / f"{study}_summary.csv")
    assert set(studies.STUDY_KEYS[study]) <= set(summary.columns)
    layout = figure_in_html((tmp_path / f"{study}.html").read_text())["layout"]
    assert experiments.STUDIES[study].title in layout["title"]["text"]
    assert str(tmp_path / f"{study}.html") in out
    if study == "ties":
        conclusions = pd.read_csv(tmp_path / "ties_conclusions.csv")
        assert set(conclusions["ties"]) == {"first", "random"} and set(conclusions["n"]) == {5, 50}


def test_reproduce_selection_writes_hit_rates(tmp_path, capsys):
    code = cli.main(["reproduce", "--figure", "selection", "--env", ENV, "--sizes", "50,200", "--runs", "2",
                     "--quiet", "--out", str(tmp_path)])
    assert code == 0, capsys.readouterr().err
    summary = pd.read_csv(tmp_path / "selection_summary.csv")
    assert list(summary["n"]) == [50, 200] and set(summary["runs"]) == {2}
    assert ((summary["hit_rate"] >= summary["ci_low"]) & (summary["hit_rate"] <= summary["ci_high"])).all()
    assert (tmp_path / "selection.html").exists()


@pytest.mark.parametrize("argv, message", [
    (["--figure", "3", "--grid", "1,2"], "--grid sets a study's own axis; figure 3 has none"),
    (["--figure", "misspec", "--grid", "-1"], "side-information factor -1 in the grid of study"),
])
def test_bad_study_command_lines_exit_2(argv, message, tmp_path, capsys):
    code = cli.main(["reproduce", *argv, "--env", ENV, "--sizes", "5", "--runs", "1", "--quiet", "--no-cache",
                     "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert code == 2 and message in err and err.strip().count("\n") == 0


def test_figure_ids_are_numbers_or_study_names():
    assert experiments.figures.figure_id("3") == 3 and experiments.figures.figure_id("ties") == "ties"
    assert experiments.figure_spec("misspec").is_study and not experiments.figure_spec(3).is_study
    with pytest.raises(ValueError, match="Unknown figure 'fig3'"):
        experiments.figures.figure_id("fig3")
    with pytest.raises(SystemExit):
        cli.main(["reproduce", "--figure", "nothing"])


def test_the_study_figures_draw_the_study_axis():
    from tests.test_app import array

    rows = rows_of("uncertainty", methods=["vanilla"], grid=[0.0, 0.2])
    fig = figure_for(experiments.STUDIES["uncertainty"], rows, title="u").to_plotly_json()
    titles = [a["text"] for a in fig["layout"]["annotations"]]
    assert {"n = 5 · TV", "n = 50 · KL", "n = 50 · χ²"} <= set(titles)
    curves = [t for t in fig["data"] if t.get("mode") == "lines+markers"]
    assert {tuple(array(t["x"]).astype(float)) for t in curves} == {(0.0, 0.2)}
    ties = figure_for(experiments.STUDIES["ties"], rows_of("ties", methods=["vanilla"])).to_plotly_json()
    assert {"Fig. 3: performance · first ties", "Fig. 4: robust performance · random ties"} <= \
        {a["text"] for a in ties["layout"]["annotations"]}


# --------------------------------------------------------------------------- the page


def test_the_service_offers_the_studies_with_their_methods():
    titles = service.sweep_figures()
    assert all(titles[k].startswith("Study — ") for k in experiments.STUDIES)
    options, defaults = service.figure_methods("misspec")
    assert "vanilla" not in options and "q_learning" not in options and defaults
    assert service.sweep_total("uncertainty", ["vanilla"], [10], 2) == 2 * 3 * len(studies.GRIDS["uncertainty"])
    assert service.sweep_total(3, ["vanilla"], [10, 100], 2) == 3 * 2 * 2


def test_the_experiments_page_offers_the_studies_beyond_the_paper():
    from tests.test_app import assert_fine, start

    at = start("experiments", exp_sizes=[10], exp_runs=1)
    options = at.selectbox(key="exp_figure").options
    for spec in experiments.STUDIES.values():
        label = f"Study — {spec.title} (beyond the paper)"
        assert label in options
    assert options.index(f"Study — {experiments.STUDIES['ties'].title} (beyond the paper)") > \
        options.index(next(o for o in options if o.startswith("Fig. 10")))
    at.selectbox(key="exp_figure").set_value("misspec").run()
    assert_fine(at)
    assert any(c.value.startswith("Beyond the paper: When does side information start to hurt?") for c in at.caption)
    spec = json.loads(at.get_by_key("exp_curves").proto.spec)
    assert "side-information factor" in json.dumps(spec["layout"])


def test_ties_conclusions_read_the_means_of_each_rule():
    def row(method, ties, perf, run=0):
        return {"env": ENV, "method": method, "setting": "nonrobust", "ties": ties, "n": 10, "run": run,
                "performance": perf, "robust_performance": -perf}

    rows = pd.DataFrame([row("vanilla", "first", 1.0), row("density_local", "first", 2.0),
                         row("dro_conservative", "first", 0.5), row("source_optimal", "first", 0.7),
                         row("target_optimal", "first", 9.0),
                         row("vanilla", "random", 3.0), row("density_local", "random", 2.0, 0),
                         row("density_local", "random", 2.4, 1),
                         row("dro_conservative", "random", 0.9), row("source_optimal", "random", 0.7)])
    out = studies.ties_conclusions(rows).set_index("ties")
    assert out.loc["first", "best"] == "density_local" and out.loc["first", "density_local_best"] == 1
    assert out.loc["first", "ibe_above_vanilla"] == 1 and out.loc["first", "conservative_below_source"] == 1
    assert out.loc["random", "best"] == "vanilla" and out.loc["random", "ibe_above_vanilla"] == 0
    assert out.loc["random", "conservative_below_source"] == 0
    with pytest.raises(ValueError, match="'ties' study rows"):
        studies.ties_conclusions(rows.drop(columns="ties"))


def test_an_unsolved_robust_plan_is_flagged_not_fatal(monkeypatch):
    from ibe_core import planning

    solve = planning.solve

    def flaky(P, R, gamma, radius=0.0, uncertainty="tv", **kwargs):
        if uncertainty == "kl" and radius > 0:
            raise RuntimeError("the KL worst case did not converge")
        return solve(P, R, gamma, radius=radius, uncertainty=uncertainty, **kwargs)

    monkeypatch.setattr(planning, "solve", flaky)
    rows = rows_of("uncertainty", methods=["vanilla"], grid=[0.0, 0.1])
    bad = rows[(rows["uncertainty"] == "kl") & (rows["radius"] == 0.1)]
    assert (bad["solved"] == 0).all() and bad["robust_performance"].isna().all()
    good = rows.drop(bad.index)
    assert (good["solved"] == 1).all() and good["robust_performance"].notna().all()
