"""Tied states on the policy maps: the figure marks exactly the states ``planning.tied_actions`` calls tied."""
from __future__ import annotations

import numpy as np
import pytest
import streamlit as st
from test_app import array, assert_fine, figure, start

from ibe_core import envs, planning, service
from ibe_core.figures import grid


@pytest.fixture(autouse=True)
def _fresh_caches():
    st.cache_data.clear()
    yield


def _tied_traces(fig) -> list:
    data = fig["data"] if isinstance(fig, dict) else [t.to_plotly_json() for t in fig.data]
    return [t for t in data if t.get("name") == grid.TIED_NAME]


def _marked(trace) -> list[int]:
    return sorted(int(v) for v in array(trace["customdata"]).ravel())


def test_marks_are_the_tied_states_of_each_panel_and_one_legend_entry():
    prob = envs.make("cliff_walking")
    layout = prob.layout
    panels = []
    for title, P in (("target", prob.target.P), ("source", prob.source.P)):
        res = planning.solve(P, prob.R, prob.gamma)
        tied = planning.tied_actions(P, prob.R, prob.gamma, res.values)
        panels.append({"title": title, "values": res.values, "policy": res.policy, "tied": tied})
    fig = grid.policy_figure(layout, panels)
    traces = _tied_traces(fig)
    assert len(traces) == 2 and [t["showlegend"] for t in traces] == [True, False]
    for trace, panel in zip(traces, panels):
        expected = np.flatnonzero(panel["tied"].sum(axis=1) > 1)
        assert expected.size and _marked(trace) == expected.tolist()
        s = int(expected[0])
        names = [layout.action_names[a] for a in np.flatnonzero(panel["tied"][s])]
        assert all(name in trace["hovertext"][0] for name in names)


def test_no_ties_no_mark_and_panels_without_tie_data_still_draw():
    prob = envs.make("frozen_lake")
    res = planning.solve(prob.target.P, prob.R, prob.gamma)
    none = np.zeros((prob.n_states, prob.n_actions), dtype=bool)
    none[np.arange(prob.n_states), res.policy] = True  # one best action everywhere
    assert not _tied_traces(grid.policy_figure(prob.layout, [{"title": "x", "values": res.values,
                                                                      "policy": res.policy, "tied": none}]))
    assert not _tied_traces(grid.policy_figure(prob.layout, [{"title": "x", "values": res.values,
                                                                      "policy": res.policy}]))


def test_tied_states_of_a_mask():
    mask = np.array([[True, False], [True, True], [False, False]])
    np.testing.assert_array_equal(grid.tied_states(mask), [False, True, False])


def test_policy_view_reports_ties_on_the_kernel_planned_on():
    params = service.default_params("cliff_walking")
    res = service.policy_view("cliff_walking", params, "distance", 300, 0)
    prob = service.problem("cliff_walking", params)
    best = res["panels"]["Target-optimal"]
    V = planning.solve(prob.target.P, prob.R, prob.gamma).values
    np.testing.assert_array_equal(best["tied"], planning.tied_actions(prob.target.P, prob.R, prob.gamma, V))
    assert best["tied"][np.arange(prob.n_states), best["policy"]].all()  # the chosen action is among the best


def test_policy_page_marks_tied_states_with_a_legend_line():
    at = start("policy", env="cliff_walking", policy_compare="side")
    assert_fine(at)
    traces = _tied_traces(figure(at, "policy_grid"))
    assert traces and traces[0]["showlegend"]
    assert any("◆ marks a state whose best actions tie" in c.value for c in at.caption)
