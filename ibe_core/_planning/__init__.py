"""Private engines of :mod:`ibe_core.planning`; tests and benchmarks import them from here.

- :mod:`.tv`   -- the TV worst case of every pair (closed form, cached worst kernel);
- :mod:`.blas` -- one BLAS thread for planning's small dense solves.

Inputs are trusted (the public functions of :mod:`ibe_core.planning` validate them).
"""
from __future__ import annotations

from ibe_core._planning.blas import single_threaded_blas
from ibe_core._planning.tv import TVModel, TVWorstCase

__all__ = ["TVModel", "TVWorstCase", "single_threaded_blas"]
