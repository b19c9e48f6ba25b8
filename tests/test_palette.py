"""The one palette: every colour of the figures comes from it, and its colours stay apart for colour-blind eyes.

Colour-vision deficiency is simulated with the matrices of Machado, Oliveira and Fernandes (2009,
severity 1, applied to linear RGB), and distances are CIEDE2000 in CIELAB (D65).  The threshold,
10 units, is ten times the just-noticeable difference of large patches side by side; thin lines and
small markers need far more.  It is also what the Okabe–Ito palette (made for colour-blind readers)
keeps between its own colours once simulated (its closest pairs sit at 11.6–12.5), and what the red
and green the figures used before (``#d62728`` vs ``#2ca02c``, 4.6 for a deuteranope) miss.
"""
from __future__ import annotations

import ast
import io
import itertools
import re
import tokenize
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from ibe_core.experiments import FIGURES, STUDIES, registry
from ibe_core.figures import curves, figure_for, kernels, palette, robustness, simplex
from ibe_core.figures import planning as planning_figures

FIGURES_DIR = Path(__file__).resolve().parents[1] / "ibe_core" / "figures"
THRESHOLD = 10.0

DEUTERANOPIA = np.array([[0.367322, 0.860646, -0.227968],
                         [0.280085, 0.672501, 0.047413],
                         [-0.011820, 0.042940, 0.968881]])
PROTANOPIA = np.array([[0.152286, 1.052583, -0.204868],
                       [0.114503, 0.786281, 0.099216],
                       [-0.003882, -0.048116, 1.051998]])
VISIONS = {"normal": np.eye(3), "deuteranopia": DEUTERANOPIA, "protanopia": PROTANOPIA}

# Colour literals in the code's strings: hex codes, rgb()/rgba() with numbers, CSS colour names.
_NAMES = "red|green|blue|white|black|gr[ae]y|orange|purple|yellow|pink|brown|magenta|cyan|navy|teal|gold"
LITERAL = re.compile(rf"#[0-9a-fA-F]{{6}}\b|#[0-9a-fA-F]{{3}}\b|rgba?\(\s*\d|^({_NAMES})$")


def lab(color: str, vision: str = "normal") -> np.ndarray:
    """CIELAB (D65) of ``color`` as seen with ``vision``."""
    rgb = np.clip(VISIONS[vision] @ palette.linear_rgb(color), 0.0, 1.0)
    xyz = np.array([[0.4124564, 0.3575761, 0.1804375],
                    [0.2126729, 0.7151522, 0.0721750],
                    [0.0193339, 0.1191920, 0.9503041]]) @ rgb / np.array([0.95047, 1.0, 1.08883])
    f = np.where(xyz > (6 / 29) ** 3, np.cbrt(xyz), xyz / (3 * (6 / 29) ** 2) + 4 / 29)
    return np.array([116 * f[1] - 16, 500 * (f[0] - f[1]), 200 * (f[1] - f[2])])


def ciede2000(lab1: np.ndarray, lab2: np.ndarray) -> float:
    """CIEDE2000 colour difference (Sharma, Wu and Dalal 2005)."""
    (L1, a1, b1), (L2, a2, b2) = lab1, lab2
    c_bar = (np.hypot(a1, b1) + np.hypot(a2, b2)) / 2
    g = 0.5 * (1 - np.sqrt(c_bar ** 7 / (c_bar ** 7 + 25 ** 7)))
    a1p, a2p = (1 + g) * a1, (1 + g) * a2
    c1p, c2p = np.hypot(a1p, b1), np.hypot(a2p, b2)
    h1p, h2p = np.degrees(np.arctan2(b1, a1p)) % 360, np.degrees(np.arctan2(b2, a2p)) % 360
    dh = 0.0 if c1p * c2p == 0 else (h2p - h1p + 180) % 360 - 180
    d_hp = 2 * np.sqrt(c1p * c2p) * np.sin(np.radians(dh) / 2)
    l_bar, c_bar_p = (L1 + L2) / 2, (c1p + c2p) / 2
    if c1p * c2p == 0:
        h_bar = h1p + h2p
    elif abs(h1p - h2p) <= 180:
        h_bar = (h1p + h2p) / 2
    else:
        h_bar = (h1p + h2p + 360) / 2 if h1p + h2p < 360 else (h1p + h2p - 360) / 2
    t = (1 - 0.17 * np.cos(np.radians(h_bar - 30)) + 0.24 * np.cos(np.radians(2 * h_bar))
         + 0.32 * np.cos(np.radians(3 * h_bar + 6)) - 0.20 * np.cos(np.radians(4 * h_bar - 63)))
    s_l = 1 + 0.015 * (l_bar - 50) ** 2 / np.sqrt(20 + (l_bar - 50) ** 2)
    s_c, s_h = 1 + 0.045 * c_bar_p, 1 + 0.015 * c_bar_p * t
    r_t = (-np.sin(np.radians(60 * np.exp(-(((h_bar - 275) / 25) ** 2))))
           * 2 * np.sqrt(c_bar_p ** 7 / (c_bar_p ** 7 + 25 ** 7)))
    terms = ((L2 - L1) / s_l, (c2p - c1p) / s_c, d_hp / s_h)
    return float(np.sqrt(sum(x * x for x in terms) + r_t * terms[1] * terms[2]))


def distance(a: str, b: str) -> tuple[float, str]:
    """The smallest CIEDE2000 distance of ``a`` and ``b`` over the three visions, and that vision."""
    return min((ciede2000(lab(a, v), lab(b, v)), v) for v in VISIONS)


def close_pairs(styles: dict[str, str]) -> list[str]:
    out = []
    for (na, a), (nb, b) in itertools.combinations(styles.items(), 2):
        d, vision = distance(a, b)
        if d < THRESHOLD:
            out.append(f"{na} {a} vs {nb} {b}: ΔE00 = {d:.1f} ({vision})")
    return out


# --- (a) every colour of the figures is the palette's -------------------------------------------------------

def string_literals(source: str):
    """(line, text) of every string literal of a module's source (comments and names are not strings)."""
    for token in tokenize.generate_tokens(io.StringIO(source).readline):
        if token.type == tokenize.STRING:
            formatted = re.match(r"[rRbB]?[fF]", token.string)  # an f-string is scanned as written
            yield token.start[0], token.string if formatted else ast.literal_eval(token.string)


def colour_literals(source: str) -> list[tuple[int, str]]:
    return [(line, text) for line, text in string_literals(source) if LITERAL.search(text.strip("'\""))]


def test_no_colour_literal_in_the_figures_outside_the_palette():
    found = [f"{path.name}:{line}: {text!r}" for path in sorted(FIGURES_DIR.glob("*.py")) if path.name != "palette.py"
             for line, text in colour_literals(path.read_text(encoding="utf-8"))]
    assert not found, "colour literals outside palette.py:\n" + "\n".join(found)


def test_the_scan_finds_literals():
    for source in ('c = "#d62728"', 'c = "rgba(31, 119, 180, 0.25)"', 'f(line_color="red")', "s = ('x', '#333')", 'c = f"rgb(0, {g}, 0)"'):
        assert colour_literals(source), source
    assert not colour_literals('c = palette.role_color("target")  # was "#d62728"')
    assert not colour_literals('"""``"#rrggbb"`` -> ``"rgba(r, g, b, alpha)"``"""')


# --- (b) colour-blind safety ------------------------------------------------------------------------------

def test_the_old_red_green_pair_fails_for_a_deuteranope():
    d, vision = distance("#d62728", "#2ca02c")
    assert d < THRESHOLD and vision == "deuteranopia"
    assert ciede2000(lab("#d62728"), lab("#2ca02c")) > 50  # obvious to normal vision
    # The Okabe–Ito colours pass the same test: the threshold is one a palette made for this meets.
    assert not close_pairs(dict(palette.OKABE_ITO))


def test_every_method_has_its_own_style():
    assert set(palette.METHOD_STYLES) == set(registry.METHOD_NAMES)
    for name, info in registry.REGISTRY.items():
        assert (info.color, info.dash, info.symbol) == tuple(vars(palette.METHOD_STYLES[name]).values())[:3]
    symbols = [s.symbol for s in palette.METHOD_STYLES.values()]
    assert len(set(symbols)) == len(symbols), "the marker is the second channel: one per method"


def together() -> list[tuple[str, ...]]:
    """Method sets drawn in one figure: every paper figure and study, and every method at once (Policy, Robust)."""
    specs = [*FIGURES.values(), *STUDIES.values()]
    return [tuple(s.methods) for s in specs if s.methods] + [registry.METHOD_NAMES]


def test_methods_drawn_together_stay_apart_for_colour_blind_eyes():
    for methods in together():
        close = close_pairs({m: palette.method_style(m).color for m in methods})
        assert not close, "\n".join(close)


def test_methods_drawn_together_differ_in_dash_or_marker_too():
    for methods in together():
        for a, b in itertools.combinations(methods, 2):
            sa, sb = palette.method_style(a), palette.method_style(b)
            assert (sa.dash, sa.symbol) != (sb.dash, sb.symbol), (a, b)


# Roles drawn in one figure (kernels.distribution_bars and simplex.simplex_figure on the Side information
# page; robustness.adversary_figure; kernels.error_bound_bars; planning.residual_figure).
ROLE_GROUPS = (
    ("source", "target", "vanilla", "estimate"),
    ("estimate", "worst", "value"),
    ("value", "bound"),
    ("value", "bound", "reference", "mark"),
)


@pytest.mark.parametrize("roles", ROLE_GROUPS, ids="+".join)
def test_roles_drawn_together_stay_apart_for_colour_blind_eyes(roles):
    close = close_pairs({r: palette.role_color(r) for r in roles})
    assert not close, "\n".join(close)


def test_unnamed_series_stay_apart_for_colour_blind_eyes():
    close = close_pairs({str(i): c for i, c in enumerate(palette.CATEGORICAL)})
    assert not close, "\n".join(close)


def test_unknown_role_is_refused():
    with pytest.raises(ValueError, match="unknown role 'truth'"):
        palette.role_style("truth")


# --- (c) the same method, the same colour, in every figure -------------------------------------------------

def sweep_rows(methods, metric: str, setting: str = "nonrobust") -> pd.DataFrame:
    rng = np.random.default_rng(0)
    rows = [{"env": "frozen_lake", "method": m, "setting": setting, "n": n, "run": r, metric: rng.random()}
            for m in methods for n in (10, 100) for r in range(2)]
    return pd.DataFrame(rows)


def curve_colors(fig) -> dict[str, tuple[str, str | None]]:
    """Legend name -> (line colour, marker symbol) of each drawn curve."""
    return {t.name: (t.line.color, t.marker.symbol) for t in fig.data if t.showlegend is not False and t.name}


def test_a_method_looks_the_same_on_estimation_and_experiments():
    estimators = ["vanilla", "distance", "moment", "density_global", "density_local"]
    estimation = figure_for(FIGURES[2], sweep_rows(estimators, "tv_error"), methods=estimators)
    spec = FIGURES[3]
    experiments = figure_for(spec, sweep_rows(spec.methods, "performance"))
    a, b = curve_colors(estimation), curve_colors(experiments)
    shared = set(a) & set(b)
    assert {registry.method_info(m).label for m in estimators} <= shared
    for label in shared:
        assert a[label] == b[label], label
    # Density local and global, and the estimators and the reference lines, are told apart.
    local, glob = (a[registry.method_info(m).label] for m in ("density_local", "density_global"))
    assert distance(local[0], glob[0])[0] >= THRESHOLD and local[1] != glob[1]


def test_a_role_looks_the_same_in_the_bars_and_on_the_simplex():
    rows = {"source Ps": np.array([0.5, 0.3, 0.2]), "target Pt": np.array([0.2, 0.5, 0.3]),
            "vanilla MLE": np.array([0.3, 0.3, 0.4]), "constrained MLE": np.array([0.25, 0.45, 0.3])}
    bars = kernels.distribution_bars(rows, ["a", "b", "c"])
    bar_colors = {t.name: t.marker.color for t in bars.data}
    view = {"labels": ["a", "b", "c"], "region": np.empty((0, 3)), "points": rows,
            "exact": dict.fromkeys(rows, True), "inside": True}
    points = {t.name: (t.marker.color, t.marker.symbol) for t in simplex.simplex_figure(view).data}
    for name in rows:
        assert bar_colors[name] == points[name][0], name
    assert len(set(bar_colors.values())) == 4
    # The target of the simplex (a star) is the target of every curve (the reference line).
    assert points["target Pt"] == (palette.role_color("target"), "star")
    assert palette.role_color("target") == registry.method_info("target_optimal").color
    assert palette.role_color("source") == registry.method_info("source_optimal").color


def test_role_figures_draw_their_roles():
    fig = planning_figures.residual_figure(np.array([1.0, 0.5, 0.1]), np.array([1.0, 0.9, 0.81]),
                                           np.array([2, 1, 0]), 1, tolerance=0.05)
    lines = {t.name: t.line.color for t in fig.data if t.type == "scatter" and t.mode == "lines"}
    assert lines["residual₀ · γᵏ"] == palette.role_color("bound")
    view = {"labels": ["a", "b"], "nominal": [0.6, 0.4], "worst": [0.7, 0.3], "removed": [0.0, 0.1], "values": [1, 2],
            "state": "s0", "action": "a0", "moved": 0.1, "receiver": "b"}
    colors = [t.marker.color for t in robustness.adversary_figure(view).data if t.type == "bar"]
    assert colors[:2] == [palette.role_color("estimate"), palette.role_color("worst")]
    band = curves.band_color(palette.role_color("estimate"))
    assert band.startswith("rgba(0, 114, 178,")


def test_marks_stand_out_on_every_colour_of_the_value_scale():
    # Rings ("changed", "different action") and tie diamonds are drawn over value-map cells of any value.
    import plotly.colors as pcolors

    cells = {f"value {t:.2f}": c for t, c in zip(np.linspace(0, 1, 21),
                                                  pcolors.sample_colorscale(palette.VALUE_SCALE, 21))}
    mark = palette.role_color("mark")
    close = [f"{name} {c}: {distance(mark, c)[0]:.1f}" for name, c in cells.items() if distance(mark, c)[0] < THRESHOLD]
    assert not close, close
