"""Size and magnitude limits of :mod:`ibe_core`, in one place.

Every public function refuses, before allocating or computing, an input whose
size or magnitude is past one of these limits; the message names the limit and
the size asked.  ``docs/limits.md`` explains how each number was derived.

Sizes are set for a machine with :data:`MEMORY_BYTES` of memory: the largest
dense array the library builds (a kernel, a count tensor, a ``k x k``
covariance) is :data:`MAX_ARRAY_BYTES`, and the heaviest pipeline (oracle
side information plus estimation) peaks at about ten kernel-sized arrays, so
one request stays under half of the memory.

Magnitudes are set so that float64 arithmetic on accepted inputs stays
finite: a product of two accepted magnitudes is finite, and so is a reward
span over ``(1 - gamma)**2`` for any float ``gamma < 1`` (``1 - gamma >=
2**-53``, so at most ``2e150 * 2**106 ~ 1.6e182``).
"""
from __future__ import annotations

#: Memory of the machine the size limits were set for (bytes).
MEMORY_BYTES = 24 * 2**30
#: Largest dense float64 array the library allocates: 1 GiB.
MAX_ARRAY_BYTES = 2**30
#: Entries of that array (``S * A * S`` for a kernel or count tensor, ``k * k`` for a covariance).
MAX_ARRAY_ENTRIES = MAX_ARRAY_BYTES // 8
#: States and actions of a kernel (each axis; the product is capped by :data:`MAX_ARRAY_ENTRIES`).
MAX_STATES = 5000
MAX_ACTIONS = 100
#: Features ``M`` of moment side information (columns of ``phi``): the exact solver's dual has ``M + 1``
#: variables and builds ``M x M`` systems per pair.
MAX_FEATURES = 256
#: Stored entries of a sparse kernel or count matrix (CSR ``(S*A, S)``): a value and a 64-bit column
#: index each, 16 bytes, so at most 1 GiB -- the same budget as one dense array.
MAX_NONZEROS = MAX_ARRAY_BYTES // 16
#: States of a sparse kernel; its size is capped by :data:`MAX_NONZEROS`, not by ``S * A * S``.
MAX_SPARSE_STATES = 10**7

#: Largest file :mod:`ibe_core.io` reads (``max_bytes``): a problem of two 1 GiB kernels fits, with room.
MAX_FILE_BYTES = 2**32
#: Transitions in one sample.
MAX_SAMPLES = 10**7
#: Steps of one episode drawn by ``sampling.rollout`` (a Python loop of one row search per step: about
#: 15 ms per 1,000 steps on a 442-state kernel, so one episode stays under 0.2 s).
MAX_ROLLOUT_STEPS = 10_000
#: Distinct sample sizes in one sweep.
MAX_SWEEP_SIZES = 100
#: Cells (method x setting x sample size x run) in one sweep.
MAX_SWEEP_CELLS = 200_000
#: Bytes of one sweep-cache cell file read back (a row is about 2 kB; anything larger is not a cell).
MAX_CACHE_FILE_BYTES = 2**20
#: Seeds must fit a signed 64-bit integer (they are stored in int64 columns).
MAX_SEED = 2**63 - 1

#: Iterations of one planning solve or evaluation.
MAX_ITERATIONS = 10**7
#: Seconds one planning solve or iterative evaluation may run; past it the loop stops and its result
#: says ``converged=False`` (with a warning), as when ``max_iter`` runs out.
MAX_SOLVE_SECONDS = 30.0
#: Passes, trees and fitted backups of a model-free baseline (the work is their product with the sample size).
MAX_BASELINE_STEPS = 10_000

#: Support points of the FIM-trace program (its dual solve and feasibility LP take well under a second here).
MAX_FIM_SUPPORT = 20_000
#: Support points of the FIM-trace program with ``backend="cvxpy"`` (the conic solver took 58 s at 3,000
#: points and returned a negative trace at 2,000).
MAX_FIM_CVXPY_SUPPORT = 500
#: Moment bounds of the FIM-trace program (powers ``x**m`` up to this order).
MAX_FIM_MOMENTS = 10

#: Largest reward, side-information bound or count scale accepted, in absolute value.
MAX_MAGNITUDE = 1e150
#: Largest value ``|V(s)|`` accepted (rewards times the horizon stay below it).
MAX_VALUE = 1e200
#: Range of the number of draws ``n`` in the Cramér–Rao and FIM bounds (``1 / n`` and ``n k**2`` stay finite).
MIN_DRAWS = 1e-150
MAX_DRAWS = 1e150


def array_bytes(entries: int) -> str:
    """Human-readable size of ``entries`` float64 numbers ("7.3 TiB")."""
    size = float(entries) * 8
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if size < 1024 or unit == "PiB":
            return f"{size:.3g} {unit}"
        size /= 1024
    return f"{size:.3g} PiB"  # pragma: no cover
