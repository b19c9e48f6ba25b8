"""The dashboard builds each distinct figure once per server, and nothing changes a shared figure."""
from __future__ import annotations

import numpy as np
from streamlit.testing.v1 import AppTest

from ibe_core.figures import kernels as library_kernels
from ui import figures

SIZES = np.array([10.0, 100.0, 1000.0])


def _traces(scale: float) -> dict:
    return {"no prior": scale / SIZES, "moment prior": 0.5 * scale / SIZES}


def test_a_figure_is_built_once_per_distinct_input():
    first = figures.kernels.fim_figure(SIZES, _traces(1.0))
    assert figures.kernels.fim_figure(SIZES, _traces(1.0)) is first
    other = figures.kernels.fim_figure(SIZES, _traces(2.0))
    assert other is not first
    assert np.allclose(other.data[0].y, 2.0 / SIZES)


def test_functions_that_return_no_figure_pass_through():
    assert figures.kernels.series_color is library_kernels.series_color
    assert figures.builds_figure(library_kernels.fim_figure)
    assert not figures.builds_figure(library_kernels.series_color)


def _page_in_presentation_mode():
    import numpy as np
    import streamlit as st

    from ui import charts, figures

    st.session_state[charts.PRESENT_KEY] = True
    sizes = np.array([10.0, 100.0, 1000.0])
    fig = figures.kernels.fim_figure(sizes, {"no prior": 7.0 / sizes, "moment prior": 3.5 / sizes})
    charts.show(fig, key="shared")


def test_presentation_mode_styles_a_copy_not_the_shared_figure():
    at = AppTest.from_function(_page_in_presentation_mode).run()
    assert not at.exception
    shared = figures.kernels.fim_figure(SIZES, {"no prior": 7.0 / SIZES, "moment prior": 3.5 / SIZES})
    assert shared.layout.font.size is None  # the page enlarged its own copy only
    spec = at.get("plotly_chart")[0].proto.spec
    assert '"size":20' in spec.replace(" ", "")
