"""The paper's baselines (Section 5): model-free learners and planners around the source.

Every baseline returns a deterministic policy ``(S,)`` that is then judged on
the true target exactly like the IBE policies.

Model-free learners, trained on sampled transitions ``(s, a, s')`` with the
known reward table ``R[s, a]``:

- :func:`q_learning` -- offline tabular Q-learning on the target transitions
  only.  ``passes`` sweeps over the data set, each in a fresh random order;
  the ``k``-th update of pair ``(s, a)`` (counted over all passes) uses the
  rescaled linear step size ``alpha_k = (H + 1) / (H + k)`` with horizon
  ``H = 1 / (1 - gamma)`` (Jin et al., 2018): the first visit sets
  ``Q(s, a)`` to its target, and the weights decay slowly enough for values
  to propagate over the horizon (``1/k`` averaging would need exponentially
  many passes in ``H``).  ``Q`` starts at 0.
- :func:`fqi` -- fitted Q-iteration (Ernst et al., 2005) with extremely
  randomised trees (scikit-learn's ``ExtraTreesRegressor``) on the inputs
  ``[phi(s), onehot(a)]``; ``Q_0 = 0`` and
  ``Q_{k+1} = fit({(s, a) -> R[s, a] + gamma max_a' Q_k(s', a')})``.
- :func:`iwfqi` -- importance-weighted FQI (Tirinzoni et al., 2018): the same
  regression on target *and* source transitions, each source transition
  weighted by the true density ratio ``Pt[s, a, s'] / Ps[s, a, s']`` (the
  paper uses the true weights, the best case for the method).
- :func:`iwfqi_select` -- the paper's description of IWFQI (Sec. 5): the
  weights *select* source transitions (:func:`select_source`: weight at
  least a threshold, default 1, an interpretation), which then enter the
  regression with weight 1 beside the target transitions.

Why the regression runs on one row per observed pair
----------------------------------------------------
The inputs of FQI depend on ``(s, a)`` only, so rows of one pair can never be
separated by a split.  For squared loss the weighted sum of squares of a node
splits into a between-pair part and a within-pair part, and the within-pair
part is the same for every candidate split; the leaf values are weighted
means.  Replacing the rows of a pair by one row carrying their weighted mean
target and their total weight therefore leaves the split ranking and the
leaf values unchanged, while the cost no longer grows with ``n``.

Where the forests are needed, and how they are grown
----------------------------------------------------
With ``min_samples_leaf=1`` a fully grown tree splits every node whose
(distinct) inputs carry different targets, so it returns each training
target at its own input, and so does the mean of such trees: at an observed
pair every fitted backup is the empirical Bellman backup
``R[s, a] + gamma P_hat[s, a] max_a' Q(., a')``, whatever the trees'
randomness.  The forests matter only at the pairs no transition reached, where
they interpolate from the inputs' neighbours.  Hence

- every pair observed: the backups are computed as such
  (:func:`_interpolating_backups`), no forest at all;
- otherwise (``backend="fast"``, the default): the trees of
  :mod:`ibe_core._extra_trees`, scikit-learn's extra-trees algorithm compiled
  and grown only along the paths of the unobserved pairs' inputs, one
  compiled call per backup (every pair is asked when ``min_samples_leaf``
  > 1).  They draw their own random numbers, so they agree with
  scikit-learn's forests in distribution, not tree by tree;
  ``bench/bench_fqi.py`` checks that the sweeps' FQI and IWFQI curves do not
  move beyond Monte-Carlo noise and measures the speed-up;
- ``backend="pairs"``: scikit-learn's ``ExtraTreesRegressor`` on one row per
  observed pair (the earlier default, the reference for the fast path);
- ``backend="rows"``: scikit-learn on every transition -- the
  obviously-correct twin of the pair rows; with ``min_samples_leaf=1`` all
  three give the same ``Q`` on observed pairs (tests compare them).

``min_samples_leaf`` counts distinct pairs under ``"fast"`` and ``"pairs"``
and transitions under ``"rows"``; the default 1 makes them agree.

Planners around the source (no target samples):

- :func:`dro_policy` -- TV-robust value iteration around the *source* kernel
  with radius ``R`` (DRO).
- :func:`over_conservative_radius` / :func:`over_conservative_dro_policy` --
  the same with the per-pair radius ``R + TV(Ps[s, a], Pt[s, a])``, large
  enough that every ball contains the target (Section 5.3).
- :func:`source_optimal_policy`, :func:`target_optimal_policy` -- the
  (robust) optimum of the source / target kernel; the floor and ceiling lines
  of the figures.

"Vanilla + source prior" is the estimator ``estimation.estimate(counts, Ps,
None, prior="source")`` (method ``"vanilla_source"``), planned like the IBE
estimates, so it needs no function here.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ibe_core import planning
from ibe_core._ties import break_ties, check_ties, relative_tolerance
from ibe_core.checks import (
    as_float_array,
    as_index_array,
    as_reward_table,
    check_choice,
    check_entries,
    check_gamma,
    check_kernel_pair,
    check_positive_int,
    check_radius,
    check_real,
    check_rng,
)
from ibe_core.limits import MAX_ACTIONS, MAX_BASELINE_STEPS, MAX_SAMPLES, MAX_STATES
from ibe_core.theory import tv_per_pair

FQI_BACKENDS = ("fast", "pairs", "rows")


@dataclass(frozen=True)
class QLearningConfig:
    """Hyper-parameters of offline Q-learning.

    Parameters
    ----------
    passes : int
        Sweeps over the data set (each in a fresh random order); the step
        size of the k-th update of a pair is ``(H + 1) / (H + k)``,
        ``H = 1 / (1 - gamma)``.
    """

    passes: int = 20

    def __post_init__(self) -> None:
        check_positive_int(self.passes, "passes", MAX_BASELINE_STEPS)


@dataclass(frozen=True)
class FQIConfig:
    """Hyper-parameters of (importance-weighted) fitted Q-iteration.

    Parameters
    ----------
    n_estimators : int
        Trees per regression.
    iterations : int
        Fitted Bellman backups ``K`` (default 20: with ``gamma = 0.9`` the
        truncated horizon weighs ``gamma**20 ~ 0.12``; on the toy-text
        environments the policies' target performance no longer changed
        between K = 20, 30 and 40).  Each backup fits one forest, so the
        cost is ``iterations * n_estimators`` trees whenever some pair is
        unobserved (about 1 ms each with scikit-learn on the toy worlds,
        0.1-0.3 ms with the fast backend).
    min_samples_leaf : int
        Minimum rows per leaf (rows are observed pairs under
        ``backend="fast"`` and ``"pairs"``; see the module docstring).
    backend : {"fast", "pairs", "rows"}
        Compiled trees grown where the unobserved pairs need them (default),
        scikit-learn on one row per observed pair, or scikit-learn on one
        row per transition (the twins; see the module docstring).
    """

    n_estimators: int = 30
    iterations: int = 20
    min_samples_leaf: int = 1
    backend: str = "fast"

    def __post_init__(self) -> None:
        check_positive_int(self.n_estimators, "n_estimators", MAX_BASELINE_STEPS)
        check_positive_int(self.iterations, "iterations", MAX_BASELINE_STEPS)
        check_positive_int(self.min_samples_leaf, "min_samples_leaf", MAX_SAMPLES)
        check_choice(self.backend, FQI_BACKENDS, "FQI backend")


def check_transitions(transitions, n_states: int, n_actions: int, name: str = "transitions"):
    """Validate sampled transitions (an object with int arrays ``s, a, s_next``).

    Returns
    -------
    (s, a, s_next) : three int64 arrays of shape (n,)
    """
    n_states = check_positive_int(n_states, "n_states")
    n_actions = check_positive_int(n_actions, "n_actions")
    try:
        arrays = [np.asarray(getattr(transitions, f)) for f in ("s", "a", "s_next")]
    except AttributeError:
        raise ValueError(
            f"{name} must have integer arrays s, a and s_next (e.g. sampling.Transitions), "
            f"got {type(transitions).__name__}"
        ) from None
    out = []
    for field, arr, bound in zip(("s", "a", "s_next"), arrays, (n_states, n_actions, n_states)):
        arr = as_index_array(arr, f"{name}.{field}")
        if arr.size and (arr.min() < 0 or arr.max() >= bound):
            i = int(np.argwhere((arr < 0) | (arr >= bound))[0, 0])
            raise ValueError(f"{name}.{field}[{i}] = {arr[i]}; it must lie in [0, {bound})")
        out.append(arr)
    if not (len(out[0]) == len(out[1]) == len(out[2])):
        raise ValueError(
            f"{name}.s, .a, .s_next have lengths {len(out[0])}, {len(out[1])}, {len(out[2])}; they must match"
        )
    return tuple(out)


def greedy_policy(Q: np.ndarray, ties: str = "first", rng=None) -> np.ndarray:
    """``argmax_a Q[s, a]`` per state -> (S,) int64.

    ``ties="first"`` takes the first maximiser; ``"random"`` picks uniformly,
    from ``rng``, among the actions within ``1e-9 (1 + max |Q|)`` of the best
    (see :mod:`ibe_core._ties`).
    """
    ties, rng = check_ties(ties, rng)
    Q = as_reward_table(Q, "Q")
    return break_ties(Q, np.argmax(Q, axis=1), ties, rng, relative_tolerance(Q))


# --------------------------------------------------------------------------- Q-learning


def q_learning_values(transitions, R, gamma, rng, config: QLearningConfig = QLearningConfig()) -> np.ndarray:
    """Offline Q-learning on a fixed batch of transitions.

    Parameters
    ----------
    transitions : sampling.Transitions
        Target transitions ``s, a, s_next``, each (n,).
    R : ndarray of shape (S, A)
    gamma : float in [0, 1)
    rng : numpy.random.Generator
        Orders the passes.
    config : QLearningConfig

    Returns
    -------
    ndarray of shape (S, A)
        ``Q``; pairs never seen keep 0.
    """
    R = as_reward_table(R)
    S, A = R.shape
    gamma = check_gamma(gamma)
    rng = check_rng(rng)
    _check_config(config, QLearningConfig)
    s, a, s_next = check_transitions(transitions, S, A)
    # Plain Python lists: a sequential update loop on scalars is several times
    # faster on lists than on numpy element access.
    Q = [[0.0] * A for _ in range(S)]
    visits = [[0] * A for _ in range(S)]
    rewards = R.tolist()
    sl, al, tl = s.tolist(), a.tolist(), s_next.tolist()
    H = 1.0 / (1.0 - gamma)
    for _ in range(config.passes):
        for i in rng.permutation(len(sl)).tolist():
            si, ai = sl[i], al[i]
            k = visits[si][ai] + 1
            visits[si][ai] = k
            q = Q[si]
            q[ai] += (H + 1.0) / (H + k) * (rewards[si][ai] + gamma * max(Q[tl[i]]) - q[ai])
    return np.array(Q, dtype=np.float64).reshape(S, A)


def q_learning(transitions, R, gamma, rng, config: QLearningConfig = QLearningConfig(),
               ties: str = "first", tie_rng=None) -> np.ndarray:
    """Greedy policy of :func:`q_learning_values` -> (S,) int64 (ties as in :func:`greedy_policy`, from ``tie_rng``)."""
    check_ties(ties, tie_rng)
    return greedy_policy(q_learning_values(transitions, R, gamma, rng, config), ties, tie_rng)


# --------------------------------------------------------------------------- FQI / IWFQI


def pair_inputs(features, n_actions: int) -> np.ndarray:
    """Regression inputs for every pair, row ``s * A + a`` = ``[phi(s), onehot(a)]``.

    Parameters
    ----------
    features : ndarray of shape (S, M)
        State features.  If two states share a feature row the trees could not
        tell them apart, so the state index is appended as one more column.
    n_actions : int

    Returns
    -------
    ndarray of shape (S * A, M' + A)
    """
    phi = as_float_array(features, "features", ndim=2)
    n_actions = check_positive_int(n_actions, "n_actions", MAX_ACTIONS)
    S = phi.shape[0]
    if S == 0:
        raise ValueError(f"features has shape {phi.shape}; it needs one row per state")
    if S > MAX_STATES:
        raise ValueError(f"features has {S:,} rows (states); at most {MAX_STATES:,} are supported")
    check_entries((S * n_actions, phi.shape[1] + 1 + n_actions), "the regression inputs (S * A, M + 1 + A)")
    if np.unique(phi, axis=0).shape[0] < S:
        phi = np.hstack([phi, np.arange(S, dtype=np.float64)[:, None]])
    onehot = np.eye(n_actions)
    return np.hstack([np.repeat(phi, n_actions, axis=0), np.tile(onehot, (S, 1))])


def importance_weights(transitions, Ps, Pt) -> np.ndarray:
    """True density ratios ``Pt[s, a, s'] / Ps[s, a, s']`` of source transitions.

    Parameters
    ----------
    transitions : sampling.Transitions
        Transitions drawn from the source kernel.
    Ps, Pt : ndarray of shape (S, A, S)

    Returns
    -------
    ndarray of shape (n,)
    """
    Ps, Pt = check_kernel_pair(Ps, Pt)
    s, a, s_next = check_transitions(transitions, Ps.shape[0], Ps.shape[1], "source transitions")
    ps = Ps[s, a, s_next]
    if (ps <= 0).any():
        i = int(np.argwhere(ps <= 0)[0, 0])
        raise ValueError(
            f"source transition {i} ({s[i]}, {a[i]}) -> {s_next[i]} has Ps = 0; "
            "source transitions must be possible under Ps"
        )
    return Pt[s, a, s_next] / ps


def _fit_forest(X, y, w, config: FQIConfig, seed: int):
    from sklearn.ensemble import ExtraTreesRegressor  # heavy import, only when fitting

    forest = ExtraTreesRegressor(
        n_estimators=config.n_estimators,
        min_samples_leaf=config.min_samples_leaf,
        random_state=seed,
        n_jobs=1,
    )
    return forest.fit(X, y, sample_weight=w)


def fitted_q_values(s, a, s_next, weights, R, gamma, features, rng, config: FQIConfig = FQIConfig()) -> np.ndarray:
    """Weighted fitted Q-iteration on validated transition arrays.

    Parameters
    ----------
    s, a, s_next : int ndarrays of shape (n,)
    weights : ndarray of shape (n,)
        Nonnegative regression weight of each transition.
    R : ndarray of shape (S, A)
    gamma : float
    features : ndarray of shape (S, M)
    rng : numpy.random.Generator
        Seeds the forest of every iteration.
    config : FQIConfig

    Returns
    -------
    ndarray of shape (S, A)
        ``Q_K`` predicted at every pair (0 everywhere if no transition has
        positive weight).
    """
    S, A = R.shape
    X_all = pair_inputs(features, A)
    keep = weights > 0
    s, a, s_next, weights = s[keep], a[keep], s_next[keep], weights[keep]
    Q = np.zeros((S, A))
    if s.size == 0:
        return Q
    if config.backend != "rows":
        pair = s * A + a
        groups, inverse = np.unique(pair, return_inverse=True)
        # W[g, s'] = total weight of transitions of group g landing in s'
        W = np.zeros((groups.size, S))
        np.add.at(W, (inverse, s_next), weights)
        w_group = W.sum(axis=1)
        X, r = X_all[groups], R.reshape(-1)[groups]
    else:
        X, r = X_all[s * A + a], R[s, a]
    seeds = rng.integers(0, 2**31 - 1, size=config.iterations)
    if config.backend != "rows" and groups.size == S * A and config.min_samples_leaf == 1:
        return _interpolating_backups(W / w_group[:, None], R, gamma, config.iterations)
    if config.backend == "fast":
        return _grown_where_asked(X_all, groups, W, w_group, r, gamma, seeds, config)
    for k in range(config.iterations):
        v_next = Q.max(axis=1)
        if config.backend != "rows":
            y, w = r + gamma * (W @ v_next) / w_group, w_group
        else:
            y, w = r + gamma * v_next[s_next], weights
        Q = _fit_forest(X, y, w, config, int(seeds[k])).predict(X_all).reshape(S, A)
    return Q


def _grown_where_asked(X_all, groups, W, w_group, r, gamma, seeds, config: FQIConfig) -> np.ndarray:
    """FQI's backups with :func:`ibe_core._extra_trees.forest_predict` (``backend="fast"``).

    With ``min_samples_leaf=1`` a fully grown tree returns every training
    target at its own input (see :func:`_interpolating_backups`), so the
    forest is asked only about the unobserved pairs; otherwise about all.

    Parameters
    ----------
    X_all : ndarray of shape (S * A, F)
        Inputs of every pair.
    groups : int ndarray of shape (g,)
        The observed pairs (rows ``s * A + a``), sorted.
    W : ndarray of shape (g, S)
        Weight of the observed transitions of each pair landing in each state.
    w_group, r : ndarrays of shape (g,)
        Total weight and reward of each observed pair.
    gamma : float
    seeds : int ndarray of shape (iterations,)
        One forest seed per backup.
    config : FQIConfig

    Returns
    -------
    ndarray of shape (S, A)
    """
    from ibe_core._extra_trees import forest_predict  # compiled on first use

    SA = X_all.shape[0]
    interpolated = config.min_samples_leaf == 1
    asked = np.setdiff1d(np.arange(SA), groups) if interpolated else np.arange(SA)
    X, X_asked = X_all[groups], X_all[asked]
    q = np.zeros(SA)
    n_states = W.shape[1]
    for seed in seeds:
        y = r + gamma * (W @ q.reshape(n_states, -1).max(axis=1)) / w_group
        if interpolated:
            q[groups] = y
        q[asked] = forest_predict(X, y, w_group, X_asked, config.n_estimators, int(seed), config.min_samples_leaf)
    return q.reshape(n_states, -1)


def _interpolating_backups(P_hat: np.ndarray, R: np.ndarray, gamma: float, iterations: int) -> np.ndarray:
    """FQI when every pair is observed and leaves may hold one row.

    A fully grown tree (``min_samples_leaf=1``) splits every node holding
    distinct inputs with different targets, so it reproduces its training
    targets exactly at the training inputs, and so does the mean of such
    trees.  With one row per pair covering all ``S * A`` pairs, the forest's
    prediction at every pair is the regression target itself, whatever the
    trees' randomness, and each fitted backup is the empirical Bellman backup
    ``Q <- R + gamma P_hat max_a Q``.

    Parameters
    ----------
    P_hat : ndarray of shape (S * A, S)
        Weighted empirical next-state distribution of every pair (row ``s * A + a``).
    R : ndarray of shape (S, A)
    gamma : float
    iterations : int

    Returns
    -------
    ndarray of shape (S, A)
    """
    S, A = R.shape
    Q = np.zeros((S, A))
    r = R.reshape(-1)
    for _ in range(iterations):
        Q = (r + gamma * (P_hat @ Q.max(axis=1))).reshape(S, A)
    return Q


def _check_config(config, kind: type) -> None:
    if not isinstance(config, kind):
        raise ValueError(f"config must be a baselines.{kind.__name__}, got {type(config).__name__}")


def _check_learning_inputs(R, gamma, features, rng, config=FQIConfig()):
    _check_config(config, FQIConfig)
    R = as_reward_table(R)
    gamma = check_gamma(gamma)
    rng = check_rng(rng)
    phi = as_float_array(features, "features", ndim=2)
    if phi.shape[0] != R.shape[0]:
        raise ValueError(f"features has {phi.shape[0]} rows but R has {R.shape[0]} states; they must match")
    return R, gamma, phi, rng


def fqi_values(transitions, R, gamma, features, rng, config: FQIConfig = FQIConfig()) -> np.ndarray:
    """FQI on target transitions only -> ``Q`` of shape (S, A).

    Parameters
    ----------
    transitions : sampling.Transitions
    R : ndarray of shape (S, A)
    gamma : float in [0, 1)
    features : ndarray of shape (S, M)
    rng : numpy.random.Generator
    config : FQIConfig
    """
    R, gamma, phi, rng = _check_learning_inputs(R, gamma, features, rng, config)
    s, a, s_next = check_transitions(transitions, *R.shape)
    return fitted_q_values(s, a, s_next, np.ones(s.size), R, gamma, phi, rng, config)


def fqi(transitions, R, gamma, features, rng, config: FQIConfig = FQIConfig(),
        ties: str = "first", tie_rng=None) -> np.ndarray:
    """Greedy policy of :func:`fqi_values` -> (S,) int64 (ties as in :func:`greedy_policy`, from ``tie_rng``)."""
    check_ties(ties, tie_rng)
    return greedy_policy(fqi_values(transitions, R, gamma, features, rng, config), ties, tie_rng)


def iwfqi_values(
    target_transitions, source_transitions, Ps, Pt, R, gamma, features, rng, config: FQIConfig = FQIConfig()
) -> np.ndarray:
    """Importance-weighted FQI on target and source transitions -> ``Q`` (S, A).

    Target transitions get weight 1; a source transition ``(s, a, s')`` gets
    ``Pt[s, a, s'] / Ps[s, a, s']`` (:func:`importance_weights`).  Both sets
    draw their pairs uniformly, so the ratio of the joint densities is the
    ratio of the kernels.

    Parameters
    ----------
    target_transitions, source_transitions : sampling.Transitions
    Ps, Pt : ndarray of shape (S, A, S)
    R : ndarray of shape (S, A)
    gamma : float in [0, 1)
    features : ndarray of shape (S, M)
    rng : numpy.random.Generator
    config : FQIConfig
    """
    R, gamma, phi, rng = _check_learning_inputs(R, gamma, features, rng, config)
    w_source = importance_weights(source_transitions, Ps, Pt)
    if Ps.shape[:2] != R.shape:
        raise ValueError(f"Ps has shape {np.shape(Ps)} but R has {R.shape}; expected (S, A, S) with (S, A) = R.shape")
    st, at, tt = check_transitions(target_transitions, *R.shape)
    ss, as_, ts = check_transitions(source_transitions, *R.shape, "source transitions")
    s = np.concatenate([st, ss])
    a = np.concatenate([at, as_])
    s_next = np.concatenate([tt, ts])
    weights = np.concatenate([np.ones(st.size), w_source])
    return fitted_q_values(s, a, s_next, weights, R, gamma, phi, rng, config)


def iwfqi(
    target_transitions, source_transitions, Ps, Pt, R, gamma, features, rng, config: FQIConfig = FQIConfig(),
    ties: str = "first", tie_rng=None,
) -> np.ndarray:
    """Greedy policy of :func:`iwfqi_values` -> (S,) int64 (ties as in :func:`greedy_policy`, from ``tie_rng``)."""
    check_ties(ties, tie_rng)
    Q = iwfqi_values(target_transitions, source_transitions, Ps, Pt, R, gamma, features, rng, config)
    return greedy_policy(Q, ties, tie_rng)


#: Default importance-weight threshold of :func:`select_source` (an interpretation; the paper gives none).
SELECT_THRESHOLD = 1.0


def select_source(source_transitions, Ps, Pt, threshold: float = SELECT_THRESHOLD) -> np.ndarray:
    """Which source transitions IWFQI-select keeps: importance weight ``Pt / Ps >= threshold``.

    The paper (Sec. 5) uses the weights "to select the most important source
    domain samples" and names no rule; the rule here is an interpretation:
    keep a source transition ``(s, a, s')`` when the target makes it at
    least ``threshold`` times as likely as the source does (default 1: the
    next states the target favours).  Selection is exact and deterministic:
    no draw, ties (weight equal to the threshold) are kept.

    Parameters
    ----------
    source_transitions : sampling.Transitions
        Transitions drawn from ``Ps``.
    Ps, Pt : ndarray of shape (S, A, S)
    threshold : float >= 0

    Returns
    -------
    ndarray of shape (n,), bool
    """
    threshold = check_real(threshold, "threshold", 0.0, 1e12)
    return importance_weights(source_transitions, Ps, Pt) >= threshold


def iwfqi_select_values(
    target_transitions, source_transitions, Ps, Pt, R, gamma, features, rng, config: FQIConfig = FQIConfig(),
    threshold: float = SELECT_THRESHOLD,
) -> np.ndarray:
    """FQI on the target transitions and the *selected* source transitions, all weight 1 -> ``Q`` (S, A).

    :func:`select_source` keeps the source transitions whose true importance
    weight is at least ``threshold``; the regression then treats them like
    target transitions.  :func:`iwfqi_values` is the weighted variant (every
    source transition, weighted by its importance weight).

    Parameters
    ----------
    As :func:`iwfqi_values`, and
    threshold : float >= 0
    """
    R, gamma, phi, rng = _check_learning_inputs(R, gamma, features, rng)
    keep = select_source(source_transitions, Ps, Pt, threshold)
    if Ps.shape[:2] != R.shape:
        raise ValueError(f"Ps has shape {np.shape(Ps)} but R has {R.shape}; expected (S, A, S) with (S, A) = R.shape")
    st, at, tt = check_transitions(target_transitions, *R.shape)
    ss, as_, ts = check_transitions(source_transitions, *R.shape, "source transitions")
    s = np.concatenate([st, ss[keep]])
    a = np.concatenate([at, as_[keep]])
    s_next = np.concatenate([tt, ts[keep]])
    return fitted_q_values(s, a, s_next, np.ones(s.size), R, gamma, phi, rng, config)


def iwfqi_select(
    target_transitions, source_transitions, Ps, Pt, R, gamma, features, rng, config: FQIConfig = FQIConfig(),
    threshold: float = SELECT_THRESHOLD, ties: str = "first", tie_rng=None,
) -> np.ndarray:
    """Greedy policy of :func:`iwfqi_select_values` -> (S,) int64 (ties as in :func:`greedy_policy`)."""
    check_ties(ties, tie_rng)
    Q = iwfqi_select_values(target_transitions, source_transitions, Ps, Pt, R, gamma, features, rng, config,
                            threshold)
    return greedy_policy(Q, ties, tie_rng)


# --------------------------------------------------------------------------- planners


def dro_policy(Ps, R, gamma, radius, ties: str = "first", rng=None) -> np.ndarray:
    """TV-robust optimal policy around the source kernel -> (S,) int64.

    Parameters
    ----------
    Ps : ndarray of shape (S, A, S)
    R : ndarray of shape (S, A)
    gamma : float in [0, 1)
    radius : float or ndarray of shape (S, A)
        TV radius of the ball around every ``Ps[s, a]``.
    ties, rng :
        Tie rule of :func:`ibe_core.planning.solve` (``rng`` for ``"random"``).
    """
    return np.asarray(planning.solve(Ps, R, gamma, radius=radius, ties=ties, rng=rng).policy, dtype=np.int64)


def over_conservative_radius(Ps, Pt, radius) -> np.ndarray:
    """Per-pair radius ``radius + TV(Ps[s, a], Pt[s, a])`` -> (S, A).

    Every ball around ``Ps[s, a]`` then contains the whole radius-``radius``
    ball around ``Pt[s, a]`` (triangle inequality).
    """
    Ps, Pt = check_kernel_pair(Ps, Pt)
    r = check_radius(radius, Ps.shape[0], Ps.shape[1])
    return r + tv_per_pair(Ps, Pt)


def over_conservative_dro_policy(Ps, Pt, R, gamma, radius, ties: str = "first", rng=None) -> np.ndarray:
    """Robust policy around the source with :func:`over_conservative_radius` -> (S,) int64.

    Its radii make every continuation nearly equal, so the policy is greedy
    on reward and the tie rule decides many states (``ties``, ``rng`` as in
    :func:`dro_policy`).
    """
    return dro_policy(Ps, R, gamma, over_conservative_radius(Ps, Pt, radius), ties, rng)


def source_optimal_policy(Ps, R, gamma, radius=0.0, ties: str = "first", rng=None) -> np.ndarray:
    """(Robust) optimal policy of the source kernel, deployed on the target -> (S,) int64."""
    return dro_policy(Ps, R, gamma, radius, ties, rng)


def target_optimal_policy(Pt, R, gamma, radius=0.0, ties: str = "first", rng=None) -> np.ndarray:
    """(Robust) optimal policy of the true target kernel (the ceiling) -> (S,) int64."""
    return dro_policy(Pt, R, gamma, radius, ties, rng)


__all__ = [
    "FQIConfig",
    "QLearningConfig",
    "check_transitions",
    "dro_policy",
    "fitted_q_values",
    "fqi",
    "fqi_values",
    "greedy_policy",
    "importance_weights",
    "iwfqi",
    "iwfqi_values",
    "over_conservative_dro_policy",
    "over_conservative_radius",
    "pair_inputs",
    "q_learning",
    "q_learning_values",
    "source_optimal_policy",
    "target_optimal_policy",
]
