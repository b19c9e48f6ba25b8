"""Physics-based shift: kernels simulated from gymnasium's classic-control dynamics.

One shared checker over every physics environment (small grids and few
samples keep it fast), the vectorised gymnasium calls against one-state-at-a-
time twins, the physically expected direction of a change, and validation.
"""
from __future__ import annotations

import time

import numpy as np
import pytest
import scipy.sparse as sp
from gymnasium.envs.classic_control.cartpole import CartPoleEnv
from hypothesis import given, settings
from hypothesis import strategies as st

from ibe_core import envs, estimation, kernels, limits, planning, sampling, side_info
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
    ({"bins_theta": 0}, r"bins_theta = 0; it must be an integer in \[1, 1000\]"),
    ({"bins_theta": 2.5}, "bins_theta must be an integer"),
    ({"bins_theta": 40, "bins_theta_dot": 40},
     r"1600 states; at most 1000 are allowed with dense kernels \(choose fewer bins or sparse=True\)"),
    ({"samples": 10_000}, r"= 44100000 simulated steps; at most 4000000 are allowed with dense kernels "
                          r"\(lower samples or bins\)$"),
    ({"samples": 2000}, r"simulated steps; at most 4000000 are allowed with dense kernels "
                        r"\(lower samples or bins, or sparse=True\)"),
    ({"bins_theta": 1000, "bins_theta_dot": 1000, "sparse": True},
     r"= 1000000000 simulated steps; at most 20000000 are allowed with sparse kernels \(lower samples or bins\)$"),
    ({"sparse": "yes"}, "sparse must be True or False, got 'yes'"),
    ({"sparse": 1}, "sparse must be True or False, got 1"),
    ({"samples": 0}, "samples = 0"),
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


# ---------------------------------------------------------------- sparse kernels (sparse=True)


@pytest.mark.parametrize("name", PHYSICS)
@pytest.mark.parametrize("pseudo_count", [0.5, 0.0])
def test_sparse_kernels_are_the_dense_ones(name, pseudo_count):
    """Same probabilities bit for bit (the row totals are exact here), in CSR, with the same support rule."""
    kw = {**SMALL[name], "pseudo_count": pseudo_count}
    dense, sparse = envs.make(name, **kw), envs.make(name, sparse=True, **kw)
    S, A = dense.n_states, dense.n_actions
    for D, Q in ((dense.source.P, sparse.source.P), (dense.target.P, sparse.target.P)):
        assert isinstance(Q, sp.csr_array) and Q.shape == (S * A, S) and Q.has_canonical_format
        np.testing.assert_array_equal(Q.toarray(), D.reshape(S * A, S))
        assert Q.nnz == np.count_nonzero(D) and (Q.data > 0).all()   # nothing stored that the dense kernel lacks
    if pseudo_count > 0:  # one structure for both, the union of the supports
        assert np.shares_memory(sparse.source.P.indices, sparse.target.P.indices)
    for key in ("R", "features"):
        np.testing.assert_array_equal(getattr(sparse, key), getattr(dense, key))
    np.testing.assert_array_equal(sparse.layout.cells, dense.layout.cells)
    assert sparse.layout.shape == dense.layout.shape and sparse.feature_names == dense.feature_names
    assert "sparse" not in dense.params and sparse.params == {**dense.params, "sparse": True}
    assert envs.make(name, sparse=False, **kw).params == dense.params


@pytest.mark.parametrize("name", PHYSICS)
def test_sparse_params_rebuild_the_same_problem(name):
    prob = envs.make(name, sparse=True, **SMALL[name])
    # a storage option, not a parameter of the world: the dashboard, which offers the parameters, never sees it
    assert "sparse" not in envs.parameters(name) and set(prob.params) == {*envs.parameters(name), "sparse"}
    again = envs.make(name, **prob.params)
    for P, Q in ((prob.source.P, again.source.P), (prob.target.P, again.target.P)):
        assert kernels.is_sparse(Q)
        np.testing.assert_array_equal(P.toarray(), Q.toarray())


@settings(max_examples=30, deadline=None)
@given(name=st.sampled_from(["pendulum_physics", "mountain_car_physics", "cart_pole_physics"]),
       bins=st.tuples(st.integers(1, 5), st.integers(1, 5)), samples=st.integers(1, 6),
       pseudo_count=st.sampled_from([0.0, 0.25, 1.0, 0.1, 0.3]), seed=st.integers(0, 2**32), chunk=st.integers(1, 40))
def test_sparse_builds_agree_with_dense_ones_at_any_chunk_size(name, bins, samples, pseudo_count, seed, chunk):
    """Chunked simulation and key counting against the dense path, for any grid, draw and chunk size."""
    spec = physics_worlds.SPECS[name]
    kw = {f"bins_{ax.key}": bins[k % 2] for k, ax in enumerate(spec.axes)}
    kw.update(samples=samples, pseudo_count=pseudo_count, seed=seed)
    dense = envs.make(name, **kw)
    saved = physics.CHUNK_STEPS
    physics.CHUNK_STEPS = chunk  # a few cells (often one) per chunk
    try:
        sparse = envs.make(name, sparse=True, **kw)
    finally:
        physics.CHUNK_STEPS = saved
    S, A = dense.n_states, dense.n_actions
    exact = pseudo_count in (0.0, 0.25, 1.0)   # row totals exact in float64: the same bits
    for D, Q in ((dense.source.P, sparse.source.P), (dense.target.P, sparse.target.P)):
        D = D.reshape(S * A, S)
        np.testing.assert_array_equal(Q.toarray() > 0, D > 0)
        if exact:
            np.testing.assert_array_equal(Q.toarray(), D)
        else:
            np.testing.assert_allclose(Q.toarray(), D, rtol=1e-15, atol=0)


def test_sparse_counts_never_allocate_a_dense_tensor(monkeypatch):
    """The sparse path never builds S*A*S counts: the dense counting functions are not called."""
    def refuse(*args, **kwargs):
        raise AssertionError("dense path used")

    monkeypatch.setattr(physics, "count_transitions", refuse)
    monkeypatch.setattr(physics, "smoothed_kernels", refuse)
    prob = envs.make("pendulum_physics", sparse=True, **SMALL["pendulum_physics"])
    assert kernels.is_sparse(prob.source.P)


def test_fine_grids_need_the_sparse_path():
    """A grid past the dense limit is refused dense (pointing to sparse=True) and built sparse."""
    kw = {"bins_theta": 41, "bins_theta_dot": 41, "samples": 20}
    with pytest.raises(ValueError, match="1681 states; at most 1000 are allowed with dense kernels"):
        envs.make("pendulum_physics", **kw)
    prob = envs.make("pendulum_physics", sparse=True, **kw)
    assert prob.n_states == 1681 and prob.source.P.shape == (1681 * 5, 1681)
    assert prob.source.P.nnz < 20 * prob.n_states * 5       # a handful of next cells per pair
    assert prob.layout.shape == (41, 41)


def test_sparse_limits_come_from_the_library():
    assert physics.MAX_SPARSE_STEPS <= limits.MAX_NONZEROS   # each configuration reaches <= samples cells a pair
    cells = {f"bins_{ax.key}": 1000 for ax in physics_worlds.CART_POLE.axes}
    with pytest.raises(ValueError, match=f"at most {limits.MAX_SPARSE_STATES} are allowed with sparse kernels"):
        envs.make("cart_pole_physics", sparse=True, **cells)


@pytest.fixture(scope="module")
def fine_pendulum():
    start = time.perf_counter()
    prob = envs.make("pendulum_physics", bins_theta=41, bins_theta_dot=41, sparse=True)
    return prob, time.perf_counter() - start


def test_every_estimator_runs_on_a_fine_sparse_pendulum(fine_pendulum):
    prob, build = fine_pendulum
    Ps, Pt = prob.source.P, prob.target.P
    counts = sampling.sample_counts(Pt, n=10_000, rng=np.random.default_rng(0))
    assert kernels.is_sparse(counts)
    sampled = (counts @ np.ones(prob.n_states)).reshape(prob.n_states, prob.n_actions) > 0
    small = envs.make("pendulum_physics", sparse=True, **SMALL["pendulum_physics"])
    warm = sampling.sample_counts(small.target.P, n=100, rng=np.random.default_rng(0))
    estimation.estimate_method("moment", warm, small.source.P, small.target.P, features=small.features)
    start = time.perf_counter()  # (after the compiled kernels' first call, which may compile them)
    for method in estimation.METHODS:
        P = estimation.estimate_method(method, counts, Ps, Pt, features=prob.features)
        assert isinstance(P, sp.csr_array) and P.shape == Ps.shape
        np.testing.assert_allclose(kernels.row_sums(P), 1.0, atol=1e-12)
        if method not in estimation.VANILLA:
            info = side_info.oracle(method, Ps, Pt, prob.features)
            assert side_info.violation(info, Ps, P)[sampled].max() <= 1e-9, method
    assert build + time.perf_counter() - start < 30.0  # (about 0.6 s on a quiet 2-core machine)


def test_plain_and_robust_planning_on_a_fine_sparse_pendulum(fine_pendulum):
    prob, _ = fine_pendulum
    plain = planning.solve(prob.target.P, prob.R, prob.gamma)
    robust = planning.solve(prob.target.P, prob.R, prob.gamma, radius=0.1)
    assert plain.converged and robust.converged
    assert (robust.values <= plain.values + 1e-7).all() and (robust.values < plain.values - 1e-3).any()
    # the greedy policy's own values (sparse evaluation) are the optimal ones, to the certificate
    np.testing.assert_allclose(planning.evaluate(plain.policy, prob.target.P, prob.R, prob.gamma), plain.values,
                               atol=2e-8)


def test_sparse_false_names_the_same_sweep_world():
    from ibe_core.experiments.worlds import resolve_world

    world = resolve_world("pendulum_physics", {"bins_theta": 5})
    same = resolve_world("pendulum_physics", {"bins_theta": 5, "sparse": False})
    assert "sparse" not in world.params and same.params == world.params
    assert same.env_id == world.env_id and same.descriptor() == world.descriptor()


def test_sweeps_refuse_sparse_worlds_before_building_them():
    from ibe_core import experiments

    with pytest.raises(ValueError, match="pendulum_physics: sweeps draw and estimate dense"):
        experiments.sweep("pendulum_physics", ["vanilla"], sample_sizes=[10], runs=1,
                          env_params={"bins_theta": 1000, "bins_theta_dot": 100, "sparse": True})
    with pytest.raises(ValueError, match="sparse must be True or False, got 'yes'"):
        experiments.sweep("pendulum_physics", ["vanilla"], sample_sizes=[10], runs=1, env_params={"sparse": "yes"})


def test_a_sparse_world_is_not_written_as_a_pickle():
    from ibe_core import io

    prob = envs.make("pendulum_physics", sparse=True, **SMALL["pendulum_physics"])
    with pytest.raises(ValueError, match="prob holds sparse CSR kernels; a problem file stores dense"):
        io.problem_bytes(prob)


def test_a_target_change_simulates_the_target_only_and_builds_the_same_kernels(monkeypatch):
    """The process keeps recent simulations: a second build reuses the source's, bit for bit."""
    name = "acrobot_physics"
    simulated = []
    real = physics.transition_keys
    monkeypatch.setattr(physics, "transition_keys", lambda spec, cfg, constants, *rest: simulated.append(
        dict(constants)) or real(spec, cfg, constants, *rest))
    monkeypatch.setattr(physics, "_simulations", physics.OrderedDict())
    first = envs.make(name, **SMALL[name])
    assert len(simulated) == 2
    changed = envs.make(name, **SMALL[name], target_link_mass_2=1.7)
    assert len(simulated) == 3 and simulated[-1]["link_mass_2"] == 1.7  # the target alone
    again = envs.make(name, **SMALL[name])
    assert len(simulated) == 3  # both kept
    monkeypatch.setattr(physics, "_simulations", physics.OrderedDict())
    fresh = envs.make(name, **SMALL[name], target_link_mass_2=1.7)
    for kept, rebuilt in ((again, first), (changed, fresh)):
        np.testing.assert_array_equal(kept.source.P, rebuilt.source.P)
        np.testing.assert_array_equal(kept.target.P, rebuilt.target.P)
    assert not np.array_equal(changed.target.P, first.target.P)
