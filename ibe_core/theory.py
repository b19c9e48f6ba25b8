r"""Error bounds (paper Thm 4, 5, Cor. 7), Cramér–Rao bounds (Thm 3) and the FIM-trace program (App. E.3).

Value bounds
------------
For any policy ``pi`` and kernels ``P_hat``, ``P`` with the same rewards
``R`` and discount ``gamma``,

.. math::

    \|V^\pi_{\hat P} - V^\pi_P\|_\infty \le
    \frac{\gamma\, \max_{s,a} TV(\hat P_{s,a}, P_{s,a})\, \operatorname{span}(R)}{(1-\gamma)^2}.

Derivation (non-robust).  ``V_hat - V = gamma (P_hat_pi V_hat - P_pi V)
= gamma P_hat_pi (V_hat - V) + gamma (P_hat_pi - P_pi) V``, so
``||V_hat - V|| <= gamma ||V_hat - V|| + gamma max_s |(p_hat - p) . V|``.
Because ``p_hat`` and ``p`` both sum to one, ``(p_hat - p) . V =
(p_hat - p) . (V - c)`` for every constant ``c``; with ``c`` the midpoint
of ``V``'s range, ``|(p_hat - p) . V| <= ||p_hat - p||_1 span(V) / 2 =
TV(p_hat, p) span(V)``.  Every value lies in ``[min R, max R] / (1 - gamma)``,
so ``span(V) <= span(R) / (1 - gamma)``; solving for ``||V_hat - V||`` gives
the bound.

Robust case (TV balls of the same radius ``rho`` around ``P_hat`` and ``P``).
The worst case has the dual form (paper eq. 34) ``sigma_p(V) =
max_tau { p . min(V, tau) - rho (tau - min V) }`` over ``tau`` in
``[min V, max V]`` (the maximiser is where the mass above ``tau`` equals
``rho``), so ``|sigma_p_hat(V) - sigma_p(V)| <= max_tau |(p_hat - p) .
min(V, tau)| <= TV(p_hat, p) span(V)``: moving the centre shifts the worst
case by at most ``TV span(V)``.  ``sigma`` is also 1-Lipschitz in ``V``
(the robust Bellman operator is a ``gamma``-contraction), and robust values
lie in the same range, so the same recursion gives the same bound.

Training error ``| max_pi V^pi_hat - max_pi V^pi |`` is at most that bound
(``|max f - max g| <= max |f - g|``); the evaluation error of the plug-in
policy, ``V^*_P - V^{pi_hat}_P <= (V^{pi*}_P - V^{pi*}_hat) + (V^{pi_hat}_hat -
V^{pi_hat}_P)``, is at most twice it.

How this differs from the paper.  Thm 4/5 and Cor. 7 write ``max TV /
(1 - gamma)^2`` with no reward scale (the paper states no reward range), so
the printed form holds only when ``gamma span(R) <= 1``, i.e. ``span(R) <=
1 / gamma``.  We (i) make the reward range explicit, ``span(R)`` (the
paper's environments pay -100..+50, where the printed form fails), and
(ii) keep the factor ``gamma``: the
paper's own recursion (eq. 37) sums ``gamma^t / (1 - gamma)`` from ``t = 1``,
which is ``gamma / (1 - gamma)^2``, and the last equality there drops the
``gamma``.  With ``span(R) = 1`` our bound is ``gamma`` times the paper's,
hence tighter and still valid.

Cramér–Rao bounds
-----------------
With ``n`` i.i.d. draws from ``p`` (``k`` outcomes) the Fisher information is
``J = n diag(1 / p)`` (Lemma 2).  Under equality constraints with gradient
matrix ``F`` (``k x M``), the constrained CRB is (Marzetta 1993; paper eq. 27)

.. math:: C = J^{-1} - J^{-1} F (F^T J^{-1} F)^{-1} F^T J^{-1}.

``F = 1`` (the simplex) gives ``C_ii = (p_i - p_i^2) / n``.  ``F = [1, s]``
(simplex and a known mean ``E_p[s] = mu``) gives

.. math::

    C_{ii} = \frac{1}{n}\left(p_i - v_i p_i^2\right), \qquad
    v_i = \frac{m_2 - 2\mu s_i + s_i^2}{m_2 - \mu^2}
        = 1 + \frac{(s_i - \mu)^2}{m_2 - \mu^2},

with ``m_2 = sum_i p_i s_i^2``.  *Discrepancy*: Thm 3 prints
``v_i = (m_2 - s_i^2 - mu s_i) / (m_2 - mu^2)``, which contradicts the
paper's own intermediate ``h_ii = m_2 - 2 mu s_i + s_i^2`` (App. B.3, eq. 30)
and the direct evaluation of eq. 27 (it can even be negative, while eq. 8
claims ``v_i >= 1``).  We implement the value that eq. 27 gives, checked
against the matrix formula in the tests.  The claim ``v_i >= 1`` (eq. 8)
holds for it: the moment prior never increases the bound.

FIM-trace program (App. E.3)
----------------------------
``min_{p in simplex} trace J(p) = n sum_j 1 / p_j`` s.t. ``E_p[x^m] <= c_m``,
``m = 1..M``: the least information ``n`` draws can carry when the first
moments are known to be bounded.  Without constraints the minimiser is
uniform, with value ``n k^2``.

References
----------
Marzetta, T. L. (1993). A simple derivation of the constrained multiple
parameter Cramér–Rao bound. *IEEE Trans. Signal Processing* 41(6).
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from ibe_core.checks import (
    ROW_SUM_TOL,
    as_float_array,
    as_reward_table,
    check_choice,
    check_entries,
    check_gamma,
    check_magnitude,
    check_positive_int,
    check_real,
    check_rewards,
)
from ibe_core.kernels import check_kernel, check_kernel_pair, is_sparse, row_sums, shape_of
from ibe_core.limits import (
    MAX_ARRAY_ENTRIES,
    MAX_DRAWS,
    MAX_FIM_CVXPY_SUPPORT,
    MAX_FIM_MOMENTS,
    MAX_FIM_SUPPORT,
    MAX_MAGNITUDE,
    MIN_DRAWS,
)

#: Default support of the App. E.3 program (the paper does not give one).
DEFAULT_SUPPORT = np.linspace(0.0, 1.0, 10)


# --------------------------------------------------------------------------
# Value bounds
# --------------------------------------------------------------------------


def tv_per_pair(P_hat, P) -> np.ndarray:
    """``TV(P_hat[s, a], P[s, a]) = 1/2 ||P_hat[s, a] - P[s, a]||_1`` for every pair.

    Parameters
    ----------
    P_hat, P : array_like of shape (S, A, S), or both CSR of shape (S * A, S)

    Returns
    -------
    ndarray of shape (S, A)
    """
    P_hat, P = check_kernel_pair(P_hat, P, ("P_hat", "P"))
    return tv_per_pair_trusted(P_hat, P)


def tv_per_pair_trusted(P_hat, P) -> np.ndarray:
    """:func:`tv_per_pair` of kernels already validated (of one kind and shape), without checking them again."""
    if is_sparse(P):
        return 0.5 * row_sums(abs(P_hat - P)).reshape(shape_of(P))
    gap = np.subtract(P_hat, P, dtype=np.float64)
    np.abs(gap, out=gap)  # in place: one kernel-sized temporary instead of two (about 3x faster)
    tv = gap.sum(axis=2)
    tv *= 0.5
    return tv


def max_tv(P_hat, P) -> float:
    """``max_{s,a} TV(P_hat[s, a], P[s, a])`` with ``TV = 1/2 L1``.

    Parameters
    ----------
    P_hat, P : array_like of shape (S, A, S), or both CSR of shape (S * A, S)
    """
    return float(tv_per_pair(P_hat, P).max())


def reward_span(R) -> float:
    """``max R - min R`` over all pairs (0 for constant rewards)."""
    return float(np.ptp(as_reward_table(R)))


def training_bound(P_hat, P, gamma, R) -> float:
    """Bound on ``||V^pi_{P_hat} - V^pi_P||_inf`` for every policy, hence on the training error.

    ``gamma * max_tv(P_hat, P) * span(R) / (1 - gamma)^2``; valid for the
    non-robust values and for robust values over TV balls of any common radius.

    Parameters
    ----------
    P_hat, P : array_like of shape (S, A, S), or both CSR of shape (S * A, S)
    gamma : float in [0, 1)
    R : array_like of shape (S, A)
    """
    gamma = check_gamma(gamma)
    P = check_kernel(P, "P")
    R = check_rewards(R, *shape_of(P))
    return training_bound_of(max_tv(P_hat, P), gamma, reward_span(R))


def training_bound_of(largest_tv: float, gamma: float, span: float) -> float:
    """:func:`training_bound` from its pieces: ``max_tv``, a checked ``gamma`` and :func:`reward_span`."""
    return gamma * largest_tv * span / (1.0 - gamma) ** 2


def evaluation_bound(P_hat, P, gamma, R) -> float:
    """Bound on ``||V^*_P - V^{pi_hat}_P||_inf`` for ``pi_hat`` optimal on ``P_hat``: twice :func:`training_bound`."""
    return 2.0 * training_bound(P_hat, P, gamma, R)


# --------------------------------------------------------------------------
# Cramér–Rao bounds
# --------------------------------------------------------------------------


def _check_distribution(p) -> np.ndarray:
    p = as_float_array(p, "p", ndim=1)
    if p.size == 0:
        raise ValueError("p is empty; it needs one probability per outcome")
    if (p < 0).any():
        j = int(np.argmax(p < 0))
        raise ValueError(f"p[{j}] = {p[j]:.6g}; probabilities must be nonnegative")
    if abs(p.sum() - 1.0) > ROW_SUM_TOL:
        raise ValueError(f"p sums to {p.sum():.10g}; a distribution must sum to 1")
    return p


def _check_n(n) -> float:
    """The number of draws: past these limits ``1 / n`` or ``n k**2`` leave float64."""
    return check_real(n, "the number of draws n", MIN_DRAWS, MAX_DRAWS)


def _unit_columns(F: np.ndarray) -> np.ndarray:
    """``F`` with every nonzero column divided by its largest magnitude.

    The CRB depends on ``F`` only through the span of its columns, so this
    changes nothing but keeps ``F^T diag(p) F`` finite for any finite ``F``.
    """
    scale = np.abs(F).max(axis=0)
    return F / np.where(scale > 0, scale, 1.0)


def _projection_factors(p: np.ndarray, F: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``DF = diag(p) F`` and ``G+ = (F^T diag(p) F)^+`` (shapes (k, M) and (M, M)), columns of F scaled."""
    F = _unit_columns(F)
    DF = p[:, None] * F
    return DF, np.linalg.pinv(F.T @ DF, hermitian=True)


def _check_constraints(F, k: int) -> np.ndarray:
    F = as_float_array(F, "F")
    if F.ndim == 1:
        F = F[:, None]
    if F.ndim != 2 or F.shape[0] != k:
        raise ValueError(f"F has shape {F.shape}; expected (k, M) with k = {k}")
    check_entries((F.shape[1], F.shape[1]), "the constraint Gram matrix F^T J^-1 F")
    return F


def constrained_crb(p, n, F) -> np.ndarray:
    """Constrained Cramér–Rao bound, paper eq. 27, for ``n`` draws from ``p``.

    ``C = J^-1 - J^-1 F (F^T J^-1 F)^+ F^T J^-1`` with ``J^-1 = diag(p) / n``.
    Written with ``J^-1`` (finite where ``p_j = 0``) and a pseudo-inverse, so
    a redundant constraint (e.g. a feature constant on the support) is simply
    inactive.  The columns of ``F`` are rescaled first (``C`` depends only on
    their span), so any finite ``F`` gives a finite ``C``.

    Parameters
    ----------
    p : array_like of shape (k,)
        A probability vector; ``k * k`` at most ``limits.MAX_ARRAY_ENTRIES``.
    n : float in [1e-150, 1e150]
    F : array_like of shape (k, M)
        Gradients of the ``M`` equality constraints (column of ones for the simplex).

    Returns
    -------
    ndarray of shape (k, k)
    """
    p = _check_distribution(p)
    n = _check_n(n)
    check_entries((p.size, p.size), "the Cramér–Rao matrix", MAX_ARRAY_ENTRIES)
    DF, G_inv = _projection_factors(p, _check_constraints(F, p.size))
    C = -(DF @ G_inv) @ DF.T
    C[np.diag_indices_from(C)] += p
    return C / n


def cramer_rao_diagonal(p, n, features=None) -> np.ndarray:
    """Diagonal of the CRB for estimating ``p`` from ``n`` draws (paper Thm 3).

    Parameters
    ----------
    p : array_like of shape (k,)
        The true distribution (e.g. ``Pt[s, a]``).
    n : float in [1e-150, 1e150]
        Number of draws.
    features : None, array_like of shape (k,) or (k, M)
        None: the simplex only, ``(p - p^2) / n``.  A scalar feature ``s``
        (shape (k,)): simplex and known mean ``E_p[s]``, the closed form
        ``(p - v p^2) / n`` with ``v_i = 1 + (s_i - mu)^2 / Var_p(s)``
        (see the module docstring for the correction to the paper's printed
        ``v_i``).  Several features (k, M): the diagonal of
        :func:`constrained_crb` with ``F = [1, features]``, computed row by
        row in ``O(k M^2)`` without the ``k x k`` matrix.

    Returns
    -------
    ndarray of shape (k,)
    """
    p = _check_distribution(p)
    n = _check_n(n)
    if features is None:
        return (p - p**2) / n
    s = as_float_array(features, "features")
    if s.shape[0:1] != (p.size,) or s.ndim not in (1, 2):
        raise ValueError(f"features has shape {s.shape}; expected ({p.size},) or ({p.size}, M)")
    if s.ndim == 2:
        DF, G_inv = _projection_factors(p, _check_constraints(np.column_stack([np.ones(p.size), s]), p.size))
        return np.clip((p - ((DF @ G_inv) * DF).sum(axis=1)) / n, 0.0, None)
    s = _unit_columns(s[:, None])[:, 0]  # v is invariant to the scale of s
    mu = p @ s
    var = p @ (s - mu) ** 2
    # A feature constant on the support of p adds nothing to the simplex.
    if var <= 1e-15 * max(1.0, p @ s**2):
        return (p - p**2) / n
    v = 1.0 + (s - mu) ** 2 / var
    # C is positive semidefinite, so p_i v_i <= 1; clip rounding only.
    return np.clip((p - v * p**2) / n, 0.0, None)


# --------------------------------------------------------------------------
# FIM trace (App. E.3)
# --------------------------------------------------------------------------


def fim_trace_unconstrained(n, k: int) -> float:
    """``min_p n sum_j 1/p_j`` over the simplex on ``k`` points: ``n k^2`` (at the uniform ``p``)."""
    n = _check_n(n)
    k = check_positive_int(k, "the number of support points k", MAX_ARRAY_ENTRIES)
    return n * float(k) ** 2


#: A bound set whose most even member has an entry below this is refused (the minimum is past ``n / FIM_MIN_ENTRY``).
FIM_MIN_ENTRY = 1e-9
#: Certificate of the exact dual solver: bound excess and relative duality gap.
_FIM_DUAL_TOL = 1e-10
#: Relative agreement required between the solver's objective and the trace recomputed from its ``p``.
_FIM_RTOL = 1e-6


def fim_trace(n, moments_bound=None, support=None, backend: str = "fast") -> float:
    """Minimum trace of the Fisher information over the simplex, with moment bounds (App. E.3).

    .. math:: \\min_{p \\in \\Delta_k} n \\sum_j 1/p_j \\quad
              \\text{s.t.}\\ \\sum_j p_j x_j^m \\le c_m,\\ m = 1..M

    Parameters
    ----------
    n : float in [1e-150, 1e150]
        Number of draws.
    moments_bound : None or sequence of M floats, M <= limits.MAX_FIM_MOMENTS
        ``c_1..c_M``, bounds on the first ``M`` raw moments; None means no
        prior (the value is then ``n k^2``).
    support : None or array_like of shape (k,), k <= limits.MAX_FIM_SUPPORT (MAX_FIM_CVXPY_SUPPORT with cvxpy)
        The outcomes ``x_j``; default :data:`DEFAULT_SUPPORT`, 10 equally
        spaced points on ``[0, 1]`` (the paper does not say).  Every power
        ``x_j^M`` must be finite and at most ``limits.MAX_MAGNITUDE``.

    Returns
    -------
    float
        The minimum; ``n k^2`` exactly whenever the uniform distribution meets
        the bounds (it is then the unconstrained minimiser), otherwise the
        optimum of the convex program, found exactly through its dual in
        ``M`` variables (:func:`_fim_dual`, certified by its duality gap);
        ``backend="cvxpy"`` solves the primal with a conic solver instead
        (the reference, checked against the trace of the distribution it
        returns).

    Raises
    ------
    ValueError
        If no distribution with every entry at least :data:`FIM_MIN_ENTRY`
        meets the bounds (the trace is then infinite or past ``n / 1e-9``;
        found by a linear program before the conic solve).
    """
    n = _check_n(n)
    check_choice(backend, ("fast", "cvxpy"), "backend")
    x = DEFAULT_SUPPORT if support is None else as_float_array(support, "support", ndim=1)
    if x.size == 0:
        raise ValueError("support is empty; it needs at least one point")
    limit = MAX_FIM_CVXPY_SUPPORT if backend == "cvxpy" else MAX_FIM_SUPPORT
    if x.size > limit:
        raise ValueError(
            f"support has {x.size:,} points; at most {limit:,} are supported with backend={backend!r} "
            "(see ibe_core.limits)"
        )
    c = _check_moments(moments_bound)
    k = x.size
    if c is None or _meets(np.full(k, 1.0 / k), x, c):
        return fim_trace_unconstrained(n, k)
    X = _moment_matrix(x, c.size)
    if not np.all(np.isfinite(X)) or np.abs(X).max() > MAX_MAGNITUDE:
        raise ValueError(
            f"support values up to {np.abs(x).max():.3g} raised to the power {c.size} leave [-{MAX_MAGNITUDE:g}, "
            f"{MAX_MAGNITUDE:g}]; rescale the support"
        )
    if _most_even_entry(X, c) < FIM_MIN_ENTRY:
        raise ValueError(
            f"no distribution on the support [{x.min():g}, {x.max():g}] with {k} points has every entry "
            f"at least {FIM_MIN_ENTRY:g} and meets {_describe_bounds(c)}, so the trace is unbounded; "
            "loosen moments_bound"
        )
    if backend == "cvxpy":
        return _fim_program(n, X, c)
    try:
        value, _ = _fim_dual(X, c)
    except RuntimeError:
        if k > MAX_FIM_CVXPY_SUPPORT:
            raise
        return _fim_program(n, X, c)  # the conic reference, checked, where the dual's certificate failed
    return n * value


def _check_moments(moments_bound):
    if moments_bound is None:
        return None
    c = check_magnitude(as_float_array(moments_bound, "moments_bound", ndim=1), "moments_bound")
    if c.size == 0:
        raise ValueError("moments_bound is empty; give None or at least one bound c_1")
    if c.size > MAX_FIM_MOMENTS:
        raise ValueError(f"moments_bound has {c.size} bounds; at most {MAX_FIM_MOMENTS} moments are supported")
    return c


def _describe_bounds(c: np.ndarray) -> str:
    return ", ".join(f"E[x^{m + 1}] <= {cm:g}" for m, cm in enumerate(c))


def _moment_matrix(x: np.ndarray, M: int) -> np.ndarray:
    """``X[m - 1, j] = x_j^m`` for ``m = 1..M``."""
    with np.errstate(over="ignore"):
        return np.vstack([x ** (m + 1) for m in range(M)])


def _meets(p, x, c) -> bool:
    return bool((_moment_matrix(x, c.size) @ p <= c).all())


def _most_even_entry(X: np.ndarray, c: np.ndarray) -> float:
    """``max t`` such that some ``p`` in the simplex with ``p >= t`` meets ``X p <= c`` (a linear program).

    Written with ``p = t 1 + r``, ``r >= 0``, so the program has ``M + 1``
    rows whatever the support size.
    """
    from scipy.optimize import linprog

    M, k = X.shape
    cost = np.zeros(k + 1)
    cost[-1] = -1.0  # variables (r_1..r_k, t); maximise t
    A_ub = np.hstack([X, X.sum(axis=1, keepdims=True)])  # X r + t X 1 <= c
    A_eq = np.concatenate([np.ones(k), [float(k)]])[None, :]  # sum r + k t = 1
    res = linprog(cost, A_ub=A_ub, b_ub=c, A_eq=A_eq, b_eq=[1.0], bounds=[(0, None)] * k + [(None, None)],
                  method="highs")
    return float(res.x[-1]) if res.status == 0 else -np.inf


def _nu_root(a: np.ndarray) -> tuple[float, np.ndarray]:
    """The ``nu`` with ``sum_j (nu + a_j)^(-1/2) = 1``: Newton from the left on a convex decreasing function.

    The root lies in ``[1 - min a, k^2 - min a]``; started at the left end,
    Newton's iterates increase monotonically to it.  Returns ``nu`` and
    ``w = nu + a`` (computed from ``a - min a``, so no digits are lost when
    ``a`` is large).
    """
    shift = a.min()
    b = a - shift  # >= 0; solve for mu = nu + shift >= 1
    mu = 1.0
    for _ in range(200):
        w = mu + b
        f = np.sum(w**-0.5) - 1.0
        step = f / (0.5 * np.sum(w**-1.5))
        mu += step
        if step <= 1e-15 * mu:
            break
    return mu - shift, mu + b


def _fim_dual(X: np.ndarray, c: np.ndarray, max_iter: int = 500) -> tuple[float, np.ndarray]:
    """``min sum_j 1/p_j`` over the simplex with ``X p <= c``, exactly, through its dual in ``M`` variables.

    For multipliers ``lam >= 0`` of the moment bounds and ``nu`` of the
    simplex, the Lagrangian is minimised by ``p_j = (nu + (X^T lam)_j)^(-1/2)``;
    ``nu`` is fixed by ``sum p = 1`` (:func:`_nu_root`).  The dual
    ``h(lam) = 2 sum sqrt(w) - nu - lam . c`` is concave with gradient
    ``X p - c`` and Hessian ``-1/2 sum_j p_j^3 (X_j - Xbar)(X_j - Xbar)^T``;
    a damped projected Newton ascent with backtracking and a trust region
    maximises it.  At the end ``p`` sums to one, meets every bound (scaled
    to unit size) within ``_FIM_DUAL_TOL``, and the duality gap
    ``lam . (c - X p)`` is below ``_FIM_DUAL_TOL`` of the value: the value is
    the optimum to that relative accuracy.

    Returns
    -------
    (value, p) : float and ndarray of shape (k,)

    Raises
    ------
    RuntimeError
        If the certificate is not reached (never seen; the caller falls back to cvxpy).
    """
    M, k = X.shape
    scale = np.maximum(np.abs(X).max(axis=1), np.abs(c))
    scale = np.where(scale > 0, scale, 1.0)
    X, c = X / scale[:, None], c / scale  # each bound to unit size: the same set, better-conditioned steps
    lam = np.zeros(M)

    def state(lam):
        nu, w = _nu_root(lam @ X)
        p = w**-0.5
        p /= p.sum()  # exact to rounding already; removes the last ulp
        return p, 2.0 * np.sum(np.sqrt(w)) - nu - lam @ c

    p, h = state(lam)
    for _ in range(max_iter):
        g = X @ p - c
        free = (lam > 0) | (g > 0)
        gap = float(lam @ (c - X @ p))
        value = float(np.sum(1.0 / p))
        if (g <= _FIM_DUAL_TOL).all() and abs(gap) <= _FIM_DUAL_TOL * value:
            return value, p
        q = p**3
        Xc = X - (X @ q / q.sum())[:, None]
        H = 0.5 * (Xc * q) @ Xc.T  # minus the Hessian
        d = np.zeros(M)
        Hf = H[np.ix_(free, free)]
        # damped Newton: directions without curvature (collinear moments, tiny supports) become gradient steps
        mu = 1e-9 * np.trace(Hf) + 1e-300
        d[free] = np.linalg.solve(Hf + mu * np.eye(Hf.shape[0]), g[free])
        # trust region: the multipliers may at most triple per step (huge steps along flat directions lose all digits)
        d /= max(1.0, np.abs(d).max() / (1.0 + 2.0 * np.abs(lam).max()))
        t = 1.0
        for _ in range(60):
            lam_new = np.maximum(lam + t * d, 0.0)
            p_new, h_new = state(lam_new)
            if h_new >= h - 1e-15 * abs(h):
                break
            t *= 0.5
        if np.array_equal(lam_new, lam):
            break
        lam, p, h = lam_new, p_new, h_new
    g = X @ p - c
    raise RuntimeError(
        f"the FIM-trace dual stopped short of its certificate (bound excess {max(g.max(), 0.0):.2g}, "
        f"duality gap {lam @ (c - X @ p):.2g} of {np.sum(1.0 / p):.6g})"
    )


def _fim_program(n: float, X: np.ndarray, c: np.ndarray) -> float:
    """Solve the App. E.3 program with cvxpy (CLARABEL, SCS on failure); accept only a checked answer.

    An answer counts when its distribution meets the bounds (within 1e-7
    relative), is strictly positive, and its trace ``n sum 1/p`` equals the
    reported optimum within ``_FIM_RTOL`` (and is at least ``n k^2``).
    """
    import cvxpy as cp

    M, k = X.shape
    p = cp.Variable(k)
    cons = [cp.sum(p) == 1, p >= 0] + ([X @ p <= c] if M else [])
    # the minimiser does not depend on n: solve for n = 1 (well scaled for any n) and multiply
    prob = cp.Problem(cp.Minimize(cp.sum(cp.inv_pos(p))), cons)
    for solver in ("CLARABEL", "SCS"):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # "may be inaccurate": the answer is checked below
            try:
                prob.solve(solver=solver)
            except cp.SolverError:
                continue
        if prob.status in ("optimal", "optimal_inaccurate") and _fim_answer_ok(X, c, p.value, prob.value):
            return n * float(prob.value)
    raise RuntimeError(
        f"the FIM-trace program with {k} support points and bounds {_describe_bounds(c) or 'none'} was not solved to "
        "the required accuracy by CLARABEL or SCS"
    )


def _fim_answer_ok(X: np.ndarray, c: np.ndarray, p, value) -> bool:
    """``p`` meets the bounds, is positive, and its ``sum 1/p`` is the reported value (at least ``k^2``)."""
    if p is None or value is None or not np.all(np.isfinite(p)) or (p <= 0).any():
        return False
    k = p.size
    trace = float(np.sum(1.0 / p))
    feasible = (X @ p <= c + 1e-7 * np.maximum(1.0, np.abs(c))).all() and abs(p.sum() - 1.0) <= 1e-7
    return bool(feasible and abs(trace - value) <= _FIM_RTOL * trace and value >= k * k * (1 - _FIM_RTOL))


# --------------------------------------------------------------------------
# A certified lower bound (Sec. 6)
# --------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class LowerBound:
    """Result of :func:`lower_bound`.

    Attributes
    ----------
    values : ndarray of shape (S,)
        Robust values of the policy on the TV ball around ``P_hat``, minus the
        evaluation tolerance: a lower bound on its target values wherever
        ``TV(Pt, P_hat) <= radius`` on every pair.
    performance : float
        ``values.mean()``, a lower bound on the target performance.
    assumption : bool or None
        Whether ``TV(Pt[s, a], P_hat[s, a]) <= radius[s, a]`` on every pair
        (``None`` when ``Pt`` is not given).
    target : ndarray of shape (S,) or None
        The policy's exact values on ``Pt`` (``None`` without ``Pt``).
    """

    values: np.ndarray
    performance: float
    assumption: bool | None
    target: np.ndarray | None


def lower_bound(policy, P_hat, R, gamma, radius, Pt=None, tol: float = 1e-10) -> LowerBound:
    """The Sec. 6 guarantee: robust value on the ball around ``P_hat`` lower-bounds the target value.

    If ``TV(Pt[s, a], P_hat[s, a]) <= radius[s, a]`` on every pair, ``Pt``
    lies in the (s, a)-rectangular TV set around ``P_hat``, and the robust
    value -- a minimum over that set -- is at most the value under ``Pt``,
    state by state.  The robust evaluation is certified to ``tol``, which is
    subtracted.  A radius from :mod:`ibe_core.radius` makes the assumption
    hold with probability at least ``1 - delta``.

    Parameters
    ----------
    policy : array_like of shape (S,) int, or (S, A) probabilities
        Typically the plug-in policy planned on ``P_hat``.
    P_hat : array_like of shape (S, A, S), or CSR of shape (S * A, S)
    R : array_like of shape (S, A)
    gamma : float in [0, 1)
    radius : float or array_like of shape (S, A)
        TV radius.
    Pt : array_like of shape (S, A, S), or CSR of shape (S * A, S) (the kind of ``P_hat``), optional
        The true target, when known: the assumption is then checked and the
        target values reported.
    tol : float > 0

    Returns
    -------
    LowerBound
    """
    from ibe_core import planning

    values = planning.evaluate(policy, P_hat, R, gamma, radius=radius, tol=tol) - tol
    assumption = target = None
    if Pt is not None:
        P_hat, Pt = check_kernel_pair(P_hat, Pt, ("P_hat", "Pt"))  # (P_hat passed above: a refusal names Pt)
        S, A = shape_of(P_hat)
        rho = np.broadcast_to(np.asarray(radius, dtype=float), (S, A))
        assumption = bool((tv_per_pair_trusted(Pt, P_hat) <= rho + 1e-12).all())
        target = planning.evaluate(policy, Pt, R, gamma)
    return LowerBound(values, float(values.mean()), assumption, target)


#: Uncertainty sets and the TV radius of a ball that contains each (see :func:`tv_radius`).
TV_CONTAINMENT = {
    "tv": "the set itself",
    "kl": "Pinsker: TV(q, p) <= sqrt(KL(q || p) / 2)",
    "chi2": "Cauchy-Schwarz: TV(q, p) <= sqrt(chi2(q || p)) / 2",
}


def tv_radius(radius, uncertainty: str = "tv"):
    r"""TV radius of a ball containing the ``uncertainty`` ball of ``radius`` around the same row.

    The value bounds above and :func:`lower_bound` are stated for TV balls.
    A KL ball of radius ``r`` lies in the TV ball of radius ``sqrt(r / 2)``
    (Pinsker) and a chi-square ball in the TV ball of radius ``sqrt(r) / 2``
    (Cauchy--Schwarz, ``sum |q - p| = sum (|q - p| / sqrt p) sqrt p <=
    sqrt(chi2)``), so the TV form applies to them with that radius: for
    instance, a robust value over the KL ball is at least the robust value
    over the TV ball of radius ``sqrt(r / 2)``, and if ``KL(Pt || P_hat) <=
    r`` on every pair then ``TV(Pt, P_hat) <= sqrt(r / 2)`` there.

    Parameters
    ----------
    radius : float or ndarray, nonnegative
    uncertainty : {"tv", "kl", "chi2"}

    Returns
    -------
    float or ndarray
        The TV radius, capped at 1 (the whole simplex).
    """
    if uncertainty not in TV_CONTAINMENT:
        raise ValueError(f"Unknown uncertainty {uncertainty!r}; allowed: {', '.join(TV_CONTAINMENT)}")
    r = as_float_array(radius, "radius")
    if (r < 0).any():
        raise ValueError("radius has a negative entry; a radius must be nonnegative")
    tv = {"tv": r, "kl": np.sqrt(r / 2.0), "chi2": np.sqrt(r) / 2.0}[uncertainty]
    out = np.minimum(tv, 1.0)
    return float(out) if out.ndim == 0 else out
