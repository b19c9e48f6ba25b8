"""Figure defects a lecture ran into: each test fails on the behaviour it replaced."""
from __future__ import annotations

import shutil

import numpy as np
import pytest

from ibe_core import envs, mdp
from ibe_core.figures import grid, kernels
from ibe_core.figures.text import number, signed


@pytest.mark.parametrize(("value", "spec", "text"), [
    (-0.0004, ".3f", "0.000"), (-0.0, "g", "0"), (0.0, "+.3f", "0.000"), (-0.0, ".2e", "0.00e+00"),
    (-14.761, "g", "-14.761"), (-0.0004, ".3g", "-0.0004"), (0.25, "+.3f", "+0.250"), (-0.25, "+.3f", "-0.250"),
])
def test_a_rounded_zero_has_no_sign(value, spec, text):
    assert number(value, spec) == text


def test_differences_keep_their_sign_unless_they_round_to_zero():
    assert signed(-0.0001) == "0.000" and signed(0.0001) == "0.000"
    assert signed(0.12) == "+0.120" and signed(-0.12) == "-0.120"


def test_value_bars_print_no_negative_zero():
    fig = kernels.value_bars(["a", "b"], [-0.0002, -1.5])
    assert list(fig.data[0].text) == ["0.000", "-1.500"]


def test_tied_counts_keep_each_count_with_its_label():
    text = grid.tied_counts({"Density IBE (local), n = 2000": 0, "Target-optimal": 3})
    assert text == "Density IBE (local), n = 2000: 0; Target-optimal: 3"
    assert "2000 0" not in text


def test_fig11s_constant_gain_is_visible():
    # Fig. 11's prior multiplies the trace by about 1.12 at every n: a sliver on log axes.
    sizes = np.array([1.0, 10.0, 100.0, 1000.0])
    without = 7.0 * sizes
    fig = kernels.fim_figure(sizes, {"without prior": without, "with prior": 1.12 * without})
    right = [t for t in fig.data if t.xaxis == "x2"]
    gain = next(t for t in right if t.name == "with prior")
    np.testing.assert_allclose(gain.y, 1.12)
    axis = fig.layout.yaxis2
    assert axis.type == "linear"
    # The gain's line sits well clear of the baseline at 1 on the drawn range.
    assert (1.12 - 1.0) / (axis.range[1] - axis.range[0]) > 0.3


PHYSICS = [name for name in envs.names() if name.endswith("_physics")]


@pytest.fixture(scope="module", params=PHYSICS)
def physics_layout(request):
    return envs.make(request.param).layout


def test_physics_axes_are_labelled_with_bin_centres(physics_layout):
    # The axis titles name physical quantities ("pole angle (rad)"): the ticks must be their values, not bin numbers.
    assert physics_layout.axis_ticks is not None
    fig = grid.value_map(physics_layout, np.zeros(physics_layout.n_states), "v", "v")
    rows = grid.tick_text(physics_layout.axis_ticks[0])
    assert list(fig.layout.yaxis.ticktext) == [rows[k] for k in fig.layout.yaxis.tickvals]
    assert list(fig.layout.yaxis.ticktext)[:2] != ["0", "1"]


def test_a_terminal_state_is_not_drawn_as_a_row():
    prob = envs.make("cart_pole_physics")
    layout = prob.layout
    terminal = layout.n_states - 1
    assert not layout.drawn[terminal] and layout.drawn[:terminal].all()
    assert layout.shape[0] == len(layout.axis_ticks[0])  # every row is a bin of the row dimension
    values = np.zeros(layout.n_states)
    values[terminal] = 1e6  # it would show in any cell it were averaged into
    assert np.nanmax(grid.cell_means(layout, values)) == 0.0
    fig = grid.policy_figure(layout, [{"title": "p", "values": values, "policy": np.zeros(layout.n_states, int)}])
    assert np.asarray(fig.data[0].z, dtype=float).shape == layout.shape
    assert terminal not in [s for t in fig.data if t.type == "scatter" for s in (t.customdata if t.mode == "markers+text" else ())]
    assert all(terminal not in layout.slice_states(k) for k in range(layout.n_slices()))


def test_every_action_has_its_own_glyph():
    for name in envs.names():
        layout = envs.make(name).layout
        glyphs = grid.action_glyphs(layout)
        assert len(set(glyphs)) == len(glyphs), (name, glyphs)
    assert grid.action_glyphs(envs.make("pendulum_physics").layout) == ["-1", "-½", "0", "+½", "+1"]
    clash = mdp.Layout((1, 1), np.zeros((1, 2), int), np.full((1, 1), ""), ("push 1", "pull 1"), np.zeros((2, 2)))
    assert grid.action_glyphs(clash) == ["a0", "a1"]


def test_only_the_off_grid_marker_may_leave_the_grid():
    arrows = np.zeros((1, 2))
    mdp.Layout((1, 2), [[0, 0], list(mdp.OFF_GRID)], np.full((1, 2), ""), ("stay",), arrows)
    with pytest.raises(ValueError, match="inside the 1x2 grid"):
        mdp.Layout((1, 2), [[0, 0], [-1, 0]], np.full((1, 2), ""), ("stay",), arrows)
    layout = mdp.Layout((1, 2), [[0, 0], [-1, -1], [0, 0]], np.full((1, 2), ""), ("stay",), arrows)
    assert list(layout.slice_ranks()) == [0, -1, 1] and layout.n_slices() == 2
    assert layout.state_labels()[1] == "s1 (not drawn)"


def horizontal_colorbars(fig) -> list:
    bars = [t.colorbar for t in fig.data if getattr(t, "colorbar", None) is not None and t.showscale is not False]
    if fig.layout.coloraxis.colorbar is not None:
        bars.append(fig.layout.coloraxis.colorbar)
    return [b for b in bars if b.orientation == "h"]


def value_maps() -> list:
    lake = envs.make("frozen_lake").layout
    S = lake.n_states
    pend = envs.make("pendulum").layout
    return [grid.policy_figure(lake, [{"title": "a", "values": np.linspace(-1, 5, S), "policy": np.zeros(S, int)}]),
            grid.value_map(pend, np.linspace(0, 1, pend.n_states), "reward", "reward R(s)")]


def test_horizontal_colour_bars_put_their_title_below_the_ticks():
    # plotly.js draws side="top" across a horizontal bar; the browser test below measures it.
    for fig in value_maps():
        bars = horizontal_colorbars(fig)
        assert bars and all(b.title.side == "bottom" for b in bars)


@pytest.mark.browser
def test_a_colour_bar_title_does_not_cover_its_bar_in_chromium(tmp_path):
    chromium = shutil.which("chromium")
    if chromium is None:
        pytest.skip("Debian chromium is not installed")
    sync_api = pytest.importorskip("playwright.sync_api")
    with sync_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=chromium, headless=True, args=["--no-sandbox"])
        try:
            for k, fig in enumerate(value_maps()):
                path = tmp_path / f"map{k}.html"
                fig.write_html(path, include_plotlyjs=True)
                page = browser.new_page(viewport={"width": 900, "height": 900})
                page.goto(path.as_uri())
                page.wait_for_selector(".colorbar .cbtitle text")
                title = page.locator(".colorbar .cbtitle text").bounding_box()
                bar = page.locator(".colorbar .cbfill").bounding_box()
                assert title["y"] >= bar["y"] + bar["height"] or title["y"] + title["height"] <= bar["y"], (title, bar)
                page.close()
        finally:
            browser.close()


def test_values_printed_in_cells_have_no_negative_zero():
    layout = mdp.Layout((1, 2), [[0, 0], [0, 1]], np.full((1, 2), ""), ("stay",), np.zeros((1, 2)))
    # -0.0 is what a plan's first sweep can hold (a negative reward times a zero value)
    panel = {"title": "x", "values": np.array([-0.0, -0.0004]), "policy": np.zeros(2, int)}
    fig = grid.policy_figure(layout, [panel], show_values=True)
    glyphs = next(t for t in fig.data if t.type == "scatter" and t.mode == "markers+text")
    assert [text.split("<br>")[1] for text in glyphs.text] == ["0", "-0.0004"]
    assert glyphs.hovertext[1].endswith("value on target 0.000")
