"""Figure defects a lecture ran into: each test fails on the behaviour it replaced."""
from __future__ import annotations

import numpy as np
import pytest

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
