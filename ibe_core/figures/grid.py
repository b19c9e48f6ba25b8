"""Grid pictures of an environment: its map, and greedy-action arrows over a value heat map.

Pure plotly builders (no Streamlit), driven by a :class:`ibe_core.mdp.Layout`:
``layout.cells[s] = (row, col)`` places state ``s``; ``layout.labels`` holds one
character per cell (``S`` start, ``F`` frozen, ``H`` hole, ``P`` prize, ``G``
goal, ``C`` cliff, ...).

Several states may share a cell (Taxi's passenger status, the hidden
dimensions of a discretised control problem).  The pictures then show one
*slice* at a time (:meth:`ibe_core.mdp.Layout.slice_states`).
"""
from __future__ import annotations

import re
from collections.abc import Mapping, Sequence

import numpy as np
import plotly.colors as pcolors
import plotly.graph_objects as go
from plotly.subplots import make_subplots

from ibe_core.figures import palette
from ibe_core.figures.text import number
from ibe_core.mdp import Layout

# What each map character means to a visitor, and how it is painted (palette.CELL_COLORS).
# An environment may give its own meanings (e.g. Taxi's P is the pick-up);
# the colour stays with the character.
_MEANINGS = {"S": "start", "F": "free", ".": "open cell", "H": "hole", "P": "prize", "G": "goal", "C": "cliff",
             "D": "drop-off", "W": "wall"}
CELL_KINDS: dict[str, tuple[str, str]] = {k: (meaning, palette.CELL_COLORS[k]) for k, meaning in _MEANINGS.items()}
_UNKNOWN_COLOR = palette.UNKNOWN_CELL
_CLEAR = palette.translucent(palette.NEUTRAL["paper"], 0)  # invisible fill: hover and click targets only
_EMPTY = ""

# Unicode arrows for the 8 compass directions, counter-clockwise from "right".
_ARROWS = ("→", "↗", "↑", "↖", "←", "↙", "↓", "↘")

VALUE_COLORSCALE = palette.VALUE_SCALE


def cell_kind(label: str, meanings: Mapping[str, str] | None = None) -> tuple[str, str]:
    """Meaning and colour of one map character (unknown characters get a neutral colour).

    ``meanings`` (character -> meaning, e.g. an environment's alphabet) overrides the
    default meaning; the colour always follows the character.
    """
    meaning, color = CELL_KINDS.get(label, (f"'{label}' cell", _UNKNOWN_COLOR))
    if meanings and label in meanings:
        meaning = str(meanings[label])
    return meaning, color


_FRACTIONS = {1: "1", 2: "½", 3: "⅓", 4: "¼", 5: "⅕", 8: "⅛"}
# A share of the largest value: "-max", "+max/2" (the physics worlds' torques).
_SHARE = re.compile(r"(?<![\w/])([+-]?)max(?:/(\d+))?\b")


def short_name(name: str) -> str:
    """A cell-sized label for an action that is not a move.

    A share of the maximum as a signed fraction (``torque -max/2`` -> ``-½``,
    ``torque +max`` -> ``+1``), else the signed number in the name if there
    is one (``torque -2`` -> ``-2``), else the initials of its words
    (``pick-up`` -> ``PU``).
    """
    share = _SHARE.search(name)
    if share:
        k = int(share.group(2) or 1)
        return share.group(1) + _FRACTIONS.get(k, f"1/{k}")
    number = re.search(r"[+-]?\d+(\.\d+)?", name)
    if number:
        return number.group(0)
    words = [w for w in re.split(r"[\s_-]+", name) if w]
    return "".join(w[0].upper() for w in words) or "?"


def action_glyphs(layout: Layout) -> list[str]:
    """One short glyph per action: an arrow for a move, :func:`short_name` otherwise; never two alike.

    Should two actions still get the same glyph (two names with the same number or initials), every
    glyph of that clash becomes the action's index, ``a0``, ``a3``: a map must never let one glyph
    stand for two actions.
    """
    glyphs = []
    for name, (d_row, d_col) in zip(layout.action_names, layout.action_arrows):
        if d_row == 0 and d_col == 0:
            glyphs.append(short_name(str(name)))
            continue
        # Screen "up" is a negative row step, hence -d_row.
        angle = np.arctan2(-d_row, d_col)
        glyphs.append(_ARROWS[int(np.round(angle / (np.pi / 4))) % 8])
    clashes = {g for g in glyphs if glyphs.count(g) > 1}
    return [f"a{a}" if g in clashes else g for a, g in enumerate(glyphs)]


def glyph_legend(layout: Layout) -> str:
    """What the non-arrow glyphs stand for, e.g. ``"PU = pick-up, DO = drop-off"`` (empty if none)."""
    glyphs = action_glyphs(layout)
    return ", ".join(f"{g} = {name}" for g, name, (dr, dc) in zip(glyphs, layout.action_names, layout.action_arrows)
                     if dr == 0 and dc == 0)


# Sizing: a cell's side in px follows from the grid's shape and the width the
# figure gets; the figure's height is then set so that square cells of that
# side fit (plotly keeps them square and shrinks them on a narrower screen).
NOMINAL_WIDTH = 900  # px of a wide page's main column on a 1400-px window with the sidebar open
MIN_FONT = 11
READABLE_CELL = 28  # px: below this a projected cell's arrow is hard to read from the back of a room
MAX_CELL = 64
# Colour bars and legends sit under the plot (not beside it), so a narrow screen keeps its width for the cells.
_MARGIN = {"l": 70, "r": 20, "t": 60, "b": 120}
_COLORBAR = 0
_PANEL_TITLE = 40


def cell_size(shape: tuple[int, int], width: float = NOMINAL_WIDTH, across: int = 1, colorbar: bool = True) -> int:
    """Side of a cell in px when ``across`` panels of ``shape`` share ``width`` px (at least 8, at most 64)."""
    rows, cols = (int(v) for v in shape)
    if rows < 1 or cols < 1 or across < 1:
        raise ValueError(f"cell_size needs a grid of at least 1 x 1 and at least one panel, got {shape}, {across}")
    usable = width - _MARGIN["l"] - _MARGIN["r"] - (_COLORBAR if colorbar else 0) - 30 * (across - 1)
    return int(np.clip(usable / (cols * across), 8, MAX_CELL))


def font_size(cell: int) -> int:
    """Font of a cell's glyph: about 45 % of the cell, never below ``MIN_FONT`` px."""
    return int(np.clip(0.45 * cell, MIN_FONT, 26))


def _height(rows: int, cell: int, stacked: int = 1) -> int:
    return int(stacked * (rows * cell + _PANEL_TITLE) + _MARGIN["t"] + _MARGIN["b"])


def _under(title: str) -> dict:
    """A horizontal colour bar at the bottom of the figure, under the x axis."""
    # The title under the tick labels: plotly.js draws a "top" title of a horizontal bar across the bar itself.
    return {"title": {"text": title, "side": "bottom"}, "orientation": "h", "yref": "container", "y": 0.01,
            "yanchor": "bottom", "len": 0.6, "thickness": 14}


_luminance = palette.luminance
text_color = palette.text_color


def value_range(values: np.ndarray) -> tuple[float, float]:
    """The ``(cmin, cmax)`` a value map is drawn with: the finite values' range, never empty.

    When every value is equal (a plan's first sweep, ``V_0 = 0``) the range is widened by ½ on each
    side (by ½ of the value's size if that is larger), so the map is drawn at the scale's middle and
    :func:`value_colors` picks the glyph colour for that same middle colour.  The figure sets these
    limits itself rather than leaving plotly to choose them.
    """
    v = np.asarray(values, dtype=float)
    finite = v[np.isfinite(v)]
    if not finite.size:
        return 0.0, 1.0
    low, high = float(finite.min()), float(finite.max())
    if high > low:
        return low, high
    pad = max(0.5, 0.5 * abs(low))
    return low - pad, high + pad


def value_colors(values: np.ndarray, low: float, high: float, colorscale: str = VALUE_COLORSCALE) -> list[str]:
    """The colour scale's colour at each (finite) value, as ``rgb(...)`` strings.

    ``low`` and ``high`` must be the ``cmin`` and ``cmax`` the map is drawn with (:func:`value_range`).
    """
    if not high > low:
        raise ValueError(f"value_colors needs low < high (see value_range), got {low}, {high}")
    t = np.clip((np.asarray(values, dtype=float) - low) / (high - low), 0.0, 1.0)
    return pcolors.sample_colorscale(colorscale, list(t))


def tick_text(values: Sequence[float]) -> list[str]:
    """Short labels for physical axis values (3 significant digits, no ``-0``)."""
    return [number(v, ".3g") for v in values]


def _grid_axes(fig: go.Figure, layout: Layout, cell: int, row: int | None = None, col: int | None = None,
               anchor: str = "x") -> None:
    rows, cols = layout.shape
    font = {"size": max(MIN_FONT, min(14, int(0.4 * cell) + 4))}

    def ticks(n: int, axis: int) -> dict:
        # Physical values (bin centres) where the layout has them; at most one tick per ~40 px.
        step = max(1, int(np.ceil(40 / max(cell, 1))))
        positions = list(range(0, n, step))
        if layout.axis_ticks is None:
            return {"tickmode": "array", "tickvals": positions, "ticktext": [str(k) for k in positions]}
        text = tick_text(layout.axis_ticks[axis])
        return {"tickmode": "array", "tickvals": positions, "ticktext": [text[k] for k in positions]}

    # constrain="domain": square cells shrink the plot area instead of widening the ranges.
    fig.update_xaxes(
        title_text=layout.axis_names[1], range=[-0.5, cols - 0.5], showgrid=False, constrain="domain",
        zeroline=False, tickfont=font, row=row, col=col, **ticks(cols, 1),
    )
    fig.update_yaxes(
        title_text=layout.axis_names[0], range=[rows - 0.5, -0.5], showgrid=False, constrain="domain",
        zeroline=False, tickfont=font, row=row, col=col, scaleanchor=anchor, scaleratio=1, **ticks(rows, 0),
    )


def state_at(layout: Layout, row: int, col: int, slice_index: int = 0) -> int | None:
    """The state drawn at grid cell ``(row, col)`` in slice ``slice_index`` (``None`` if none is)."""
    states = layout.slice_states(slice_index)
    hit = states[(layout.cells[states, 0] == int(row)) & (layout.cells[states, 1] == int(col))]
    return int(hit[0]) if hit.size else None


def highlight(fig: go.Figure, layout: Layout, state: int | None, slice_index: int = 0,
              xref: str = "x", yref: str = "y") -> None:
    """Frame the cell of ``state`` (if it is drawn in this slice) with a thick outline."""
    if state is None or not 0 <= int(state) < layout.cells.shape[0]:
        return
    if layout.slice_ranks()[int(state)] != int(slice_index):
        return
    r, c = (int(v) for v in layout.cells[int(state)])
    fig.add_shape(type="rect", x0=c - 0.5, x1=c + 0.5, y0=r - 0.5, y1=r + 0.5, xref=xref, yref=yref,
                  line={"color": palette.role_color("selected"), "width": 5}, fillcolor=_CLEAR, name="selected")
    # A white core inside the dark frame: the frame stays visible on the darkest and the palest cells alike.
    fig.add_shape(type="rect", x0=c - 0.5, x1=c + 0.5, y0=r - 0.5, y1=r + 0.5, xref=xref, yref=yref,
                  line={"color": palette.NEUTRAL["paper"], "width": 1.5}, fillcolor=_CLEAR, name="selected core")


def _cell_layer(cells_rc: np.ndarray, text: Sequence[str], colors: Sequence[str], size: int, custom,
                name: str, hover: Sequence[str]) -> go.Scatter:
    """Glyphs drawn over the heat map, each in its own contrasting colour.

    The transparent squares under them carry the hover text and catch clicks
    (plotly selects scatter points, not heat-map cells), without hiding the colours.
    """
    return go.Scatter(
        x=cells_rc[:, 1], y=cells_rc[:, 0], mode="markers+text", text=list(text),
        textfont={"size": size, "color": list(colors)}, textposition="middle center",
        marker={"symbol": "square", "size": max(size * 2, 12), "color": _CLEAR},
        customdata=custom, hovertext=list(hover), hovertemplate="%{hovertext}<extra></extra>",
        showlegend=False, name=name,
    )


def map_figure(layout: Layout, title: str = "Map", meanings: Mapping[str, str] | None = None,
               width: float = NOMINAL_WIDTH, selected: int | None = None) -> go.Figure:
    """The environment's map: one coloured square per cell with its character.

    Parameters
    ----------
    layout : Layout
    title : str
    meanings : mapping character -> meaning, optional
        The environment's alphabet, for the legend and hover.
    width : float
        Width in px the figure is drawn for; cells are sized from it and the grid's shape.
    selected : int, optional
        A state whose cell is framed.

    Returns
    -------
    plotly Figure: a heatmap (cell kinds, ``text`` the characters), a glyph layer
    (``customdata`` = state or -1, for clicks), one legend entry per kind present.
    """
    rows, cols = layout.shape
    cell = cell_size(layout.shape, width, colorbar=False)
    occupied = np.zeros((rows, cols), dtype=bool)
    placed = np.flatnonzero(layout.drawn)  # an off-grid state (a terminal one) has no cell to paint
    occupied[layout.cells[placed, 0], layout.cells[placed, 1]] = True
    labels = np.asarray(layout.labels, dtype=object)
    kinds: list[str] = []
    codes = np.full((rows, cols), np.nan)
    hover = np.empty((rows, cols), dtype=object)
    ranks_states: dict[tuple[int, int], list[int]] = {}
    for s in placed:
        r, c = layout.cells[s]
        ranks_states.setdefault((int(r), int(c)), []).append(int(s))
    for r in range(rows):
        for c in range(cols):
            label = str(labels[r, c])
            if not occupied[r, c] and label == _EMPTY:
                hover[r, c] = f"({r},{c}): no state"
                continue
            key = label if label else "."
            if key not in kinds:
                kinds.append(key)
            codes[r, c] = kinds.index(key)
            states = ranks_states.get((r, c), [])
            shown = ", ".join(map(str, states[:6])) + (" ..." if len(states) > 6 else "")
            plural = "s" if len(states) != 1 else ""
            hover[r, c] = f"({r},{c}) {cell_kind(key, meanings)[0]}<br>state{plural} {shown or 'none'}"
    k = max(len(kinds), 1)
    colorscale = []
    for i, key in enumerate(kinds):
        color = cell_kind(key)[1]
        colorscale += [[i / k, color], [(i + 1) / k, color]]
    if not colorscale:
        colorscale = [[0, _UNKNOWN_COLOR], [1, _UNKNOWN_COLOR]]
    text = np.where(labels == _EMPTY, "", labels).astype(str)
    fig = go.Figure(
        go.Heatmap(
            z=codes, zmin=-0.5, zmax=k - 0.5, colorscale=colorscale, showscale=False,
            text=text, texttemplate="", customdata=hover, hoverinfo="skip",
            xgap=2, ygap=2, name="map",
        )
    )
    drawn = np.argwhere(~np.isnan(codes))
    first_state = {rc: states[0] for rc, states in ranks_states.items()}
    fig.add_trace(_cell_layer(
        drawn, [text[r, c] for r, c in drawn],
        [text_color(cell_kind(text[r, c] or ".")[1]) for r, c in drawn], font_size(cell) + 2,
        [first_state.get((int(r), int(c)), -1) for r, c in drawn], "cells", [hover[r, c] for r, c in drawn],
    ))
    for key in kinds:
        meaning, color = cell_kind(key, meanings)
        fig.add_trace(
            go.Scatter(
                x=[None], y=[None], mode="markers", name=f"{key if key != '.' else '·'}: {meaning}",
                marker={"symbol": "square", "size": 14, "color": color,
                        "line": {"width": 1, "color": palette.NEUTRAL["dim"]}},
                showlegend=True, hoverinfo="skip",
            )
        )
    _grid_axes(fig, layout, cell)
    highlight(fig, layout, selected)
    fig.update_layout(
        title=title, plot_bgcolor=palette.NEUTRAL["paper"], margin=dict(_MARGIN), height=_height(rows, cell),
        legend={"orientation": "h", "yref": "container", "y": 0.01, "yanchor": "bottom",
                "font": {"size": MIN_FONT + 1}},
    )
    return fig


def has_labels(layout: Layout) -> bool:
    """Whether the layout's cells carry map characters (toy text) or are all blank (control)."""
    return any(str(v) for v in np.asarray(layout.labels, dtype=object).ravel())


def cell_means(layout: Layout, values: np.ndarray) -> np.ndarray:
    """Average of a per-state quantity over the states of each cell.

    Parameters
    ----------
    values : ndarray of shape (S,)

    Returns
    -------
    ndarray of shape (n_rows, n_cols); ``nan`` where a cell holds no state.  Off-grid states
    (:data:`ibe_core.mdp.OFF_GRID`) count in no cell.
    """
    rows, cols = layout.shape
    placed = layout.drawn
    cell_id = _cell_ids(layout)
    total = np.bincount(cell_id, weights=np.asarray(values, dtype=float)[placed], minlength=rows * cols)
    count = np.bincount(cell_id, minlength=rows * cols)
    with np.errstate(invalid="ignore", divide="ignore"):
        means = np.where(count > 0, total / np.maximum(count, 1), np.nan)
    return means.reshape(rows, cols)


def _cell_ids(layout: Layout) -> np.ndarray:
    """``row * n_cols + col`` of every drawn state's cell (off-grid states left out), int."""
    cells = layout.cells[layout.drawn]
    return cells[:, 0] * layout.shape[1] + cells[:, 1]


def value_map(layout: Layout, values: np.ndarray, title: str, value_label: str,
              width: float = NOMINAL_WIDTH, selected: int | None = None) -> go.Figure:
    """Heat map of a per-state quantity on the layout's grid, averaged over the states of a cell.

    Used for layouts without map characters (the control problems: a cell is
    a pair of bins of the two drawn dimensions, the others averaged out).
    Axes carry the layout's physical values where it has them.
    """
    z = cell_means(layout, values)
    cell = cell_size(layout.shape, width)
    counts = np.bincount(_cell_ids(layout), minlength=layout.shape[0] * layout.shape[1]).reshape(layout.shape)
    fig = go.Figure(
        go.Heatmap(
            z=z, customdata=counts, colorscale=VALUE_COLORSCALE, colorbar=_under(value_label),
            xgap=1, ygap=1, name=title, hoverinfo="skip",
        )
    )
    # A click on a cell selects the first of its states (slice 0), which is also the one framed.
    first = layout.slice_states(0)
    cells = layout.cells[first]
    hover = [f"({r},{c})<br>{value_label} {number(z[r, c], '.3g')}<br>mean over {counts[r, c]} states"
             for r, c in cells]
    fig.add_trace(_cell_layer(cells, [""] * first.size, [palette.NEUTRAL["ink"]] * first.size, MIN_FONT,
                              [int(s) for s in first], "cells", hover))
    _grid_axes(fig, layout, cell)
    highlight(fig, layout, selected)
    fig.update_layout(title=title, plot_bgcolor=palette.NEUTRAL["paper"], margin=dict(_MARGIN),
                      height=_height(layout.shape[0], cell))
    return fig


TIED_NAME = "◆ tied: several actions equally good (the tie rule picked the arrow)"
TIED_COLOR = palette.role_color("mark")


def tied_states(tied: np.ndarray) -> np.ndarray:
    """States with more than one tied action, bool (S,), from a (S, A) tie mask."""
    return np.asarray(tied, dtype=bool).sum(axis=1) > 1


def tied_counts(counts: Mapping[str, int]) -> str:
    """``"Density IBE (local), n = 2000: 0; Target-optimal: 3"``: the number of tied states per map.

    A colon after each label and semicolons between them: labels carry commas and numbers of their own.
    """
    return "; ".join(f"{label}: {int(k)}" for label, k in counts.items())


def _tied_layer(fig: go.Figure, layout: Layout, tied: np.ndarray, states: np.ndarray, cell: int, where: dict,
                first: bool) -> None:
    """A diamond in the top-right corner of every tied state's cell, hovering the tied actions."""
    shown = states[tied_states(tied)[states]]
    if not shown.size:
        return
    names = layout.action_names
    cells = layout.cells[shown]
    fig.add_trace(
        go.Scatter(
            x=cells[:, 1] + 0.32, y=cells[:, 0] - 0.32, mode="markers", name=TIED_NAME, legendgroup="tied",
            showlegend=first,
            marker={"symbol": "diamond", "size": max(7, int(0.2 * cell)), "color": TIED_COLOR,
                    "line": {"color": palette.NEUTRAL["paper"], "width": 1}},
            customdata=[int(s) for s in shown],
            hovertext=[f"state {s}: tied among " + ", ".join(names[a] for a in np.flatnonzero(tied[s]))
                       for s in shown],
            hovertemplate="%{hovertext}<extra></extra>",
        ),
        **where,
    )


def policy_figure(
    layout: Layout,
    panels: Sequence[Mapping[str, object]],
    slice_index: int = 0,
    value_label: str = "value on target",
    meanings: Mapping[str, str] | None = None,
    width: float = NOMINAL_WIDTH,
    stacked: bool = False,
    show_values: bool = False,
    selected: int | None = None,
) -> go.Figure:
    """Greedy-action arrows over a value heat map, one panel per policy, one colour scale.

    Parameters
    ----------
    layout : Layout
    panels : sequence of mappings with keys
        ``title`` (str), ``values`` (ndarray of shape (S,)), ``policy`` (int ndarray of shape (S,)).
    slice_index : int
        Which slice of states sharing a cell to draw (see :meth:`ibe_core.mdp.Layout.slice_states`).
    value_label : str
        Colour-bar title.
    meanings : mapping character -> meaning, optional
        The environment's alphabet, for the hover.
    width : float
        Width in px the figure is drawn for; cells are sized from it, the grid's
        shape and how many panels share a row.
    stacked : bool
        Panels one above the other (full width each) instead of side by side.
    show_values : bool
        Print each cell's value under its arrow (for projection).
    selected : int, optional
        A state whose cell is framed in every panel.

    A panel may also carry ``tied`` (bool ndarray of shape (S, A), e.g.
    :func:`ibe_core.planning.tied_actions`): states with more than one tied
    action get a mark in their cell's corner (one legend entry, "tied"), and
    the hover names the tied actions.

    Returns
    -------
    plotly Figure with one heatmap per panel (``z`` the values of the slice's
    states on the grid, ``text`` the arrows, ``customdata`` state/action/kind
    for the hover) sharing ``coloraxis``, and over each a glyph layer whose
    ``customdata`` is the state (what a click selects).
    """
    if not panels:
        raise ValueError("policy_figure needs at least one panel")
    states = layout.slice_states(slice_index)
    rows, cols = layout.shape
    glyphs = action_glyphs(layout)
    names = layout.action_names
    r_idx, c_idx = layout.cells[states, 0], layout.cells[states, 1]
    count = len(panels)
    across = 1 if stacked else count
    cell = cell_size(layout.shape, width, across=across)
    fig = make_subplots(
        rows=count if stacked else 1, cols=1 if stacked else count,
        subplot_titles=[str(p["title"]) for p in panels],
        horizontal_spacing=0.04 if not stacked else None, vertical_spacing=0.3 / count if stacked else None,
    )
    labels = np.asarray(layout.labels, dtype=object).astype(str)
    # Special cells (holes, goal, pick-up ...) get their letter in a corner, so arrows stay readable.
    marked = [(r, c) for r in range(rows) for c in range(cols) if labels[r, c] not in ("", "F", ".")]
    all_values = np.concatenate([np.asarray(p["values"], dtype=float)[states] for p in panels])
    low, high = value_range(all_values)
    glyph_font = font_size(cell) if not show_values else max(MIN_FONT, int(0.8 * font_size(cell)))
    for i, panel in enumerate(panels, start=1):
        where = {"row": i, "col": 1} if stacked else {"row": 1, "col": i}
        values = np.asarray(panel["values"], dtype=float)
        policy = np.asarray(panel["policy"], dtype=int)
        z = np.full((rows, cols), np.nan)
        text = np.full((rows, cols), "", dtype=object)
        custom = np.full((rows, cols, 3), "", dtype=object)
        z[r_idx, c_idx] = values[states]
        text[r_idx, c_idx] = [glyphs[a] for a in policy[states]]
        custom[r_idx, c_idx, 0] = [str(s) for s in states]
        custom[r_idx, c_idx, 1] = [f"{names[a]} {glyphs[a]}" for a in policy[states]]
        custom[r_idx, c_idx, 2] = [cell_kind(labels[r, c] or ".", meanings)[0] for r, c in zip(r_idx, c_idx)]
        fig.add_trace(
            go.Heatmap(
                z=z, text=text, texttemplate="", coloraxis="coloraxis",
                customdata=custom, xgap=1, ygap=1, name=str(panel["title"]), hoverinfo="skip",
            ),
            **where,
        )
        shown = [glyphs[a] for a in policy[states]]
        if show_values:
            shown = [f"{g}<br>{number(v, '.3g')}" for g, v in zip(shown, values[states])]
        colors = [text_color(c) for c in value_colors(values[states], low, high)]
        hover = [f"state {s} ({r},{c}), {custom[r, c, 2]}<br>action {custom[r, c, 1]}<br>{value_label} {number(v)}"
                 for s, r, c, v in zip(states, r_idx, c_idx, values[states])]
        fig.add_trace(_cell_layer(np.column_stack([r_idx, c_idx]), shown, colors, glyph_font,
                                  [int(s) for s in states], f"{panel['title']} (cells)", hover), **where)
        if marked:
            under = [value_colors([z[r, c]], low, high)[0] if np.isfinite(z[r, c]) else palette.EMPTY_CELL
                     for r, c in marked]
            fig.add_trace(
                go.Scatter(
                    x=[c - 0.3 for _, c in marked], y=[r - 0.28 for r, _ in marked],
                    text=[labels[r, c] for r, c in marked], mode="text", showlegend=False,
                    textfont={"size": max(MIN_FONT, int(0.3 * cell)), "color": [text_color(u) for u in under],
                              "family": "Arial Black, Arial, sans-serif"},
                    hoverinfo="skip",
                ),
                **where,
            )
        if panel.get("tied") is not None:
            _tied_layer(fig, layout, np.asarray(panel["tied"], dtype=bool), states, cell, where,
                        first=not any(t.name == TIED_NAME for t in fig.data))
        anchor = f"x{i if i > 1 else ''}"
        _grid_axes(fig, layout, cell, anchor=anchor, **where)
        highlight(fig, layout, selected, slice_index, xref=anchor, yref=f"y{i if i > 1 else ''}")
        if i > 1 and not stacked:
            fig.update_yaxes(title_text="", **where)
    fig.update_annotations(font={"size": max(MIN_FONT + 2, min(18, int(0.35 * cell) + 8))})
    fig.update_layout(
        coloraxis={"colorscale": VALUE_COLORSCALE, "cmin": low, "cmax": high, "colorbar": _under(value_label)},
        plot_bgcolor=palette.NEUTRAL["paper"], margin=dict(_MARGIN),
        height=_height(rows, cell, count if stacked else 1),
        # The only legend entry a policy map may have (the tied mark): top right, clear of the colour bar.
        legend={"orientation": "h", "yref": "container", "y": 0.995, "yanchor": "top", "x": 1, "xanchor": "right",
                "font": {"size": MIN_FONT + 1}},
    )
    return fig
