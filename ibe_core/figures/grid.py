"""Grid pictures of an environment: its map, and greedy-action arrows over a value heat map.

Pure plotly builders (no Streamlit), driven by a :class:`ibe_core.mdp.Layout`:
``layout.cells[s] = (row, col)`` places state ``s``; ``layout.labels`` holds one
character per cell (``S`` start, ``F`` frozen, ``H`` hole, ``P`` prize, ``G``
goal, ``C`` cliff, ...).

Several states may share a cell (Taxi's passenger status, the hidden
dimensions of a discretised control problem).  The pictures then show one
*slice* at a time: slice ``k`` holds, in every cell, the ``k``-th state placed
there in state order (:func:`slice_ranks`).  For the environments of the paper
the state index is a mixed-radix number whose fastest digits are the hidden
dimensions, so a slice fixes those dimensions.
"""
from __future__ import annotations

import re
from collections.abc import Mapping, Sequence

import numpy as np
import plotly.graph_objects as go
from plotly.subplots import make_subplots

from ibe_core.mdp import Layout

# What each map character means to a visitor, and how it is painted.
# An environment may give its own meanings (e.g. Taxi's P is the pick-up);
# the colour stays with the character.
CELL_KINDS: dict[str, tuple[str, str]] = {
    "S": ("start", "#6baed6"),
    "F": ("free", "#eef5fb"),
    ".": ("open cell", "#f4f4f4"),
    "H": ("hole", "#3b3b3b"),
    "P": ("prize", "#f2c94c"),
    "G": ("goal", "#4caf50"),
    "C": ("cliff", "#c0392b"),
    "D": ("drop-off", "#4caf50"),
    "W": ("wall", "#9e9e9e"),
}
_UNKNOWN_COLOR = "#d9c8e8"
_EMPTY = ""

# Unicode arrows for the 8 compass directions, counter-clockwise from "right".
_ARROWS = ("→", "↗", "↑", "↖", "←", "↙", "↓", "↘")

VALUE_COLORSCALE = "RdYlGn"


def cell_kind(label: str, meanings: Mapping[str, str] | None = None) -> tuple[str, str]:
    """Meaning and colour of one map character (unknown characters get a neutral colour).

    ``meanings`` (character -> meaning, e.g. an environment's alphabet) overrides the
    default meaning; the colour always follows the character.
    """
    meaning, color = CELL_KINDS.get(label, (f"'{label}' cell", _UNKNOWN_COLOR))
    if meanings and label in meanings:
        meaning = str(meanings[label])
    return meaning, color


def slice_ranks(layout: Layout) -> np.ndarray:
    """Rank of each state among the states sharing its cell, in state order.

    Returns
    -------
    ndarray of shape (S,), int
        ``ranks[s] = k`` when ``s`` is the ``k``-th state placed on its cell.
    """
    rows, cols = layout.shape
    cell_id = layout.cells[:, 0] * cols + layout.cells[:, 1]
    order = np.argsort(cell_id, kind="stable")
    sorted_ids = cell_id[order]
    # Position within each run of equal cell ids = index minus the run's first index.
    first = np.searchsorted(sorted_ids, sorted_ids, side="left")
    ranks = np.empty_like(cell_id)
    ranks[order] = np.arange(cell_id.size) - first
    return ranks


def n_slices(layout: Layout) -> int:
    """How many states share the most crowded cell (1 for a plain grid)."""
    return int(slice_ranks(layout).max()) + 1


def slice_states(layout: Layout, slice_index: int) -> np.ndarray:
    """States of slice ``slice_index`` (one per cell at most), as an int array."""
    count = n_slices(layout)
    if not 0 <= int(slice_index) < count:
        raise ValueError(f"slice_index = {slice_index}; this layout has slices 0..{count - 1}")
    return np.flatnonzero(slice_ranks(layout) == int(slice_index))


def short_name(name: str) -> str:
    """A cell-sized label for an action that is not a move.

    The signed number in the name if there is one (``torque -2`` -> ``-2``),
    else the initials of its words (``pick-up`` -> ``PU``).
    """
    number = re.search(r"[+-]?\d+(\.\d+)?", name)
    if number:
        return number.group(0)
    words = [w for w in re.split(r"[\s_-]+", name) if w]
    return "".join(w[0].upper() for w in words) or "?"


def action_glyphs(layout: Layout) -> list[str]:
    """One short glyph per action: an arrow for a move, :func:`short_name` otherwise."""
    glyphs = []
    for name, (d_row, d_col) in zip(layout.action_names, layout.action_arrows):
        if d_row == 0 and d_col == 0:
            glyphs.append(short_name(str(name)))
            continue
        # Screen "up" is a negative row step, hence -d_row.
        angle = np.arctan2(-d_row, d_col)
        glyphs.append(_ARROWS[int(np.round(angle / (np.pi / 4))) % 8])
    return glyphs


def glyph_legend(layout: Layout) -> str:
    """What the non-arrow glyphs stand for, e.g. ``"PU = pick-up, DO = drop-off"`` (empty if none)."""
    glyphs = action_glyphs(layout)
    return ", ".join(f"{g} = {name}" for g, name, (dr, dc) in zip(glyphs, layout.action_names, layout.action_arrows)
                     if dr == 0 and dc == 0)


def state_labels(layout: Layout | None, n_states: int, slice_names: Sequence[str] | None = None) -> list[str]:
    """Readable state names: ``s5 (1,1) H`` on a grid, ``s5`` otherwise.

    Where states share a cell, their slice is named too: ``slice_names[k]``
    if given (e.g. ``passenger 2/3``), else ``#k``.
    """
    if layout is None:
        return [f"s{s}" for s in range(n_states)]
    names = []
    multi = n_slices(layout) > 1
    ranks = slice_ranks(layout)
    for s, (r, c) in enumerate(layout.cells):
        label = str(layout.labels[r, c])
        text = f"s{s} ({r},{c})"
        if label:
            text += f" {label}"
        if multi:
            text += f", {slice_names[ranks[s]]}" if slice_names is not None else f" #{ranks[s]}"
        names.append(text)
    return names


def _grid_axes(fig: go.Figure, layout: Layout, row: int | None = None, col: int | None = None) -> None:
    rows, cols = layout.shape
    # constrain="domain": square cells shrink the plot area instead of widening the ranges.
    fig.update_xaxes(
        title_text=layout.axis_names[1], range=[-0.5, cols - 0.5], showgrid=False, constrain="domain",
        zeroline=False, tickmode="linear" if cols <= 12 else "auto", row=row, col=col,
    )
    fig.update_yaxes(
        title_text=layout.axis_names[0], range=[rows - 0.5, -0.5], showgrid=False, constrain="domain",
        zeroline=False, tickmode="linear" if rows <= 12 else "auto", row=row, col=col,
        scaleanchor=f"x{col if col and col > 1 else ''}", scaleratio=1,
    )


def _font_size(layout: Layout, panels: int = 1) -> int:
    rows, cols = layout.shape
    return int(np.clip(300 / (max(rows, cols) * max(panels, 1) ** 0.5), 7, 22))


def map_figure(layout: Layout, title: str = "Map", meanings: Mapping[str, str] | None = None) -> go.Figure:
    """The environment's map: one coloured square per cell with its character.

    Parameters
    ----------
    layout : Layout
    title : str
    meanings : mapping character -> meaning, optional
        The environment's alphabet, for the legend and hover.

    Returns
    -------
    plotly Figure with one heatmap (cell kinds) and one legend entry per kind present.
    """
    rows, cols = layout.shape
    occupied = np.zeros((rows, cols), dtype=bool)
    occupied[layout.cells[:, 0], layout.cells[:, 1]] = True
    labels = np.asarray(layout.labels, dtype=object)
    kinds: list[str] = []
    codes = np.full((rows, cols), np.nan)
    hover = np.empty((rows, cols), dtype=object)
    ranks_states: dict[tuple[int, int], list[int]] = {}
    for s, (r, c) in enumerate(layout.cells):
        ranks_states.setdefault((int(r), int(c)), []).append(s)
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
            text=text, texttemplate="%{text}", textfont={"size": _font_size(layout) + 4},
            customdata=hover, hovertemplate="%{customdata}<extra></extra>", xgap=2, ygap=2,
            name="map",
        )
    )
    for key in kinds:
        meaning, color = cell_kind(key, meanings)
        fig.add_trace(
            go.Scatter(
                x=[None], y=[None], mode="markers", name=f"{key if key != '.' else '·'}: {meaning}",
                marker={"symbol": "square", "size": 14, "color": color, "line": {"width": 1, "color": "#555"}},
                showlegend=True, hoverinfo="skip",
            )
        )
    _grid_axes(fig, layout)
    fig.update_layout(
        title=title, plot_bgcolor="white", margin={"l": 40, "r": 10, "t": 50, "b": 40},
        legend={"orientation": "v", "x": 1.02, "y": 1}, height=max(260, min(620, 60 * rows + 120)),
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
    ndarray of shape (n_rows, n_cols); ``nan`` where a cell holds no state.
    """
    rows, cols = layout.shape
    cell_id = layout.cells[:, 0] * cols + layout.cells[:, 1]
    total = np.bincount(cell_id, weights=np.asarray(values, dtype=float), minlength=rows * cols)
    count = np.bincount(cell_id, minlength=rows * cols)
    with np.errstate(invalid="ignore", divide="ignore"):
        means = np.where(count > 0, total / np.maximum(count, 1), np.nan)
    return means.reshape(rows, cols)


def value_map(layout: Layout, values: np.ndarray, title: str, value_label: str) -> go.Figure:
    """Heat map of a per-state quantity on the layout's grid, averaged over the states of a cell.

    Used for layouts without map characters (the control problems: a cell is
    a pair of bins of the two drawn dimensions, the others averaged out).
    """
    z = cell_means(layout, values)
    counts = np.bincount(layout.cells[:, 0] * layout.shape[1] + layout.cells[:, 1],
                         minlength=layout.shape[0] * layout.shape[1]).reshape(layout.shape)
    fig = go.Figure(
        go.Heatmap(
            z=z, customdata=counts, colorscale="Viridis", colorbar={"title": {"text": value_label}},
            xgap=1, ygap=1, name=title,
            hovertemplate="(%{y},%{x})<br>" + value_label + " %{z:.3g}<br>mean over %{customdata} states"
                          "<extra></extra>",
        )
    )
    _grid_axes(fig, layout)
    fig.update_layout(title=title, plot_bgcolor="white", margin={"l": 40, "r": 10, "t": 50, "b": 40},
                      height=max(260, min(620, 40 * layout.shape[0] + 160)))
    return fig


def policy_figure(
    layout: Layout,
    panels: Sequence[Mapping[str, object]],
    slice_index: int = 0,
    value_label: str = "value on target",
    meanings: Mapping[str, str] | None = None,
) -> go.Figure:
    """Greedy-action arrows over a value heat map, one panel per policy, one colour scale.

    Parameters
    ----------
    layout : Layout
    panels : sequence of mappings with keys
        ``title`` (str), ``values`` (ndarray of shape (S,)), ``policy`` (int ndarray of shape (S,)).
    slice_index : int
        Which slice of states sharing a cell to draw (see :func:`slice_states`).
    value_label : str
        Colour-bar title.
    meanings : mapping character -> meaning, optional
        The environment's alphabet, for the hover.

    Returns
    -------
    plotly Figure with one heatmap per panel (``z`` the values of the slice's
    states on the grid, ``text`` the arrows, ``customdata`` state/action/kind
    for the hover) sharing ``coloraxis``.
    """
    if not panels:
        raise ValueError("policy_figure needs at least one panel")
    states = slice_states(layout, slice_index)
    rows, cols = layout.shape
    glyphs = action_glyphs(layout)
    names = layout.action_names
    r_idx, c_idx = layout.cells[states, 0], layout.cells[states, 1]
    fig = make_subplots(
        rows=1, cols=len(panels), subplot_titles=[str(p["title"]) for p in panels],
        horizontal_spacing=0.04,
    )
    labels = np.asarray(layout.labels, dtype=object).astype(str)
    # Special cells (holes, goal, ...) get their letter in a corner, so arrows stay readable.
    marked = [(r, c) for r in range(rows) for c in range(cols) if labels[r, c] not in ("", "F", ".")]
    for i, panel in enumerate(panels, start=1):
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
                z=z, text=text, texttemplate="%{text}", coloraxis="coloraxis",
                textfont={"size": _font_size(layout, len(panels)), "color": "black"},
                customdata=custom, xgap=1, ygap=1, name=str(panel["title"]),
                hovertemplate=(
                    "state %{customdata[0]} (%{y},%{x}), %{customdata[2]}<br>"
                    "action %{customdata[1]}<br>" + value_label + " %{z:.3f}<extra></extra>"
                ),
            ),
            row=1, col=i,
        )
        if marked:
            fig.add_trace(
                go.Scatter(
                    x=[c - 0.32 for _, c in marked], y=[r - 0.3 for r, _ in marked],
                    text=[labels[r, c] for r, c in marked], mode="text", showlegend=False,
                    textfont={"size": max(8, _font_size(layout, len(panels)) - 6), "color": "#333"},
                    hoverinfo="skip",
                ),
                row=1, col=i,
            )
        _grid_axes(fig, layout, row=1, col=i)
        if i > 1:
            fig.update_yaxes(title_text="", row=1, col=i)
    fig.update_layout(
        coloraxis={"colorscale": VALUE_COLORSCALE, "colorbar": {"title": {"text": value_label}}},
        plot_bgcolor="white", margin={"l": 40, "r": 10, "t": 60, "b": 40},
        height=max(300, min(640, 40 * rows + 160)),
    )
    return fig
