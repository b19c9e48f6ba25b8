"""Plotly figure builders: pure functions, no Streamlit, used by the pages and the CLI.

- :mod:`.palette` -- the one palette: a colour, dash and marker per method and role, the value scale;
- :mod:`.grid`    -- maps, greedy-action arrows over value heat maps;
- :mod:`.kernels` -- next-state laws, TV gaps, Cramér–Rao diagonals, FIM traces, value bars;
- :mod:`.curves`  -- the paper's curves: mean and 95 % band per method vs n, error vs bound;
- :mod:`.paper`   -- :func:`figure_for`, the plot of each paper figure;
- :mod:`.planning`, :mod:`.robustness`, :mod:`.simplex`, :mod:`.rollout`, :mod:`.marks` -- the pages' other
  pictures;
- :mod:`.text`    -- numbers as printed (a rounded zero without a sign).

The builders are imported on first use: the method registry reads :mod:`.palette` (plain data)
without loading plotly, and without the cycle registry -> figures -> curves -> registry.
"""
from __future__ import annotations

import importlib

__all__ = ["curves", "figure_for", "grid", "kernels", "palette", "paper"]
_MODULES = {"curves", "grid", "kernels", "marks", "palette", "paper", "planning", "robustness", "rollout", "simplex",
            "text"}


def __getattr__(name: str):
    if name in _MODULES:
        return importlib.import_module(f"{__name__}.{name}")
    if name == "figure_for":
        return importlib.import_module(f"{__name__}.paper").figure_for
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
