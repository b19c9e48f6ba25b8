"""Tests for ibe_core.sampling."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ibe_core import envs, sampling
from ibe_core.sampling import Transitions


def random_kernel(rng, S, A, zero_frac=0.3):
    """A kernel with some exact zeros (at least one positive entry per row)."""
    P = rng.random((S, A, S)) * (rng.random((S, A, S)) >= zero_frac)
    P[..., 0] += (P.sum(axis=2) == 0)
    return P / P.sum(axis=2, keepdims=True)


@pytest.fixture(scope="module")
def pendulum_P():
    return envs.make("pendulum").target.P


# ---------------------------------------------------------------- basic contract

def test_totals_shapes_and_dtypes(pendulum_P):
    S, A = pendulum_P.shape[:2]
    tr = sampling.sample_transitions(pendulum_P, 1000, np.random.default_rng(0))
    assert len(tr) == 1000
    for arr in (tr.s, tr.a, tr.s_next):
        assert arr.shape == (1000,) and arr.dtype == np.int64 and not arr.flags.writeable
    assert tr.s.max() < S and tr.a.max() < A and tr.s_next.max() < S and min(tr.s.min(), tr.a.min()) >= 0
    counts = sampling.sample_counts(pendulum_P, 1234, np.random.default_rng(1))
    assert counts.shape == (S, A, S) and counts.dtype == np.int64 and counts.sum() == 1234


def test_sample_counts_equals_counts_of_transitions(pendulum_P):
    S, A = pendulum_P.shape[:2]
    counts = sampling.sample_counts(pendulum_P, 5000, np.random.default_rng(42))
    tr = sampling.sample_transitions(pendulum_P, 5000, np.random.default_rng(42))
    np.testing.assert_array_equal(counts, sampling.counts_from_transitions(tr, S, A))


def test_same_seed_same_sample_and_different_seed_differs(pendulum_P):
    a = sampling.sample_transitions(pendulum_P, 300, np.random.default_rng(3))
    b = sampling.sample_transitions(pendulum_P, 300, np.random.default_rng(3))
    c = sampling.sample_transitions(pendulum_P, 300, np.random.default_rng(4))
    for f in ("s", "a", "s_next"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f))
    assert not np.array_equal(a.s_next, c.s_next)


def test_zero_samples():
    P = np.full((3, 2, 3), 1 / 3)
    tr = sampling.sample_transitions(P, 0, np.random.default_rng(0))
    assert len(tr) == 0
    assert sampling.sample_counts(P, 0, np.random.default_rng(0)).sum() == 0


def test_empirical_frequencies_approach_P():
    rng = np.random.default_rng(2024)
    P = random_kernel(rng, 4, 3)
    n = 240_000
    counts = sampling.sample_counts(P, n, np.random.default_rng(7))
    per_pair = counts.sum(axis=2)
    # pairs uniform: each expects n / 12 = 20000 draws, sd ~ 136
    assert np.abs(per_pair - n / 12).max() < 6 * np.sqrt(n / 12)
    freq = counts / per_pair[..., None]
    # next states: sd of a frequency is at most 0.5 / sqrt(20000) ~ 0.0035
    assert np.abs(freq - P).max() < 0.02
    assert (counts[P == 0] == 0).all()


def test_zero_probability_next_states_are_never_drawn():
    rng = np.random.default_rng(5)
    P = random_kernel(rng, 30, 4, zero_frac=0.8)
    counts = sampling.sample_counts(P, 50_000, rng)
    assert counts[P == 0].sum() == 0


def test_deterministic_rows():
    S, A = 5, 2
    P = np.zeros((S, A, S))
    target = np.arange(S * A).reshape(S, A) % S
    P[np.arange(S)[:, None], np.arange(A)[None], target] = 1.0
    tr = sampling.sample_transitions(P, 500, np.random.default_rng(0))
    np.testing.assert_array_equal(tr.s_next, target[tr.s, tr.a])


def test_rows_summing_to_one_within_tolerance_are_accepted():
    P = np.full((3, 1, 3), 1 / 3)
    P[0, 0, 2] += 5e-10                       # within checks.ROW_SUM_TOL
    counts = sampling.sample_counts(P, 3000, np.random.default_rng(0))
    assert counts.sum() == 3000


# ---------------------------------------------------------------- fast vs slow twins

@settings(max_examples=60, deadline=None)
@given(st.integers(1, 25), st.integers(1, 4), st.integers(0, 300), st.integers(0, 2**32 - 1))
def test_inverse_cdf_matches_searchsorted(S, A, n, seed):
    rng = np.random.default_rng(seed)
    P = random_kernel(rng, S, A, zero_frac=0.5)
    F = sampling.cumulative_rows(P)
    rows = rng.integers(0, S * A, size=n)
    u = rng.random(n)
    # the extreme uniforms, and exact CDF values below 1 (a tie goes to the next positive entry)
    u[: min(n, 2)] = [0.0, np.nextafter(1.0, 0.0)][: min(n, 2)]
    ties = F[rows[2:], rng.integers(0, S, size=max(n - 2, 0))]
    u[2:] = np.where((ties < 1.0) & (rng.random(ties.shape) < 0.5), ties, u[2:])
    fast = sampling.inverse_cdf(F, rows, u)
    slow = np.array([np.searchsorted(F[k], x, side="right") for k, x in zip(rows, u)], dtype=np.int64)
    np.testing.assert_array_equal(fast, slow)
    flatP = P.reshape(S * A, S)
    assert (flatP[rows, fast] > 0).all()


@settings(max_examples=40, deadline=None)
@given(st.integers(1, 8), st.integers(1, 3), st.integers(0, 200), st.integers(0, 2**32 - 1))
def test_counts_from_transitions_matches_loop(S, A, n, seed):
    rng = np.random.default_rng(seed)
    tr = Transitions(rng.integers(0, S, n), rng.integers(0, A, n), rng.integers(0, S, n))
    slow = np.zeros((S, A, S), dtype=np.int64)
    for s, a, t in zip(tr.s, tr.a, tr.s_next):
        slow[s, a, t] += 1
    np.testing.assert_array_equal(sampling.counts_from_transitions(tr, S, A), slow)


def test_fast_enough(pendulum_P):
    import time

    rng = np.random.default_rng(0)
    sampling.sample_counts(pendulum_P, 10_000, rng)
    start = time.perf_counter()
    for _ in range(10):
        sampling.sample_counts(pendulum_P, 10_000, rng)
    # measured about 4 ms per call; a loose bound that still catches a per-sample Python loop
    assert (time.perf_counter() - start) / 10 < 0.1


# ---------------------------------------------------------------- errors

GOOD_P = np.full((3, 2, 3), 1 / 3)


@pytest.mark.parametrize(
    "n, match",
    [
        (-1, r"number of samples n must be a whole number in \[0, 10,000,000\], got -1"),
        (10**7 + 1, r"number of samples n must be a whole number in \[0, 10,000,000\], got 10000001"),
        (1.5, r"number of samples n must be a whole number in \[0, 10,000,000\], got 1.5"),
        (100.0, r"n must be a whole number in \[0, 10,000,000\], got 100.0"),
        (True, r"n must be a whole number in \[0, 10,000,000\], got True"),
        ("10", r"n must be a whole number in \[0, 10,000,000\], got '10'"),
        (10**400, r"n must be a whole number in \[0, 10,000,000\], got an integer of 401 digits"),
    ],
)
@pytest.mark.parametrize("fn", [sampling.sample_transitions, sampling.sample_counts])
def test_bad_n_raises(fn, n, match):
    with pytest.raises(ValueError, match=match):
        fn(GOOD_P, n, np.random.default_rng(0))


def test_numpy_integer_n_is_accepted():
    assert sampling.sample_counts(GOOD_P, np.int64(7), np.random.default_rng(0)).sum() == 7


@pytest.mark.parametrize("rng", [0, None, np.random.RandomState(0)])
def test_bad_rng_raises(rng):
    with pytest.raises(ValueError, match=r"rng must be a numpy.random.Generator"):
        sampling.sample_counts(GOOD_P, 5, rng)


@pytest.mark.parametrize(
    "P, match",
    [
        (np.full((3, 2, 3), 0.3), r"P\[0, 0\] sums to 0.9; each row must sum to 1"),
        (np.full((3, 2, 4), 0.25), r"P has shape \(3, 2, 4\); a kernel must have shape \(S, A, S\)"),
        (np.full((3, 3), 1 / 3), r"P must have 3 dimensions"),
        (np.array([[[1.5, -0.5]], [[0.5, 0.5]]]), r"P\[0, 0, 1\] = -0.5; probabilities must be nonnegative"),
        (np.array([[[np.nan, 1.0]], [[0.5, 0.5]]]), r"all entries must be finite"),
    ],
)
def test_bad_kernel_raises(P, match):
    with pytest.raises(ValueError, match=match):
        sampling.sample_transitions(P, 5, np.random.default_rng(0))


def test_bad_transitions_raise():
    with pytest.raises(ValueError, match=r"Transitions arrays must have the same length"):
        Transitions([0, 1], [0, 1], [0])
    with pytest.raises(ValueError, match=r"Transitions.s must hold integers, got dtype float64"):
        Transitions([0.5], [0], [0])
    with pytest.raises(ValueError, match=r"Transitions.a must be one-dimensional"):
        Transitions([0], [[0]], [0])
    tr = Transitions([0, 3], [1, 0], [2, 1])
    with pytest.raises(ValueError, match=r"tr.s\[1\] = 3 is out of range; it must lie in \[0, 3\)"):
        sampling.counts_from_transitions(tr, 3, 2)
    with pytest.raises(ValueError, match=r"tr.a\[0\] = 1 is out of range; it must lie in \[0, 1\)"):
        sampling.counts_from_transitions(tr, 4, 1)
    with pytest.raises(ValueError, match=r"n_states must be a whole number in \[1, 5,000\], got 0"):
        sampling.counts_from_transitions(tr, 0, 2)
    with pytest.raises(ValueError, match=r"tr must be a sampling.Transitions, got tuple"):
        sampling.counts_from_transitions((tr.s, tr.a, tr.s_next), 4, 2)


def test_transitions_are_frozen():
    tr = Transitions([0], [0], [0])
    with pytest.raises(AttributeError):
        tr.s = np.array([1])
    with pytest.raises(ValueError):
        tr.s[0] = 1
