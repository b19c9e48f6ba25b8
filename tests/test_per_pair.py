"""Per-pair sampling: n next states for every pair (the setting of the paper's Sec. 4.3)."""
from __future__ import annotations

import numpy as np
import pytest

from ibe_core import envs, sampling


@pytest.fixture(scope="module")
def frozen_lake_P():
    return envs.make("frozen_lake", seed=0).target.P


def test_every_pair_gets_exactly_n(frozen_lake_P):
    counts = sampling.sample_counts(frozen_lake_P, 7, np.random.default_rng(0), per_pair=True)
    assert counts.shape == frozen_lake_P.shape and counts.dtype == np.int64
    assert (counts.sum(axis=2) == 7).all()
    assert (counts[frozen_lake_P == 0] == 0).all()
    again = sampling.sample_counts(frozen_lake_P, 7, np.random.default_rng(0), per_pair=True)
    np.testing.assert_array_equal(counts, again)


def test_per_pair_draws_follow_the_rows(frozen_lake_P):
    # the mean of many per-pair count rows is n P[s, a], within a few binomial standard errors
    rng = np.random.default_rng(1)
    n, draws = 20, 300
    total = sum(sampling.sample_counts(frozen_lake_P, n, rng, per_pair=True) for _ in range(draws))
    expected = draws * n * frozen_lake_P
    se = np.sqrt(draws * n * frozen_lake_P * (1 - frozen_lake_P)) + 1e-12
    assert (np.abs(total - expected) <= 5 * se + 1e-9).all()


def test_per_pair_transitions_are_pair_major(frozen_lake_P):
    S, A = frozen_lake_P.shape[:2]
    tr = sampling.sample_transitions(frozen_lake_P, 3, np.random.default_rng(2), per_pair=True)
    assert len(tr) == S * A * 3
    np.testing.assert_array_equal(tr.s * A + tr.a, np.repeat(np.arange(S * A), 3))


def test_zero_per_pair_is_empty(frozen_lake_P):
    counts = sampling.sample_counts(frozen_lake_P, 0, np.random.default_rng(0), per_pair=True)
    assert counts.sum() == 0


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"n": 10**6, "per_pair": True}, r"n = 1000000 per pair with per_pair=True is 64000000 samples on 64 pairs; .*\(n <= 156250\)"),
        ({"n": 5, "per_pair": "yes"}, r"per_pair must be True or False"),
        ({"n": -1, "per_pair": True}, r"number of samples n must be a whole number in \[0, 10,000,000\], got -1"),
    ],
)
def test_bad_input_is_refused(frozen_lake_P, kwargs, match):
    with pytest.raises(ValueError, match=match):
        sampling.sample_counts(frozen_lake_P, rng=np.random.default_rng(0), **kwargs)


def test_sweep_with_per_pair_sampling():
    from ibe_core import experiments

    config = experiments.SweepConfig(sampling="per-pair")
    rows = experiments.sweep("frozen_lake", ["vanilla"], sample_sizes=[3], runs=2, config=config)
    total = experiments.sweep("frozen_lake", ["vanilla"], sample_sizes=[3], runs=2)
    # 3 per pair covers every pair: a far smaller TV error than 3 transitions in all
    assert (rows.tv_error < total.tv_error).all()
    with pytest.raises(ValueError, match="Unknown sampling 'pairs'; allowed: total, per-pair"):
        experiments.SweepConfig(sampling="pairs")
