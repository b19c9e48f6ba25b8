"""One episode in motion: the same plan walked in two worlds side by side, one animation frame per step.

Pure plotly (no Streamlit).  The input is :func:`ibe_core.service.rollout_view`'s
episodes, walked from the same start with the same uniform draws
(:func:`ibe_core.sampling.rollout`), so wherever the two walks part, the kernels
moved the agent differently.

On a world with a grid each panel is the map (:func:`ibe_core.figures.grid.map_figure`'s
drawing, its cells as shapes so that no frame redraws them) with the agent and its
last moves; without one, a trace of the state index against time.  Frame ``t``
(``t = 0 .. T``) shows the walks up to step ``t``; a play / pause pair and a step
slider drive the frames.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
import plotly.graph_objects as go
from plotly.subplots import make_subplots

from ibe_core.figures import grid, palette
from ibe_core.figures.text import number
from ibe_core.mdp import Layout

#: Milliseconds a frame stays on screen while playing.
FRAME_MS = 350
#: Moves drawn behind the agent on a map (its tail).
TAIL = 6
_AGENT_SIZE = 22
# px between the plot area and the buttons (room for the x axis' ticks and title), from the buttons to the
# slider under them (each on its own row, so that nothing overlaps on a phone), and the margin that holds
# them and the legend
_CONTROLS_GAP = 62
_SLIDER_GAP = 40
_BOTTOM = 250


def _color(world: str, index: int) -> str:
    """The role's colour for "source" and "target" (as on every page), else the ``index``-th categorical one."""
    role = world.split(" ")[0].lower()
    return palette.role_color(role) if role in palette.ROLE_STYLES else palette.categorical(index)


def _controls(steps: int, plot_height: float) -> dict:
    """The play / pause buttons and, under them, the step slider; frames named ``"0" .. str(steps)``.

    ``plot_height``: the plot area's height in px (the controls sit under it, in paper coordinates).
    """
    still = {"frame": {"duration": 0, "redraw": False}, "mode": "immediate", "transition": {"duration": 0}}
    play = {"frame": {"duration": FRAME_MS, "redraw": False}, "fromcurrent": True, "transition": {"duration": 0}}
    below = _CONTROLS_GAP / max(plot_height, 1)
    return {
        "updatemenus": [{
            "type": "buttons", "direction": "left", "showactive": False, "x": 0, "xanchor": "left",
            "y": -below, "yanchor": "top",
            "buttons": [{"label": "▶ play", "method": "animate", "args": [None, play]},
                        {"label": "❚❚ pause", "method": "animate", "args": [[None], still]}],
        }],
        "sliders": [{
            "active": 0, "x": 0, "len": 1, "y": -below - _SLIDER_GAP / max(plot_height, 1), "yanchor": "top",
            "pad": {"t": 10, "l": 0}, "currentvalue": {"prefix": "step ", "font": {"size": 13}}, "font": {"size": 9},
            "steps": [{"label": str(t), "method": "animate", "args": [[str(t)], still]} for t in range(steps + 1)],
        }],
    }


def _walk(index: int, ep: Mapping, t: int, xy, hover, tail: int | None) -> list[dict]:
    """What moves at step ``t``: the episode's last ``tail`` moves (all if ``None``), and the agent at their
    end labelled with the reward collected so far -- two traces' positions and texts, nothing else.

    (A frame carries only what changes, as plain arrays, and no layout: plotly validates every property
    of every frame, and plotly.js keeps the styles the figure's own traces set, presentation mode's
    thicker lines included.  On a map a short tail keeps a frame's size the same whatever ``t``.)
    """
    t0 = 0 if tail is None else max(t - tail, 0)
    states = np.asarray(ep["states"][t0: t + 1])
    x, y = xy(states, index, t0)
    return [{"type": "scatter", "x": x, "y": y},
            {"type": "scatter", "x": x[-1:], "y": y[-1:], "text": [number(np.sum(ep["rewards"][:t]), "+.2f")],
             "hovertext": [hover(int(states[-1]), ep, t)]}]


def _styles(name: str, index: int, where: dict) -> list[dict]:
    """How the two moving traces of an episode are drawn (see :func:`_walk`): its tail, its agent."""
    color = _color(name, index)
    return [{"mode": "lines+markers", "name": f"in the {name}: last moves", "line": {"color": color, "width": 3},
             "marker": {"size": 7, "color": color}, "hoverinfo": "skip", "showlegend": False, **where},
            {"mode": "markers+text", "name": f"in the {name}",
             "marker": {"size": _AGENT_SIZE, "color": color, "line": {"color": palette.NEUTRAL["paper"], "width": 2}},
             "textposition": "top center", "textfont": {"color": palette.NEUTRAL["ink"], "size": 13},
             "hovertemplate": "%{hovertext}<extra></extra>", "showlegend": False,
             "cliponaxis": False, **where}]  # (the label of an agent on the top row stands above the plot)


def _hover(state_labels: Sequence[str], action_names: Sequence[str]):
    def text(s: int, ep: Mapping, t: int) -> str:
        if t == 0:
            return f"start: {state_labels[s]}"
        return (f"step {t}: {state_labels[s]}<br>after {action_names[int(ep['actions'][t - 1])]}, reward "
                f"{number(ep['rewards'][t - 1], '.3g')}; so far {number(np.sum(ep['rewards'][:t]), '+.3g')}")
    return text


def episode_figure(
    episodes: Mapping[str, Mapping[str, np.ndarray]],
    layout: Layout | None,
    state_labels: Sequence[str],
    action_names: Sequence[str],
    meanings: Mapping[str, str] | None = None,
    width: float = grid.NOMINAL_WIDTH,
) -> go.Figure:
    """The episodes animated, one panel per episode on a grid, one shared trace without.

    Parameters
    ----------
    episodes : mapping name -> {``states`` (T + 1,) int, ``actions`` (T,) int, ``rewards`` (T,)}
        E.g. ``{"source": ..., "target": ...}``, all of the same length ``T``.
    layout : Layout or None
        Where states sit on the grid (the agent is drawn in its state's cell); ``None``: state index vs step.
    state_labels : sequence of S str
    action_names : sequence of A str
    meanings : mapping character -> meaning, optional
        The environment's alphabet, for the map's legend.
    width : float
        Width in px the figure is drawn for.

    Returns
    -------
    plotly Figure with ``T + 1`` frames named ``"0" .. "T"``; frame ``t`` moves two traces per episode:
    its moves up to step ``t`` (on a map the last :data:`TAIL`, on a time trace all) and the agent, a
    large marker at ``states[t]`` labelled with the reward so far.  The figure's data is the drawing
    under them and frame 0, with play / pause buttons and a step slider.
    """
    if not episodes:
        raise ValueError("episode_figure needs at least one episode")
    lengths = {len(ep["actions"]) for ep in episodes.values()}
    if len(lengths) != 1:
        raise ValueError(f"the episodes must have the same number of steps, got {sorted(lengths)}")
    steps = lengths.pop()
    hover = _hover(state_labels, action_names)
    tail = None  # a time trace keeps its whole past
    if layout is None:
        base, xy = _trace_base(episodes, len(state_labels))
        axes = [{}] * len(episodes)
    else:
        tail = TAIL
        base, xy = _grid_base(episodes, layout, meanings, width)
        axes = [{"xaxis": f"x{i + 1 if i else ''}", "yaxis": f"y{i + 1 if i else ''}"} for i in range(len(episodes))]
    first = len(base.data)
    spec = base.to_plotly_json()

    def walks(t: int) -> list[dict]:
        return [trace for i, ep in enumerate(episodes.values()) for trace in _walk(i, ep, t, xy, hover, tail)]

    styles = [style for i, name in enumerate(episodes) for style in _styles(name, i, axes[i])]
    margin = base.layout.margin
    spec["data"] = list(spec["data"]) + [{**moving, **style} for moving, style in zip(walks(0), styles)]
    moving = list(range(first, first + len(styles)))
    spec["frames"] = [{"name": str(t), "data": walks(t), "traces": moving} for t in range(steps + 1)]
    spec["layout"].update(_controls(steps, base.layout.height - margin.t - margin.b))
    return go.Figure(spec)  # validated once, as a whole


def _grid_base(episodes, layout: Layout, meanings, width: float):
    """One map per episode (the map's cells, characters and legend), axes as on every grid picture."""
    count = len(episodes)
    cell = grid.cell_size(layout.shape, width, across=count, colorbar=False)
    fig = make_subplots(rows=1, cols=count, subplot_titles=[f"in the {name}" for name in episodes],
                        horizontal_spacing=0.04)
    base = grid.map_figure(layout, meanings=meanings, width=width / count)
    labelled = grid.has_labels(layout)  # (a control grid's cells are all of one kind: no legend, no shapes)
    shapes = []
    for col in range(1, count + 1):
        for trace in base.data:
            if trace.type == "heatmap":
                if labelled:
                    shapes += _cells_as_shapes(trace, f"x{col if col > 1 else ''}", f"y{col if col > 1 else ''}")
                continue
            if trace.showlegend and (col > 1 or not labelled):
                continue  # one legend for the kinds of cell
            fig.add_trace(trace, row=1, col=col)
        anchor = f"x{col if col > 1 else ''}"
        grid._grid_axes(fig, layout, cell, row=1, col=col, anchor=anchor)  # the axes every grid picture has
        if col > 1:  # the same rows as the first panel's: their labels would crowd the gap between the panels
            fig.update_yaxes(title_text="", showticklabels=False, row=1, col=col)
    # several states may share a cell (hidden dimensions): the agent stands in its state's cell; a state the
    # map leaves out (a physics world's terminal state) has none, and there the agent leaves the map
    cells = layout.cells.astype(float)
    cells[(layout.cells < 0).any(axis=1)] = np.nan

    def xy(states: np.ndarray, _i: int, _t0: int):
        return cells[states, 1], cells[states, 0]

    background = palette.NEUTRAL["paper"] if labelled else palette.CELL_COLORS["."]
    fig.update_layout(shapes=shapes, plot_bgcolor=background, height=layout.shape[0] * cell + 100 + _BOTTOM,
                      margin={"l": 70, "r": 20, "t": 60, "b": _BOTTOM},
                      legend={"orientation": "h", "yref": "container", "y": 0.01, "yanchor": "bottom"})
    return fig, xy


def _cells_as_shapes(heatmap, xref: str, yref: str) -> list[dict]:
    """:func:`ibe_core.figures.grid.map_figure`'s heat map of cell kinds as one rectangle per drawn cell.

    (plotly.js drops a heat map from an animation that does not redraw every frame, and one that does
    redraws the heat map each frame, which flickers; layout shapes stay put.)  The heat map's ``z`` holds
    each cell's kind ``k`` and its colour scale paints ``k`` with its entry ``2 k``.
    """
    z = np.asarray(heatmap.z, dtype=float)
    colors = [heatmap.colorscale[2 * k][1] for k in range(len(heatmap.colorscale) // 2)]
    return [{"type": "rect", "xref": xref, "yref": yref, "x0": c - 0.5, "x1": c + 0.5, "y0": r - 0.5, "y1": r + 0.5,
             "fillcolor": colors[int(z[r, c])], "line": {"color": palette.NEUTRAL["paper"], "width": 2},
             "layer": "below"} for r, c in np.argwhere(np.isfinite(z))]


def _trace_base(episodes, n_states: int):
    """A state-index-vs-step axis for every episode (offset a little so equal steps stay visible)."""
    fig = go.Figure()
    count = len(episodes)
    offsets = np.linspace(-0.12, 0.12, count) if count > 1 else np.zeros(1)

    def xy(states: np.ndarray, i: int, t0: int):
        return np.arange(t0, t0 + states.size, dtype=float), states.astype(float) + offsets[i]

    steps = len(next(iter(episodes.values()))["actions"])
    for i, name in enumerate(episodes):  # legend entries (the walks themselves carry none)
        fig.add_trace(go.Scatter(x=[None], y=[None], mode="lines+markers", name=f"in the {name}",
                                 line={"color": _color(name, i), "width": 3}, hoverinfo="skip"))
    fig.update_layout(xaxis={"title": "step t", "range": [-0.5, steps + 0.5]},
                      yaxis={"title": "state index", "range": [-0.5, n_states - 0.5]},
                      plot_bgcolor=palette.NEUTRAL["paper"], height=340 + _BOTTOM,
                      margin={"l": 70, "r": 20, "t": 60, "b": _BOTTOM},
                      legend={"orientation": "h", "yref": "container", "y": 0.01, "yanchor": "bottom"})
    return fig, xy
