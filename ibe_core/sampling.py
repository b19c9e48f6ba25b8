"""Target-domain samples and their count tensor (paper, Section 5).

The paper's sampling procedure: draw ``n`` state-action pairs uniformly over
all ``S * A`` pairs and, for each draw, one next state ``s' ~ P[s, a]``.
The next states are drawn by inversion: with ``u ~ U[0, 1)`` and the
cumulative row ``F[j] = sum_{i <= j} P[s, a, i]``, ``s'`` is the smallest
``j`` with ``F[j] > u``.  A vectorised binary search over all samples at
once finds it in ``ceil(log2 S)`` sweeps (``n = 10**4`` samples on a
``240 x 5`` kernel: about 4 ms including validation and the count tensor).

Generator use is fixed: first ``rng.integers(0, S * A, size=n)`` for the
pairs (pair ``k`` is ``(k // A, k % A)``), then ``rng.random(n)`` for the
inversion, so a seed gives the same sample whatever the caller.

Sparse kernels (CSR ``(S*A, S)``, see :mod:`ibe_core.kernels`) are sampled
the same way over each row's stored entries: their cumulative sums are the
dense row's cumulative sums at those columns (adding the zeros between them
changes nothing in floating point), so a seed gives *the same transitions*
for a kernel and its sparse twin.  Counts of a sparse kernel are a sparse
CSR ``(S*A, S)`` integer matrix holding only the observed transitions: a
dense ``(S, A, S)`` count tensor of ``10**5`` states would not fit in memory.

:func:`rollout` draws one episode of a policy by the same inversion, one
step at a time, with *common random numbers*: step ``t`` uses the uniforms
``u[t]`` drawn up front, whatever the kernel, so two kernels rolled out
from the same start with generators of the same seed give episodes that
differ only where the kernels' row CDFs place ``u[t]`` differently (with
equal kernels, identical episodes).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from ibe_core.checks import (
    as_index_array,
    check_budget,
    check_entries,
    check_int,
    check_policy,
    check_positive_int,
    check_rewards,
    check_rng,
    show,
)
from ibe_core.kernels import check_kernel, is_sparse, segment_cumsum, shape_of
from ibe_core.limits import MAX_ACTIONS, MAX_ROLLOUT_STEPS, MAX_SAMPLES, MAX_SPARSE_STATES, MAX_STATES

_CHUNK = 2**20


@dataclass(frozen=True, eq=False)
class Transitions:
    """``n`` observed transitions ``(s, a, s_next)``.

    Parameters
    ----------
    s, a, s_next : ndarray of shape (n,), int
        Stored as read-only int64 copies.
    """

    s: np.ndarray
    a: np.ndarray
    s_next: np.ndarray

    def __post_init__(self) -> None:
        arrays = {}
        for field in ("s", "a", "s_next"):
            arr = as_index_array(getattr(self, field), f"Transitions.{field}")
            arr.setflags(write=False)
            arrays[field] = arr
        lengths = {field: arr.shape[0] for field, arr in arrays.items()}
        if len(set(lengths.values())) != 1:
            raise ValueError(f"Transitions arrays must have the same length, got {lengths}")
        for field, arr in arrays.items():
            object.__setattr__(self, field, arr)

    def __len__(self) -> int:
        return self.s.shape[0]


def check_sample_size(n) -> int:
    """A whole number of transitions in ``[0, MAX_SAMPLES]`` (bools rejected)."""
    return check_budget(n, "number of samples n", 0, MAX_SAMPLES)


def cumulative_rows(P: np.ndarray) -> np.ndarray:
    """Cumulative sums of the rows, each rescaled so its last entry is exactly 1.

    Parameters
    ----------
    P : ndarray of shape (S, A, S)
        A checked kernel (rows sum to 1 within ``checks.ROW_SUM_TOL``).

    Returns
    -------
    ndarray of shape (S * A, S)
        Row ``k = s * A + a`` is the CDF of ``P[s, a]``; the last entry is
        exactly 1 (``x / x == 1`` in floating point), so ``u < 1`` always
        finds a next state.
    """
    F = np.cumsum(P.reshape(-1, P.shape[2]), axis=1)
    return F / F[:, -1:]


def inverse_cdf(F: np.ndarray, rows: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Smallest ``j`` with ``F[rows[i], j] > u[i]``, for every ``i`` at once.

    Parameters
    ----------
    F : ndarray of shape (K, S)
        Nondecreasing rows with last entry 1.
    rows : ndarray of shape (n,), int
    u : ndarray of shape (n,), values in [0, 1)

    Returns
    -------
    ndarray of shape (n,), int64
        Never an index ``j`` with ``P[j] = F[j] - F[j-1] = 0``: the strict
        ``>`` skips flat steps of the CDF.
    """
    S = F.shape[1]
    flat = F.ravel()
    base = rows.astype(np.int64) * S
    lo = np.zeros(rows.shape[0], dtype=np.int64)
    hi = np.full(rows.shape[0], S - 1, dtype=np.int64)
    # invariant: the answer lies in [lo, hi]; F[row, S-1] = 1 > u guarantees one exists
    while (lo < hi).any():
        mid = (lo + hi) // 2
        above = flat[base + mid] > u
        hi = np.where(above, mid, hi)
        lo = np.where(above, lo, mid + 1)
    return lo


def cumulative_entries(P) -> np.ndarray:
    """Cumulative sums of each row's stored entries of a checked CSR kernel, each row ending at exactly 1.

    Parameters
    ----------
    P : CSR of shape (S * A, S), canonical

    Returns
    -------
    ndarray of shape (nnz,)
        Entry ``i`` of row ``k`` is ``sum`` of the row's stored values up to
        ``i``, summed left to right as :func:`cumulative_rows` sums the dense
        row (so the two agree bit for bit), divided by the row's total.
    """
    F = segment_cumsum(P.data, P.indptr)
    lengths = np.diff(P.indptr)
    totals = np.repeat(F[P.indptr[1:][lengths > 0] - 1], lengths[lengths > 0])
    return F / totals


def _next_sparse(P, pairs: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Inversion over stored entries: the column of the first entry of row ``pairs[i]`` whose CDF exceeds ``u[i]``."""
    F = cumulative_entries(P)
    s_next = np.empty(pairs.size, dtype=np.int64)
    for start in range(0, pairs.size, _CHUNK):
        rows, uu = pairs[start : start + _CHUNK], u[start : start + _CHUNK]
        lo, hi = P.indptr[rows].astype(np.int64), P.indptr[rows + 1].astype(np.int64) - 1
        while (lo < hi).any():  # the answer lies in [lo, hi]; the row's last entry is 1 > u
            mid = (lo + hi) // 2
            above = F[mid] > uu
            hi = np.where(above, mid, hi)
            lo = np.where(above, lo, mid + 1)
        s_next[start : start + _CHUNK] = P.indices[lo]
    return s_next


def _next_dense(P: np.ndarray, pairs: np.ndarray, u: np.ndarray) -> np.ndarray:
    F = cumulative_rows(P)
    s_next = np.empty(pairs.size, dtype=np.int64)
    # chunks bound the search's temporaries; the generator was used before, so results do not depend on them
    for start in range(0, pairs.size, _CHUNK):
        stop = start + _CHUNK
        s_next[start:stop] = inverse_cdf(F, pairs[start:stop], u[start:stop])
    return s_next


def sample_transitions(P, n, rng, per_pair: bool = False) -> Transitions:
    """Draw ``n`` transitions: pairs uniform over ``S * A``, ``s' ~ P[s, a]``.

    Parameters
    ----------
    P : array_like of shape (S, A, S), or CSR of shape (S * A, S)
        The (target) kernel; a sparse one gives the same transitions as its dense twin.
    n : int in [0, 10**7]
    rng : numpy.random.Generator
    per_pair : bool
        ``True``: ``n`` next states for *every* pair (the setting of the
        paper's Sec. 4.3), pair-major order, ``S * A * n <= 10**7``; the
        generator is then used for ``rng.random(S * A * n)`` only.

    Returns
    -------
    Transitions
        Arrays ``s, a, s_next`` of shape ``(n,)`` (``(S * A * n,)`` per pair).
    """
    P = check_kernel(P, "P")
    n = check_sample_size(n)
    rng = check_rng(rng)
    S, A = shape_of(P)
    if not isinstance(per_pair, (bool, np.bool_)):
        raise ValueError(f"per_pair must be True or False, got {show(per_pair)}")
    if per_pair:
        if S * A * n > MAX_SAMPLES:
            raise ValueError(
                f"n = {n} per pair with per_pair=True is {S * A * n} samples on {S * A} pairs; "
                f"at most {MAX_SAMPLES} in all (n <= {MAX_SAMPLES // (S * A)})"
            )
        pairs = np.repeat(np.arange(S * A), n)
        n = pairs.size
    else:
        pairs = rng.integers(0, S * A, size=n)
    u = rng.random(n)
    s_next = _next_sparse(P, pairs, u) if is_sparse(P) else _next_dense(P, pairs, u)
    s, a = np.divmod(pairs, A)
    return Transitions(s, a, s_next)


def counts_from_transitions(tr: Transitions, n_states: int, n_actions: int, sparse: bool = False):
    """Count tensor of a set of transitions.

    Parameters
    ----------
    tr : Transitions
    n_states, n_actions : int >= 1
        At most ``MAX_STATES`` states dense, ``MAX_SPARSE_STATES`` sparse.
    sparse : bool
        ``False``: a dense ``(S, A, S)`` tensor.  ``True``: a CSR ``(S * A, S)``
        matrix storing the observed transitions only (the counts of a sparse kernel).

    Returns
    -------
    ndarray of shape (S, A, S), int64, or scipy.sparse.csr_array of shape (S * A, S), int64
        ``counts[s, a, s']`` (sparse: ``counts[s * A + a, s']``) = number of transitions ``(s, a, s')``.
    """
    if not isinstance(tr, Transitions):
        raise ValueError(f"tr must be a sampling.Transitions, got {type(tr).__name__}")
    if not isinstance(sparse, (bool, np.bool_)):
        raise ValueError(f"sparse must be True or False, got {show(sparse)}")
    S = check_positive_int(n_states, "n_states", MAX_SPARSE_STATES if sparse else MAX_STATES)
    A = check_positive_int(n_actions, "n_actions", MAX_ACTIONS)
    if not sparse:
        check_entries((S, A, S), "the count tensor")
    for field, upper in (("s", S), ("a", A), ("s_next", S)):
        arr = getattr(tr, field)
        bad = (arr < 0) | (arr >= upper)
        if bad.any():
            i = int(np.argmax(bad))
            raise ValueError(f"tr.{field}[{i}] = {arr[i]} is out of range; it must lie in [0, {upper})")
    flat = (tr.s * A + tr.a) * S + tr.s_next
    if sparse:
        return _sparse_counts(flat, S, A)
    return np.bincount(flat, minlength=S * A * S).astype(np.int64).reshape(S, A, S)


def _sparse_counts(flat: np.ndarray, S: int, A: int):
    """CSR ``(S * A, S)`` counts of the flat indices ``(s * A + a) * S + s'`` (canonical: sorted, unique)."""
    keys, counts = np.unique(flat, return_counts=True)
    rows, cols = np.divmod(keys, S)
    indptr = np.zeros(S * A + 1, dtype=np.int64)
    np.cumsum(np.bincount(rows, minlength=S * A), out=indptr[1:])
    out = sp.csr_array((counts.astype(np.int64), cols, indptr), shape=(S * A, S))
    out.has_canonical_format = True  # np.unique sorted the keys: columns ascend within rows, no repeats
    return out


def sample_counts(P, n, rng, per_pair: bool = False):
    """Counts of ``n`` sampled transitions (``n`` for every pair if ``per_pair``); equals
    ``counts_from_transitions(sample_transitions(P, n, rng, per_pair), S, A, sparse=kernels.is_sparse(P))``.

    Returns
    -------
    ndarray of shape (S, A, S), int64, or csr_array of shape (S * A, S), int64 for a sparse ``P``
        Sums to ``n`` (each row to ``n`` if ``per_pair``).
    """
    tr = sample_transitions(P, n, rng, per_pair)
    S, A = shape_of(P)
    return counts_from_transitions(tr, S, A, sparse=is_sparse(P))


@dataclass(frozen=True, eq=False)
class Episode:
    """One episode of ``T`` steps: ``states[t]`` --``actions[t]``--> ``states[t + 1]``, paying ``rewards[t]``.

    Parameters
    ----------
    states : ndarray of shape (T + 1,), int64
        ``states[0]`` is the start.
    actions : ndarray of shape (T,), int64
    rewards : ndarray of shape (T,), float64
        ``R[states[t], actions[t]]``.
    """

    states: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray

    def __len__(self) -> int:
        return self.actions.shape[0]


def _next_state(P, row: int, u: float) -> int:
    """Inversion of one row: the smallest ``j`` whose CDF exceeds ``u`` (never a state of probability 0).

    The CDF is summed left to right and divided by its last entry, as :func:`cumulative_rows`
    (dense) and :func:`cumulative_entries` (CSR, over the stored entries) do.
    """
    if is_sparse(P):
        lo, hi = int(P.indptr[row]), int(P.indptr[row + 1])
        F = np.cumsum(P.data[lo:hi])
        return int(P.indices[lo + int(np.searchsorted(F / F[-1], u, side="right"))])
    # (the last entry of F / F[-1] is exactly 1 > u: the search always lands inside the row)
    F = np.cumsum(P[row // P.shape[1], row % P.shape[1]])
    return int(np.searchsorted(F / F[-1], u, side="right"))


def rollout(P, R, policy, start, steps, rng) -> Episode:
    """One episode of ``policy`` on the kernel ``P`` from ``start``, ``steps`` steps long.

    Step ``t`` draws the uniforms ``u[t] = (u_action, u_next)`` (all of them are drawn first,
    ``rng.random((steps, 2))``): the action is the inversion of the policy's row at ``u_action``
    (a deterministic policy's action whatever ``u_action``), the next state the inversion of
    ``P[s, a]``'s CDF at ``u_next``.  Rolling two kernels out with generators of the same seed
    therefore uses common random numbers: the episodes part only where the two CDFs place the same
    ``u_next`` in different states.  No state ends an episode: an absorbing state (a physics
    world's terminal state) repeats itself, and the toy-text worlds' holes and goals move on like
    any other cell.

    Parameters
    ----------
    P : array_like of shape (S, A, S), or CSR of shape (S * A, S)
    R : array_like of shape (S, A)
    policy : array_like of shape (S,), int, or (S, A) action probabilities
    start : int in [0, S)
    steps : int in [1, MAX_ROLLOUT_STEPS]
    rng : numpy.random.Generator

    Returns
    -------
    Episode
        ``states`` (steps + 1,), ``actions`` (steps,), ``rewards`` (steps,).

    Examples
    --------
    >>> import numpy as np
    >>> from ibe_core import envs, planning, sampling
    >>> prob = envs.make("frozen_lake")
    >>> _, pi = planning.solve(prob.target.P, prob.R, prob.gamma)
    >>> ep = sampling.rollout(prob.target.P, prob.R, pi, 0, 20, np.random.default_rng(0))
    >>> ep.states.shape, ep.actions.shape, ep.rewards.shape
    ((21,), (20,), (20,))
    >>> again = sampling.rollout(prob.target.P, prob.R, pi, 0, 20, np.random.default_rng(0))
    >>> bool((ep.states == again.states).all())
    True
    """
    P = check_kernel(P, "P")
    S, A = shape_of(P)
    R = check_rewards(R, S, A)
    pi_cdf = np.cumsum(check_policy(policy, S, A), axis=1)
    start = check_int(start, "start", 0, S - 1)
    steps = check_positive_int(steps, "steps", MAX_ROLLOUT_STEPS)
    u = check_rng(rng).random((steps, 2))
    states = np.empty(steps + 1, dtype=np.int64)
    actions = np.empty(steps, dtype=np.int64)
    states[0] = start
    for t in range(steps):
        s = int(states[t])
        cdf = pi_cdf[s]
        actions[t] = int(np.searchsorted(cdf / cdf[-1], u[t, 0], side="right"))
        states[t + 1] = _next_state(P, s * A + int(actions[t]), u[t, 1])
    return Episode(states, actions, R[states[:-1], actions].astype(np.float64))
