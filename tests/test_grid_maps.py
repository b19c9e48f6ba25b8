"""Map sizing and legibility (``ibe_core.figures.grid``): cells from shape and width, fonts, contrast, axes, clicks."""
from __future__ import annotations

import numpy as np
import pytest

from ibe_core import envs
from ibe_core.figures import grid
from ibe_core.mdp import Layout
from ui import clicks


def lake(rows: int, cols: int) -> Layout:
    labels = np.full((rows, cols), "F", dtype=object)
    labels[0, 0], labels[-1, -1] = "S", "G"
    labels[rows // 2, cols // 2] = "H"
    cells = np.array([(r, c) for r in range(rows) for c in range(cols)])
    return Layout(shape=(rows, cols), cells=cells, labels=labels, action_names=("left", "down", "right", "up"),
                  action_arrows=np.array([(0, -1), (1, 0), (0, 1), (-1, 0)]))


def panels_for(layout: Layout, k: int = 3) -> list[dict]:
    S = layout.cells.shape[0]
    rng = np.random.default_rng(0)
    A = len(layout.action_names)
    return [{"title": f"p{i}", "values": rng.normal(size=S), "policy": rng.integers(0, A, size=S)}
            for i in range(k)]


def glyph_layers(fig):
    return [t for t in fig.data if t.type == "scatter" and t.mode == "markers+text"]


def test_pendulum_cells_are_large_enough_on_a_wide_window():
    layout = envs.make("pendulum").layout
    assert layout.shape == (12, 20)
    cell = grid.cell_size(layout.shape)  # one panel at a time, the nominal main column of a 1400-px window
    assert cell >= 28
    assert grid.font_size(cell) >= 11
    fig = grid.policy_figure(layout, panels_for(layout, 1))
    # The height holds 12 square cells of that size (plus title and axes), so plotly draws them that large.
    assert fig.layout.height >= 12 * 28


@pytest.mark.parametrize("env", envs.names())
def test_every_built_in_map_has_readable_labels(env):
    layout = envs.make(env).layout
    if layout is None:
        pytest.skip("no grid")
    for across in (1, 3):
        cell = grid.cell_size(layout.shape, across=across)
        assert grid.font_size(cell) >= grid.MIN_FONT
    fig = grid.policy_figure(layout, panels_for(layout), stacked=True)
    for layer in glyph_layers(fig):
        assert layer.textfont.size >= grid.MIN_FONT
    for axis in (fig.layout.xaxis, fig.layout.yaxis):
        assert axis.tickfont.size >= grid.MIN_FONT


@pytest.mark.parametrize("shape", [(1, 1), (4, 12), (12, 20), (30, 30), (30, 1)])
def test_cells_follow_shape_and_width(shape):
    wide, narrow = grid.cell_size(shape, 1400), grid.cell_size(shape, 390)
    assert 8 <= narrow <= wide <= grid.MAX_CELL
    assert grid.cell_size(shape, 900, across=3) <= grid.cell_size(shape, 900, across=1)
    fig = grid.policy_figure(lake(*shape), panels_for(lake(*shape), 1), width=1400)
    assert fig.layout.height <= 2400


def test_cell_size_refuses_an_empty_grid():
    with pytest.raises(ValueError, match="at least 1 x 1"):
        grid.cell_size((0, 3))


def test_stacked_panels_get_the_full_width_each():
    layout = envs.make("pendulum").layout
    side = grid.policy_figure(layout, panels_for(layout), stacked=False)
    stacked = grid.policy_figure(layout, panels_for(layout), stacked=True)
    assert glyph_layers(stacked)[0].textfont.size > glyph_layers(side)[0].textfont.size
    assert stacked.layout.height > 2.5 * side.layout.height * 0.5
    # Panels one above the other: three distinct y domains, one x domain.
    assert stacked.layout.yaxis.domain != stacked.layout.yaxis3.domain
    assert stacked.layout.xaxis.domain == stacked.layout.xaxis3.domain


def test_control_axes_are_labelled_in_physical_units():
    layout = envs.make("pendulum").layout
    fig = grid.policy_figure(layout, panels_for(layout, 1))
    ticks = list(fig.layout.xaxis.ticktext)
    positions = list(fig.layout.xaxis.tickvals)
    centres = grid.tick_text(layout.axis_ticks[1])
    assert ticks == [centres[k] for k in positions]
    assert "-9.5" in ticks  # the first angular-velocity bin centre, not "0"
    fig = grid.value_map(layout, np.zeros(layout.cells.shape[0]), "r", "R")
    assert list(fig.layout.yaxis.ticktext)[0] == grid.tick_text(layout.axis_ticks[0])[0]


def test_grid_worlds_keep_row_and_column_numbers():
    fig = grid.map_figure(lake(4, 12))
    assert list(fig.layout.xaxis.ticktext)[:3] == ["0", "1", "2"]


def test_letters_contrast_with_their_cell():
    assert grid.text_color("#3b3b3b") == "white"  # a hole
    assert grid.text_color("#eef5fb") == "black"  # frozen
    assert grid.text_color("rgb(68, 1, 84)") == "white"  # the dark end of the value scale (viridis)
    assert grid.text_color("rgb(253, 231, 37)") == "black"  # its light end
    fig = grid.map_figure(lake(4, 4))
    layer = glyph_layers(fig)[0]
    colors = dict(zip(layer.text, layer.textfont.color))
    assert colors["H"] == "white" and colors["F"] == "black"
    values = np.linspace(0, 1, 16)
    fig = grid.policy_figure(lake(4, 4), [{"title": "x", "values": values, "policy": np.zeros(16, int)}])
    colors = glyph_layers(fig)[0].textfont.color
    assert colors[0] == "white" and colors[-1] == "black"  # viridis runs from dark to light


def test_taxi_marks_are_legible():
    layout = envs.make("taxi").layout
    fig = grid.policy_figure(layout, panels_for(layout))
    marks = [t for t in fig.data if t.type == "scatter" and t.mode == "text"]
    assert marks and all(t.textfont.size >= grid.MIN_FONT for t in marks)
    assert set(marks[0].text) == {"P", "D"}


def test_values_can_be_printed_in_the_cells():
    layout = lake(2, 2)
    panel = {"title": "x", "values": np.array([1.0, 2.5, -3.0, 4.0]), "policy": np.array([0, 1, 2, 3])}
    text = glyph_layers(grid.policy_figure(layout, [panel], show_values=True))[0].text
    assert text[1] == "↓<br>2.5" and text[2] == "→<br>-3"


def test_a_selected_state_is_framed_where_it_is_drawn():
    layout = lake(3, 4)
    fig = grid.policy_figure(layout, panels_for(layout, 2), selected=6)
    frames = [s for s in fig.layout.shapes if s.name == "selected"]
    assert len(frames) == 2  # once per panel
    assert (frames[0].x0, frames[0].y0) == (1.5, 0.5) and frames[1].xref == "x2"
    assert not [s for s in grid.map_figure(layout, selected=None).layout.shapes]


def test_a_click_maps_back_to_its_state():
    layout = envs.make("taxi").layout
    for s in (0, 17, 107):
        rank = layout.slice_ranks()[s]
        assert grid.state_at(layout, *layout.cells[s], slice_index=rank) == s
    fig = grid.policy_figure(layout, panels_for(layout, 1), slice_index=2)
    layer = glyph_layers(fig)[0]
    for x, y, state in zip(layer.x, layer.y, layer.customdata):
        assert grid.state_at(layout, y, x, slice_index=2) == state
    event = {"selection": {"points": [{"x": 1, "y": 0, "customdata": 9}]}}
    assert clicks.clicked_state(event, 108) == 9
    assert clicks.clicked_state({"selection": {"points": [{"customdata": -1}]}}, 108) is None
    assert clicks.clicked_state({"selection": {"points": [{"customdata": [200]}]}}, 108) is None
    assert clicks.clicked_state(None, 108) is None
