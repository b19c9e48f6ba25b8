"""Choosing the side information by k-fold held-out log-likelihood."""
from __future__ import annotations

import numpy as np
import pytest

from ibe_core import envs, experiments, sampling, side_info


@pytest.fixture(scope="module")
def lake():
    prob = envs.make("frozen_lake", seed=0)
    return prob.source.P, prob.target.P


def test_the_right_side_information_beats_a_wrong_one(lake):
    Ps, Pt = lake
    S, A, _ = Ps.shape
    tr = sampling.sample_transitions(Pt, 40 * S * A, np.random.default_rng(0))
    candidates = {
        "pinned to the source": side_info.Distance(np.zeros((S, A))),  # forces P_hat = Ps
        "oracle density": side_info.oracle("density_local", Ps, Pt),  # contains Pt
    }
    choice = experiments.select_side_info(tr, Ps, candidates, folds=5, rng=np.random.default_rng(1))
    assert choice.best == "oracle density"
    assert set(choice.scores) == set(candidates)
    assert all(v.shape == (5,) and np.isfinite(v).all() for v in choice.fold_scores.values())
    again = experiments.select_side_info(tr, Ps, candidates, folds=5, rng=np.random.default_rng(1))
    assert again.scores == choice.scores


def test_smoothing_keeps_unseen_next_states_finite(lake):
    Ps, _ = lake
    S, A, _ = Ps.shape
    # a target that always moves to state 0, scored by candidates that (mostly) forbid it
    s = np.repeat(np.arange(S), 3)
    tr = sampling.Transitions(s, np.zeros_like(s), np.zeros_like(s))
    caps = side_info.Density(np.zeros((S, A, S)) + 1e-6)
    with pytest.raises(ValueError):  # an empty density set is refused, not scored
        experiments.select_side_info(tr, Ps, {"empty": caps}, folds=3, rng=np.random.default_rng(0))
    choice = experiments.select_side_info(tr, Ps, {"source": side_info.Distance(np.zeros((S, A))), "vanilla": None},
                                          folds=3, rng=np.random.default_rng(0), smoothing=1e-3)
    assert choice.best == "vanilla"
    assert choice.scores["source"] >= np.log(1e-3 / S)  # one transition costs at most log(S / smoothing)


def test_study_rows(lake):
    rows = experiments.selection_study("frozen_lake", sizes=[200], runs=2, kinds=("distance",), folds=3)
    assert len(rows) == 2 and {r["chosen"] for r in rows} <= {"vanilla", "distance"}
    assert all(isinstance(r["hit"], bool) for r in rows)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"folds": 1}, r"folds = 1; it must be an integer >= 2"),
        ({"folds": 10**6}, r"folds = 1000000 but there are only 30 transitions"),
        ({"smoothing": 0.0}, r"smoothing = 0.0; it must lie strictly between 0 and 1"),
        ({"candidates": {}}, r"candidates must be a non-empty mapping"),
        ({"candidates": {3: None}}, r"candidate names must be strings"),
        ({"rng": None}, r"rng must be a numpy.random.Generator"),
    ],
)
def test_bad_input_is_refused(lake, kwargs, match):
    Ps, Pt = lake
    tr = sampling.sample_transitions(Pt, 30, np.random.default_rng(0))
    args = {"candidates": {"vanilla": None}, "folds": 5, "rng": np.random.default_rng(0)} | kwargs
    with pytest.raises(ValueError, match=match):
        experiments.select_side_info(tr, Ps, **args)


def test_hit_rates_count_hits_with_a_wilson_interval():
    import pandas as pd

    from ibe_core.experiments import selection

    rows = pd.DataFrame({"env": ["frozen_lake"] * 4, "n": [10, 10, 10, 50], "hit": [True, False, True, False],
                         "chosen": ["a", "b", "a", "b"], "best_by_tv": ["a", "a", "a", "c"],
                         "tv_chosen": [0.1, 0.3, 0.2, 0.5], "tv_best": [0.1, 0.2, 0.2, 0.4]})
    out = selection.hit_rates(rows).set_index("n")
    assert out.loc[10, "hits"] == 2 and out.loc[10, "runs"] == 3 and out.loc[10, "hit_rate"] == pytest.approx(2 / 3)
    assert out.loc[10, "tv_regret"] == pytest.approx(0.1 / 3) and out.loc[10, "chosen_most"] == "a"
    # Wilson's interval: inside [0, 1], around the rate, and not degenerate at 0 hits
    assert 0 < out.loc[10, "ci_low"] < 2 / 3 < out.loc[10, "ci_high"] < 1
    assert out.loc[50, "ci_low"] == 0 and 0.5 < out.loc[50, "ci_high"] < 1
    low, high = selection._wilson(50, 100)
    assert (low, high) == pytest.approx((0.4038, 0.5962), abs=1e-4)


def test_the_study_reports_progress_and_the_tv_of_both_choices():
    seen = []
    rows = experiments.selection_study("frozen_lake", sizes=[100, 200], runs=2, kinds=("distance",), folds=3,
                                       progress=lambda d, t: seen.append((d, t)))
    assert seen == [(1, 4), (2, 4), (3, 4), (4, 4)]
    for r in rows:
        assert r["tv_best"] <= r["tv_chosen"] + 1e-12 and (r["tv_best"] == r["tv_chosen"]) == r["hit"]
    with pytest.raises(ValueError, match="runs"):
        experiments.selection_study("frozen_lake", sizes=[100], runs=0)
