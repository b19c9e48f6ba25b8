"""Physics-based shift: kernels simulated from gymnasium's classic-control dynamics.

One shared checker over every physics environment (small grids and few
samples keep it fast), the vectorised gymnasium calls against one-state-at-a-
time twins, the physically expected direction of a change, and validation.
"""
from __future__ import annotations

import numpy as np
import pytest
from gymnasium.envs.classic_control.cartpole import CartPoleEnv
from hypothesis import given, settings
from hypothesis import strategies as st

from ibe_core import envs
from ibe_core.envs import physics, physics_worlds
from ibe_core.mdp import Layout, ShiftProblem

PHYSICS = [name for name in envs.names() if envs.is_physics(name)]
SMALL = {
    "cart_pole_physics": {"bins_x": 2, "bins_x_dot": 2, "bins_theta": 5, "bins_theta_dot": 5, "samples": 10},
    "pendulum_physics": {"bins_theta": 9, "bins_theta_dot": 9, "samples": 10},
    "acrobot_physics": {"bins_theta1": 3, "bins_theta2": 3, "bins_dtheta1": 2, "bins_dtheta2": 2, "samples": 3},
    "mountain_car_physics": {"bins_position": 6, "bins_velocity": 6, "samples": 4},
}


def tv(P, Q):
    return 0.5 * np.abs(P - Q).sum(axis=-1)


def test_the_four_families_are_registered_after_the_papers_six():
    assert PHYSICS == ["cart_pole_physics", "pendulum_physics", "acrobot_physics", "mountain_car_physics"]
    assert envs.names()[:6] == ["frozen_lake", "cliff_walking", "taxi", "cart_pole", "acrobot", "pendulum"]
    assert not any(envs.is_grid(name) for name in PHYSICS)
    assert not envs.is_physics("cart_pole")


@pytest.fixture(scope="module", params=PHYSICS)
def env(request):
    name = request.param
    return name, envs.make(name, **SMALL[name])


# ---------------------------------------------------------------- shared checker


def test_shapes_rows_and_rewards(env):
    name, prob = env
    spec = physics_worlds.SPECS[name]
    cells = int(np.prod([SMALL[name][f"bins_{ax.key}"] for ax in spec.axes]))
    S = cells + int(spec.terminal)
    assert isinstance(prob, ShiftProblem) and prob.name == name
    assert prob.source.P.shape == prob.target.P.shape == (S, len(spec.action_names), S)
    for P in (prob.source.P, prob.target.P):
        assert (P >= 0).all()
        np.testing.assert_allclose(P.sum(axis=2), 1.0, atol=1e-12)
    assert np.isfinite(prob.R).all() and prob.gamma == 0.9


def test_terminal_state_is_absorbing_with_reward_zero(env):
    name, prob = env
    if not physics_worlds.SPECS[name].terminal:
        pytest.skip("no terminal state")
    for P in (prob.source.P, prob.target.P):
        np.testing.assert_array_equal(P[-1, :, -1], 1.0)
    np.testing.assert_array_equal(prob.R[-1], 0.0)
    assert prob.features[-1, -1] == 1 and (prob.features[:-1, -1] == 0).all()


def test_kernels_are_stochastic_and_sparse(env):
    _, prob = env
    support = (prob.source.P > 0).sum(axis=2)
    assert support.max() >= 2, "one step from K start states in a cell should reach several cells"
    assert support.mean() < 0.5 * prob.n_states, "a step reaches a handful of cells, not all"


def test_source_differs_from_target_and_shares_support(env):
    _, prob = env
    assert tv(prob.source.P, prob.target.P).max() > 0.05
    # the pseudo-count lives on the union of the supports: every density ratio is finite
    np.testing.assert_array_equal(prob.source.P > 0, prob.target.P > 0)


def test_features_and_layout(env):
    _, prob = env
    f = prob.features
    assert f.min() >= 0 and f.max() <= 1 and len(prob.feature_names) == f.shape[1]
    assert np.unique(f, axis=0).shape[0] == prob.n_states
    lay = prob.layout
    assert isinstance(lay, Layout) and lay.n_states == prob.n_states
    assert set(lay.axis_names) <= set(prob.feature_names)


def test_params_rebuild_the_same_problem(env):
    name, prob = env
    assert set(prob.params) == set(envs.parameters(name))
    again = envs.make(name, **prob.params)
    np.testing.assert_array_equal(again.source.P, prob.source.P)
    np.testing.assert_array_equal(again.target.P, prob.target.P)
    np.testing.assert_array_equal(again.R, prob.R)


def test_deterministic_for_a_seed_and_different_for_another(env):
    name, prob = env
    other = envs.make(name, **{**SMALL[name], "seed": 1})
    assert not np.array_equal(other.source.P, prob.source.P)
    np.testing.assert_array_equal(other.R, prob.R)   # rewards come from the cell centres, not the draw


def test_unchanged_constants_give_identical_kernels(env):
    """Source and target step from the same start states, so equal physics means equal kernels."""
    name, _ = env
    nominal = {f"target_{c.name}": c.nominal for c in physics_worlds.SPECS[name].constants}
    same = envs.make(name, **SMALL[name], **nominal)
    np.testing.assert_array_equal(same.source.P, same.target.P)
    assert envs.describe_shift(same) == []


def test_rewards_do_not_depend_on_the_target(env):
    name, prob = env
    spec = physics_worlds.SPECS[name]
    changed = {f"target_{c.name}": 1.5 * c.nominal for c in spec.constants}
    np.testing.assert_array_equal(envs.make(name, **SMALL[name], **changed).R, prob.R)


def test_describe_shift_says_what_changed(env):
    name, prob = env
    spec = physics_worlds.SPECS[name]
    lines = envs.describe_shift(prob)
    assert len(lines) == len(spec.target_change)
    for (key, value), line in zip(spec.target_change.items(), lines):
        const = next(c for c in spec.constants if c.name == key)
        assert line.startswith(f"{const.label} {const.nominal:g} → {value:g}")


def test_scenarios_are_valid_problems(env):
    name, _ = env
    for scenario in physics_worlds.SCENARIOS[name]:
        params = physics_worlds.scenario_params(name, scenario)
        assert envs.describe_shift(envs.make(name, **SMALL[name], **params))


# ---------------------------------------------------------------- exact wording and defaults


def test_cart_pole_default_shift_in_words():
    prob = envs.make("cart_pole_physics", **SMALL["cart_pole_physics"])
    assert envs.describe_shift(prob) == ["pole half-length 0.5 → 1 m (2×)"]
    assert envs.describe_shift(envs.make("frozen_lake")) == []


@pytest.mark.parametrize("name", PHYSICS)
def test_default_sizes_stay_on_the_dense_path(name):
    spec = physics_worlds.SPECS[name]
    cells = int(np.prod([ax.bins for ax in spec.axes]))
    assert cells + int(spec.terminal) <= 500
    assert envs.parameters(name)["samples"] == spec.samples


def test_pendulum_default_grid_is_21_by_21():
    defaults = envs.parameters("pendulum_physics")
    assert (defaults["bins_theta"], defaults["bins_theta_dot"]) == (21, 21)


# ---------------------------------------------------------------- gymnasium calls vs one-at-a-time twins


def _cart_pole_one_by_one(constants, states, actions):
    env = CartPoleEnv()
    env.reset(seed=0)
    for k, v in constants.items():
        setattr(env, k, v)
    env.total_mass = env.masspole + env.masscart
    env.polemass_length = env.masspole * env.length
    out, done = [], []
    for s, a in zip(states, actions):
        env.state = np.array(s, dtype=np.float64)
        env.steps_beyond_terminated = None
        _, _, term, _, _ = env.step(int(a))
        out.append(np.array(env.state))
        done.append(term)
    return np.array(out), np.array(done)


def _pendulum_one_by_one(constants, states, actions):
    env = physics_worlds.pendulum_env(constants)
    out = []
    for s, a in zip(states, actions):
        env.state = np.array(s, dtype=np.float64)
        env.step(np.array([physics_worlds.PENDULUM_FRACTIONS[a] * env.max_torque]))
        out.append(np.array(env.state))
    out = np.array(out)
    out[:, 0] = (out[:, 0] + np.pi) % (2 * np.pi) - np.pi
    return out


constant = st.floats(0.2, 5.0)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10**6), scale=st.tuples(constant, constant, constant, constant, constant))
def test_vector_cart_pole_equals_gymnasium_single_env(seed, scale):
    spec = physics_worlds.CART_POLE
    constants = {c.name: c.nominal * f for c, f in zip(spec.constants, scale)}
    rng = np.random.default_rng(seed)
    states = rng.uniform([-2.4, -2, -0.2, -3], [2.4, 2, 0.2, 3], size=(20, 4))
    actions = rng.integers(0, 2, size=20)
    nxt, _, term = physics_worlds.simulate_cart_pole(constants, states, actions)
    ref, ref_term = _cart_pole_one_by_one(constants, states, actions)
    np.testing.assert_allclose(nxt, ref, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(term, ref_term)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10**6), scale=st.tuples(constant, constant, constant, constant))
def test_batched_pendulum_equals_one_state_at_a_time(seed, scale):
    spec = physics_worlds.PENDULUM
    constants = {c.name: c.nominal * f for c, f in zip(spec.constants, scale)}
    rng = np.random.default_rng(seed)
    states = rng.uniform([-np.pi, -8], [np.pi, 8], size=(20, 2))
    actions = rng.integers(0, 5, size=20)
    nxt, _, _ = physics_worlds.simulate_pendulum(constants, states, actions)
    np.testing.assert_allclose(nxt, _pendulum_one_by_one(constants, states, actions), rtol=0, atol=1e-12)


def test_counts_follow_the_simulated_steps():
    """The kernel is the histogram of binned gymnasium steps, checked by a plain loop."""
    name = "mountain_car_physics"
    spec = physics_worlds.SPECS[name]
    cfg = physics.check_params(spec, {**SMALL[name], "pseudo_count": 0.0})
    starts, actions = physics.draw_starts(cfg.dims, 3, cfg.samples, np.random.default_rng(cfg.seed))
    counts = physics.count_transitions(spec, cfg, cfg.target, starts, actions)
    env = physics_worlds.mountain_car_env(cfg.target)
    ref = np.zeros_like(counts)
    for k, (state, a) in enumerate(zip(starts, actions)):
        env.state = np.array(state)
        _, _, done, _, _ = env.step(int(a))
        pos, vel = env.state
        i = min(max(int((pos + 1.2) / (1.8 / 6)), 0), 5)
        j = min(max(int((vel + 0.07) / (0.14 / 6)), 0), 5)
        ref[k // (3 * cfg.samples), a, cfg.n_cells if done else i * 6 + j] += 1
    np.testing.assert_array_equal(counts, ref)
    prob = envs.make(name, **SMALL[name], pseudo_count=0.0)
    live = counts[:-1]
    np.testing.assert_allclose(prob.target.P[:-1], live / live.sum(axis=2, keepdims=True))


# ---------------------------------------------------------------- physically expected direction


def _theta_dot_moves(P, shape):
    """Mass of live next cells whose angular-velocity bin differs from the current one."""
    C = int(np.prod(shape))
    bins = np.indices(shape).reshape(len(shape), -1).T[:, -1]
    return float((P[:C, :, :C] * (bins[:, None, None] != bins[None, None, :])).sum())


def test_a_longer_pole_falls_more_slowly():
    """Gymnasium's pole acceleration scales like 1 / length: its angular velocity changes bin less often."""
    kw = {**SMALL["cart_pole_physics"], "samples": 20, "pseudo_count": 0.0}
    shape = (2, 2, 5, 5)
    moves = [_theta_dot_moves(envs.make("cart_pole_physics", target_length=L, **kw).target.P, shape)
             for L in (0.5, 1.0, 2.0)]
    assert moves[0] > moves[1] > moves[2]
    assert moves[2] < 0.5 * moves[0]


def test_a_heavier_pendulum_bob_answers_the_motor_less():
    kw = {**SMALL["pendulum_physics"], "samples": 20}

    def motor_effect(m):
        prob = envs.make("pendulum_physics", target_m=m, **kw)
        v = prob.features[:, 1]          # scaled angular velocity
        return float((prob.target.P[:, 4] @ v - prob.target.P[:, 0] @ v).mean())

    light, heavy = motor_effect(1.0), motor_effect(2.0)
    assert light > heavy > 0


# ---------------------------------------------------------------- validation


@pytest.mark.parametrize("value, match", [
    (-1.0, "must be a positive finite number"), (0.0, "must be a positive finite number"),
    (float("nan"), "must be a positive finite number"), (float("inf"), "must be a positive finite number"),
    ("long", "must be a positive finite number"), (True, "must be a positive finite number"),
])
def test_bad_physical_constants_are_refused(value, match):
    with pytest.raises(ValueError, match=f"target_length.*{match}"):
        envs.make("cart_pole_physics", target_length=value)
    with pytest.raises(ValueError, match=f"source_g.*{match}"):
        envs.make("pendulum_physics", source_g=value)


@pytest.mark.parametrize("params, match", [
    ({"bins_theta": 0}, r"bins_theta = 0; it must be an integer in \[1, 100\]"),
    ({"bins_theta": 2.5}, "bins_theta must be an integer"),
    ({"bins_theta": 40, "bins_theta_dot": 40}, "1600 states; at most 1000"),
    ({"samples": 0}, "samples = 0"),
    ({"samples": 10_000}, "simulated steps; at most"),
    ({"pseudo_count": -1}, "pseudo_count must be a finite number >= 0"),
    ({"gamma": 1.0}, r"gamma must be a number in \[0, 1\)"),
    ({"seed": -1}, "seed must be a whole number"),
    ({"target_length": 1.0}, "Unknown pendulum_physics parameter 'target_length'"),
])
def test_bad_keywords_are_refused(params, match):
    with pytest.raises(ValueError, match=match):
        envs.make("pendulum_physics", **params)


def test_bad_bounds_are_refused():
    with pytest.raises(ValueError, match="theta_dot_bound = -3"):
        envs.make("cart_pole_physics", theta_dot_bound=-3.0)


def test_unknown_scenario():
    with pytest.raises(ValueError, match="Unknown pendulum_physics scenario 'wind'"):
        physics_worlds.scenario_params("pendulum_physics", "wind")
