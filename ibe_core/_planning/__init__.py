"""Private engines of :mod:`ibe_core.planning`; tests and benchmarks import them from here.

- :mod:`.tv`        -- the TV worst case of every pair of a dense kernel (closed form, cached worst
  kernel), and :class:`TVModel`, the layout every loop works on (dense or sparse);
- :mod:`.dense_tv_jit` -- the worst-case rows of a dense kernel's policy rows, compiled (bit for bit
  the numpy path of :class:`TVWorstCase`), used once :func:`.dense_tv_jit.warm` has loaded them;
- :mod:`.sparse_tv` -- the TV worst case of every row of a CSR kernel, ``O(nnz)`` per sweep;
- :mod:`.solvers`   -- modified policy iteration, evaluation, value iteration, the certificate;
- :mod:`.policy_solve` -- the exact evaluation's linear solve, a sparse LU where the policy kernel is
  sparse enough (a physics world's), else the dense one;
- :mod:`.blas`      -- one BLAS thread for planning's small dense solves.

Inputs are trusted (the public functions of :mod:`ibe_core.planning` validate them).
"""
from __future__ import annotations

from ibe_core._planning.blas import single_threaded_blas
from ibe_core._planning.sparse_tv import SparseTVWorstCase
from ibe_core._planning.tv import TVModel, TVWorstCase

__all__ = ["SparseTVWorstCase", "TVModel", "TVWorstCase", "single_threaded_blas"]
