"""Views in motion: the Policy page's episode (source and target, same draws) and the Estimation scrubber over n."""
from __future__ import annotations

import numpy as np
import pytest
import streamlit as st
from test_app import array, assert_fine, figure, start

from ibe_core import envs, planning, sampling, service
from ibe_core.figures import rollout
from ibe_core.figures.text import number


@pytest.fixture(autouse=True)
def _fresh_caches():
    st.cache_data.clear()
    yield


def _episodes(name: str, steps: int, seed: int = 0) -> tuple[dict, object]:
    prob = envs.make(name)
    pi = planning.solve(prob.source.P, prob.R, prob.gamma).policy
    out = {}
    for world, mdp in (("source", prob.source), ("target", prob.target)):
        ep = sampling.rollout(mdp.P, prob.R, pi, 0, steps, np.random.default_rng(seed))
        out[world] = {"states": ep.states, "actions": ep.actions, "rewards": ep.rewards}
    return out, prob


# --------------------------------------------------------------------------- the figure
@pytest.mark.parametrize("name", ["frozen_lake", "taxi", "cart_pole_physics"])
def test_the_episode_figure_has_a_frame_per_step_and_the_agent_where_the_episode_is(name):
    episodes, prob = _episodes(name, 12)
    fig = rollout.episode_figure(episodes, prob.layout, service.state_labels(prob), service.action_names(prob))
    assert [f.name for f in fig.frames] == [str(t) for t in range(13)]
    assert len(fig.layout.sliders[0].steps) == 13
    assert [b.label for b in fig.layout.updatemenus[0].buttons] == ["▶ play", "❚❚ pause"]
    for t in (0, 5, 12):
        frame = fig.frames[t]
        assert len(frame.data) == 4 and list(frame.traces) == list(range(len(fig.data) - 4, len(fig.data)))
        for k, world in enumerate(("source", "target")):
            tail, agent = frame.data[2 * k], frame.data[2 * k + 1]
            r, c = prob.layout.cells[episodes[world]["states"][t]]
            if r < 0:  # a state the map leaves out (a physics world's terminal state): off the map
                assert np.isnan(agent.x[0]) and np.isnan(agent.y[0])
            else:  # the agent stands in its state's cell, at the end of its tail
                assert (agent.x[0], agent.y[0]) == (c, r) == (tail.x[-1], tail.y[-1])
            assert len(tail.x) == min(t, rollout.TAIL) + 1
            assert agent.text[0] == number(episodes[world]["rewards"][:t].sum(), "+.2f")
    assert fig.data[-1].xaxis == "x2" and fig.data[-1].marker.size == rollout._AGENT_SIZE  # the target's agent
    # no heat map (plotly.js drops or flickers one under an animation): a labelled map's cells are shapes
    assert not any(trace.type == "heatmap" for trace in fig.data)
    cells = len({tuple(rc) for rc in prob.layout.cells if rc[0] >= 0})
    assert len(fig.layout.shapes) == (2 * cells if name == "frozen_lake" else len(fig.layout.shapes))
    assert not fig.layout.updatemenus[0].buttons[0].args[1]["frame"]["redraw"]


def test_without_a_grid_the_episode_is_a_state_trace_with_its_whole_past():
    episodes, prob = _episodes("frozen_lake", 9)
    fig = rollout.episode_figure(episodes, None, service.state_labels(prob), service.action_names(prob))
    assert len(fig.frames) == 10
    last = fig.frames[-1].data[0]
    np.testing.assert_array_equal(last.x, np.arange(10))
    np.testing.assert_allclose(last.y, episodes["source"]["states"] - 0.12)


def test_the_episode_figure_refuses_episodes_of_different_lengths():
    episodes, prob = _episodes("frozen_lake", 5)
    episodes["target"] = {k: v[:-1] for k, v in episodes["target"].items()}
    with pytest.raises(ValueError, match="the episodes must have the same number of steps, got \\[4, 5\\]"):
        rollout.episode_figure(episodes, prob.layout, service.state_labels(prob), service.action_names(prob))


# --------------------------------------------------------------------------- the service
def test_the_rollout_view_walks_both_worlds_with_the_same_draws():
    params = service.default_params("frozen_lake")
    prob = service.problem("frozen_lake", params)
    pi = planning.solve(prob.target.P, prob.R, prob.gamma).policy
    out = service.rollout_view("frozen_lake", params, pi, 0, 40, 3)
    for world, mdp in (("source", prob.source), ("target", prob.target)):
        ep = sampling.rollout(mdp.P, prob.R, pi, 0, 40, np.random.default_rng(3))
        np.testing.assert_array_equal(out["episodes"][world]["states"], ep.states)
        assert out["episodes"][world]["total"] == pytest.approx(ep.rewards.sum())
    src, tgt = out["episodes"]["source"]["states"], out["episodes"]["target"]["states"]
    assert out["parted"] == int(np.flatnonzero(src != tgt)[0])
    with pytest.raises(ValueError, match="episode seed must be a whole number"):
        service.rollout_view("frozen_lake", params, pi, 0, 40, -1)


def test_one_pairs_estimates_settle_on_the_target_row_with_nested_draws():
    params = service.default_params("frozen_lake")
    res = service.pair_convergence("frozen_lake", params, "density_local", 5, 1, 0)
    np.testing.assert_array_equal(res["counts"].sum(axis=1), service.PAIR_SIZES)
    assert (np.diff(res["counts"], axis=0) >= 0).all()  # each size adds draws to the previous ones
    for rows in res["estimates"].values():
        np.testing.assert_allclose(rows.sum(axis=1), 1.0)
    assert res["tv"]["vanilla"][-1] < 0.03 and res["tv"]["density_local"][-1] < 0.03
    assert res["tv"]["vanilla"][0] > res["tv"]["density_local"][0]  # one sample: the side information holds on


# --------------------------------------------------------------------------- the pages
def test_the_policy_page_animates_one_episode_with_a_frame_per_step():
    at = start("policy")
    assert_fine(at)
    spec = figure(at, "policy_rollout")
    assert len(spec["frames"]) == 31  # the default 30 steps and the start
    at.slider(key="roll_steps").set_value(12).run()
    assert_fine(at)
    spec = figure(at, "policy_rollout")
    assert len(spec["frames"]) == 13 and len(spec["layout"]["sliders"][0]["steps"]) == 13
    # the page's episode is the library's: the estimator's plan from the map's start, the episode seed
    res = service.policy_view("frozen_lake", service.default_params("frozen_lake"), "density_local", 500, 0)
    out = service.rollout_view("frozen_lake", service.default_params("frozen_lake"),
                               next(iter(res["panels"].values()))["policy"], 0, 12, 0)
    layout = service.problem("frozen_lake", service.default_params("frozen_lake")).layout
    for t in (0, 6, 12):
        for trace, world in zip(spec["frames"][t]["data"][1::2], ("source", "target")):  # the agents
            r, c = layout.cells[out["episodes"][world]["states"][t]]
            assert (array(trace["x"])[-1], array(trace["y"])[-1]) == (c, r)
    at.number_input(key="roll_seed").set_value(4).run()
    at.radio(key="roll_plan").set_value(2).run()
    assert_fine(at)
    notes = [c.value for c in at.caption if "episode seed 4" in c.value]
    assert len(notes) == 1 and notes[0].startswith("Source-optimal from s0")
    assert "Holes and the goal are not terminal here" in notes[0]


def test_the_estimation_scrubber_follows_its_slider():
    at = start("estimation", est_sizes=[10], est_runs=1)
    assert_fine(at)
    params = service.default_params("frozen_lake")
    res = service.pair_convergence("frozen_lake", params, "density_local", 0, 0, 0)
    for n in (1, 100, 10000):
        at.select_slider(key="pair_n").set_value(n).run()
        assert_fine(at)
        spec = figure(at, "est_pair_bars")
        assert spec["layout"]["title"]["text"].startswith(f"n = {n} samples")
        k = service.PAIR_SIZES.index(n)
        estimate = next(t for t in spec["data"] if t["name"].startswith("estimate"))
        np.testing.assert_allclose(array(estimate["y"]), res["estimates"]["density_local"][k], atol=1e-12)
        shown = {m.label: m.value for m in at.metric}
        assert shown["TV to the target, vanilla"] == f"{res['tv']['vanilla'][k]:.3f}"


def test_the_episode_and_the_scrubber_travel_in_the_link():
    from test_links_views import from_link, query

    at = start("policy")
    at.slider(key="roll_steps").set_value(12).run()
    at.number_input(key="roll_seed").set_value(3).run()
    at.radio(key="roll_plan").set_value(1).run()
    at.radio(key="roll_from").set_value("selected").run()
    assert_fine(at)
    params = query(at)
    assert params == {"esteps": "12", "eseed": "3", "eplan": "1", "efrom": "selected"}
    again = from_link("policy", params)  # a reload is a new session on the same address
    assert figure(again, "policy_rollout")["frames"] == figure(at, "policy_rollout")["frames"]
    est = from_link("estimation", {"pn": "100", "pest": "distance", "sizes": "10", "runs": "1"})
    assert est.session_state["pair_n"] == 100 and est.session_state["pair_method"] == "distance"
    assert figure(est, "est_pair_bars")["layout"]["title"]["text"].startswith("n = 100 samples")


def test_the_start_state_is_the_maps_start_cell():
    starts = {env: service.environment_view(env, service.default_params(env))["start"]
              for env in ("frozen_lake", "cliff_walking", "taxi", "cart_pole_physics")}
    assert starts == {"frozen_lake": 0, "cliff_walking": 36, "taxi": None, "cart_pole_physics": None}
