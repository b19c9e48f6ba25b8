"""Discretised classic-control problems and the Table-4 kernel.

Paper, Appendix D.2, Table 4.  For every pair ``(s, a)`` two distinct random
states ``s1 != s2`` are drawn once (from ``seed``) and shared by source and
target.  With ``|S|`` states::

    source:  P[s, a, s1] = alpha r_s,      P[s, a, s2] = (1 - alpha) r_s
    target:  P[s, a, s1] = (1 - alpha) r_t, P[s, a, s2] = alpha r_t
    every other j:  P[s, a, j] = (1 - r) / |S|

and each row is normalised.  Table 4 literally says ``r / |S|`` for the other
states; then ``r`` is a common factor of the row and cancels once it is
normalised, so ``r_s`` and ``r_t`` would change nothing.  We read it as
``(1 - r) / |S|``, as in Table 3.

The continuous observation space is cut into a product grid of equal-width
bins; a state is one bin combination, numbered in C order over the
dimensions (the last dimension varies fastest).  Rewards are evaluated at the
bin centres and depend on the state only: ``R[s, a] = reward(centre(s))``
for every action (the kernel is random, so there is no "intended" cell).
Features are the bin centres scaled to [0, 1] by each dimension's range.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ibe_core.envs.params import check_seed, check_shift
from ibe_core.mdp import Layout, ShiftProblem, TabularMDP


@dataclass(frozen=True)
class Dimension:
    """One discretised observation coordinate: ``bins`` equal bins on ``[low, high]``."""

    name: str
    low: float
    high: float
    bins: int

    @property
    def centres(self) -> np.ndarray:
        """Bin centres, shape ``(bins,)``."""
        width = (self.high - self.low) / self.bins
        return self.low + width * (np.arange(self.bins) + 0.5)


@dataclass(frozen=True)
class ControlSpec:
    """What distinguishes one control problem from another.

    Attributes
    ----------
    env, title : str
        Registry name and display title.
    dims : tuple of Dimension
        The discretised observation coordinates.
    action_names : tuple of str
    reward : callable
        Maps bin centres of shape ``(S, D)`` to state rewards of shape ``(S,)``.
    layout_dims : (int, int)
        The two dimensions drawn as grid rows and columns.
    """

    env: str
    title: str
    dims: tuple[Dimension, ...]
    action_names: tuple[str, ...]
    reward: Callable[[np.ndarray], np.ndarray]
    layout_dims: tuple[int, int]

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(d.bins for d in self.dims)

    @property
    def n_states(self) -> int:
        return int(np.prod(self.shape))


def bin_indices(spec: ControlSpec) -> np.ndarray:
    """Per-dimension bin index of every state, shape ``(S, D)``, C order."""
    return np.indices(spec.shape).reshape(len(spec.dims), -1).T


def bin_centres(spec: ControlSpec) -> np.ndarray:
    """Bin-centre coordinates of every state, shape ``(S, D)``."""
    idx = bin_indices(spec)
    return np.column_stack([d.centres[idx[:, k]] for k, d in enumerate(spec.dims)])


def scaled_centres(spec: ControlSpec) -> np.ndarray:
    """Bin centres scaled to [0, 1] by each dimension's range, shape ``(S, D)``."""
    low = np.array([d.low for d in spec.dims])
    high = np.array([d.high for d in spec.dims])
    return (bin_centres(spec) - low) / (high - low)


def draw_random_pairs(n_states: int, n_actions: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Two distinct uniformly random states per pair.

    Returns
    -------
    s1, s2 : ndarray of shape (S, A), int
        ``s1`` uniform on ``[0, S)``; ``s2`` uniform on the other ``S - 1``
        states.
    """
    s1 = rng.integers(0, n_states, size=(n_states, n_actions))
    s2 = (s1 + rng.integers(1, n_states, size=(n_states, n_actions))) % n_states
    return s1, s2


def table4_kernel(s1: np.ndarray, s2: np.ndarray, r: float, w1: float) -> np.ndarray:
    """Table-4 kernel (with ``(1 - r)/|S|`` on the other states).

    Parameters
    ----------
    s1, s2 : ndarray of shape (S, A), int
        The two random states of each pair, ``s1 != s2``.
    r : float in [0, 1]
        Concentration (``r_s`` or ``r_t``).
    w1 : float in [0, 1]
        Share of ``r`` on ``s1`` (``alpha`` in the source, ``1 - alpha`` in
        the target); ``s2`` gets ``1 - w1``.

    Returns
    -------
    ndarray of shape (S, A, S)
        Row-stochastic kernel.
    """
    S, A = s1.shape
    if S < 3:
        # with two states and r = 0 a row would be all zeros
        raise ValueError(f"the Table-4 kernel needs at least 3 states, got {S}")
    P = np.full((S, A, S), (1.0 - r) / S)
    s_idx, a_idx = np.indices((S, A))
    P[s_idx, a_idx, s1] = w1 * r
    P[s_idx, a_idx, s2] = (1.0 - w1) * r
    return P / P.sum(axis=2, keepdims=True)


def control_layout(spec: ControlSpec) -> Layout:
    """Draw two chosen dimensions as the grid; the other dimensions share cells."""
    row_dim, col_dim = spec.layout_dims
    idx = bin_indices(spec)
    shape = (spec.dims[row_dim].bins, spec.dims[col_dim].bins)
    return Layout(
        shape=shape,
        cells=idx[:, [row_dim, col_dim]],
        labels=np.full(shape, "", dtype=object),
        action_names=spec.action_names,
        action_arrows=np.zeros((len(spec.action_names), 2)),
        axis_names=(spec.dims[row_dim].name, spec.dims[col_dim].name),
        axis_ticks=(tuple(spec.dims[row_dim].centres), tuple(spec.dims[col_dim].centres)),
    )


def make_control(spec: ControlSpec, r_s, r_t, alpha, gamma, seed) -> ShiftProblem:
    """Build the source/target pair of a discretised control problem.

    Parameters
    ----------
    spec : ControlSpec
    r_s, r_t, alpha : float in [0, 1]
    gamma : float in [0, 1)
    seed : int >= 0
        Draws the random states ``s1, s2`` (shared by source and target).

    Returns
    -------
    ShiftProblem
    """
    r_s, r_t, alpha, gamma = check_shift(r_s, r_t, alpha, gamma)
    seed = check_seed(seed)
    S, A = spec.n_states, len(spec.action_names)
    s1, s2 = draw_random_pairs(S, A, np.random.default_rng(seed))
    Ps = table4_kernel(s1, s2, r_s, alpha)
    Pt = table4_kernel(s1, s2, r_t, 1.0 - alpha)
    state_reward = np.asarray(spec.reward(bin_centres(spec)), dtype=np.float64)
    R = np.repeat(state_reward[:, None], A, axis=1)
    params = {"r_s": r_s, "r_t": r_t, "alpha": alpha, "gamma": gamma, "seed": seed}
    return ShiftProblem(
        source=TabularMDP(Ps, R, gamma, f"{spec.title} source"),
        target=TabularMDP(Pt, R, gamma, f"{spec.title} target"),
        features=scaled_centres(spec),
        layout=control_layout(spec),
        name=spec.env,
        feature_names=tuple(d.name for d in spec.dims),
        params=params,
    )


def maker(spec: ControlSpec):
    """The ``make`` function of one control environment, with the paper's defaults.

    :func:`ibe_core.envs.parameters` reads the defaults from its signature, so
    every control environment keeps them in this one place.
    """

    def make(
        r_s: float = 0.6, r_t: float = 0.7, alpha: float = 0.2, gamma: float = 0.9, seed: int = 0
    ) -> ShiftProblem:
        return make_control(spec, r_s, r_t, alpha, gamma, seed)

    make.__doc__ = f"""Build the {spec.title} shift problem ({spec.n_states} states, {len(spec.action_names)} actions).

    Parameters
    ----------
    r_s, r_t, alpha : float in [0, 1]
        Table-4 shift parameters.
    gamma : float in [0, 1)
    seed : int >= 0
        Draws the two random next states of every pair.

    Returns
    -------
    ShiftProblem
        Features ``({spec.n_states}, {len(spec.dims)})``: the bin centres scaled to [0, 1].
    """
    return make
