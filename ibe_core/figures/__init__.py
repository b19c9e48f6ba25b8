"""Plotly figure builders: pure functions, no Streamlit, used by the pages and the CLI."""
from ibe_core.figures import grid, kernels  # noqa: E402,F401  (map/policy grids; kernels, bounds, FIM)
