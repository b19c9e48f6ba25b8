"""Plotly figure builders: pure functions, no Streamlit, used by the pages and the CLI.

- :mod:`.grid`    -- maps, greedy-action arrows over value heat maps;
- :mod:`.kernels` -- next-state laws, TV gaps, Cramér–Rao diagonals, FIM traces, value bars;
- :mod:`.curves`  -- the paper's curves: mean and 95 % band per method vs n, error vs bound;
- :mod:`.paper`   -- :func:`figure_for`, the plot of each paper figure.
"""
from ibe_core.figures import curves, grid, kernels, paper
from ibe_core.figures.paper import figure_for

__all__ = ["curves", "figure_for", "grid", "kernels", "paper"]
