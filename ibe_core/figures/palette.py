"""The app's one palette: a colour, a dash and a marker per method and per role, and the value scale.

Every figure takes its colours from here, so a method or a role (the source,
the true target, an estimate, the worst case, a bound ...) looks the same on
every page.  The module is plain data and a little colour arithmetic (no
plotly), so the method registry can read it without loading the plotting
stack.

Colour-blind safety
-------------------
Categories start from the Okabe–Ito palette [1]_ (designed to stay apart for
the common colour-vision deficiencies); the methods a figure can draw at once
(up to twelve, Fig. 3) need more colours than its seven, so the rest were
chosen to stay at least 10 CIEDE2000 units from every other method colour for
normal vision and under simulated deuteranopia and protanopia (Machado et al.
[2]_, severity 1) -- ``tests/test_palette.py`` checks it.  Colour is never the
only channel: methods also differ by marker, and their kinds by dash
(estimators solid, model-free learners dash-dot, planners dashed, the
reference policies dotted).  Value maps use viridis, a perceptually uniform
sequential scale that stays ordered without red-green discrimination [3]_.

References
----------
.. [1] M. Okabe and K. Ito, "Color Universal Design" (2002), https://jfly.uni-koeln.de/color/
.. [2] G. M. Machado, M. M. Oliveira and L. A. F. Fernandes, "A physiologically-based model for
   simulation of color vision deficiency", IEEE TVCG 15(6), 2009.
.. [3] S. van der Walt and N. Smith, "A better default colormap for Matplotlib" (viridis), SciPy 2015.
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace
from types import MappingProxyType

import numpy as np


@dataclass(frozen=True)
class Style:
    """How one method or role is drawn.

    Parameters
    ----------
    color : str
        ``#rrggbb``.
    dash : str
        Plotly line dash (``"solid"``, ``"dash"``, ``"dot"``, ``"dashdot"``).
    symbol : str
        Plotly marker symbol.
    pattern : str
        Plotly bar pattern (``""`` plain, ``"/"``, ``"."``, ``"x"`` ...), the second channel of bars.
    """

    color: str
    dash: str = "solid"
    symbol: str = "circle"
    pattern: str = ""


#: The Okabe–Ito colours (yellow left out: it is too light for lines and markers on white).
OKABE_ITO: Mapping[str, str] = MappingProxyType({
    "blue": "#0072B2", "vermillion": "#D55E00", "bluish green": "#009E73", "orange": "#E69F00",
    "sky blue": "#56B4E9", "reddish purple": "#CC79A7", "black": "#000000",
})

#: Greys for what is not data: annotation lines, outlines, the unfinished-size marks.
NEUTRAL: Mapping[str, str] = MappingProxyType({
    "ink": "#222222", "dark": "#444444", "dim": "#666666", "mid": "#888888", "light": "#bbbbbb",
    "paper": "#ffffff",
})

_GREY = "#999999"

# Kinds are told apart by dash, methods within a kind by colour and marker.
METHOD_STYLES: Mapping[str, Style] = MappingProxyType({
    "vanilla": Style(_GREY, "solid", "x"),
    "vanilla_source": Style("#882255", "solid", "cross"),
    "distance": Style(OKABE_ITO["blue"], "solid", "circle"),
    "moment": Style(OKABE_ITO["orange"], "solid", "diamond"),
    "density_global": Style(OKABE_ITO["sky blue"], "solid", "triangle-up"),
    "density_local": Style(OKABE_ITO["vermillion"], "solid", "triangle-down"),
    "q_learning": Style("#332288", "dashdot", "pentagon"),
    "fqi": Style("#446644", "dashdot", "hexagon"),
    "iwfqi": Style("#88BB77", "dashdot", "star-triangle-up"),
    "iwfqi_select": Style("#3388FF", "dashdot", "star-square"),
    "dro": Style("#772200", "dash", "hourglass"),
    "dro_conservative": Style("#777788", "dash", "bowtie"),
    "source_optimal": Style(OKABE_ITO["black"], "dot", "square"),
    "target_optimal": Style(OKABE_ITO["bluish green"], "dot", "star"),
})

#: A method the palette does not know yet (a new estimator): drawn neutral until it gets its own entry.
FALLBACK_STYLE = Style(NEUTRAL["dark"], "solid", "circle")

# Roles shared with a method take the method's style: "the source" is black and "the target" bluish green in a
# kernel's bars, on the simplex and as the reference lines of every curve.
ROLE_STYLES: Mapping[str, Style] = MappingProxyType({
    "source": METHOD_STYLES["source_optimal"],
    "target": replace(METHOD_STYLES["target_optimal"], pattern="/"),  # the truth: the true target, its optimum
    "vanilla": replace(METHOD_STYLES["vanilla"], pattern="."),
    "estimate": Style(OKABE_ITO["blue"], "solid", "diamond", "x"),  # a constrained estimate, a nominal row P̂
    "worst": Style(OKABE_ITO["vermillion"], "solid", "x"),     # the adversary's worst case in the ball
    "bound": Style(OKABE_ITO["orange"], "dash", "triangle-up"),  # a guarantee: error bounds, the γᵏ envelope
    "value": Style(NEUTRAL["dark"], "solid", "circle"),        # values themselves: V, residuals, true values
    "mark": Style("#CC3311", "solid", "square-open"),          # "look here": changed, tied, no guarantee
    "selected": Style(NEUTRAL["ink"], "solid", "circle-open"),  # the state or iteration the visitor picked
    "reference": Style(NEUTRAL["mid"], "dot", "line-ns"),       # context lines: mean TV, tolerances
})

#: Unnamed series (one per environment, two variants of one quantity ...), in order.
CATEGORICAL: tuple[str, ...] = (OKABE_ITO["blue"], OKABE_ITO["vermillion"], OKABE_ITO["bluish green"],
                                OKABE_ITO["orange"], OKABE_ITO["sky blue"], OKABE_ITO["reddish purple"],
                                OKABE_ITO["black"])

#: Map characters' fills; the character is printed on the cell too, so colour is never the only channel.
CELL_COLORS: Mapping[str, str] = MappingProxyType({
    "S": OKABE_ITO["sky blue"], "F": "#EEF5FB", ".": "#F4F4F4", "H": "#3B3B3B", "P": "#F0E442",
    "G": OKABE_ITO["bluish green"], "C": OKABE_ITO["vermillion"], "D": OKABE_ITO["bluish green"],
    "W": "#9E9E9E",
})
UNKNOWN_CELL = "#D9C8E8"
#: Where a value map has no value.
EMPTY_CELL = NEUTRAL["paper"]

#: The sequential scale of every value map and heat map (plotly's name).
VALUE_SCALE = "Viridis"


def method_style(name: str) -> Style:
    """The style of method ``name`` (:data:`FALLBACK_STYLE` for a method the palette does not list)."""
    return METHOD_STYLES.get(name, FALLBACK_STYLE)


def role_style(role: str) -> Style:
    """The style of ``role`` (a key of :data:`ROLE_STYLES`); unknown roles raise ``ValueError``."""
    if role not in ROLE_STYLES:
        raise ValueError(f"unknown role {role!r}; roles are {', '.join(ROLE_STYLES)}")
    return ROLE_STYLES[role]


def role_color(role: str) -> str:
    """The colour of ``role``."""
    return role_style(role).color


def bar_marker(role: str) -> dict:
    """A bar trace's ``marker`` for ``role``: its colour and its pattern."""
    style = role_style(role)
    return {"color": style.color, "pattern": {"shape": style.pattern}}


def categorical(index: int) -> str:
    """The ``index``-th colour for unnamed series (cycling)."""
    return CATEGORICAL[index % len(CATEGORICAL)]


def rgb255(color: str) -> tuple[float, float, float]:
    """``#rrggbb`` or ``rgb(r, g, b)`` -> its three channels in [0, 255]."""
    if color.startswith("#") and len(color) == 7:
        return tuple(float(int(color[i:i + 2], 16)) for i in (1, 3, 5))
    if color.startswith("rgb"):
        parts = color[color.index("(") + 1:color.index(")")].split(",")[:3]
        return tuple(float(v) for v in parts)
    raise ValueError(f"colour {color!r} must be of the form '#rrggbb' or 'rgb(r, g, b)'")


def translucent(color: str, alpha: float) -> str:
    """``color`` with opacity ``alpha``, as ``rgba(r, g, b, alpha)`` (bands, filled regions)."""
    r, g, b = (int(round(v)) for v in rgb255(color))
    return f"rgba({r}, {g}, {b}, {alpha})"


def linear_rgb(color: str) -> np.ndarray:
    """The linear-light sRGB channels of ``color``, shape (3,), in [0, 1] (the sRGB transfer undone)."""
    c = np.asarray(rgb255(color)) / 255.0
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def luminance(color: str) -> float:
    """Relative luminance (WCAG 2) of ``#rrggbb`` or ``rgb(r, g, b)``."""
    return float(np.dot([0.2126, 0.7152, 0.0722], linear_rgb(color)))


def text_color(background: str) -> str:
    """Black or white, whichever contrasts more with ``background`` (WCAG contrast ratio)."""
    lum = luminance(background)
    return "black" if (lum + 0.05) / 0.05 >= 1.05 / (lum + 0.05) else "white"

