"""Argument validation shared by the public functions of :mod:`ibe_core`.

Every check raises ``ValueError`` with a message that says what is wrong, where,
and what is allowed.  Inner kernels trust their (already checked) inputs.
"""
from __future__ import annotations

import numbers

import numpy as np

ROW_SUM_TOL = 1e-9
MAX_STATES = 5000
MAX_ACTIONS = 100


def as_float_array(x, name: str, ndim: int | None = None) -> np.ndarray:
    """Convert ``x`` to a float64 array, checking dimension and finiteness."""
    try:
        arr = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a numeric array ({exc})") from None
    if ndim is not None and arr.ndim != ndim:
        raise ValueError(f"{name} must have {ndim} dimensions, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        where = tuple(int(i) for i in np.argwhere(~np.isfinite(arr))[0])
        raise ValueError(f"{name}{list(where)} is {arr[where]}; all entries must be finite")
    return arr


def check_kernel(P, name: str = "P") -> np.ndarray:
    """Validate a transition kernel.

    Parameters
    ----------
    P : array_like of shape (S, A, S)
        Row ``P[s, a]`` must be nonnegative and sum to 1 within ``ROW_SUM_TOL``.

    Returns
    -------
    ndarray of shape (S, A, S), float64
    """
    P = as_float_array(P, name, ndim=3)
    S, A, S2 = P.shape
    if S == 0 or A == 0:
        raise ValueError(f"{name} has shape {P.shape}; it needs at least one state and one action")
    if S2 != S:
        raise ValueError(f"{name} has shape {P.shape}; a kernel must have shape (S, A, S)")
    if S > MAX_STATES or A > MAX_ACTIONS:
        raise ValueError(
            f"{name} has shape {P.shape}; at most {MAX_STATES} states and {MAX_ACTIONS} actions are supported"
        )
    if (P < 0).any():
        s, a, t = (int(i) for i in np.argwhere(P < 0)[0])
        raise ValueError(f"{name}[{s}, {a}, {t}] = {P[s, a, t]:.6g}; probabilities must be nonnegative")
    sums = P.sum(axis=2)
    bad = np.abs(sums - 1.0) > ROW_SUM_TOL
    if bad.any():
        s, a = (int(i) for i in np.argwhere(bad)[0])
        raise ValueError(f"{name}[{s}, {a}] sums to {sums[s, a]:.10g}; each row must sum to 1")
    return P


def check_kernel_pair(P, Q, names: tuple[str, str] = ("Ps", "Pt")) -> tuple[np.ndarray, np.ndarray]:
    """Validate two kernels of the same shape ``(S, A, S)`` (e.g. source and target)."""
    P = check_kernel(P, names[0])
    Q = check_kernel(Q, names[1])
    if P.shape != Q.shape:
        raise ValueError(f"{names[0]} has shape {P.shape} but {names[1]} has shape {Q.shape}; they must match")
    return P, Q


def check_rewards(R, n_states: int, n_actions: int, name: str = "R") -> np.ndarray:
    """Validate a reward table of shape ``(n_states, n_actions)``."""
    R = as_float_array(R, name, ndim=2)
    if R.shape != (n_states, n_actions):
        raise ValueError(f"{name} has shape {R.shape}; expected (S, A) = ({n_states}, {n_actions})")
    return R


def check_gamma(gamma) -> float:
    """Validate a discount factor; allowed: a real number in [0, 1)."""
    if isinstance(gamma, bool) or not isinstance(gamma, numbers.Real):
        raise ValueError(f"gamma must be a real number in [0, 1), got {gamma!r}")
    gamma = float(gamma)
    if not (0.0 <= gamma < 1.0):
        raise ValueError(f"gamma = {gamma}; the discount must lie in [0, 1)")
    return gamma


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


def check_counts(counts, shape: tuple[int, int, int] | None = None) -> np.ndarray:
    """Validate a count tensor: nonnegative integers of shape ``(S, A, S)``.

    Returns
    -------
    ndarray of shape (S, A, S), float64 (exact for counts below 2**53)
    """
    c = as_float_array(counts, "counts", ndim=3)
    if shape is not None and c.shape != tuple(shape):
        raise ValueError(f"counts has shape {c.shape}; expected {tuple(shape)} to match the kernel")
    if (c < 0).any():
        s, a, t = (int(i) for i in np.argwhere(c < 0)[0])
        raise ValueError(f"counts[{s}, {a}, {t}] = {c[s, a, t]:g}; counts must be nonnegative")
    if (c != np.round(c)).any():
        s, a, t = (int(i) for i in np.argwhere(c != np.round(c))[0])
        raise ValueError(f"counts[{s}, {a}, {t}] = {c[s, a, t]:g}; counts must be whole numbers")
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
        if not np.issubdtype(arr.dtype, np.integer):
            if not np.all(np.isfinite(arr)) or (arr != np.round(arr)).any():
                raise ValueError("a deterministic policy must hold integer actions")
            arr = arr.astype(np.int64)
        if (arr < 0).any() or (arr >= n_actions).any():
            s = int(np.argwhere((arr < 0) | (arr >= n_actions))[0, 0])
            raise ValueError(f"policy[{s}] = {arr[s]}; actions must lie in [0, {n_actions})")
        return np.eye(n_actions)[arr]
    if arr.shape == (n_states, n_actions):
        pi = as_float_array(arr, "policy")
        if (pi < 0).any() or (np.abs(pi.sum(axis=1) - 1) > ROW_SUM_TOL).any():
            raise ValueError("a stochastic policy's rows must be nonnegative and sum to 1")
        return pi
    raise ValueError(
        f"policy has shape {arr.shape}; expected ({n_states},) ints or ({n_states}, {n_actions}) probabilities"
    )


def check_rng(rng) -> np.random.Generator:
    """Require an explicit ``numpy.random.Generator``."""
    if not isinstance(rng, np.random.Generator):
        raise ValueError(
            f"rng must be a numpy.random.Generator (e.g. numpy.random.default_rng(0)), got {type(rng).__name__}"
        )
    return rng


def check_choice(value, allowed, name: str) -> str:
    """Validate that ``value`` is one of ``allowed``."""
    if value not in allowed:
        raise ValueError(f"Unknown {name} {value!r}; allowed: {', '.join(map(str, allowed))}")
    return value
