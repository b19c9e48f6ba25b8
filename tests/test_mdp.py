"""Validation of TabularMDP, ShiftProblem, Layout and the shared argument checks."""
from __future__ import annotations

import numpy as np
import pytest

from ibe_core import Layout, ShiftProblem, TabularMDP, checks


def _uniform(S=3, A=2):
    return np.full((S, A, S), 1.0 / S), np.zeros((S, A))


def test_valid_mdp_is_frozen_and_copied():
    P, R = _uniform()
    mdp = TabularMDP(P, R, 0.9, "toy")
    P[0, 0, 0] = 5.0
    assert mdp.P[0, 0, 0] == pytest.approx(1 / 3)
    with pytest.raises(ValueError):
        mdp.P[0, 0, 0] = 1.0
    assert (mdp.n_states, mdp.n_actions) == (3, 2)


def test_row_sum_error_names_the_pair():
    P, R = _uniform()
    P[2, 1, 0] -= 0.0003
    with pytest.raises(ValueError, match=r"P\[2, 1\] sums to 0.9997; each row must sum to 1"):
        TabularMDP(P, R, 0.9)


def test_row_sum_tolerance_is_1e_9():
    P, R = _uniform()
    P[0, 0, 0] += 5e-10
    TabularMDP(P, R, 0.9)
    P[0, 0, 0] += 5e-9
    with pytest.raises(ValueError, match="each row must sum to 1"):
        TabularMDP(P, R, 0.9)


@pytest.mark.parametrize(
    "mutate, match",
    [
        (lambda P, R: (P[:, :, :2], R), r"shape \(3, 2, 2\); a kernel must have shape \(S, A, S\)"),
        (lambda P, R: (P[0], R), "must have 3 dimensions"),
        (lambda P, R: (np.where(np.arange(3) == 1, np.nan, P), R), "must be finite"),
        (lambda P, R: (P * np.array([-1, 1, 1]), R), "must be nonnegative"),
        (lambda P, R: (P, R[:, :1]), r"expected \(S, A\) = \(3, 2\)"),
        (lambda P, R: (P, np.full((3, 2), np.inf)), "must be finite"),
    ],
)
def test_invalid_mdp_inputs(mutate, match):
    P, R = mutate(*_uniform())
    with pytest.raises(ValueError, match=match):
        TabularMDP(P, R, 0.9)


@pytest.mark.parametrize("gamma", [1.0, -0.1, 1.5, float("nan"), "0.9", True])
def test_gamma_outside_unit_interval(gamma):
    P, R = _uniform()
    with pytest.raises(ValueError, match="gamma"):
        TabularMDP(P, R, gamma)


def _problem(**overrides):
    P, R = _uniform()
    kw = dict(
        source=TabularMDP(P, R, 0.9),
        target=TabularMDP(P, R, 0.9),
        features=np.arange(3.0)[:, None],
    )
    kw.update(overrides)
    return ShiftProblem(**kw)


def test_shift_problem_valid():
    prob = _problem()
    assert prob.feature_names == ("phi0",)
    assert prob.n_states == 3 and prob.gamma == 0.9


def test_shift_problem_rewards_must_match():
    P, R = _uniform()
    R2 = R.copy()
    R2[1, 0] = 1.0
    with pytest.raises(ValueError, match=r"R\[1, 0\] is 0.0 in the source but 1.0 in the target"):
        _problem(target=TabularMDP(P, R2, 0.9))


def test_shift_problem_shapes_and_gamma_must_match():
    P4 = np.full((4, 2, 4), 0.25)
    with pytest.raises(ValueError, match="they must match"):
        _problem(target=TabularMDP(P4, np.zeros((4, 2)), 0.9))
    P, R = _uniform()
    with pytest.raises(ValueError, match="gamma"):
        _problem(target=TabularMDP(P, R, 0.8))


def test_shift_problem_feature_shape():
    with pytest.raises(ValueError, match=r"features has shape \(2, 1\); expected \(S, M\) with S = 3"):
        _problem(features=np.zeros((2, 1)))


def _layout(**overrides):
    kw = dict(
        shape=(1, 3),
        cells=[[0, 0], [0, 1], [0, 2]],
        labels=[["S", "F", "G"]],
        action_names=("left", "right"),
        action_arrows=[[0, -1], [0, 1]],
    )
    kw.update(overrides)
    return Layout(**kw)


def test_layout_validation():
    assert _layout().n_states == 3
    with pytest.raises(ValueError, match="inside the 1x3 grid"):
        _layout(cells=[[0, 0], [0, 1], [0, 3]])
    with pytest.raises(ValueError, match="action_arrows must have shape"):
        _layout(action_arrows=[[0, 1]])
    with pytest.raises(ValueError, match="layout places 2 states but the MDP has 3"):
        _problem(layout=_layout(cells=[[0, 0], [0, 1]]))


def test_radius_check():
    assert checks.check_radius(0.1, 2, 3).shape == (2, 3)
    with pytest.raises(ValueError, match=r"radius\[0, 1\] = -0.1; a TV radius must be nonnegative"):
        checks.check_radius(np.array([[0.0, -0.1, 0.0], [0, 0, 0]]), 2, 3)
    with pytest.raises(ValueError, match="scalar or an"):
        checks.check_radius(np.zeros(3), 2, 3)


def test_counts_check():
    with pytest.raises(ValueError, match="counts must be nonnegative"):
        checks.check_counts(-np.ones((2, 1, 2)))
    with pytest.raises(ValueError, match="whole numbers"):
        checks.check_counts(np.full((2, 1, 2), 0.5))
    with pytest.raises(ValueError, match="to match the kernel"):
        checks.check_counts(np.zeros((2, 1, 2)), shape=(3, 1, 3))


def test_policy_check():
    assert checks.check_policy([0, 1, 1], 3, 2).shape == (3, 2)
    with pytest.raises(ValueError, match=r"policy\[2\] = 2; actions must lie in \[0, 2\)"):
        checks.check_policy([0, 1, 2], 3, 2)
    with pytest.raises(ValueError, match="sum to 1"):
        checks.check_policy(np.full((3, 2), 0.6), 3, 2)


def test_choice_and_rng_checks():
    with pytest.raises(ValueError, match="Unknown method 'x'; allowed: a, b"):
        checks.check_choice("x", ("a", "b"), "method")
    with pytest.raises(ValueError, match="numpy.random.Generator"):
        checks.check_rng(np.random.RandomState(0))
