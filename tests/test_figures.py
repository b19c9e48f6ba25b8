"""Pure figure builders: what they draw is checked on the figure data, no browser."""
from __future__ import annotations

import numpy as np
import pytest

from ibe_core import envs
from ibe_core.figures import grid, kernels
from ibe_core.mdp import Layout

DESC = ("SFFF", "FHFH", "FFFH", "HFFG")


def lake_layout() -> Layout:
    cells = np.array([(r, c) for r in range(4) for c in range(4)])
    return Layout((4, 4), cells, np.array([list(r) for r in DESC]), ("left", "down", "right", "up"),
                  np.array([(0, -1), (1, 0), (0, 1), (-1, 0)]))


def stacked_layout() -> Layout:
    """Two states per cell on a 2x2 grid, in slice-major order (like Taxi)."""
    cells = np.array([(r, c) for _ in range(2) for r in range(2) for c in range(2)])
    return Layout((2, 2), cells, np.array([["P", "F"], ["F", "D"]]), ("left", "pick-up"),
                  np.array([(0, -1), (0, 0)]))


def test_action_glyphs_follow_the_arrows():
    assert grid.action_glyphs(lake_layout()) == ["←", "↓", "→", "↑"]
    assert grid.action_glyphs(stacked_layout()) == ["←", "PU"]


def test_glyph_legend_explains_the_non_arrows():
    assert grid.glyph_legend(stacked_layout()) == "PU = pick-up"
    assert grid.glyph_legend(lake_layout()) == ""


def test_short_names_fit_a_cell():
    assert grid.short_name("drop-off") == "DO"
    assert grid.short_name("torque -2") == "-2"
    assert grid.short_name("torque +1") == "+1"


def test_slices_group_states_sharing_a_cell():
    layout = stacked_layout()
    assert layout.n_slices() == 2
    np.testing.assert_array_equal(layout.slice_ranks(), [0, 0, 0, 0, 1, 1, 1, 1])
    np.testing.assert_array_equal(layout.slice_states(1), [4, 5, 6, 7])
    assert lake_layout().n_slices() == 1


def test_slice_index_out_of_range_is_an_error():
    with pytest.raises(ValueError, match="slices 0..1"):
        stacked_layout().slice_states(2)


def test_map_figure_paints_each_cell_kind_and_explains_it():
    fig = grid.map_figure(lake_layout(), meanings={"H": "hole"})
    heat = fig.data[0]
    assert heat.type == "heatmap"
    z = np.asarray(heat.z, dtype=float)
    # Every hole cell has the same colour code, different from the start's.
    holes = [(1, 1), (1, 3), (2, 3), (3, 0)]
    assert len({z[r, c] for r, c in holes}) == 1
    assert z[0, 0] != z[1, 1]
    assert np.asarray(heat.text)[3, 3] == "G"
    legend = [t.name for t in fig.data[1:]]
    assert any("hole" in name for name in legend) and any("goal" in name for name in legend)


def test_map_figure_leaves_cells_without_states_blank_but_draws_labelled_ones():
    prob = envs.make("cliff_walking")
    fig = grid.map_figure(prob.layout)
    z = np.asarray(fig.data[0].z, dtype=float)
    # The cliff cells are not states but are drawn (they carry the label C).
    assert not np.isnan(z[3, 5])
    assert np.asarray(fig.data[0].text)[3, 5] == "C"


def test_policy_figure_places_values_and_arrows_per_state():
    layout = lake_layout()
    values = np.arange(16, dtype=float)
    policy = np.array([2] * 16)
    other = np.array([0] * 16)
    fig = grid.policy_figure(layout, [{"title": "a", "values": values, "policy": policy},
                                      {"title": "b", "values": -values, "policy": other}])
    heats = [t for t in fig.data if t.type == "heatmap"]
    assert len(heats) == 2
    np.testing.assert_allclose(np.asarray(heats[0].z, dtype=float), values.reshape(4, 4))
    np.testing.assert_allclose(np.asarray(heats[1].z, dtype=float), -values.reshape(4, 4))
    assert np.asarray(heats[0].text)[2, 1] == "→"
    assert np.asarray(heats[1].text)[2, 1] == "←"
    # One shared colour scale, so colours compare across panels.
    assert heats[0].coloraxis == heats[1].coloraxis == "coloraxis"
    # The hover names the state and the action.
    custom = np.asarray(heats[0].customdata)
    assert custom[1, 2, 0] == "6" and custom[1, 2, 1].startswith("right")


def test_policy_figure_shows_one_slice():
    layout = stacked_layout()
    values = np.arange(8, dtype=float)
    policy = np.array([0, 0, 0, 0, 1, 1, 1, 1])
    fig = grid.policy_figure(layout, [{"title": "x", "values": values, "policy": policy}], slice_index=1)
    heat = fig.data[0]
    np.testing.assert_allclose(np.asarray(heat.z, dtype=float), [[4, 5], [6, 7]])
    assert np.asarray(heat.text)[0, 0] == "PU"


def test_policy_figure_needs_a_panel():
    with pytest.raises(ValueError, match="at least one panel"):
        grid.policy_figure(lake_layout(), [])


def test_state_labels_name_cell_and_slice():
    labels = stacked_layout().state_labels()
    assert labels[0] == "s0 (0,0) P #0"
    assert labels[7] == "s7 (1,1) D #1"
    named = stacked_layout().state_labels(slice_names=["empty", "full"])
    assert named[5] == "s5 (0,1) F, full"
    assert lake_layout().state_labels()[0] == "s0 (0,0) S"


def test_distribution_bars_keep_heavy_states_and_report_the_rest():
    p = np.full(100, 0.5 / 98)
    p[[3, 7]] = 0.25
    q = np.zeros(100)
    q[5] = 1.0
    labels = [f"s{j}" for j in range(100)]
    fig = kernels.distribution_bars({"source": p, "target": q}, labels, max_states=3)
    # The background 0.5/98 is below 1.5/S, so only the three heavy states are drawn.
    assert list(fig.data[0].x) == ["s3", "s5", "s7"]
    np.testing.assert_allclose(fig.data[1].y, [0.0, 1.0, 0.0])
    note = fig.layout.title.text
    # s5 is drawn, so the source mass not drawn is 1 - 0.5 - 0.5/98.
    assert f"97 states not drawn: source {0.5 - 0.5 / 98:.3f}" in note and "target" not in note


def test_small_kernels_are_drawn_whole():
    p = np.array([0.5, 0.5, 0.0, 0.0])
    np.testing.assert_array_equal(kernels.shown_states({"p": p}), [0, 1, 2, 3])


def test_shown_states_never_empty():
    keep = kernels.shown_states({"p": np.full(2000, 1 / 2000)})
    assert keep.size == 1
    p = np.full(100, 0.004)
    p[[10, 20]] = 0.302
    np.testing.assert_array_equal(kernels.shown_states({"p": p}), [10, 20])


def test_tv_heatmap_is_actions_by_states():
    tv = np.arange(6, dtype=float).reshape(3, 2) / 10
    fig = kernels.tv_heatmap(tv, ["l", "r"], ["s0", "s1", "s2"])
    np.testing.assert_allclose(np.asarray(fig.data[0].z, dtype=float), tv.T)
    assert list(fig.data[0].y) == ["l", "r"]


def test_fim_figure_draws_trace_and_its_gain():
    sizes = np.array([1, 10, 100])
    fig = kernels.fim_figure(sizes, {"without prior": np.array([2.0, 20.0, 200.0])})
    np.testing.assert_allclose(fig.data[0].y, [2, 20, 200])
    np.testing.assert_allclose(fig.data[1].y, [1, 1, 1])  # the baseline over itself
    assert fig.layout.xaxis.type == "log" and fig.layout.yaxis.type == "log"


def test_value_and_bound_bars():
    fig = kernels.value_bars(["a", "b"], [1.0, 2.0], reference=3.0, reference_label="optimum")
    np.testing.assert_allclose(fig.data[0].x, [1.0, 2.0])
    assert fig.layout.shapes[0].x0 == 3.0
    fig = kernels.error_bound_bars(["a", "b"], [0.1, 0.2], [1.0, np.nan])
    np.testing.assert_allclose(fig.data[0].y, [0.1, 0.2])
    assert fig.layout.yaxis.type == "log"


def test_cramer_rao_figure_reports_traces():
    fig = kernels.cramer_rao_figure({"plain": np.array([0.1, 0.2])}, ["s0", "s1"])
    assert "trace 0.3" in fig.data[0].name


def test_value_map_averages_the_states_of_a_cell():
    layout = stacked_layout()
    values = np.array([0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0])
    np.testing.assert_allclose(grid.cell_means(layout, values), [[2.0, 3.0], [4.0, 5.0]])
    fig = grid.value_map(layout, values, "reward", "R")
    np.testing.assert_allclose(np.asarray(fig.data[0].z, dtype=float), [[2.0, 3.0], [4.0, 5.0]])
    assert grid.has_labels(layout)
    blank = Layout((1, 2), np.array([(0, 0), (0, 0)]), np.array([["", ""]]), ("a",), np.array([(0, 1)]))
    assert not grid.has_labels(blank)
    assert np.isnan(grid.cell_means(blank, np.array([1.0, 3.0]))[0, 1])


def test_long_state_names_shorten_on_the_axis_but_stay_in_the_hover():
    labels = ["s0 (0,0), cart velocity 1/4, pole angular velocity 1/3", "s1 (0,0), cart velocity 1/4, x 2/3"]
    assert kernels.axis_names(labels) == ["s0", "s1"]
    assert kernels.axis_names(["s0 (0,0) S"]) == ["s0 (0,0) S"]
    fig = kernels.distribution_bars({"p": np.array([0.5, 0.5])}, labels)
    assert list(fig.data[0].x) == ["s0", "s1"] and list(fig.data[0].customdata) == labels


def test_environment_titles_come_from_each_module():
    assert [envs.title(e) for e in envs.names()[:6]] == [
        "Frozen Lake", "Cliff Walking", "Taxi", "Cart Pole", "Acrobot", "Pendulum"]
    assert envs.title("cart_pole_physics") == "Cart Pole (gymnasium physics)"
    with pytest.raises(ValueError, match="Unknown environment"):
        envs.title("lake")


def test_figure_for_draws_what_the_spec_asks():
    from ibe_core import experiments
    from ibe_core.figures import figure_for

    rows = experiments.sweep("frozen_lake", ["vanilla", "distance", "source_optimal"], sample_sizes=[5, 50], runs=2,
                             metrics="tv_error")
    fig = figure_for(experiments.FIGURES[2], rows, methods=["distance"], title="t")
    names = {t.name for t in fig.data if t.mode and t.name}
    assert names == {"Distance IBE", "Source"} and fig.layout.title.text == "t"
    assert fig.layout.annotations[0].text == "Frozen Lake"
    bound_rows = experiments.sweep("frozen_lake", ["vanilla", "q_learning", "source_optimal"], sample_sizes=[5, 50],
                                   runs=2, setting="robust")
    bound = figure_for(experiments.FIGURES[10], bound_rows, methods=["vanilla", "q_learning", "source_optimal"])
    assert [a.text for a in bound.layout.annotations] == ["Vanilla IBE", "Source"]  # the learner has no bound
    fim = figure_for(experiments.FIGURES[11], experiments.fim_rows([1, 10]))
    assert [t.name for t in fim.data if t.showlegend] == ["without prior", "with prior"]
