"""Tests for ibe_core.envs: one shared checker over every environment, then
per-environment checks against the paper's Tables 3 and 4."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ibe_core import envs
from ibe_core.envs import control, grid
from ibe_core.mdp import Layout, ShiftProblem

# (r_s, r_t, alpha, |S|, |A|) from Appendix D
PAPER = {
    "frozen_lake": (0.3, 0.8, 0.7, 16, 4),
    "cliff_walking": (0.8, 0.2, 0.3, 38, 4),
    "taxi": (0.4, 0.8, 0.2, 108, 6),
    "cart_pole": (0.6, 0.7, 0.2, 240, 2),
    "acrobot": (0.6, 0.7, 0.2, 144, 3),
    "pendulum": (0.6, 0.7, 0.2, 240, 5),
}
GRID_ENVS = ["frozen_lake", "cliff_walking", "taxi"]
CONTROL_ENVS = ["cart_pole", "acrobot", "pendulum"]
LEFT, DOWN, RIGHT, UP = range(4)


def tv(P, Q):
    return 0.5 * np.abs(P - Q).sum(axis=-1)


# ---------------------------------------------------------------- registry

def test_names_are_the_papers_six_in_order():
    # the physics-based environments follow them (tests/test_physics.py)
    assert envs.names()[:6] == list(PAPER)


def test_is_grid():
    assert [envs.is_grid(n) for n in list(PAPER)] == [True, True, True, False, False, False]


def test_unknown_environment_raises():
    with pytest.raises(ValueError, match="Unknown environment 'lunar'; allowed: frozen_lake"):
        envs.make("lunar")
    with pytest.raises(ValueError, match="Unknown environment"):
        envs.parameters("lunar")
    with pytest.raises(ValueError, match="Unknown environment"):
        envs.is_grid("lunar")


# ---------------------------------------------------------------- shared checker

@pytest.fixture(scope="module", params=list(PAPER))
def env(request):
    return request.param, envs.make(request.param)


def test_shapes_and_types(env):
    name, prob = env
    _, _, _, S, A = PAPER[name]
    assert isinstance(prob, ShiftProblem) and prob.name == name
    assert prob.source.P.shape == prob.target.P.shape == (S, A, S)
    assert prob.R.shape == (S, A)
    assert prob.features.shape[0] == S and len(prob.feature_names) == prob.features.shape[1]


def test_rows_are_stochastic_and_source_positive(env):
    _, prob = env
    for P in (prob.source.P, prob.target.P):
        assert (P >= 0).all()
        np.testing.assert_allclose(P.sum(axis=2), 1.0, rtol=0, atol=1e-12)
    assert (prob.source.P > 0).all()


def test_source_and_target_share_rewards_and_gamma(env):
    _, prob = env
    assert np.array_equal(prob.source.R, prob.target.R)
    assert prob.source.gamma == prob.target.gamma == 0.9


def test_source_differs_from_target(env):
    _, prob = env
    gap = tv(prob.source.P, prob.target.P)
    assert gap.min() > 0.05, "every pair should be shifted"


def test_features_scaled_and_layout_consistent(env):
    name, prob = env
    f = prob.features
    assert np.isfinite(f).all() and f.min() >= 0 and f.max() <= 1
    # distinct states must be distinguishable by their features
    assert np.unique(f, axis=0).shape[0] == prob.n_states
    lay = prob.layout
    assert isinstance(lay, Layout) and lay.n_states == prob.n_states
    assert len(lay.action_names) == prob.n_actions and lay.action_arrows.shape == (prob.n_actions, 2)
    rows, cols = lay.shape
    assert (lay.cells[:, 0] < rows).all() and (lay.cells[:, 1] < cols).all()
    if envs.is_grid(name):
        # grid features are the layout position
        np.testing.assert_allclose(f[:, :2] * (np.array(lay.shape) - 1), lay.cells)
        np.testing.assert_array_equal(lay.action_arrows[:4], grid.MOVE_ARROWS)
        assert (lay.action_arrows[4:] == 0).all()
        assert set(lay.labels[tuple(lay.cells.T)]) <= set("SFHPGD")
    else:
        assert (lay.labels == "").all() and (lay.action_arrows == 0).all()


def test_defaults_are_the_papers_parameters(env):
    name, prob = env
    r_s, r_t, alpha, _, _ = PAPER[name]
    defaults = envs.parameters(name)
    assert (defaults["r_s"], defaults["r_t"], defaults["alpha"], defaults["gamma"]) == (r_s, r_t, alpha, 0.9)
    for key in ("r_s", "r_t", "alpha", "gamma"):
        assert prob.params[key] == defaults[key]
    assert set(prob.params) == set(defaults)
    assert ("desc" in defaults) == envs.is_grid(name)
    assert ("seed" in defaults) == (not envs.is_grid(name))


def test_params_rebuild_the_same_problem(env):
    name, prob = env
    again = envs.make(name, **prob.params)
    np.testing.assert_array_equal(again.source.P, prob.source.P)
    np.testing.assert_array_equal(again.target.P, prob.target.P)
    np.testing.assert_array_equal(again.R, prob.R)


def test_parameters_change_the_kernels(env):
    name, prob = env
    other = envs.make(name, r_t=0.5, alpha=0.4, gamma=0.5)
    assert other.gamma == 0.5 and other.params["r_t"] == 0.5
    assert not np.allclose(other.target.P, prob.target.P)
    assert not np.allclose(other.source.P, prob.source.P)  # alpha moves the source too
    np.testing.assert_array_equal(other.R, prob.R)


def test_determinism_by_seed(env):
    name, prob = env
    if envs.is_grid(name):
        # accepted for a uniform call signature, but the toy-text kernels are deterministic
        np.testing.assert_array_equal(envs.make(name, seed=7).target.P, prob.target.P)
        return
    np.testing.assert_array_equal(envs.make(name, seed=0).source.P, prob.source.P)
    other = envs.make(name, seed=1)
    assert not np.array_equal(other.source.P, prob.source.P)
    np.testing.assert_array_equal(other.R, prob.R)


def test_parameters_returns_fresh_copies(env):
    name, _ = env
    d = envs.parameters(name)
    d["r_s"] = -1
    if "desc" in d:
        d["desc"].append("junk")
    fresh = envs.parameters(name)
    assert fresh["r_s"] == PAPER[name][0]
    assert "junk" not in fresh.get("desc", [])


@pytest.mark.parametrize("name", list(PAPER))
@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"beta": 1}, r"Unknown \w+ parameter 'beta'; allowed: r_s, r_t, alpha, gamma"),
        ({"r_s": 1.5}, r"r_s must be a number in \[0, 1\], got 1.5"),
        ({"r_t": -0.1}, r"r_t must be a number in \[0, 1\], got -0.1"),
        ({"alpha": 2}, r"alpha must be a number in \[0, 1\], got 2"),
        ({"alpha": "half"}, r"alpha must be a number in \[0, 1\], got 'half'"),
        ({"r_s": True}, r"r_s must be a number in \[0, 1\], got True"),
        ({"gamma": 1.0}, r"gamma must be a number in \[0, 1\), got 1.0"),
        ({"seed": -1}, r"seed must be a whole number ≥ 0, got -1"),
        ({"seed": 1.5}, r"seed must be a whole number ≥ 0, got 1.5"),
        ({"seed": True}, r"seed must be a whole number ≥ 0, got True"),
        ({"seed": 2**70}, r"seed must be a whole number ≥ 0 below 2\^63, got 1180591620717411303424"),
    ],
)
def test_bad_parameters_raise(name, kwargs, match):
    with pytest.raises(ValueError, match=match):
        envs.make(name, **kwargs)


@pytest.mark.parametrize("name", CONTROL_ENVS)
def test_control_rejects_desc(name):
    with pytest.raises(ValueError, match=f"Unknown {name} parameter 'desc'"):
        envs.make(name, desc=["SG"])


@pytest.mark.parametrize("name", ["frozen_lake", "cliff_walking"])
def test_goal_reward_parameter(name):
    prob = envs.make(name, goal_reward=7.5)
    assert prob.R.max() == 7.5
    with pytest.raises(ValueError, match=r"goal_reward must be a number in \[-1e\+150, 1e\+150\], got nan"):
        envs.make(name, goal_reward=float("nan"))


# ---------------------------------------------------------------- Table 3 (toy text)

def table3_weights(r, w, S):
    heavy = r + 2 * (1 - r) / S
    return w * heavy, (1 - w) * heavy, (1 - r) / S


def test_frozen_lake_interior_cell_matches_table3():
    prob = envs.make("frozen_lake")
    r_s, r_t, alpha, S, _ = PAPER["frozen_lake"]
    s = 1 * 4 + 2            # cell (1, 2); "right" intends (1, 3), opposite (1, 1)
    intended, opposite = 1 * 4 + 3, 1 * 4 + 1
    for P, r, w in ((prob.source.P, r_s, 1 - alpha), (prob.target.P, r_t, alpha)):
        w_int, w_opp, w_other = table3_weights(r, w, S)
        # an interior row already sums to 1, so normalisation leaves the formula intact
        assert P[s, RIGHT, intended] == pytest.approx(w_int, abs=1e-15)
        assert P[s, RIGHT, opposite] == pytest.approx(w_opp, abs=1e-15)
        others = np.delete(P[s, RIGHT], [intended, opposite])
        np.testing.assert_allclose(others, w_other, rtol=1e-14)


def test_frozen_lake_wall_keeps_agent_in_place_without_merging():
    prob = envs.make("frozen_lake")
    r_s, _, alpha, S, _ = PAPER["frozen_lake"]
    w_int, w_opp, _ = table3_weights(r_s, 1 - alpha, S)
    # from (0, 0) "left" hits the wall: intended = stay, opposite = (0, 1)
    assert prob.source.P[0, LEFT, 0] == pytest.approx(w_int)
    assert prob.source.P[0, LEFT, 1] == pytest.approx(w_opp)


def test_frozen_lake_wall_moves_merge_weights():
    desc = ["SFFG"]          # one row: "up" and its opposite "down" both stay put
    prob = envs.make("frozen_lake", desc=desc)
    r_s, r_t, alpha, _, _ = PAPER["frozen_lake"]
    S = 4
    for P, r, w in ((prob.source.P, r_s, 1 - alpha), (prob.target.P, r_t, alpha)):
        w_int, w_opp, w_other = table3_weights(r, w, S)
        total = w_int + w_opp + (S - 1) * w_other
        for a in (UP, DOWN):
            assert P[1, a, 1] == pytest.approx((w_int + w_opp) / total, abs=1e-15)
            np.testing.assert_allclose(np.delete(P[1, a], 1), w_other / total, rtol=1e-14)
    # a merged row no longer depends on alpha, so both blocked moves give the same row
    np.testing.assert_array_equal(prob.source.P[1, UP], prob.source.P[1, DOWN])


def test_frozen_lake_default_map_is_the_papers():
    labels = "".join(envs.make("frozen_lake").layout.labels.ravel())
    # 4x4: a start, an end state, two holes, one prize
    assert len(labels) == 16 and [labels.count(c) for c in "SGHP"] == [1, 1, 2, 1]


def test_frozen_lake_rewards_of_the_intended_cell():
    prob = envs.make("frozen_lake")          # SFFF / FHFF / FFFH / PFFG
    R = prob.R
    assert R[0, RIGHT] == -0.04               # into frozen
    assert R[1, DOWN] == -1.0                 # (0,1) down into the hole (1,1)
    assert R[8, DOWN] == 5.0                  # (2,0) down onto the prize (3,0)
    assert R[14, RIGHT] == 1.0                # (3,2) right onto the goal
    assert R[5, UP] == -0.04                  # leaving the hole: reward of the cell entered
    assert R[12, LEFT] == 5.0                 # bumping the wall on the prize: stays on it


def test_custom_lake():
    desc = ["SFFHF", "FHFFF", "FFPFH", "HFFFG", "FFFHF", "FGFFF"]
    prob = envs.make("frozen_lake", desc=desc, goal_reward=3.0)
    assert prob.n_states == 30 and prob.layout.shape == (6, 5)
    assert prob.params["desc"] == tuple(desc)
    assert (prob.source.P > 0).all()
    np.testing.assert_allclose(prob.source.P.sum(axis=2), 1.0)
    assert prob.R[4 * 5 + 2, RIGHT] == -1.0   # (4,2) right into the hole (4,3)
    assert prob.R[3 * 5 + 3, RIGHT] == 3.0    # (3,3) right onto G (3,4)
    assert prob.R[5 * 5 + 0, RIGHT] == 3.0    # second goal at (5,1)
    assert "".join(prob.layout.labels.ravel()) == "".join(desc)


def test_cliff_walking_has_38_states_and_cliff_is_not_a_state():
    prob = envs.make("cliff_walking")
    lay = prob.layout
    assert prob.n_states == 38 and lay.shape == (4, 12)
    assert (lay.labels == "C").sum() == 10
    assert not (lay.labels[tuple(lay.cells.T)] == "C").any()
    assert tuple(lay.cells[36]) == (3, 0) and lay.labels[3, 0] == "S"
    assert tuple(lay.cells[37]) == (3, 11) and lay.labels[3, 11] == "G"


def test_cliff_walking_cliff_returns_to_start():
    prob = envs.make("cliff_walking")
    r_s, _, alpha, S, _ = PAPER["cliff_walking"]
    start, above = 36, 2 * 12 + 5            # (2, 5), above the cliff
    w_int, w_opp, w_other = table3_weights(r_s, 1 - alpha, S)
    assert prob.R[above, DOWN] == -100.0
    assert prob.source.P[above, DOWN, start] == pytest.approx(w_int)
    assert prob.source.P[above, DOWN, 1 * 12 + 5] == pytest.approx(w_opp)   # opposite: up
    # from the start, "right" (cliff -> start) and its opposite "left" (wall) merge
    total = w_int + w_opp + (S - 1) * w_other
    assert prob.source.P[start, RIGHT, start] == pytest.approx((w_int + w_opp) / total)
    assert prob.R[start, RIGHT] == -100.0
    assert prob.R[2 * 12 + 11, DOWN] == 50.0  # onto the goal
    assert prob.R[0, RIGHT] == -1.0


def test_taxi_states_actions_and_pick_up():
    prob = envs.make("taxi")
    assert (prob.n_states, prob.n_actions) == (108, 6)
    assert prob.layout.action_names[4:] == ("pick-up", "drop-off")
    r_s, r_t, alpha, S, _ = PAPER["taxi"]
    n_cells = 36
    pick = 0                                  # waiting at (0, 0)
    in_taxi_at_pick = n_cells + 0
    drop_ready = n_cells + 35                 # in taxi at (5, 5)
    delivered = 2 * n_cells + 35
    assert prob.R[pick, 4] == 20.0
    assert prob.R[drop_ready, 5] == 50.0
    for P, r, w in ((prob.source.P, r_s, 1 - alpha), (prob.target.P, r_t, alpha)):
        w_int, w_opp, _ = table3_weights(r, w, S)
        assert P[pick, 4, in_taxi_at_pick] == pytest.approx(w_int)
        assert P[pick, 4, pick] == pytest.approx(w_opp)      # opposite of pick-up: stay put
        assert P[drop_ready, 5, delivered] == pytest.approx(w_int)
    # wrong pick-up / drop-off: -10, intended = opposite = stay (merged)
    wrong = n_cells + 7
    assert prob.R[wrong, 4] == prob.R[wrong, 5] == prob.R[pick, 5] == -10.0
    assert prob.R[delivered, 4] == prob.R[delivered, 5] == -10.0
    assert prob.source.P[wrong, 4].argmax() == wrong
    assert (prob.R[:, :4] == -1.0).all()
    assert np.unique(prob.R[:, 4:], return_counts=True)[1].tolist() == [214, 1, 1]


def test_taxi_moves_keep_status_and_features():
    prob = envs.make("taxi")
    n_cells = 36
    s = 2 * n_cells + 1 * 6 + 2               # delivered, taxi at (1, 2)
    heaviest = prob.source.P[s, DOWN].argsort()[::-1][:2]
    # intended (2, 2), then opposite (0, 2), both still delivered
    assert heaviest.tolist() == [2 * n_cells + 2 * 6 + 2, 2 * n_cells + 0 * 6 + 2]
    np.testing.assert_allclose(prob.features[s], [1 / 5, 2 / 5, 1.0])
    assert prob.feature_names == ("row", "column", "passenger")
    assert tuple(prob.layout.cells[s]) == (1, 2)


def test_taxi_custom_map_with_walls():
    desc = ["PFW", "FWF", "FFD"]
    prob = envs.make("taxi", desc=desc)
    assert prob.n_states == 3 * 7
    # from (0, 1) "right" runs into the wall cell (0, 2): the taxi stays
    s = 1
    assert prob.source.P[s, RIGHT].argmax() == s


# ---------------------------------------------------------------- custom-map validation

@pytest.mark.parametrize(
    "name, desc, match",
    [
        ("frozen_lake", ["SFFF", "FHFH", "FFFFF", "HFFG"],
         r"map row 3 has 5 characters, row 1 has 4; all rows must have the same length"),
        ("frozen_lake", ["SFFF", "FHFX", "FFFH", "HFFG"],
         r"unknown character 'X' at row 2, column 4; allowed: S \(start\), F \(frozen\), H \(hole\), P \(prize\), G"),
        ("frozen_lake", ["SFFS", "FFFG"],
         r"desc has 2 start cells 'S' at \(row 1, column 1\), \(row 1, column 4\); exactly one"),
        ("frozen_lake", ["FFFF", "FFFG"], r"desc has 0 start cells 'S'; exactly one is required"),
        ("frozen_lake", ["SFFF", "FFFH"], r"desc has no goal cell 'G'; at least one is required"),
        ("frozen_lake", ["S" + "F" * 30 + "G"], r"desc is 1x32; maps may have at most 30 rows and 30 columns"),
        ("frozen_lake", ["SG"] + ["FF"] * 30, r"desc is 31x2"),
        ("frozen_lake", [], r"desc is empty"),
        ("frozen_lake", "SFFG", r"desc must be a list of strings, one per map row"),
        ("frozen_lake", ["SF", 12], r"desc row 2 is a int; every row must be a string"),
        ("frozen_lake", ["", ""], r"desc row 1 is empty"),
        ("cliff_walking", ["SHG"],
         r"unknown character 'H' at row 1, column 2; allowed: S \(start\), F \(free\), C \(cliff\)"),
        ("cliff_walking", ["FFF", "CCG"], r"desc has 0 start cells 'S'"),
        ("taxi", ["PFF", "FFF"], r"desc has 0 drop-off cells 'D'; exactly one is required"),
        ("taxi", ["PFP", "FFD"], r"desc has 2 pick-up cells 'P'"),
        ("taxi", ["PFS", "FFD"], r"unknown character 'S' at row 1, column 3; allowed: F \(free\), W \(wall\)"),
    ],
)
def test_malformed_maps_raise(name, desc, match):
    with pytest.raises(ValueError, match=match):
        envs.make(name, desc=desc)


def test_taxi_map_too_many_states():
    desc = ["P" + "F" * 19] + ["F" * 20] * 14 + ["F" * 19 + "D"]     # 16 x 20 = 320 cells
    with pytest.raises(ValueError, match="the taxi map has 960 states; at most 900 are supported"):
        envs.make("taxi", desc=desc)


# ---------------------------------------------------------------- Table 4 (classic control)

@pytest.mark.parametrize("name", CONTROL_ENVS)
def test_control_kernels_have_two_heavy_entries_per_row(name):
    prob = envs.make(name)
    r_s, r_t, alpha, S, A = PAPER[name]
    heavy_sets = []
    for P, r, w1 in ((prob.source.P, r_s, alpha), (prob.target.P, r_t, 1 - alpha)):
        total = (S - 2) * (1 - r) / S + r                     # row sum before normalising
        light = (1 - r) / S / total
        heavy = ~np.isclose(P, light, rtol=1e-12, atol=0)
        assert (heavy.sum(axis=2) == 2).all()
        weights = np.sort(P[heavy].reshape(S, A, 2), axis=2)
        np.testing.assert_allclose(weights[..., 0], min(w1, 1 - w1) * r / total, rtol=1e-12)
        np.testing.assert_allclose(weights[..., 1], max(w1, 1 - w1) * r / total, rtol=1e-12)
        heavy_sets.append(heavy)
    # the two random states are shared by source and target; only their weights swap
    np.testing.assert_array_equal(heavy_sets[0], heavy_sets[1])
    big_in_source = prob.source.P.argmax(axis=2)              # s2, weight (1 - alpha) r_s
    small_in_target = np.take_along_axis(prob.target.P, big_in_source[..., None], axis=2)[..., 0]
    total_t = (S - 2) * (1 - r_t) / S + r_t
    np.testing.assert_allclose(small_in_target, alpha * r_t / total_t, rtol=1e-12)


def test_table4_literal_reading_would_cancel_r():
    # why "(1 - r)/|S|" replaces Table 4's literal "r/|S|": there r is a common factor of the row
    def literal(r):
        row = np.full(10, r / 10)
        row[[2, 5]] = [0.2 * r, 0.8 * r]
        return row / row.sum()

    np.testing.assert_allclose(literal(0.3), literal(0.9))
    s1, s2 = np.array([[1], [2], [0]]), np.array([[2], [0], [1]])
    assert not np.allclose(control.table4_kernel(s1, s2, 0.3, 0.2), control.table4_kernel(s1, s2, 0.9, 0.2))


def test_control_rewards_at_cell_centres():
    cp = envs.make("cart_pole")
    spec = envs.cart_pole.SPEC
    idx = control.bin_indices(spec)           # (x, v, theta, omega) bins

    def reward_at(x, v, th, om):
        s = np.flatnonzero((idx == [x, v, th, om]).all(axis=1))[0]
        return cp.R[s, 0]

    assert reward_at(1, 1, 2, 0) == 50.0      # upright, slow, central
    assert reward_at(0, 2, 2, 1) == 25.0      # upright, slow, off-centre
    assert reward_at(1, 1, 1, 2) == 10.0      # tilted 9.6 deg, slow
    assert reward_at(1, 0, 2, 0) == 0.0       # upright but fast
    assert reward_at(1, 1, 0, 0) == 0.0       # tilted 19.2 deg
    assert np.unique(cp.R, return_counts=True)[1].tolist() == [168 * 2, 48 * 2, 12 * 2, 12 * 2]

    pen = envs.make("pendulum")
    cen = control.bin_centres(envs.pendulum.SPEC)
    assert cen.shape == (240, 2)
    s = np.flatnonzero(np.isclose(cen[:, 0], -np.pi / 12) & np.isclose(cen[:, 1], 0.5))[0]
    assert pen.R[s].tolist() == [100.0] * 5
    s = np.flatnonzero(np.isclose(cen[:, 0], np.pi / 4) & np.isclose(cen[:, 1], -0.5))[0]
    assert pen.R[s, 0] == 100.0               # |angle| 0.785 <= 1, slow
    s = np.flatnonzero(np.isclose(cen[:, 0], np.pi / 12) & np.isclose(cen[:, 1], 9.5))[0]
    assert pen.R[s, 0] == 50.0                # near upright but fast
    s = np.flatnonzero(np.isclose(cen[:, 0], np.pi / 4) & np.isclose(cen[:, 1], 9.5))[0]
    assert pen.R[s, 0] == 10.0

    ac = envs.make("acrobot")
    cen = control.bin_centres(envs.acrobot.SPEC)
    hanging = np.flatnonzero(np.isclose(cen[:, 0], 5 / 6) & np.isclose(cen[:, 1], 5 / 6))[0]
    raised = np.flatnonzero(np.isclose(cen[:, 0], -5 / 6) & np.isclose(cen[:, 1], 5 / 6))[0]
    assert ac.R[hanging, 0] == 0.0            # phi < 0: the free end is low
    assert ac.R[raised, 0] == 20.0            # phi = 5/6 + 1 >= 1
    assert set(np.unique(ac.R)) == {0.0, 5.0, 10.0, 15.0, 20.0}


def test_control_layouts():
    assert envs.make("pendulum").layout.shape == (12, 20)
    cp = envs.make("cart_pole").layout
    assert cp.shape == (5, 4) and cp.axis_names == ("pole angle (deg)", "cart position")
    assert envs.make("acrobot").layout.axis_names == ("cos theta1", "cos theta2")


@settings(max_examples=60, deadline=None)
@given(st.integers(3, 40), st.integers(1, 5), st.integers(0, 2**32 - 1))
def test_draw_random_pairs_distinct_and_in_range(S, A, seed):
    s1, s2 = control.draw_random_pairs(S, A, np.random.default_rng(seed))
    assert s1.shape == s2.shape == (S, A)
    assert (s1 != s2).all() and s1.min() >= 0 and s2.max() < S


# ---------------------------------------------------------------- fast builders vs slow twins

def table3_reference(intended, opposite, r, w):
    """Row by row, straight from Table 3 (weights added where the two states coincide)."""
    S, A = intended.shape
    P = np.zeros((S, A, S))
    heavy = r + 2 * (1 - r) / S
    for s in range(S):
        for a in range(A):
            weights = {}
            weights[intended[s, a]] = weights.get(intended[s, a], 0.0) + w * heavy
            weights[opposite[s, a]] = weights.get(opposite[s, a], 0.0) + (1 - w) * heavy
            row = [weights.get(j, (1 - r) / S) for j in range(S)]
            P[s, a] = np.array(row) / sum(row)
    return P


def table4_reference(s1, s2, r, w1):
    S, A = s1.shape
    P = np.zeros((S, A, S))
    for s in range(S):
        for a in range(A):
            row = [(1 - r) / S] * S
            row[s1[s, a]] = w1 * r
            row[s2[s, a]] = (1 - w1) * r
            P[s, a] = np.array(row) / sum(row)
    return P


unit = st.floats(0.0, 1.0)


@settings(max_examples=80, deadline=None)
@given(st.integers(2, 12), st.integers(1, 4), unit, unit, st.integers(0, 2**32 - 1))
def test_table3_kernel_matches_reference(S, A, r, w, seed):
    rng = np.random.default_rng(seed)
    intended = rng.integers(0, S, size=(S, A))
    # a third of the pairs merge, as walls do
    opposite = np.where(rng.random((S, A)) < 1 / 3, intended, rng.integers(0, S, size=(S, A)))
    P = grid.table3_kernel(intended, opposite, r, w)
    np.testing.assert_allclose(P, table3_reference(intended, opposite, r, w), rtol=0, atol=1e-14)
    np.testing.assert_allclose(P.sum(axis=2), 1.0, atol=1e-12)


@settings(max_examples=80, deadline=None)
@given(st.integers(3, 12), st.integers(1, 4), unit, unit, st.integers(0, 2**32 - 1))
def test_table4_kernel_matches_reference(S, A, r, w1, seed):
    s1, s2 = control.draw_random_pairs(S, A, np.random.default_rng(seed))
    P = control.table4_kernel(s1, s2, r, w1)
    np.testing.assert_allclose(P, table4_reference(s1, s2, r, w1), rtol=0, atol=1e-14)


def test_table4_kernel_needs_three_states():
    with pytest.raises(ValueError, match="the Table-4 kernel needs at least 3 states, got 2"):
        control.table4_kernel(np.array([[0], [1]]), np.array([[1], [0]]), 0.0, 0.5)


@pytest.mark.parametrize("name", GRID_ENVS)
def test_extreme_shift_parameters_stay_stochastic(name):
    prob = envs.make(name, r_s=1.0, r_t=0.0, alpha=1.0)
    np.testing.assert_allclose(prob.source.P.sum(axis=2), 1.0, atol=1e-12)
    np.testing.assert_allclose(prob.target.P.sum(axis=2), 1.0, atol=1e-12)


open_unit = st.floats(0.01, 0.99)


@settings(max_examples=30, deadline=None)
@given(st.sampled_from(list(PAPER)), open_unit, st.floats(0.0, 1.0), open_unit, st.floats(0.0, 0.99))
def test_random_shift_parameters(name, r_s, r_t, alpha, gamma):
    prob = envs.make(name, r_s=r_s, r_t=r_t, alpha=alpha, gamma=gamma)
    np.testing.assert_allclose(prob.target.P.sum(axis=2), 1.0, atol=1e-12)
    # r_s < 1 and 0 < alpha < 1 keep every source entry positive (density ratios stay finite)
    assert (prob.source.P > 0).all()
    assert prob.params["alpha"] == alpha and prob.gamma == gamma
