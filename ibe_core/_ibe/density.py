"""Density IBE: ``max Σ_j n_j log p_j`` over the simplex subject to ``0 <= p_j <= c_j = B_j q_j``.

Water-filling solution (one row per pair, all rows at once).  With ``O`` the
observed states that may carry mass (``n_j > 0`` and ``c_j > 0``), the KKT
conditions give ``p_j = min(c_j, n_j / ν)`` on ``O`` for the unique ``ν > 0``
with ``Σ_O min(c_j, n_j/ν) = 1`` — states with a large ratio ``n_j / c_j``
sit at their cap — and ``p_j = 0`` elsewhere.  Sorting the ratios gives
``ν`` exactly: if the ``k`` largest ratios are capped,
``ν = (N − N_k) / (1 − C_k)`` (``N_k``, ``C_k`` the counts and caps of those
``k``), and the right ``k`` is the largest one whose breakpoint value
``C_k + (N − N_k) / ρ_(k)`` is at most 1.

Rules where the program leaves a choice
---------------------------------------
- Observed states with cap 0 cannot carry mass: their samples contradict the
  side information and are left out of the likelihood (``p_j = 0``).
- If the observed caps cannot hold all the mass (``C_O = Σ_O c_j <= 1``), every
  observed state sits at its cap and the rest, ``1 − C_O``, goes to the other
  states; any split within their caps is optimal, and we split it in
  proportion to capacity, ``p_j = c_j (1 − C_O) / C_U`` (for a global bound:
  in proportion to the source).
- A total capacity within the feasibility tolerance below 1 is accepted: the
  answer is then ``c / Σ c`` (the caps are exceeded by at most that tolerance).
"""
from __future__ import annotations

import numpy as np

from ibe_core._ibe.support import Support


def solve_density(n: np.ndarray, q: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Exact density-IBE rows.

    Parameters
    ----------
    n : ndarray of shape (P, S)
        Counts per row (each row with at least one count).
    q : ndarray of shape (P, S)
        Source rows.
    B : ndarray of shape (P,) or (P, S)
        Ratio bounds: one per row (global) or one per entry (local).  The caps
        ``B · q`` sum to at least ``1 − tol`` in every row.

    Returns
    -------
    ndarray of shape (P, S)
        Stochastic rows with ``p <= B · q`` (within the tolerance above).
    """
    local = B.ndim == 2
    sup = Support.of(n > 0)
    caps_obs = sup.gather(B * q if local else q) * (1.0 if local else B[:, None])
    n_obs = np.where(caps_obs > 0, sup.gather(n), 0.0)
    cap_obs = caps_obs.sum(axis=1)
    cap_all = (B * q).sum(axis=1) if local else B * q.sum(axis=1)

    fill = cap_obs > 1.0
    p = np.zeros_like(q)
    if fill.any():
        rows = np.flatnonzero(fill)
        values = _water_fill(n_obs[rows], caps_obs[rows])
        p[rows] = Support(sup.idx[rows], sup.valid[rows]).scatter(np.zeros((rows.size, q.shape[1])), values)
    rest = ~fill
    if rest.any():
        rows = np.flatnonzero(rest)
        caps = B[rows] * q[rows] if local else B[rows, None] * q[rows]
        p[rows] = _fill_unobserved(Support(sup.idx[rows], sup.valid[rows]), caps, cap_obs[rows], cap_all[rows])
    return p


def _water_fill(n: np.ndarray, c: np.ndarray) -> np.ndarray:
    """``p_j = min(c_j, n_j/ν)`` with ``Σ p = 1`` on packed observed states; the caps exceed 1."""
    ratio = np.full_like(n, -np.inf)
    np.divide(n, c, out=ratio, where=n > 0)
    order = np.argsort(-ratio, axis=1, kind="stable")
    r_sorted = np.take_along_axis(ratio, order, axis=1)
    # the counts after the k-th largest ratio, summed from the end (not N - N_k: with a count near 2**53,
    # N and N_k round differently and their difference can be 0 while counts remain)
    tail = np.cumsum(np.take_along_axis(n, order, axis=1)[:, ::-1], axis=1)[:, ::-1]
    after = np.zeros_like(tail)
    after[:, :-1] = tail[:, 1:]
    C_k = np.cumsum(np.take_along_axis(np.where(n > 0, c, 0.0), order, axis=1), axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        level = C_k + after / r_sorted
    # h(ν) = Σ min(c, n/ν) is nonincreasing in ν, so its value at the k-th
    # largest ratio grows with k; capped = the k largest with h(ρ_(k)) <= 1.
    k = np.where(r_sorted > 0, level <= 1.0, False).sum(axis=1)
    rows = np.arange(n.shape[0])
    last = np.maximum(k - 1, 0)
    N_rest = np.where(k > 0, after[rows, last], tail[:, 0])
    C_cap = np.where(k > 0, C_k[rows, last], 0.0)
    # with every observed state capped (caps summing to 1 up to rounding) no state is left for ν
    nu = np.full(n.shape[0], np.inf)
    np.divide(N_rest, 1.0 - C_cap, out=nu, where=(1.0 - C_cap) > 0)
    capped = np.empty(n.shape, dtype=bool)
    np.put_along_axis(capped, order, np.arange(n.shape[1])[None, :] < k[:, None], axis=1)
    return np.where(capped, c, n / nu[:, None])


def _fill_unobserved(sup: Support, caps: np.ndarray, cap_obs: np.ndarray, cap_all: np.ndarray) -> np.ndarray:
    """Observed states at their caps, the rest of the mass spread over the others in proportion to capacity.

    A total capacity below 1 (within tolerance) gives ``c / Σ c``.
    """
    cap_rest = cap_all - cap_obs
    short = cap_all >= 1.0
    share = np.where(short, 0.0, 1.0 / np.maximum(cap_all, 1e-300))
    np.divide(1.0 - cap_obs, cap_rest, out=share, where=short & (cap_rest > 0))
    p = caps * share[:, None]
    observed_caps = np.take_along_axis(caps, sup.idx, axis=1)
    scale_obs = np.where(short, 1.0, share)[:, None]
    return sup.scatter(p, observed_caps * scale_obs)
