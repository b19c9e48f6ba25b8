"""The compiled extra trees: equal to their fully grown twin, distributed like scikit-learn's."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ibe_core import _extra_trees as et


def random_problem(rng, n, F, q, grid: bool):
    """Inputs on a coarse grid (many ties and constant features) or continuous ones."""
    def inputs(rows):
        if grid:
            return rng.integers(0, 3, size=(rows, F)) / 2.0
        return rng.normal(size=(rows, F))
    y = rng.normal(size=n)
    if grid:
        y = np.round(y)  # equal targets: leaves before the last split
    return inputs(n), y, rng.uniform(0.1, 3.0, size=n), inputs(q)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 25), F=st.integers(1, 5), q=st.integers(0, 12),
       min_leaf=st.integers(1, 3), grid=st.booleans())
def test_grown_where_asked_equals_the_fully_grown_twin(seed, n, F, q, min_leaf, grid):
    rng = np.random.default_rng(seed)
    X, y, w, Xq = random_problem(rng, n, F, q, grid)
    fast = et.forest_predict(X, y, w, Xq, 5, seed, min_leaf)
    slow = et.reference_predict(X, y, w, Xq, 5, seed, min_leaf)
    np.testing.assert_array_equal(fast, slow)


def test_fully_grown_trees_interpolate_their_targets():
    rng = np.random.default_rng(1)
    X, y, w, _ = random_problem(rng, 30, 3, 0, grid=False)
    np.testing.assert_array_equal(et.forest_predict(X, y, w, X, 4, 0), y)


def test_a_seed_fixes_the_forest_and_another_seed_changes_it():
    rng = np.random.default_rng(2)
    X, y, w, Xq = random_problem(rng, 20, 2, 6, grid=False)
    a = et.forest_predict(X, y, w, Xq, 3, 11)
    np.testing.assert_array_equal(a, et.forest_predict(X, y, w, Xq, 3, 11))
    assert not np.array_equal(a, et.forest_predict(X, y, w, Xq, 3, 12))


@pytest.mark.parametrize("case", range(6))
def test_forest_means_match_scikit_learn_within_monte_carlo_noise(case):
    """Same algorithm, other random numbers: the mean over many trees agrees to a few standard errors."""
    from sklearn.ensemble import ExtraTreesRegressor

    rng = np.random.default_rng(100 + case)
    X, y, w, Xq = random_problem(rng, 12 + 4 * case, 1 + case % 3, 8, grid=case % 2 == 0)
    trees, min_leaf = 1500, 1 + case // 4
    sk = ExtraTreesRegressor(n_estimators=trees, min_samples_leaf=min_leaf, random_state=case)
    sk.fit(X, y, sample_weight=w)
    per_tree = np.array([tree.predict(Xq.astype(np.float32)) for tree in sk.estimators_])
    ours = et.forest_predict(X, y, w, Xq, trees, case, min_leaf)
    # standard error of the difference of two independent means of `trees` draws
    se = per_tree.std(axis=0) * np.sqrt(2.0 / trees)
    assert np.all(np.abs(ours - per_tree.mean(axis=0)) <= 5 * se + 1e-12)


def test_the_draws_of_both_twins_are_the_same_numbers():
    key = et._py_root_key(7, 3)
    assert int(et._root_key(np.uint64(7), 3)) == key
    assert int(et._child_key(np.uint64(key), 1)) == et._py_child_key(key, 1)
    assert [et._draw(np.uint64(key), i) for i in range(5)] == [et._py_draw(key, i) for i in range(5)]
    assert all(0.0 <= et._py_draw(key, i) < 1.0 for i in range(100))


@pytest.mark.parametrize("args, match", [
    ((np.zeros((2, 2)), np.zeros(3), np.ones(2), np.zeros((1, 2)), 2), "expected X"),
    ((np.zeros((2, 2)), np.zeros(2), np.ones(2), np.zeros((1, 3)), 2), "expected X"),
    ((np.zeros((2, 2)), np.zeros(2), np.array([1.0, 0.0]), np.zeros((1, 2)), 2), "every weight positive"),
    ((np.zeros((0, 2)), np.zeros(0), np.ones(0), np.zeros((1, 2)), 2), "at least one row"),
    ((np.zeros((2, 1)), np.zeros(2), np.ones(2), np.zeros((1, 1)), 0), "n_trees = 0"),
])
def test_rejects_bad_forest_inputs(args, match):
    with pytest.raises(ValueError, match=match):
        et.forest_predict(*args, seed=0)
