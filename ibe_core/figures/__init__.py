"""Plotly figure builders: pure functions, no Streamlit, used by the pages and the CLI."""
from ibe_core.figures import grid, kernels  # noqa: E402,F401  (map/policy grids; kernels, bounds, FIM)
from ibe_core.figures import curves  # noqa: E402,F401  (paper curves: mean + 95 % band per method vs n; error vs bound)
