"""Ties made explicit: "first" keeps the deterministic choice, "random" is uniform among tied actions."""
from __future__ import annotations

import numpy as np
import pytest

from ibe_core import baselines, envs, planning


def tied_mdp(S=5, A=4):
    """Every action of a state has the same row and reward: all actions tie everywhere."""
    rng = np.random.default_rng(0)
    rows = rng.random((S, 1, S))
    P = np.repeat(rows / rows.sum(axis=2, keepdims=True), A, axis=1)
    R = np.repeat(rng.normal(size=(S, 1)), A, axis=1)
    return P, R


def test_first_is_the_default_and_random_is_reproducible():
    P, R = tied_mdp()
    default = planning.solve(P, R, 0.9)
    first = planning.solve(P, R, 0.9, ties="first")
    np.testing.assert_array_equal(default.policy, first.policy)
    a = planning.solve(P, R, 0.9, ties="random", rng=np.random.default_rng(5))
    b = planning.solve(P, R, 0.9, ties="random", rng=np.random.default_rng(5))
    np.testing.assert_array_equal(a.policy, b.policy)
    np.testing.assert_array_equal(a.values, first.values)  # only the policy depends on the rule


def test_random_ties_are_uniform_among_the_tied_actions():
    P, R = tied_mdp(S=5, A=4)
    picks = np.array([planning.solve(P, R, 0.9, ties="random", rng=np.random.default_rng(k)).policy
                      for k in range(400)])
    freq = np.stack([(picks == a).mean(axis=0) for a in range(4)])  # (A, S)
    # 400 draws per state: each frequency within 4 standard errors of 1/4
    assert np.abs(freq - 0.25).max() <= 4 * np.sqrt(0.25 * 0.75 / 400)


def test_random_ties_only_choose_near_optimal_actions():
    prob = envs.make("frozen_lake", seed=0)
    P, R, gamma = prob.target.P, prob.target.R, prob.target.gamma
    tol = 1e-8
    for radius, uncertainty in ((0.0, "tv"), (0.3, "tv"), (0.05, "kl"), (0.1, "chi2")):
        best = planning.solve(P, R, gamma, radius=radius, uncertainty=uncertainty, tol=tol)
        for k in range(5):
            pi = planning.solve(P, R, gamma, radius=radius, uncertainty=uncertainty, tol=tol,
                                ties="random", rng=np.random.default_rng(k)).policy
            V = planning.evaluate(pi, P, R, gamma, radius=radius, uncertainty=uncertainty)
            # a 2 tol-greedy policy loses at most 2 tol / (1 - gamma) (plus the values' own tol)
            assert (V >= best.values - 2 * tol / (1 - gamma) - 2 * tol).all()


def test_over_conservative_dro_depends_on_tie_order():
    # its radii make every continuation equal: the policy is greedy on reward, and the rule decides
    prob = envs.make("frozen_lake", seed=0)
    Ps, Pt, R, gamma = prob.source.P, prob.target.P, prob.target.R, prob.target.gamma
    first = baselines.over_conservative_dro_policy(Ps, Pt, R, gamma, 0.1)
    rand = [baselines.over_conservative_dro_policy(Ps, Pt, R, gamma, 0.1, ties="random",
                                                   rng=np.random.default_rng(k)) for k in range(3)]
    assert any((r != first).any() for r in rand)


def test_greedy_policy_of_learned_values():
    Q = np.array([[1.0, 1.0 + 1e-12, 0.0], [0.0, 2.0, 2.0]])
    np.testing.assert_array_equal(baselines.greedy_policy(Q), [1, 1])
    seen = {tuple(baselines.greedy_policy(Q, "random", np.random.default_rng(k))) for k in range(50)}
    assert seen == {(0, 1), (0, 2), (1, 1), (1, 2)}  # 1e-12 is within the relative tolerance


@pytest.mark.parametrize(
    ("call", "match"),
    [
        (lambda P, R: planning.solve(P, R, 0.9, ties="last"), r"Unknown ties 'last'; allowed: first, random"),
        (lambda P, R: planning.solve(P, R, 0.9, ties="random"), r"ties='random' needs rng"),
        (lambda P, R: planning.solve(P, R, 0.9, ties="random", rng=3), r"rng must be a numpy.random.Generator"),
        (lambda P, R: baselines.greedy_policy(R, ties="up"), r"Unknown ties 'up'"),
    ],
)
def test_bad_tie_rules_are_refused(call, match):
    P, R = tied_mdp()
    with pytest.raises(ValueError, match=match):
        call(P, R)


def test_sweep_ties_and_sampling_settings_give_the_same_rows_for_any_worker_count():
    from ibe_core import experiments

    config = experiments.SweepConfig(ties="random", sampling="per-pair")
    kw = {"sample_sizes": [2], "runs": 2, "setting": ["nonrobust", "robust"], "config": config}
    methods = ["vanilla", "dro_conservative", "q_learning"]
    one = experiments.sweep("frozen_lake", methods, n_jobs=1, **kw)
    two = experiments.sweep("frozen_lake", methods, n_jobs=2, **kw)
    cols = [c for c in one.columns if c != "seconds"]
    assert one[cols].equals(two[cols])
    first = experiments.sweep("frozen_lake", ["dro_conservative"], sample_sizes=[2], runs=1)
    rand = one[(one.method == "dro_conservative") & (one.setting == "nonrobust")]
    assert rand.performance.iloc[0] != first.performance.iloc[0]  # the tie rule matters for this planner
    with pytest.raises(ValueError, match="Unknown ties 'last'"):
        experiments.SweepConfig(ties="last")
    with pytest.raises(ValueError, match="Unknown sampling 'pairs'; allowed: total, per-pair"):
        experiments.SweepConfig(sampling="pairs")


def test_tied_actions_mark_what_random_ties_choose_from():
    P, R = tied_mdp(S=5, A=4)
    res = planning.solve(P, R, 0.9)
    assert planning.tied_actions(P, R, 0.9, res.values).all()
    prob = envs.make("frozen_lake", seed=0)
    P, R, gamma = prob.target.P, prob.target.R, prob.target.gamma
    res = planning.solve(P, R, gamma)
    mask = planning.tied_actions(P, R, gamma, res.values)
    assert mask[np.arange(P.shape[0]), res.policy].all()  # the chosen action is always among the best
    for k in range(5):
        pi = planning.solve(P, R, gamma, ties="random", rng=np.random.default_rng(k)).policy
        assert mask[np.arange(P.shape[0]), pi].all()
