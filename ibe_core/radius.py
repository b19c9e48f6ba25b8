r"""Radii with a guarantee: per-pair TV radii that cover the true target kernel with probability ``1 - delta``.

Concentration (:func:`concentration`)
-------------------------------------
Given the counts of a sample, the empirical row ``p_hat = n_j / n`` of a pair
with ``n`` draws from ``p`` satisfies, with probability at least ``1 - d``,

- Weissman et al. (2003):
  ``||p_hat - p||_1 <= sqrt(2 (log(2^k - 2) - log d) / n)``, ``k`` the number
  of possible next states;
- empirical Bernstein (Maurer and Pontil 2009, Thm 4, both tails, a union over
  the ``S`` coordinates): ``|p_hat_j - p_j| <= sqrt(2 v_j log(4S/d) / n) +
  7 log(4S/d) / (3 (n - 1))`` with ``v_j = n p_hat_j (1 - p_hat_j) / (n - 1)``,
  summed over ``j`` (``n >= 2``; a pair with one draw gets radius 1).

The TV radius is half the L1 bound, capped at 1.  Bernstein's additive terms
add up over the next states, so it beats Weissman only on rows with few
likely next states and many draws; Weissman is the default.  **Joint coverage is by a
union bound**: each of the ``m`` sampled pairs is given ``d = delta / m``, so
with probability at least ``1 - delta`` the bound holds on *every* sampled
pair at once.  The guarantee is conditional on the number of draws of each
pair; since pairs are chosen independently of the next states they produce
(uniformly, or a fixed number per pair), it holds unconditionally too.
Unsampled pairs carry no data: they get the ``unsampled`` bound (1 by
default, which is always true; the side-information bound when the estimate
there is the source row, see below).

Side-information-aware radius for IBE estimates (:func:`ibe`)
-------------------------------------------------------------
Let ``C`` be the side-information set of a pair, ``P_hat`` the IBE estimate
(which lies in ``C``) and suppose the side information is correct
(``Pt in C``).  Two bounds hold:

1. *Data.*  By the triangle inequality, ``TV(P_hat, Pt) <= TV(P_hat, p_emp) +
   TV(p_emp, Pt)``; the first term is computed from the sample, the second is
   at most the concentration radius on the event above (probability
   ``1 - delta``, jointly).
2. *Side information* (deterministic).  ``TV(P_hat, Pt) <= sup_{q in C}
   TV(P_hat, q)``, bounded by :func:`side_bound`: for the distance set
   ``||q - Ps||_1 <= d`` the triangle inequality gives
   ``(||P_hat - Ps||_1 + d) / 2``; for density sets ``q_j <= c_j`` and
   ``TV(P_hat, q) = sum_j (q_j - P_hat_j)_+ <= sum_j (c_j - P_hat_j)_+``;
   for moment sets only the trivial bound 1 is used.

The radius is the smaller of the two (the second alone on unsampled pairs),
so on the event of the concentration bound -- probability at least
``1 - delta`` -- it covers ``Pt`` on every pair.  A mis-specified side
information voids bound 2 (and the data term of bound 1 does not need it).

References
----------
Weissman, T., Ordentlich, E., Seroussi, G., Verdú, S. and Weinberger, M. J.
(2003). Inequalities for the L1 deviation of the empirical distribution.
HP Labs Tech. Report HPL-2003-97.
Maurer, A. and Pontil, M. (2009). Empirical Bernstein bounds and sample
variance penalization. *COLT*.
"""
from __future__ import annotations

import numbers

import numpy as np

from ibe_core.checks import as_float_array, check_choice, check_counts, check_kernel, check_real, show
from ibe_core.side_info import Density, Distance, check_side_info

METHODS = ("weissman", "bernstein")


def check_delta(delta) -> float:
    """A failure probability strictly between 0 and 1 (a numpy scalar or 0-d array is the number it holds)."""
    return check_real(delta, "delta", 0.0, 1.0, low_open=True, high_open=True)


def _check_bound(value, shape: tuple[int, int], name: str) -> np.ndarray:
    arr = as_float_array(value, name)
    if arr.ndim == 0:
        arr = np.full(shape, float(arr))
    elif arr.shape != shape:
        raise ValueError(f"{name} has shape {arr.shape}; it must be a scalar or an (S, A) = {shape} array")
    if (arr < 0).any():
        raise ValueError(f"{name} has a negative entry; a TV bound must be nonnegative")
    return np.minimum(arr, 1.0)


def _log_over(x: float, delta: float, m: int) -> float:
    """``log(x / d)`` with ``d = delta / m``, in logs when ``d`` is too small to divide by (it may underflow)."""
    d = delta / m
    if d >= 1e-300:
        return float(np.log(x / d))
    return float(np.log(x) + np.log(m) - np.log(delta))


def _weissman_l1(n: np.ndarray, k: int, delta: float, m: int) -> np.ndarray:
    """L1 deviation bound for ``n`` (array, > 0) draws over ``k`` outcomes at confidence ``1 - delta / m``."""
    if k == 1:
        return np.zeros_like(n)
    log_count = k * np.log(2.0) + np.log1p(-(2.0 ** (1 - k)))  # log(2^k - 2), no overflow
    d = delta / m
    log_1_d = -np.log(d) if d >= 1e-300 else _log_over(1.0, delta, m)
    return np.sqrt(2.0 * (log_count + log_1_d) / n)


def _bernstein_l1(counts: np.ndarray, n: np.ndarray, delta: float, m: int) -> np.ndarray:
    """Summed empirical-Bernstein deviations of all ``S`` coordinates (pairs with ``n >= 2``), ``d = delta / m``."""
    log_term = _log_over(4.0 * counts.shape[-1], delta, m)
    p_hat = counts / n[..., None]
    v = n[..., None] * p_hat * (1.0 - p_hat) / (n[..., None] - 1.0)
    per = np.sqrt(2.0 * v * log_term / n[..., None]) + 7.0 * log_term / (3.0 * (n[..., None] - 1.0))
    return per.sum(axis=-1)


def concentration(counts, delta, method: str = "weissman", unsampled=1.0, n_outcomes: int | None = None) -> np.ndarray:
    """Per-pair TV radii covering the empirical rows' targets jointly with probability ``>= 1 - delta``.

    Parameters
    ----------
    counts : array_like of shape (S, A, S)
        Observed transition counts.
    delta : float in (0, 1)
        Failure probability, shared over the sampled pairs by a union bound.
    method : {"weissman", "bernstein"}
    unsampled : float or array_like of shape (S, A)
        TV bound used where a pair has no draws (capped at 1; 1 is always valid).
    n_outcomes : int, optional
        Number of next states a row may put mass on (default ``S``); fewer,
        when known, gives tighter Weissman radii (Bernstein always takes all
        ``S`` coordinates).

    Returns
    -------
    ndarray of shape (S, A)
        ``rho[s, a]`` in ``[0, 1]``: with probability at least ``1 - delta``,
        ``TV(counts[s, a] / n[s, a], Pt[s, a]) <= rho[s, a]`` on every sampled pair.
    """
    c = check_counts(counts)
    delta = check_delta(delta)
    check_choice(method, METHODS, "method")
    S, A, _ = c.shape
    k = S if n_outcomes is None else _check_outcomes(n_outcomes, S)
    rho = _check_bound(unsampled, (S, A), "unsampled").copy()
    n = c.sum(axis=2)
    sampled = n > 0
    m = int(sampled.sum())
    if m == 0:
        return rho
    if method == "weissman":  # (each of the m sampled pairs at d = delta / m)
        l1 = _weissman_l1(n[sampled], k, delta, m)
    else:
        l1 = np.full(m, 2.0)
        two = n[sampled] >= 2
        l1[two] = _bernstein_l1(c[sampled][two], n[sampled][two], delta, m)
    rho[sampled] = np.minimum(0.5 * l1, 1.0)
    return rho


def _check_outcomes(k, S: int) -> int:
    if isinstance(k, bool) or not isinstance(k, numbers.Integral) or not (1 <= k <= S):
        raise ValueError(f"n_outcomes = {show(k)}; it must be an integer in [1, S] = [1, {S}]")
    return int(k)


def side_bound(info, Ps, P_hat) -> np.ndarray:
    """``sup_{q in C} TV(P_hat[s, a], q)`` bounded from above, for every pair, shape (S, A).

    Parameters
    ----------
    info : side_info.Distance, Moment or Density
    Ps, P_hat : array_like of shape (S, A, S)
        Source kernel and an estimate (any kernel; the bound is about the set ``C``).

    Returns
    -------
    ndarray of shape (S, A), values in [0, 1]
        Distance: ``(||P_hat - Ps||_1 + d) / 2``; density: ``sum_j (c_j - P_hat_j)_+``
        with caps ``c = B Ps``; moment: 1.
    """
    Ps, P_hat = check_kernel(Ps, "Ps"), check_kernel(P_hat, "P_hat")
    info = check_side_info(info, Ps.shape)
    if isinstance(info, Distance):
        bound = 0.5 * (np.abs(P_hat - Ps).sum(axis=2) + info.d)
    elif isinstance(info, Density):
        bound = np.maximum(info.caps(Ps) - P_hat, 0.0).sum(axis=2)
    else:
        bound = np.ones(Ps.shape[:2])
    return np.minimum(bound, 1.0)


def ibe(counts, P_hat, Ps, info, delta, method: str = "weissman") -> np.ndarray:
    """Side-information-aware TV radii for an IBE estimate (see the module docstring for the proof).

    Parameters
    ----------
    counts : array_like of shape (S, A, S)
    P_hat : array_like of shape (S, A, S)
        The estimate built from ``counts`` under ``info``.
    Ps : array_like of shape (S, A, S)
    info : side information (assumed correct: ``Pt`` in its set)
    delta : float in (0, 1)
    method : {"weissman", "bernstein"}

    Returns
    -------
    ndarray of shape (S, A)
        ``min(TV(P_hat, p_emp) + concentration, side_bound)`` on sampled pairs,
        ``side_bound`` elsewhere; with probability at least ``1 - delta`` it
        covers ``TV(P_hat, Pt)`` on every pair.
    """
    side = side_bound(info, Ps, P_hat)
    return np.minimum(data_bound(counts, P_hat, delta, method), side)


def data_bound(counts, P_hat, delta, method: str = "weissman") -> np.ndarray:
    """Bound 1 of the module docstring alone: ``TV(P_hat, p_emp) + concentration``, for any kernel ``P_hat``.

    Needs no side information, so it serves any centre -- the vanilla
    estimates, or the source kernel of a DRO ball -- on the same event (probability
    ``>= 1 - delta``, jointly over pairs) as :func:`concentration`.

    Parameters
    ----------
    counts : array_like of shape (S, A, S)
    P_hat : array_like of shape (S, A, S)
    delta : float in (0, 1)
    method : {"weissman", "bernstein"}

    Returns
    -------
    ndarray of shape (S, A), values in [0, 1]
        1 on unsampled pairs.
    """
    c = check_counts(counts)
    P_hat = check_kernel(P_hat, "P_hat")
    if c.shape != P_hat.shape:
        raise ValueError(f"counts has shape {c.shape}; expected {P_hat.shape} to match the kernels")
    conc = concentration(c, delta, method)
    n = c.sum(axis=2)
    with np.errstate(invalid="ignore", divide="ignore"):
        p_emp = np.where(n[..., None] > 0, c / n[..., None], 0.0)
    to_emp = 0.5 * np.abs(P_hat - p_emp).sum(axis=2)
    return np.minimum(np.where(n > 0, to_emp + conc, 1.0), 1.0)
