"""envs.from_gymnasium: two configurations of one gymnasium tabular world."""
from __future__ import annotations

import gymnasium
import numpy as np
import pytest
from gymnasium.envs.toy_text.frozen_lake import generate_random_map

from ibe_core import envs, planning

CASES = [
    ("FrozenLake-v1", {"is_slippery": False}, {"is_slippery": True}),
    ("FrozenLake-v1", {"success_rate": 0.8}, {"success_rate": 0.4}),
    ("CliffWalking-v1", {}, {"is_slippery": True}),
    ("Taxi-v4", {}, {"is_rainy": True}),
]


def gym_tables(env_id, kwargs):
    """gymnasium's own model, read the plainest way."""
    model = gymnasium.make(env_id, **kwargs).unwrapped.P
    S, A = len(model), len(model[0])
    P, R = np.zeros((S, A, S)), np.zeros((S, A))
    for s in model:
        for a in model[s]:
            for prob, nxt, reward, _ in model[s][a]:
                P[s, a, nxt] += prob
                R[s, a] += prob * reward
    return P, R


@pytest.mark.parametrize("env_id, src, tgt", CASES)
def test_kernels_are_gymnasiums_own(env_id, src, tgt):
    prob = envs.from_gymnasium(env_id, src, tgt, absorb_terminal=False)
    Ps, R = gym_tables(env_id, src)
    Pt, _ = gym_tables(env_id, tgt)
    np.testing.assert_allclose(prob.source.P, Ps, atol=1e-12)
    np.testing.assert_allclose(prob.target.P, Pt, atol=1e-12)
    np.testing.assert_allclose(prob.R, R, atol=1e-12)   # expected reward under the source
    assert 0.5 * np.abs(prob.source.P - prob.target.P).sum(axis=2).max() > 0.1
    assert prob.name == f"gymnasium:{env_id}"
    again = envs.from_gymnasium(**prob.params)
    np.testing.assert_array_equal(again.target.P, prob.target.P)


@pytest.mark.parametrize("env_id, src, tgt", CASES)
def test_terminal_states_become_absorbing(env_id, src, tgt):
    prob = envs.from_gymnasium(env_id, src, tgt)
    raw = envs.from_gymnasium(env_id, src, tgt, absorb_terminal=False)
    ends = np.flatnonzero((prob.source.P[:, :, :] != raw.source.P).any(axis=(1, 2))
                          | (prob.R != raw.R).any(axis=1))
    loops = np.all([np.allclose(prob.source.P[s, :, s], 1) and np.allclose(prob.target.P[s, :, s], 1)
                    and np.all(prob.R[s] == 0) for s in ends])
    assert loops
    others = np.setdiff1d(np.arange(prob.n_states), ends)
    np.testing.assert_array_equal(prob.source.P[others], raw.source.P[others])
    if env_id == "CliffWalking-v1":
        assert 47 in ends      # gymnasium's goal is not absorbing in its own model


def test_random_maps_and_layout():
    desc_s = generate_random_map(size=5, seed=1)
    desc_t = generate_random_map(size=5, seed=2)
    prob = envs.from_gymnasium("FrozenLake-v1", {"desc": desc_s}, {"desc": desc_t})
    assert prob.n_states == 25 and prob.layout.shape == (5, 5)
    assert "".join(prob.layout.labels.ravel()) == "".join(desc_s)
    V, _ = planning.solve(prob.target.P, prob.R, prob.gamma)
    assert np.isfinite(V).all()


def test_taxi_features_and_layout():
    prob = envs.from_gymnasium("Taxi-v4", {}, {"fickle_passenger": True})
    assert prob.features.shape == (500, 4) and prob.features.min() == 0 and prob.features.max() == 1
    assert prob.layout.shape == (5, 5) and prob.layout.action_names[4] == "pick-up"


@pytest.mark.parametrize("args, match", [
    (("Lunar-v9", {}, {}), "unknown gymnasium environment 'Lunar-v9'"),
    (("CartPole-v1", {}, {}), "does not expose its model as env.unwrapped.P"),
    (("FrozenLake-v1", {"map_name": "4x4"}, {"map_name": "8x8"}), "the source has 16 states .* the target 64"),
    (("FrozenLake-v1", {"slippery": True}, {}), r"gymnasium.make\('FrozenLake-v1', \*\*source_kwargs\) failed"),
    (("FrozenLake-v1", {}, ["is_slippery"]), "target_kwargs must be a mapping"),
    ((42, {}, {}), "env_id must be a gymnasium id"),
])
def test_bad_imports_are_refused(args, match):
    with pytest.raises(ValueError, match=match):
        envs.from_gymnasium(*args)
