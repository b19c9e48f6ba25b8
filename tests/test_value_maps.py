"""Value maps: the glyph on each cell is chosen against the colour plotly actually draws there.

Plotly draws a coloraxis with the ``cmin``/``cmax`` the figure sets; a figure that leaves them unset
gets plotly's own choice (for all-equal values, the scale's middle) while the glyphs were picked for
another colour.  So every value map sets them, and the test recomputes each cell's drawn colour from
the figure alone.
"""
from __future__ import annotations

import numpy as np
import plotly.colors as pcolors
import pytest

from ibe_core import envs
from ibe_core.figures import grid
from ibe_core.figures import planning as planning_figures


def contrast(a: str, b: str) -> float:
    """WCAG contrast ratio of two colours (``rgb(...)``, ``#rrggbb``, ``black`` or ``white``)."""
    named = {"black": "#000000", "white": "#ffffff"}
    la, lb = sorted(grid._luminance(named.get(c, c)) for c in (a, b))
    return (lb + 0.05) / (la + 0.05)


def drawn_colors(fig, panel: int = 0) -> tuple[list[str], list[str]]:
    """(cell colour as plotly draws it, glyph colour) for every glyph of one panel."""
    axis = fig.layout.coloraxis
    assert axis.cmin is not None and axis.cmax is not None, "the value map leaves its colour range to plotly"
    assert axis.cmax > axis.cmin
    heat = [t for t in fig.data if t.type == "heatmap"][panel]
    glyph = [t for t in fig.data if t.type == "scatter" and t.mode == "markers+text"][panel]
    z = np.asarray(heat.z, dtype=float)
    cells = [z[int(r), int(c)] for r, c in zip(glyph.y, glyph.x)]
    t = np.clip((np.asarray(cells) - axis.cmin) / (axis.cmax - axis.cmin), 0, 1)
    scale = [[float(a), b] for a, b in axis.colorscale]
    return pcolors.sample_colorscale(scale, list(t)), list(glyph.textfont.color)


def white_or_black_contrast(cell: str) -> float:
    return max(contrast(cell, "#ffffff"), contrast(cell, "#000000"))


@pytest.mark.parametrize("fill", [0.0, -3.7, 12.0])
def test_constant_values_get_glyphs_that_contrast_with_the_drawn_colour(fill):
    layout = envs.make("frozen_lake", seed=0).layout
    S = layout.cells.shape[0]
    fig = planning_figures.iterate_figure(layout, np.full(S, fill), np.zeros(S, dtype=int),
                                          np.zeros(S, dtype=bool), "sweep 0")
    cells, glyphs = drawn_colors(fig)
    for cell, glyph in zip(cells, glyphs):
        # The better of black and white, i.e. the one text_color picks for the drawn colour.
        assert contrast(cell, glyph) == pytest.approx(white_or_black_contrast(cell)), (cell, glyph)
    # All-equal values are drawn at the scale's middle, the same colour on every cell.
    assert len(set(cells)) == 1


def test_varied_values_get_glyphs_that_contrast_with_the_drawn_colour():
    layout = envs.make("frozen_lake", seed=0).layout
    S = layout.cells.shape[0]
    values = np.linspace(-1, 5, S)
    fig = grid.policy_figure(layout, [{"title": "a", "values": values, "policy": np.zeros(S, dtype=int)},
                                      {"title": "b", "values": values[::-1] * 0.5, "policy": np.ones(S, dtype=int)}])
    for panel in (0, 1):
        cells, glyphs = drawn_colors(fig, panel)
        for cell, glyph in zip(cells, glyphs):
            assert contrast(cell, glyph) == pytest.approx(white_or_black_contrast(cell))


def test_value_range_is_never_empty():
    assert grid.value_range(np.array([1.0, 3.0])) == (1.0, 3.0)
    low, high = grid.value_range(np.zeros(4))
    assert low < 0 < high and low == -high
    assert grid.value_range(np.array([np.nan])) == (0.0, 1.0)
    with pytest.raises(ValueError, match="low < high"):
        grid.value_colors(np.zeros(2), 1.0, 1.0)
