"""Plotly figure builders: pure functions, no Streamlit, used by the pages and the CLI."""
from ibe_core.figures import (  # noqa: E402,F401  (map/policy grids; kernels, bounds, FIM)
    curves,  # noqa: E402,F401  (paper curves: mean + 95 % band per method vs n; error vs bound)
    grid,
    kernels,
)
