"""IWFQI-select: the importance weights select source transitions (paper, Sec. 5)."""
from __future__ import annotations

import numpy as np
import pytest

from ibe_core import baselines, envs, experiments, sampling
from ibe_core.experiments import studies
from ibe_core.experiments.cells import SweepConfig


@pytest.fixture(scope="module")
def fl():
    return envs.make("frozen_lake")


def _draws(prob, n, seed):
    return sampling.sample_transitions(prob.source.P, n, np.random.default_rng(seed))


def test_selection_rule_is_weight_at_least_threshold(fl):
    src = _draws(fl, 500, 0)
    w = fl.target.P[src.s, src.a, src.s_next] / fl.source.P[src.s, src.a, src.s_next]
    for threshold in (0.0, 0.5, 1.0, 2.0):
        keep = baselines.select_source(src, fl.source.P, fl.target.P, threshold)
        np.testing.assert_array_equal(keep, w >= threshold)
    assert baselines.select_source(src, fl.source.P, fl.target.P, 0.0).all()
    assert 0 < baselines.select_source(src, fl.source.P, fl.target.P).sum() < len(src.s)


def test_threshold_keeping_nothing_is_fqi_and_keeping_all_is_unweighted_fqi(fl):
    tgt = sampling.sample_transitions(fl.target.P, 60, np.random.default_rng(1))
    src = _draws(fl, 200, 2)
    cfg = baselines.FQIConfig(n_estimators=5, iterations=5)
    args = (fl.source.P, fl.target.P, fl.R, fl.gamma, fl.features)
    none = baselines.iwfqi_select_values(tgt, src, *args, np.random.default_rng(3), cfg, threshold=1e9)
    only_target = baselines.fqi_values(tgt, fl.R, fl.gamma, fl.features, np.random.default_rng(3), cfg)
    np.testing.assert_array_equal(none, only_target)
    every = baselines.iwfqi_select_values(tgt, src, *args, np.random.default_rng(3), cfg, threshold=0.0)
    s = np.concatenate([tgt.s, src.s])
    a = np.concatenate([tgt.a, src.a])
    s_next = np.concatenate([tgt.s_next, src.s_next])
    pooled = baselines.fitted_q_values(s, a, s_next, np.ones(s.size), fl.R, fl.gamma, fl.features,
                                       np.random.default_rng(3), cfg)
    np.testing.assert_array_equal(every, pooled)


def test_same_seed_same_policy(fl):
    tgt = sampling.sample_transitions(fl.target.P, 80, np.random.default_rng(4))
    src = _draws(fl, 160, 5)
    args = (tgt, src, fl.source.P, fl.target.P, fl.R, fl.gamma, fl.features)
    one = baselines.iwfqi_select(*args, np.random.default_rng(6))
    two = baselines.iwfqi_select(*args, np.random.default_rng(6))
    np.testing.assert_array_equal(one, two)
    assert one.dtype == np.int64 and one.shape == (fl.n_states,)


@pytest.mark.parametrize("threshold, match", [(-0.1, "threshold must be"), (float("nan"), "threshold must be"),
                                              ("1", "threshold must be"), (True, "threshold must be")])
def test_bad_threshold(fl, threshold, match):
    src = _draws(fl, 10, 0)
    with pytest.raises(ValueError, match=match):
        baselines.select_source(src, fl.source.P, fl.target.P, threshold)


def test_impossible_source_transition_is_refused(fl):
    Ps = fl.source.P.copy()
    Ps[0, 0] = 0.0
    Ps[0, 0, 1] = 1.0
    src = sampling.Transitions(np.array([0]), np.array([0]), np.array([2]))
    with pytest.raises(ValueError, match="has Ps = 0"):
        baselines.select_source(src, Ps, fl.target.P)


def test_sweep_config_threshold_is_checked_and_keys_the_cell():
    with pytest.raises(ValueError, match="iwfqi_select_threshold"):
        SweepConfig(iwfqi_select_threshold=-1)
    assert SweepConfig().method_params("iwfqi_select")["threshold"] == 1.0
    assert "threshold" not in SweepConfig().method_params("iwfqi")


def test_registry_and_methods_command(capsys):
    from ibe_core import cli

    assert experiments.method_info("iwfqi_select").kind == "model_free"
    assert cli.main(["methods"]) == 0
    assert "iwfqi_select" in capsys.readouterr().out


def test_sweep_rows_do_not_depend_on_workers():
    kw = dict(sample_sizes=[10, 50], runs=2, setting=["nonrobust", "robust"])
    one = experiments.sweep("frozen_lake", ["iwfqi_select"], n_jobs=1, **kw)
    two = experiments.sweep("frozen_lake", ["iwfqi_select"], n_jobs=2, **kw)
    cols = [c for c in experiments.ROW_COLUMNS if c != "seconds"]
    assert one[cols].equals(two[cols])


def test_iwfqi_source_study_runs_both_variants_at_matched_sizes():
    rows = studies.study_rows("iwfqi-source", "frozen_lake", methods=["iwfqi", "iwfqi_select"],
                              sample_sizes=[20], runs=1, grid=[1, 3])
    sourced = rows[rows["method"].isin(studies.SOURCE_METHODS)]
    got = sorted(set(zip(sourced["method"], sourced["source_per_pair"])))
    assert got == [("iwfqi", 1.0), ("iwfqi", 3.0), ("iwfqi_select", 1.0), ("iwfqi_select", 3.0)]
    assert studies.study_total("iwfqi-source", ["iwfqi", "iwfqi_select"], [20], 1, [1, 3]) == len(rows)
