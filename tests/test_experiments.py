"""Sweep engine: columns, documented NaNs, bounds, determinism across back ends, cache, summary."""
from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from ibe_core import estimation, experiments
from ibe_core.experiments import cells
from ibe_core.experiments.cache import CellCache, cell_key

ENV = "frozen_lake"
FAST = ["vanilla", "density_local", "q_learning", "dro", "source_optimal", "target_optimal"]
NOT_SECONDS = [c for c in experiments.ROW_COLUMNS if c != "seconds"]
BOTH = ["nonrobust", "robust"]


@pytest.fixture(scope="module")
def all_rows():
    """Every method, both settings, a tiny grid (the reference for several tests)."""
    return experiments.sweep(ENV, None, sample_sizes=[5, 200], runs=2, setting=BOTH, seed=3)


def test_columns_and_one_row_per_cell(all_rows):
    df = all_rows
    assert list(df.columns) == list(experiments.ROW_COLUMNS)
    assert len(df) == len(experiments.METHOD_NAMES) * 2 * 2 * 2
    assert not df.duplicated(["method", "setting", "n", "run"]).any()
    assert list(dict.fromkeys(df["method"])) == list(experiments.METHOD_NAMES)
    assert df["n"].dtype == np.int64 and df["run"].dtype == np.int64
    assert set(df["env"]) == {ENV} and (df["radius"] == 0.1).all() and (df["seed"] == 3).all()
    for col in ("performance", "robust_performance", "eval_error", "seconds"):
        assert np.isfinite(df[col]).all(), col
    assert (df["seconds"] >= 0).all()


def test_nan_only_where_not_applicable(all_rows):
    df = all_rows
    kind = df["method"].map(lambda m: experiments.method_info(m).kind)
    model_free = kind == "model_free"
    assert df.loc[model_free, ["tv_error", "max_tv"]].isna().all().all()
    assert np.isfinite(df.loc[~model_free, ["tv_error", "max_tv"]]).all().all()
    no_bound = model_free | (df["method"] == "dro_conservative") | (
        (df["method"] == "dro") & (df["setting"] == "nonrobust"))
    assert df.loc[no_bound, "eval_bound"].isna().all()
    assert np.isfinite(df.loc[~no_bound, "eval_bound"]).all()


def test_evaluation_error_never_exceeds_its_bound(all_rows):
    df = all_rows.dropna(subset=["eval_bound"])
    assert len(df) > 0
    assert (df["eval_error"] <= df["eval_bound"] + 1e-6).all()


def test_reference_rows(all_rows):
    df = all_rows
    tgt = df[df["method"] == "target_optimal"]
    assert (tgt["eval_error"] == 0).all() and (tgt["tv_error"] == 0).all() and (tgt["eval_bound"] == 0).all()
    # planner rows do not depend on n or the run
    for method in ("dro", "dro_conservative", "source_optimal", "target_optimal"):
        for setting in BOTH:
            sub = df[(df["method"] == method) & (df["setting"] == setting)]
            assert sub[["tv_error", "performance", "robust_performance"]].nunique().max() == 1
    src = df[df["method"] == "source_optimal"]
    # the source kernel's TV gap is what the source line of Fig. 2 shows
    from ibe_core import envs

    prob = envs.make(ENV)
    assert src["tv_error"].iloc[0] == pytest.approx(cells.mean_tv(prob.source.P, prob.target.P))
    # in the robust setting DRO and the source policy coincide
    rob = df[df["setting"] == "robust"]
    a = rob[rob["method"] == "dro"][["performance", "robust_performance"]].to_numpy()
    b = rob[rob["method"] == "source_optimal"][["performance", "robust_performance"]].to_numpy()
    np.testing.assert_array_equal(a, b)
    # target policy is the best there is on the target
    for setting, col in (("nonrobust", "performance"), ("robust", "robust_performance")):
        sub = df[df["setting"] == setting]
        best = sub.loc[sub["method"] == "target_optimal", col].iloc[0]
        assert (sub[col] <= best + 1e-6).all()


def test_model_free_policies_shared_between_settings(all_rows):
    df = all_rows
    for m in ("q_learning", "fqi", "iwfqi"):
        a = df[(df["method"] == m) & (df["setting"] == "nonrobust")]["performance"].to_numpy()
        b = df[(df["method"] == m) & (df["setting"] == "robust")]["performance"].to_numpy()
        np.testing.assert_array_equal(a, b)


def test_cells_do_not_depend_on_which_methods_run():
    one = experiments.sweep(ENV, ["vanilla"], sample_sizes=[20], runs=2, seed=1)
    many = experiments.sweep(ENV, ["q_learning", "vanilla", "density_local"], sample_sizes=[20], runs=2, seed=1)
    pd.testing.assert_frame_equal(one[NOT_SECONDS], many[many["method"] == "vanilla"][NOT_SECONDS]
                                  .reset_index(drop=True))
    other = experiments.sweep(ENV, ["vanilla"], sample_sizes=[20], runs=2, seed=2)
    assert not np.array_equal(one["tv_error"], other["tv_error"])
    # runs differ from each other
    assert one["tv_error"].iloc[0] != one["tv_error"].iloc[1]


@pytest.mark.parametrize("metrics", [("tv_error",), ("tv_error", "max_tv", "eval_bound")])
def test_a_kernel_metric_sweep_reports_the_full_sweeps_numbers_and_nothing_else(all_rows, metrics):
    rows = experiments.sweep(ENV, None, sample_sizes=[5, 200], runs=2, setting=BOTH, seed=3, metrics=metrics)
    assert list(rows.columns) == list(experiments.ROW_COLUMNS)
    key = ["method", "setting", "n", "run"]
    pd.testing.assert_frame_equal(rows[key], all_rows[key])
    for m in experiments.METRICS:
        if m in metrics:
            np.testing.assert_array_equal(rows[m], all_rows[m])
        else:
            assert rows[m].isna().all(), m


def test_a_kernel_metric_sweep_plans_nothing(monkeypatch):
    def no_planning(*args, **kwargs):
        raise AssertionError("planned")

    monkeypatch.setattr(cells.planning, "solve", no_planning)
    monkeypatch.setattr(cells.planning, "evaluate", no_planning)
    monkeypatch.setattr(cells.planning, "PolicyEvaluator", no_planning)
    cells.shared.clear()  # no evaluator built by an earlier sweep
    monkeypatch.setattr(cells.baselines, "fqi", no_planning)
    rows = experiments.sweep(ENV, ["vanilla", "fqi", "dro", "target_optimal"], sample_sizes=[10], runs=1,
                             setting=BOTH, metrics="tv_error")
    assert rows.query("method == 'target_optimal'")["tv_error"].eq(0.0).all()
    assert rows.query("method == 'fqi'")["tv_error"].isna().all()


def test_a_kernel_metric_sweep_has_its_own_cache_entries(tmp_path):
    tv = experiments.sweep(ENV, ["vanilla"], sample_sizes=[10], runs=1, cache_dir=tmp_path, metrics=["tv_error"])
    full = experiments.sweep(ENV, ["vanilla"], sample_sizes=[10], runs=1, cache_dir=tmp_path)
    assert tv["performance"].isna().all() and full["performance"].notna().all()
    assert len(list(tmp_path.glob("*/*.json"))) == 2


@pytest.mark.parametrize("metrics, match", [((), "metrics is empty"), (("speed",), "Unknown metric 'speed'")])
def test_sweep_rejects_unknown_metrics(metrics, match):
    with pytest.raises(ValueError, match=match):
        experiments.sweep(ENV, ["vanilla"], sample_sizes=[10], runs=1, metrics=metrics)


def test_cell_counts_are_the_sample_every_method_of_the_cell_sees():
    counts = experiments.cell_counts(ENV, 200, 1, seed=3)
    prob = cells.envs.make(ENV)
    assert counts.shape == prob.target.P.shape and counts.sum() == 200
    P_hat = estimation.estimate_method("density_local", counts, prob.source.P, prob.target.P)
    row = experiments.sweep(ENV, ["density_local"], sample_sizes=[200], runs=2, seed=3, metrics="tv_error")
    assert row.query("run == 1")["tv_error"].item() == cells.mean_tv(P_hat, prob.target.P)
    with pytest.raises(ValueError, match="run must be a whole number"):
        experiments.cell_counts(ENV, 200, -1)


def test_identical_rows_for_any_n_jobs():
    # FQI and IWFQI too: their compiled trees draw keyed random numbers, the same in any process
    kw = {"methods": [*FAST, "fqi", "iwfqi"], "sample_sizes": [5, 50, 500], "runs": 3, "setting": BOTH, "seed": 11}
    local = experiments.sweep(ENV, n_jobs=1, **kw)
    parallel = experiments.sweep(ENV, n_jobs=2, **kw)
    pd.testing.assert_frame_equal(local[NOT_SECONDS], parallel[NOT_SECONDS])
    log = parallel.attrs["tasks"]
    assert log["backend"] == "joblib" and log["groups"] == 9 and 1 <= log["tasks"] <= 9


def test_dask_local_cluster_gives_the_local_rows():
    distributed = pytest.importorskip("dask.distributed")
    kw = {"methods": FAST, "sample_sizes": [5, 50], "runs": 2, "setting": BOTH, "seed": 5}
    local = experiments.sweep(ENV, **kw)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=False, dashboard_address=None,
                                  host="127.0.0.1", protocol="tcp") as cluster:
        assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
        seen = []
        remote = experiments.sweep(ENV, scheduler=cluster.scheduler_address,
                                   progress=lambda d, t: seen.append((d, t)), **kw)
    pd.testing.assert_frame_equal(local[NOT_SECONDS], remote[NOT_SECONDS])
    assert seen == [(k, len(local)) for k in range(len(local) + 1)]  # once per cell
    assert remote.attrs["tasks"]["backend"] == "dask" and remote.attrs["tasks"]["groups"] == 4


class Interrupt(Exception):
    pass


def test_cache_resumes_an_interrupted_sweep_and_reloads(tmp_path):
    kw = {"methods": FAST, "sample_sizes": [5, 50], "runs": 3, "setting": BOTH, "seed": 2}
    reference = experiments.sweep(ENV, **kw)
    total = len(reference)

    def stop_after(k):
        def cb(done, total):
            if done >= k:
                raise Interrupt
        return cb

    with pytest.raises(Interrupt):
        experiments.sweep(ENV, cache_dir=tmp_path, progress=stop_after(20), **kw)
    files = sorted(tmp_path.glob("*/*.json"))
    assert 20 <= len(files) < total
    assert not list(tmp_path.glob("*/.tmp-*"))  # atomic writes leave no partial files
    seen = []
    resumed = experiments.sweep(ENV, cache_dir=tmp_path, progress=lambda d, t: seen.append((d, t)), **kw)
    assert seen[0] == (len(files), total)  # the finished cells came from the cache
    assert seen[-1] == (total, total)
    pd.testing.assert_frame_equal(resumed[NOT_SECONDS], reference[NOT_SECONDS])
    reloaded = experiments.sweep(ENV, cache_dir=tmp_path, progress=lambda d, t: seen.append((d, t)), **kw)
    assert seen[-1] == (total, total) and seen[-2] == (total, total)
    pd.testing.assert_frame_equal(reloaded, resumed)  # seconds too: nothing was recomputed


def test_corrupted_cache_files_are_discarded_and_recomputed(tmp_path):
    kw = {"methods": ["vanilla", "q_learning"], "sample_sizes": [10], "runs": 3, "seed": 4, "cache_dir": tmp_path}
    first = experiments.sweep(ENV, **kw)
    files = sorted(tmp_path.glob("*/*.json"))
    assert len(files) == len(first) == 6
    files[0].write_text("{not json")                                   # parse failure
    files[1].write_bytes(files[1].read_bytes()[:40])                   # truncated
    payload = json.loads(files[2].read_text())
    payload["row"]["performance"] += 1.0                               # checksum mismatch
    files[2].write_text(json.dumps(payload))
    files[3].write_bytes(b"\xff\xfe\x00garbage")                       # not UTF-8
    seen = []
    again = experiments.sweep(ENV, progress=lambda d, t: seen.append(d), **kw)
    assert seen[0] == 2  # only two intact cells were taken from the cache
    pd.testing.assert_frame_equal(again[NOT_SECONDS], first[NOT_SECONDS])
    assert len(sorted(tmp_path.glob("*/*.json"))) == 6
    assert all(json.loads(f.read_text())["row"] for f in tmp_path.glob("*/*.json"))


def test_cache_key_covers_what_determines_a_cell():
    base = {"env": ENV, "env_params": {"r_t": 0.8}, "method": "fqi", "setting": "robust", "radius": 0.1,
            "n": 10, "run": 0, "seed": 0, "method_params": {"n_estimators": 30}}
    key = cell_key(base)
    assert cell_key(dict(base)) == key
    assert cell_key({**base, "env_params": {"r_t": 0.8}}) == key
    for field, value in [("env", "taxi"), ("env_params", {"r_t": 0.9}), ("method", "iwfqi"),
                         ("setting", "nonrobust"), ("radius", 0.2), ("n", 11), ("run", 1), ("seed", 1),
                         ("method_params", {"n_estimators": 10})]:
        assert cell_key({**base, field: value}) != key, field


def test_cache_key_covers_the_numerical_source(monkeypatch):
    from ibe_core.experiments import cache

    base = {"env": ENV, "n": 1}
    assert cell_key(base, "a" * 64) != cell_key(base, "b" * 64)
    full = cache.source_fingerprint()
    assert full == cache.source_fingerprint() and len(full) == 64
    monkeypatch.setattr(cache, "NUMERIC_SOURCES", tuple(s for s in cache.NUMERIC_SOURCES if s != "estimation.py"))
    assert cache.source_fingerprint() != full  # the estimator's source is part of the key


def test_cache_store_and_load_roundtrip(tmp_path):
    cache = CellCache(tmp_path / "c")
    row = {"env": ENV, "tv_error": math.nan, "performance": 1.25, "n": 3}
    cache.store("ab" * 32, row)
    back = cache.load("ab" * 32, ["env", "tv_error", "performance", "n"])
    assert back["performance"] == 1.25 and math.isnan(back["tv_error"]) and back["n"] == 3
    assert cache.load("cd" * 32, ["env"]) is None
    assert cache.load("ab" * 32, ["a_column_it_lacks"]) is None  # incomplete row: discarded
    assert not cache.path("ab" * 32).exists()


def test_env_params_and_config_reach_the_cells():
    a = experiments.sweep(ENV, ["vanilla"], sample_sizes=[50], runs=1)
    b = experiments.sweep(ENV, ["vanilla"], sample_sizes=[50], runs=1, env_params={"r_t": 0.5})
    assert a["tv_error"].iloc[0] != b["tv_error"].iloc[0]
    cfg = experiments.SweepConfig(q_learning=experiments.cells.QLearningConfig(passes=1))
    c = experiments.sweep(ENV, ["q_learning"], sample_sizes=[200], runs=2, config=cfg)
    d = experiments.sweep(ENV, ["q_learning"], sample_sizes=[200], runs=2)
    assert not np.array_equal(c["eval_error"], d["eval_error"])


# --------------------------------------------------------------------------- summary


def test_summary_is_a_t_interval(all_rows):
    table = experiments.summarize(all_rows)
    assert list(table.columns) == list(experiments.SUMMARY_COLUMNS)
    sub = all_rows[(all_rows["method"] == "vanilla") & (all_rows["setting"] == "robust") & (all_rows["n"] == 5)]
    row = table[(table["method"] == "vanilla") & (table["setting"] == "robust") & (table["n"] == 5)
                & (table["metric"] == "performance")].iloc[0]
    x = sub["performance"].to_numpy()
    half = stats.t.ppf(0.975, len(x) - 1) * x.std(ddof=1) / np.sqrt(len(x))
    assert row["mean"] == pytest.approx(x.mean()) and row["count"] == 2
    assert row["ci_half"] == pytest.approx(half)
    assert row["ci_low"] == pytest.approx(x.mean() - half) and row["ci_high"] == pytest.approx(x.mean() + half)
    # "not applicable" values are left out, not averaged as NaN
    assert table[(table["method"] == "fqi") & (table["metric"] == "tv_error")].empty
    assert np.isfinite(table["mean"]).all()


def test_summary_single_run_and_levels():
    df = experiments.sweep(ENV, ["vanilla"], sample_sizes=[10], runs=1)
    t = experiments.summarize(df, "tv_error")
    assert len(t) == 1 and math.isnan(t["ci_half"].iloc[0])
    df = experiments.sweep(ENV, ["vanilla"], sample_sizes=[10], runs=4)
    w90 = experiments.summarize(df, "tv_error", level=0.9)["ci_half"].iloc[0]
    w99 = experiments.summarize(df, "tv_error", level=0.99)["ci_half"].iloc[0]
    assert 0 < w90 < w99


# --------------------------------------------------------------------------- registry


def test_registry_covers_estimators_and_baselines():
    for m in estimation.METHODS:
        assert experiments.method_info(m).kind == "estimator"
    names = experiments.METHOD_NAMES
    assert {"q_learning", "fqi", "iwfqi", "dro", "dro_conservative", "source_optimal", "target_optimal"} <= set(names)
    infos = [experiments.method_info(m) for m in names]
    assert len({i.label for i in infos}) == len(infos)
    assert len({i.color for i in infos}) == len(infos)
    assert experiments.check_methods(["fqi", "vanilla", "fqi"]) == ("fqi", "vanilla")


# --------------------------------------------------------------------------- validation


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"env": "mars"}, r"Unknown environment 'mars'; allowed: frozen_lake"),
        ({"methods": ["vanilla", "magic"]}, r"Unknown method 'magic'; allowed: vanilla"),
        ({"methods": []}, r"methods is empty"),
        ({"setting": "sideways"}, r"Unknown setting 'sideways'; allowed: nonrobust, robust"),
        ({"sample_sizes": []}, r"sample_sizes is empty"),
        ({"sample_sizes": [10, 0]}, r"sample size must be a whole number in \[1, 10,000,000\], got 0"),
        ({"sample_sizes": [2.5]}, r"sample size must be a whole number in .*, got 2.5"),
        ({"sample_sizes": range(1, 10**6 + 1)}, r"sample_sizes must hold at most 100 sizes, got 1,000,000"),
        ({"sample_sizes": 5.0}, r"sample_sizes must be a list of whole numbers"),
        ({"runs": 0}, r"runs must be a whole number ≥ 1, got 0"),
        ({"runs": 10**8}, r"1 methods x 1 settings x 1 sizes x 100000000 runs = 100000000 cells; at most 200,000"),
        ({"runs": 10**400}, r"runs = an integer of 401 digits cells; at most 200,000"),
        ({"radius": 1.5}, r"radius must be a number in \[0, 1\], got 1.5"),
        ({"radius": "0.5"}, r"radius must be a number in \[0, 1\], got '0.5'"),
        ({"seed": -1}, r"seed must be a whole number ≥ 0, got -1"),
        ({"seed": 2**70}, r"seed must be a whole number ≥ 0 below 2\^63"),
        ({"n_jobs": 0}, r"n_jobs must be a whole number ≥ 1, or -1 for all cores, got 0"),
        ({"env_params": {"r_t": 2.0}}, r"r_t must be a number in \[0, 1\], got 2.0"),
        ({"methods": 5}, r"methods must be a name or a list of names from vanilla"),
        ({"setting": None}, r"setting must be a name or a list of names from nonrobust, robust; got None"),
        ({"setting": 5}, r"setting must be a name or a list of names from nonrobust, robust; got 5"),
        ({"cache_dir": 5}, r"cache_dir must be a directory path \(str or pathlib.Path\), got int"),
        ({"cache_dir": ""}, r"cache_dir must be a directory path, got the empty string"),
        ({"progress": 5}, r"progress must be a function \(or None\), got int"),
        ({"env_params": [("r_t", 0.5)]}, r"env_params must be a mapping"),
        ({"scheduler": "localhost"}, r"give a Dask scheduler address such as 'tcp://"),
        ({"config": {"fqi": 1}}, r"config must be an experiments.SweepConfig"),
    ],
)
def test_sweep_rejects_bad_arguments(kwargs, match):
    args = {"env": ENV, "methods": ["vanilla"], "sample_sizes": [5], "runs": 1}
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        experiments.sweep(**args)


def test_unreachable_scheduler_is_a_value_error(monkeypatch):
    monkeypatch.setattr(experiments.engine, "DASK_CONNECT_TIMEOUT", "1s")
    with pytest.raises(ValueError, match="cannot connect to the Dask scheduler at tcp://127.0.0.1:9"):
        experiments.sweep(ENV, ["vanilla"], sample_sizes=[5], runs=1, scheduler="tcp://127.0.0.1:9")


def test_cache_dir_must_be_a_directory(tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(ValueError, match="exists and is not a directory"):
        experiments.sweep(ENV, ["vanilla"], sample_sizes=[5], runs=1, cache_dir=f)


def test_summarize_rejects_bad_arguments(all_rows):
    with pytest.raises(ValueError, match=r"level = 1.5; a confidence level must lie strictly between 0 and 1"):
        experiments.summarize(all_rows, level=1.5)
    with pytest.raises(ValueError, match=r"Unknown metric 'speed'"):
        experiments.summarize(all_rows, "speed")
    with pytest.raises(ValueError, match="rows lacks the columns"):
        experiments.summarize(all_rows.drop(columns=["n"]))


# --------------------------------------------------------------------------- figures


def test_curves_figure_has_a_band_and_curve_per_method_and_reference_lines(all_rows):
    from ibe_core.figures.curves import curves_figure

    methods = ["vanilla", "density_local", "fqi"]
    fig = curves_figure(all_rows, "performance", methods=methods, setting="nonrobust")
    names = [t.name for t in fig.data if t.showlegend]
    assert names == [experiments.method_info(m).label for m in (*methods, "source_optimal", "target_optimal")]
    curve = next(t for t in fig.data if t.name == "Density IBE (local)")
    assert curve.line.color == experiments.method_info("density_local").color
    assert list(curve.x) == [5, 200]
    bands = [t for t in fig.data if t.fill == "toself"]
    assert len(bands) == len(methods)
    target = next(t for t in fig.data if t.name == "Target")
    assert target.y[0] == target.y[1] and target.line.dash == "dash"
    assert fig.layout.xaxis.type == "log"
    with pytest.raises(ValueError, match="rows mix the settings"):
        curves_figure(all_rows, "performance")


def test_bound_figure_has_error_and_bound_per_method(all_rows):
    from ibe_core.figures.curves import bound_curves_figure

    fig = bound_curves_figure(all_rows, methods=["vanilla", "distance"], setting="robust")
    names = [t.name for t in fig.data if t.mode == "lines+markers"]
    assert names == ["Vanilla IBE: EV error", "Vanilla IBE: bound", "Distance IBE: EV error", "Distance IBE: bound"]
    assert fig.layout.yaxis.type == "log" and fig.layout.xaxis.type == "log"
    default = bound_curves_figure(all_rows, setting="nonrobust")
    titles = [a.text for a in default.layout.annotations]
    assert "FQI" not in titles and "Vanilla IBE" in titles  # only methods with a bound


def test_markdown_table(all_rows):
    text = experiments.markdown_table(all_rows, sizes=(5, 200), metrics=("tv_error", "performance"))
    assert text.startswith("### frozen_lake")
    assert "| method | tv_error (n=5) | tv_error (n=200) | performance (n=5) | performance (n=200) |" in text
    fqi = next(line for line in text.splitlines() if line.startswith("| FQI |"))
    assert fqi.split(" | ")[1] == "–" and "±" in fqi.split(" | ")[3]
    with pytest.raises(ValueError, match="sample size 1000 is not in the rows"):
        experiments.markdown_table(all_rows, sizes=(1000,))


def test_figure_registry_fields_compose_the_captions():
    figs = experiments.FIGURES
    assert list(figs) == [2, 3, 4, 7, 8, 9, 10, 11] and experiments.sweep_figure_numbers() == [2, 3, 4, 7, 8, 9, 10]
    assert figs[4].caption == "Robust target performance, robust setting R = 0.1 (toy text)"
    assert figs[7].caption == "Target performance, non-robust setting (classic control)"
    assert figs[9].caption == "Evaluation error and its bound, non-robust setting (Frozen Lake)"
    assert figs[11].caption.endswith("moment prior (App. E.3)") and not figs[11].is_sweep
    for spec in figs.values():
        assert "(" not in spec.title and "R =" not in spec.title
        assert (spec.radius is not None) == (spec.setting == "robust")
        assert set(spec.references) <= set(spec.methods) or not spec.is_sweep
        experiments.check_methods(spec.methods or None)
    assert figs[2].curve_methods == tuple(m for m in figs[2].methods if m != "source_optimal")
    with pytest.raises(ValueError, match="Unknown figure 5"):
        experiments.figure_spec(5)


def test_fim_rows_are_fig11s_prior_table():
    rows = experiments.fim_rows([10, 1, 10])
    assert list(rows["n"]) == [1, 1, 10, 10] and list(rows["prior"][:2]) == ["without prior", "with prior"]
    np.testing.assert_allclose(rows.query("prior == 'without prior'")["trace"], [100.0, 1000.0])
    assert (rows.query("prior == 'with prior'")["trace"].to_numpy() > [100.0, 1000.0]).all()
    np.testing.assert_allclose(rows["inverse_trace"], 1.0 / rows["trace"])
