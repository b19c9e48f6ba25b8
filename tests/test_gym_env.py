"""TabularEnv: an (estimated) kernel as a gymnasium environment."""
from __future__ import annotations

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from ibe_core import envs, estimation, sampling, side_info
from ibe_core.gym_env import ENV_ID, TabularEnv


@pytest.fixture(scope="module")
def lake():
    return envs.make("frozen_lake")


def test_passes_gymnasiums_checker(lake):
    # made through gymnasium.make the environment has a spec, so the render modes are checked too
    check_env(gymnasium.make(ENV_ID, P=lake.target.P, R=lake.R, render_mode="ansi").unwrapped)
    check_env(TabularEnv(lake.target.P, lake.R, initial=0), skip_render_check=True)


def test_registered_id_makes_the_environment(lake):
    env = gymnasium.make(ENV_ID, P=lake.target.P, R=lake.R, gamma=0.8, max_episode_steps=7)
    assert isinstance(env.unwrapped, TabularEnv) and env.unwrapped.gamma == 0.8
    env.reset(seed=0)
    steps = 0
    while True:
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        steps += 1
        if terminated or truncated:
            break
    assert steps == 7 and truncated and not terminated


def test_seeded_reset_repeats_the_episode(lake):
    def episode(seed):
        env = TabularEnv(lake.target.P, lake.R)
        obs, _ = env.reset(seed=seed)
        out = [obs]
        for t in range(30):
            obs, reward, *_ = env.step(t % 4)
            out.append((obs, reward))
        return out

    assert episode(3) == episode(3) and episode(3) != episode(4)


def test_steps_sample_from_the_kernel():
    P = np.zeros((3, 1, 3))
    P[:, 0] = [0.2, 0.5, 0.3]
    env = TabularEnv(P, np.arange(3.0)[:, None], initial=1)
    env.reset(seed=0)
    nxt = [env.step(0)[0] for _ in range(20_000)]
    freq = np.bincount(nxt, minlength=3) / len(nxt)
    np.testing.assert_allclose(freq, [0.2, 0.5, 0.3], atol=0.015)
    env.reset(seed=1)
    assert env.state == 1 and env.step(0)[1] == 1.0


def test_an_estimate_can_be_wrapped_and_run(lake):
    counts = sampling.sample_counts(lake.target.P, n=500, rng=np.random.default_rng(0))
    info = side_info.oracle("density_local", lake.source.P, lake.target.P)
    P_hat = estimation.estimate(counts, lake.source.P, info)
    env = gymnasium.make(ENV_ID, P=P_hat, R=lake.R, max_episode_steps=20)
    returns = []
    for episode in range(3):
        env.reset(seed=episode)
        total, done = 0.0, False
        while not done:
            _, r, terminated, truncated, _ = env.step(env.action_space.sample())
            total, done = total + r, terminated or truncated
        returns.append(total)
    assert np.isfinite(returns).all()


@pytest.mark.parametrize("kwargs, match", [
    ({"P": np.full((2, 1, 2), 0.4)}, r"P\[0, 0\] sums to 0.8"),
    ({"R": np.zeros((3, 1))}, r"R has shape \(3, 1\)"),
    ({"gamma": 1.5}, r"gamma must be a number in \[0, 1\)"),
    ({"initial": 5}, r"a start state must be an integer in \[0, 2\)"),
    ({"initial": [0.5, 0.6]}, "probability vector of shape"),
    ({"render_mode": "human"}, "render_mode must be None or 'ansi'"),
])
def test_bad_arguments(kwargs, match):
    args = {"P": np.full((2, 1, 2), 0.5), "R": np.zeros((2, 1)), **kwargs}
    with pytest.raises(ValueError, match=match):
        TabularEnv(**args)


def test_bad_action_and_step_before_reset():
    env = TabularEnv(np.full((2, 1, 2), 0.5), np.zeros((2, 1)))
    with pytest.raises(RuntimeError, match="reset"):
        env.step(0)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"outside Discrete\(1\)"):
        env.step(3)
