"""Work that the cells of one problem share, done once per process: side information, evaluators, samples.

Every cell of a sweep on a problem builds the same oracle side information
(it depends on ``Ps``, ``Pt`` and the features only) and evaluates its
policies on the same target, and the cells ``(n, run)`` of different sweeps
with one seed draw the very same target sample (the Estimation page runs one
sweep per estimator and size, so each sample is drawn once per estimator).
:func:`shared_work` hands out one :class:`SharedWork` per problem digest
(``cells.problem_digest``, which covers every array these depend on), so
that work is done once.

Nothing here changes a number: an entry is the result of the very call it
replaces (``side_info.oracle``, ``planning.evaluate`` through one
``planning.PolicyEvaluator``, ``sampling.sample_transitions`` on a generator
seeded as ``cells.cell_generator`` seeds it), stored read-only so no caller
can alter what the next one reads.

Memory is bounded.  The problems' shared work (each entry about one kernel's
size at most: a local density bound, a robust evaluator's transposed kernel)
takes at most :data:`WORK_BYTES` bytes over all problems, the most recently
used problem always kept, and at most :data:`PROBLEMS` problems and
:data:`EVALUATORS` radii per problem; the samples of all problems together
take at most :data:`SAMPLE_BYTES` bytes.  Least recently used goes first; a
sample larger than the whole budget is drawn and not kept.
"""
from __future__ import annotations

import threading
from collections import OrderedDict

import numpy as np

from ibe_core import kernels, sampling
from ibe_core import side_info as si
from ibe_core.mdp import ShiftProblem

#: Problems whose shared work is kept (as many as ``cells.BUILT_PROBLEMS``).
PROBLEMS = 10
#: Bytes of shared work (side information, evaluators) kept over all problems.
WORK_BYTES = 256 * 2**20
#: Robust evaluators (one per radius) kept per problem; a sweep uses one radius.
EVALUATORS = 3
#: Bytes of target samples kept over all problems (a sample of ``n`` transitions takes ``24 n``).
SAMPLE_BYTES = 32 * 2**20


class SharedWork:
    """The oracle side information, the target's policy evaluators and ``TV(Ps, Pt)`` of one problem.

    Each is built on first use.

    Parameters
    ----------
    problem : ShiftProblem
        Its kernels are trusted (a ``ShiftProblem`` validated them).
    """

    def __init__(self, problem: ShiftProblem) -> None:
        self.problem = problem
        self._infos: dict[str, si.SideInfo] = {}
        self._evaluators: OrderedDict[float, object] = OrderedDict()
        self._source_tv: np.ndarray | None = None
        self._lock = threading.Lock()

    def oracle(self, kind: str) -> si.SideInfo:
        """``side_info.oracle(kind, Ps, Pt, features)`` (no slack), built once (its arrays are read-only)."""
        info = self._infos.get(kind)
        if info is None:
            prob = self.problem
            info = si.oracle(kind, prob.source.P, prob.target.P, features=prob.features)
            with self._lock:
                info = self._infos.setdefault(kind, info)
        return info

    def evaluator(self, radius: float):
        """``planning.PolicyEvaluator`` of the target at TV radius ``radius`` (default tolerances), built once."""
        radius = float(radius)
        with self._lock:
            found = self._evaluators.get(radius)
            if found is not None:
                self._evaluators.move_to_end(radius)
                return found
        from ibe_core import planning

        prob = self.problem
        found = planning.PolicyEvaluator(prob.target.P, prob.R, prob.gamma, radius=radius)
        with self._lock:
            found = self._evaluators.setdefault(radius, found)
            while len(self._evaluators) > EVALUATORS:
                self._evaluators.popitem(last=False)
        return found

    def source_tv(self) -> np.ndarray:
        """``theory.tv_per_pair(Ps, Pt)``, shape (S, A), computed once (read-only)."""
        if self._source_tv is None:
            from ibe_core import theory

            tv = theory.tv_per_pair(self.problem.source.P, self.problem.target.P)
            tv.setflags(write=False)
            self._source_tv = tv
        return self._source_tv

    def nbytes(self) -> int:
        """About what this work holds: one kernel's size per local density bound and robust evaluator."""
        big = sum(1 for info in self._infos.values() if info.kind == "density_local")
        big += sum(1 for radius in self._evaluators if radius > 0)
        return big * kernels.kernel_bytes(self.problem.target.P) if big else 0


_LOCK = threading.Lock()
_WORK: OrderedDict[str, SharedWork] = OrderedDict()
_SAMPLES: OrderedDict[tuple, sampling.Transitions] = OrderedDict()
_sample_bytes = 0


def shared_work(digest: str, problem: ShiftProblem) -> SharedWork:
    """The :class:`SharedWork` of the problem with this digest (made on first use; see the budgets above)."""
    with _LOCK:
        work = _WORK.get(digest)
        if work is None:
            work = _WORK[digest] = SharedWork(problem)
        else:
            _WORK.move_to_end(digest)
        while len(_WORK) > 1 and (len(_WORK) > PROBLEMS or sum(w.nbytes() for w in _WORK.values()) > WORK_BYTES):
            _WORK.popitem(last=False)
        return work


def _nbytes(tr: sampling.Transitions) -> int:
    return int(tr.s.nbytes + tr.a.nbytes + tr.s_next.nbytes)


def sample(key: tuple, draw) -> sampling.Transitions:
    """The transitions ``draw()`` returns for ``key``, drawn once while kept (read-only arrays).

    ``key`` must determine the draw entirely: the caller's problem digest,
    seed, stream and size.
    """
    global _sample_bytes
    with _LOCK:
        tr = _SAMPLES.get(key)
        if tr is not None:
            _SAMPLES.move_to_end(key)
            return tr
    tr = draw()
    for arr in (tr.s, tr.a, tr.s_next):
        arr.setflags(write=False)
    size = _nbytes(tr)
    if size > SAMPLE_BYTES:
        return tr
    with _LOCK:
        if key not in _SAMPLES:
            _SAMPLES[key] = tr
            _sample_bytes += size
            while _sample_bytes > SAMPLE_BYTES:
                _, old = _SAMPLES.popitem(last=False)
                _sample_bytes -= _nbytes(old)
        return _SAMPLES[key]


def clear() -> None:
    """Forget every problem's shared work and every kept sample (tests and benchmarks start cold)."""
    global _sample_bytes
    with _LOCK:
        _WORK.clear()
        _SAMPLES.clear()
        _sample_bytes = 0
