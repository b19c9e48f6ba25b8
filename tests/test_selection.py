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
