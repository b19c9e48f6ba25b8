"""Argument validation shared by the public functions of :mod:`ibe_core`.

One function per rule, one message style: ``"<field> must be <rule>, got
<value>"``, where ``<field>`` is the name the caller sees (``"sampling seed"``,
``"runs"``, ``"radius"``).  Array checks locate the offending entry
(``"P[2, 1] sums to 0.9997; each row must sum to 1"``).  Every check raises
``ValueError``; inner kernels trust their (already checked) inputs.  Size and
magnitude limits come from :mod:`ibe_core.limits`.
"""
from __future__ import annotations

import math
import numbers
import os
from collections.abc import Callable, Iterable
from itertools import islice

import numpy as np

from ibe_core.limits import (
    MAX_ACTIONS,
    MAX_ARRAY_ENTRIES,
    MAX_FEATURES,
    MAX_ITERATIONS,
    MAX_MAGNITUDE,
    MAX_SAMPLES,
    MAX_SEED,
    MAX_STATES,
    MAX_VALUE,
    array_bytes,
)

ROW_SUM_TOL = 1e-9
_REPR_DIGITS = 24
_NUMERIC_KINDS = "iuf"

__all__ = [
    "MAX_ACTIONS", "MAX_STATES", "ROW_SUM_TOL",
    "as_float_array", "as_index_array", "as_reward_table", "check_budget", "check_callable", "check_choice",
    "check_choices", "check_counts",
    "check_entries", "check_gamma", "check_int", "check_kernel", "check_kernel_pair", "check_magnitude",
    "check_path", "check_policy", "check_positive_int", "check_probability", "check_radius", "check_real",
    "check_rewards", "check_rng", "check_scalar_radius", "check_seed", "check_sizes", "check_stopping",
    "check_finite", "check_moment_size", "check_values", "show",
]


# --------------------------------------------------------------------------- scalars


def show(value) -> str:
    """``repr`` for messages: numpy scalars as plain numbers, huge integers by their digit count."""
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, numbers.Integral) and not isinstance(value, bool):
        text = str(int(value))
        if len(text) > _REPR_DIGITS:
            return f"an integer of {len(text.lstrip('-'))} digits"
        return text
    text = " ".join(repr(value).split())  # one line: an array's or a sparse matrix's repr spans several
    return text if len(text) <= 60 else text[:57] + "..."


def _is_int(value) -> bool:
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)


def _is_real(value) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def as_scalar(value):
    """A 0-d array as the numpy scalar it holds (``np.array(0.9)`` is the number 0.9); anything else as is."""
    if isinstance(value, np.ndarray) and value.ndim == 0:
        return value[()]
    return value


_scalar = as_scalar


def _interval(low, high, low_open: bool = False, high_open: bool = False, integer: bool = False) -> str:
    """``"≥ 0"``, ``"in [0, 1)"``, ``"≤ 10"`` or ``""`` for the message of a range rule."""
    fmt = (lambda v: f"{int(v):,}") if integer else (lambda v: f"{v:g}")
    has_low, has_high = low is not None and low > -math.inf, high is not None and high < math.inf
    if has_low and has_high:
        return f"in {'(' if low_open else '['}{fmt(low)}, {fmt(high)}{')' if high_open else ']'}"
    if has_low:
        return f"{'>' if low_open else '≥'} {fmt(low)}"
    if has_high:
        return f"{'<' if high_open else '≤'} {fmt(high)}"
    return ""


def check_int(value, name: str, low: int | None = None, high: int | None = None) -> int:
    """A whole number (bools refused) in ``[low, high]``; a numpy unsigned integer never wraps.

    Message: ``"<name> must be a whole number ≥ 0, got -1"``.
    """
    value = _scalar(value)
    rule = " ".join(filter(None, ("a whole number", _interval(low, high, integer=True))))
    if not _is_int(value):
        raise ValueError(f"{name} must be {rule}, got {show(value)}")
    v = int(value)
    if (low is not None and v < low) or (high is not None and v > high):
        raise ValueError(f"{name} must be {rule}, got {show(v)}")
    return v


def check_positive_int(value, name: str, high: int | None = None) -> int:
    """A whole number ``≥ 1`` (and ``≤ high``)."""
    return check_int(value, name, 1, high)


def check_seed(value, name: str = "seed") -> int:
    """A seed: a whole number in ``[0, 2**63 - 1]`` (it is stored in int64 columns)."""
    if _is_int(value) and int(value) > MAX_SEED:
        raise ValueError(f"{name} must be a whole number ≥ 0 below 2^63, got {show(value)}")
    return check_int(value, name, 0)


def check_budget(value, name: str = "sample size", low: int = 0, high: int = MAX_SAMPLES) -> int:
    """A number of transitions: a whole number in ``[low, high]`` (default ``[0, 10**7]``)."""
    return check_int(value, name, low, high)


def check_real(
    value, name: str, low: float = -math.inf, high: float = math.inf,
    low_open: bool = False, high_open: bool = False,
) -> float:
    """A finite real number (bools and strings refused) in the interval from ``low`` to ``high``.

    A huge Python integer is compared exactly, never converted to ``inf``.
    """
    value = _scalar(value)
    kind = "a number" if low > -math.inf and high < math.inf else "a finite number"
    rule = " ".join(filter(None, (kind, _interval(low, high, low_open, high_open))))
    if not _is_real(value):
        raise ValueError(f"{name} must be {rule}, got {show(value)}")
    try:
        v = float(value)
    except OverflowError:
        raise ValueError(f"{name} must be {rule}, got {show(value)}") from None
    below = v < low or (low_open and v == low)
    above = v > high or (high_open and v == high)
    if not math.isfinite(v) or below or above:
        raise ValueError(f"{name} must be {rule}, got {show(value)}")
    return v


def check_probability(value, name: str) -> float:
    """A number in ``[0, 1]`` (a probability, a shift weight ``alpha``, a confidence δ)."""
    return check_real(value, name, 0.0, 1.0)


def check_scalar_radius(value, name: str = "radius") -> float:
    """A scalar TV radius in ``[0, 1]`` (TV distances never exceed 1)."""
    return check_real(value, name, 0.0, 1.0)


def check_gamma(gamma, name: str = "gamma") -> float:
    """A discount factor in ``[0, 1)``."""
    return check_real(gamma, name, 0.0, 1.0, high_open=True)


def check_sizes(sizes, name: str = "sample sizes", low: int = 1, high: int = MAX_SAMPLES,
                max_count: int = 100, item: str = "sample size") -> tuple[int, ...]:
    """A list of sample sizes -> sorted tuple without repeats.

    A single integer is a list of one.  At most ``max_count`` distinct sizes,
    each a whole number in ``[low, high]`` (``item`` names one in messages); the list is read lazily, so an
    endless or huge iterable is refused without being materialised.
    """
    if _is_int(sizes):
        sizes = [sizes]
    if isinstance(sizes, (str, bytes)) or not isinstance(sizes, Iterable):
        raise ValueError(f"{name} must be a list of whole numbers in [{low:,}, {high:,}], got {show(sizes)}")
    if hasattr(sizes, "__len__") and len(sizes) > max_count:
        raise ValueError(f"{name} must hold at most {max_count} sizes, got {len(sizes):,}")
    items = list(islice(sizes, max_count + 1))
    if not items:
        raise ValueError(f"{name} is empty; give at least one size in [{low:,}, {high:,}]")
    if len(items) > max_count:
        raise ValueError(f"{name} must hold at most {max_count} sizes, got more")
    return tuple(sorted({check_int(n, item, low, high) for n in items}))


def check_callable(value, name: str) -> Callable:
    """A callable or ``None``."""
    if value is not None and not callable(value):
        raise ValueError(f"{name} must be a function (or None), got {type(value).__name__}")
    return value


def check_path(value, name: str):
    """A filesystem path (``str`` or ``os.PathLike``) or ``None``; the empty string is refused."""
    if value is None:
        return None
    if not isinstance(value, (str, os.PathLike)):
        raise ValueError(f"{name} must be a directory path (str or pathlib.Path), got {type(value).__name__}")
    if os.fspath(value) == "":
        raise ValueError(f"{name} must be a directory path, got the empty string")
    return value


def check_choice(value, allowed, name: str) -> str:
    """Validate that ``value`` is one of ``allowed`` (unhashable values are simply not allowed)."""
    try:
        ok = bool(value in allowed)
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise ValueError(f"Unknown {name} {show(value)}; allowed: {', '.join(map(str, allowed))}")
    return value


def check_choices(values, allowed, name: str, what: str) -> tuple:
    """One name or a list of names from ``allowed`` -> tuple in the order given, repeats dropped.

    ``name`` is the argument (``"methods"``), ``what`` one of its items (``"method"``).
    """
    if isinstance(values, str):
        values = [values]
    if not isinstance(values, Iterable) or isinstance(values, (bytes, dict)):
        raise ValueError(f"{name} must be a name or a list of names from {', '.join(map(str, allowed))}; "
                         f"got {show(values)}")
    out: list = []
    for v in islice(values, 10 * len(allowed) + 1):
        check_choice(v, allowed, what)
        if v not in out:
            out.append(v)
    if not out:
        raise ValueError(f"{name} is empty; choose at least one of: {', '.join(map(str, allowed))}")
    return tuple(out)


def check_stopping(tol, max_iter) -> tuple[float, int]:
    """An iteration's stopping rule: ``tol`` in ``(0, MAX_MAGNITUDE]``, ``max_iter`` in ``[1, MAX_ITERATIONS]``."""
    tol = check_real(tol, "tol", 0.0, MAX_MAGNITUDE, low_open=True)
    return tol, check_positive_int(max_iter, "max_iter", MAX_ITERATIONS)


def check_rng(rng) -> np.random.Generator:
    """Require an explicit ``numpy.random.Generator``."""
    if not isinstance(rng, np.random.Generator):
        raise ValueError(
            f"rng must be a numpy.random.Generator (e.g. numpy.random.default_rng(0)), got {type(rng).__name__}"
        )
    return rng


# --------------------------------------------------------------------------- sizes and arrays


def check_moment_size(S: int, A: int, M: int, name: str = "features") -> None:
    """Refuse moment side information whose solve would be too large, before anything is built.

    ``M`` (features) is at most :data:`~ibe_core.limits.MAX_FEATURES`, and the
    per-pair ``M x M`` systems of the exact solver, ``S * A * M * M`` numbers
    in all, at most :data:`~ibe_core.limits.MAX_ARRAY_ENTRIES`.
    """
    if M > MAX_FEATURES:
        raise ValueError(f"{name} has {M:,} columns (features M); at most {MAX_FEATURES:,} are supported "
                         "(see ibe_core.limits)")
    work = int(S) * int(A) * int(M) * int(M)
    if work > MAX_ARRAY_ENTRIES:
        raise ValueError(
            f"moment side information with S = {S:,}, A = {A:,} and M = {M:,} {name} needs S x A x M x M = "
            f"{work:,} numbers ({array_bytes(work)}); at most {MAX_ARRAY_ENTRIES:,} ({array_bytes(MAX_ARRAY_ENTRIES)}) "
            "are supported (see ibe_core.limits)"
        )


def check_entries(shape, name: str, limit: int = MAX_ARRAY_ENTRIES) -> None:
    """Refuse, before allocating, an array of ``shape`` with more than ``limit`` entries."""
    entries = math.prod(int(d) for d in shape)
    if entries > limit:
        dims = " x ".join(f"{int(d):,}" for d in shape)
        raise ValueError(
            f"{name} would have {dims} = {entries:,} entries ({array_bytes(entries)}); "
            f"at most {limit:,} ({array_bytes(limit)}) are supported (see ibe_core.limits)"
        )


def _refuse_non_numeric(arr: np.ndarray, x, name: str) -> None:
    """Strings, complex numbers with an imaginary part and non-numbers are never converted silently."""
    kind = arr.dtype.kind
    if kind in "USV":
        got = f"text {show(x)}" if arr.ndim == 0 else f"text (dtype {arr.dtype})"
        raise ValueError(f"{name} must be a numeric array, got {got}")
    if kind == "c":
        if np.any(arr.imag != 0):
            where = tuple(int(i) for i in np.argwhere(arr.imag != 0)[0])
            raise ValueError(f"{name}{list(where)} is {arr[where]}; entries must be real (no imaginary part)")
    elif kind == "O":
        for item in arr.flat:
            if not _is_real(item):
                what = type(item).__name__
                raise ValueError(f"{name} must be a numeric array, got an entry {show(item)} of type {what}")
    elif kind == "b":  # True is not the number 1 here: a flag passed where a number is meant is a mistake
        got = f"the boolean {show(x)}" if arr.ndim == 0 else "booleans (dtype bool)"
        raise ValueError(f"{name} must be numeric, got {got}; give numbers")
    elif kind not in _NUMERIC_KINDS:
        raise ValueError(f"{name} must be a numeric array, got dtype {arr.dtype}")


def as_float_array(x, name: str, ndim: int | None = None, finite: bool = True) -> np.ndarray:
    """Convert ``x`` to a float64 array, checking type, dimension and (unless ``finite=False``) finiteness.

    Refused: text, complex entries with a nonzero imaginary part, objects that
    are not numbers, integers too large for float64, and arrays past
    :data:`~ibe_core.limits.MAX_ARRAY_ENTRIES` (checked before any copy).
    A caller that passes ``finite=False`` checks finiteness itself
    (:func:`check_finite`).
    """
    if isinstance(x, np.ndarray):
        check_entries(x.shape, name)
    elif type(x).__module__.startswith("scipy.sparse"):
        raise ValueError(f"{name} is a scipy.sparse matrix; this function needs a dense array")
    try:
        raw = np.asarray(x)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a numeric array ({exc})") from None
    _refuse_non_numeric(raw, x, name)
    try:
        arr = np.asarray(raw.real if raw.dtype.kind == "c" else raw, dtype=np.float64)
    except (TypeError, ValueError, OverflowError) as exc:
        raise ValueError(f"{name} must be a numeric array ({exc})") from None
    if ndim is not None and arr.ndim != ndim:
        raise ValueError(f"{name} must have {ndim} dimensions, got shape {arr.shape}")
    if finite:
        check_finite(arr, name)
    return arr


def check_finite(arr: np.ndarray, name: str) -> None:
    """Refuse NaN and infinite entries, naming the first one."""
    if not np.all(np.isfinite(arr)):
        where = tuple(int(i) for i in np.argwhere(~np.isfinite(arr))[0])
        raise ValueError(f"{name}{list(where)} is {arr[where]}; all entries must be finite")


def as_reward_table(R, name: str = "R") -> np.ndarray:
    """A non-empty ``(S, A)`` table of finite entries within ``±MAX_MAGNITUDE`` (rewards, ``Q`` values)."""
    R = as_float_array(R, name, ndim=2)
    if R.size == 0:
        raise ValueError(f"{name} has shape {R.shape}; it needs at least one state and one action")
    return check_magnitude(R, name)


def check_values(V, n_states: int, name: str = "V") -> np.ndarray:
    """A value vector of shape ``(n_states,)`` with entries within ``±MAX_VALUE``."""
    V = as_float_array(V, name, ndim=1)
    if V.shape != (n_states,):
        raise ValueError(f"{name} has shape {V.shape}; expected (S,) = ({n_states},)")
    return check_magnitude(V, name, MAX_VALUE)


def check_magnitude(arr: np.ndarray, name: str, limit: float = MAX_MAGNITUDE) -> np.ndarray:
    """Refuse entries with ``|x| > limit``: past it float64 arithmetic on them can overflow."""
    big = np.abs(arr) > limit
    if big.any():
        where = tuple(int(i) for i in np.argwhere(big)[0])
        raise ValueError(
            f"{name}{list(where)} is {arr[where]:.3g}; entries must lie in [-{limit:g}, {limit:g}] "
            "so that the computation stays finite in float64"
        )
    return arr


def as_index_array(x, name: str) -> np.ndarray:
    """A 1-D array of whole numbers as int64; unsigned values past int64 are refused, never wrapped."""
    if isinstance(x, np.ndarray):
        check_entries(x.shape, name)
    arr = np.asarray(x)
    if arr.ndim != 1:
        raise ValueError(f"{name} must be one-dimensional, got shape {arr.shape}")
    if arr.size == 0:
        return np.zeros(0, dtype=np.int64)
    if not np.issubdtype(arr.dtype, np.integer):
        raise ValueError(f"{name} must hold integers, got dtype {arr.dtype}")
    if arr.dtype.kind == "u" and arr.max() > np.iinfo(np.int64).max:
        i = int(np.argmax(arr > np.iinfo(np.int64).max))
        raise ValueError(f"{name}[{i}] = {arr[i]} does not fit a signed 64-bit integer")
    return arr.astype(np.int64)


# --------------------------------------------------------------------------- MDP pieces


def check_kernel(P, name: str = "P") -> np.ndarray:
    """Validate a transition kernel.

    Parameters
    ----------
    P : array_like of shape (S, A, S)
        Row ``P[s, a]`` must be nonnegative and sum to 1 within ``ROW_SUM_TOL``;
        at most ``MAX_STATES`` states, ``MAX_ACTIONS`` actions and
        ``MAX_ARRAY_ENTRIES`` entries (checked before any copy).

    Returns
    -------
    ndarray of shape (S, A, S), float64

    A function that also takes sparse kernels validates with
    :func:`ibe_core.kernels.check_kernel`; here a sparse one is refused.
    """
    if type(P).__module__.startswith("scipy.sparse"):
        raise ValueError(
            f"{name} is a scipy.sparse matrix; this function needs a dense (S, A, S) kernel "
            f"(ibe_core.kernels.to_dense({name}) converts one of a few thousand states)"
        )
    if isinstance(P, np.ndarray) and P.ndim == 3:
        _check_kernel_shape(P.shape, name)
    P = as_float_array(P, name, ndim=3, finite=False)
    _check_kernel_shape(P.shape, name)
    # Two passes and no temporaries of the kernel's size when it is valid: a NaN or an
    # infinity shows in its row sum (the full scan then names it), a negative entry in the minimum.
    sums = P.sum(axis=2)
    if not np.isfinite(sums).all():
        check_finite(P, name)
    if P.size and P.min() < 0:
        s, a, t = (int(i) for i in np.argwhere(P < 0)[0])
        raise ValueError(f"{name}[{s}, {a}, {t}] = {P[s, a, t]:.6g}; probabilities must be nonnegative")
    bad = np.abs(sums - 1.0) > ROW_SUM_TOL
    if bad.any():
        s, a = (int(i) for i in np.argwhere(bad)[0])
        raise ValueError(f"{name}[{s}, {a}] sums to {sums[s, a]:.10g}; each row must sum to 1")
    return P


def _check_kernel_shape(shape: tuple[int, ...], name: str) -> None:
    S, A, S2 = shape
    if S == 0 or A == 0:
        raise ValueError(f"{name} has shape {shape}; it needs at least one state and one action")
    if S2 != S:
        raise ValueError(f"{name} has shape {shape}; a kernel must have shape (S, A, S)")
    if S > MAX_STATES or A > MAX_ACTIONS:
        raise ValueError(
            f"{name} has shape {shape}; at most {MAX_STATES} states and {MAX_ACTIONS} actions are supported"
        )
    check_entries(shape, name)


def check_kernel_pair(P, Q, names: tuple[str, str] = ("Ps", "Pt")) -> tuple[np.ndarray, np.ndarray]:
    """Validate two kernels of the same shape ``(S, A, S)`` (e.g. source and target)."""
    P = check_kernel(P, names[0])
    Q = check_kernel(Q, names[1])
    if P.shape != Q.shape:
        raise ValueError(f"{names[0]} has shape {P.shape} but {names[1]} has shape {Q.shape}; they must match")
    return P, Q


def check_rewards(R, n_states: int, n_actions: int, name: str = "R") -> np.ndarray:
    """Validate a reward table of shape ``(n_states, n_actions)``, entries within ``±MAX_MAGNITUDE``."""
    R = as_float_array(R, name, ndim=2)
    if R.shape != (n_states, n_actions):
        raise ValueError(f"{name} has shape {R.shape}; expected (S, A) = ({n_states}, {n_actions})")
    return check_magnitude(R, name)


def check_radius(radius, n_states: int, n_actions: int) -> np.ndarray:
    """Validate a TV radius: a scalar or an ``(S, A)`` array, nonnegative and finite.

    Returns
    -------
    ndarray of shape (S, A)
        The radius broadcast to every pair (values above 1 act like 1).
    """
    r = as_float_array(radius, "radius")
    if r.ndim == 0:
        r = np.full((n_states, n_actions), float(r))
    elif r.shape != (n_states, n_actions):
        raise ValueError(
            f"radius has shape {r.shape}; it must be a scalar or an (S, A) = ({n_states}, {n_actions}) array"
        )
    if (r < 0).any():
        s, a = (int(i) for i in np.argwhere(r < 0)[0])
        raise ValueError(f"radius[{s}, {a}] = {r[s, a]:.6g}; a TV radius must be nonnegative")
    return r


#: Counts are exact in float64 up to here.
MAX_COUNT = 2**53


def check_counts(counts, shape: tuple[int, int, int] | None = None) -> np.ndarray:
    """Validate a count tensor: whole numbers in ``[0, 2**53]`` of shape ``(S, A, S)``.

    Returns
    -------
    ndarray of shape (S, A, S), float64 (exact, every count is below 2**53)
    """
    c = as_float_array(counts, "counts", ndim=3)
    if shape is not None and c.shape != tuple(shape):
        raise ValueError(f"counts has shape {c.shape}; expected {tuple(shape)} to match the kernel")
    if shape is None and (c.shape[0] != c.shape[2] or 0 in c.shape):
        raise ValueError(f"counts has shape {c.shape}; counts must have shape (S, A, S) with S, A >= 1")
    if (c < 0).any():
        s, a, t = (int(i) for i in np.argwhere(c < 0)[0])
        raise ValueError(f"counts[{s}, {a}, {t}] = {c[s, a, t]:g}; counts must be nonnegative")
    if (c != np.round(c)).any():
        s, a, t = (int(i) for i in np.argwhere(c != np.round(c))[0])
        raise ValueError(f"counts[{s}, {a}, {t}] = {c[s, a, t]:g}; counts must be whole numbers")
    if (c > MAX_COUNT).any():
        s, a, t = (int(i) for i in np.argwhere(c > MAX_COUNT)[0])
        raise ValueError(
            f"counts[{s}, {a}, {t}] = {c[s, a, t]:.3g}; counts must be at most 2^53 (exact in float64)"
        )
    return c


def check_policy(policy, n_states: int, n_actions: int) -> np.ndarray:
    """Validate a policy: ``(S,)`` ints in ``[0, A)`` or an ``(S, A)`` stochastic matrix.

    Returns
    -------
    ndarray of shape (S, A)
        The policy as action probabilities (a deterministic policy is one-hot).
    """
    arr = np.asarray(policy)
    if arr.shape == (n_states,):
        if arr.dtype.kind not in "iu":
            pi = as_float_array(arr, "policy")
            if (pi != np.round(pi)).any():
                s = int(np.argmax(pi != np.round(pi)))
                raise ValueError(f"policy[{s}] = {pi[s]:g}; a deterministic policy must hold whole-number actions")
            arr = pi
        bad = (arr < 0) | (arr >= n_actions)
        if bad.any():
            s = int(np.argmax(bad))
            raise ValueError(f"policy[{s}] = {show(arr[s])}; actions must lie in [0, {n_actions})")
        return np.eye(n_actions)[arr.astype(np.int64)]
    if arr.shape == (n_states, n_actions):
        pi = as_float_array(arr, "policy")
        if (pi < 0).any() or (np.abs(pi.sum(axis=1) - 1) > ROW_SUM_TOL).any():
            raise ValueError("a stochastic policy's rows must be nonnegative and sum to 1")
        return pi
    raise ValueError(
        f"policy has shape {arr.shape}; expected ({n_states},) ints or ({n_states}, {n_actions}) probabilities"
    )
