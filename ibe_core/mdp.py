"""Tabular MDPs and the source/target shift problem, validated at construction."""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from ibe_core.checks import (
    as_float_array,
    as_index_array,
    check_gamma,
    check_positive_int,
    check_rewards,
    show,
)
from ibe_core.kernels import check_kernel, describe_kind, freeze, is_sparse, shape_of
from ibe_core.limits import MAX_STATES


def _freeze(arr: np.ndarray) -> np.ndarray:
    arr = np.array(arr, copy=True)
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class TabularMDP:
    """A finite discounted MDP.

    Parameters
    ----------
    P : ndarray of shape (S, A, S), or scipy.sparse CSR of shape (S*A, S)
        Transition kernel (either kind, see :mod:`ibe_core.kernels`); every
        row ``P[s, a]`` nonnegative and summing to 1.
    R : ndarray of shape (S, A)
        Rewards ``R[s, a]``.
    gamma : float
        Discount in [0, 1).
    name : str
        Label for display.

    Arrays are copied and made read-only, so an MDP never changes after it
    has been validated (a kernel that already owns read-only memory, such as
    another MDP's, is shared rather than copied).
    """

    P: np.ndarray
    R: np.ndarray
    gamma: float
    name: str = ""

    def __post_init__(self) -> None:
        P = check_kernel(self.P, "P")
        R = check_rewards(self.R, *shape_of(P), "R")
        object.__setattr__(self, "P", freeze(P))
        object.__setattr__(self, "R", _freeze(R))
        object.__setattr__(self, "gamma", check_gamma(self.gamma))

    @property
    def n_states(self) -> int:
        return shape_of(self.P)[0]

    @property
    def n_actions(self) -> int:
        return shape_of(self.P)[1]

    @property
    def sparse(self) -> bool:
        """Whether the kernel is a sparse CSR ``(S*A, S)`` matrix."""
        return is_sparse(self.P)

    def with_kernel(self, P: np.ndarray, name: str | None = None) -> TabularMDP:
        """The same rewards and discount with another kernel."""
        return TabularMDP(P, self.R, self.gamma, self.name if name is None else name)


def _check_names(names, field: str) -> None:
    if isinstance(names, str) or not isinstance(names, (tuple, list)) or not all(isinstance(n, str) for n in names):
        raise ValueError(f"{field} must be a tuple of strings, got {show(names)}")


def _check_grid_shape(shape) -> tuple[int, int]:
    if isinstance(shape, str) or not isinstance(shape, (tuple, list)) or len(shape) != 2:
        raise ValueError(f"layout shape must be a pair (n_rows, n_cols), got {show(shape)}")
    return tuple(check_positive_int(v, "layout shape entry", MAX_STATES) for v in shape)


#: The cell of a state the pictures leave out (``Layout.cells[s] = OFF_GRID``).
OFF_GRID = (-1, -1)


def _off_grid(cells: np.ndarray) -> np.ndarray:
    """Which rows of ``cells`` (shape (S, 2)) are :data:`OFF_GRID`, bool (S,)."""
    return (np.asarray(cells) == np.asarray(OFF_GRID)).all(axis=1)


@dataclass(frozen=True, eq=False)
class Layout:
    """How to draw the states of an environment on a 2-D grid.

    Parameters
    ----------
    shape : (int, int)
        Grid size ``(n_rows, n_cols)``.
    cells : ndarray of shape (S, 2), int
        ``cells[s] = (row, col)`` of state ``s``.  Several states may share a
        cell (Taxi's passenger status, the hidden dimensions of a control
        problem); the app then aggregates or slices them.  :data:`OFF_GRID`
        ``(-1, -1)`` marks a state the pictures leave out (a physics world's
        absorbing terminal state, which has no position in the state space).
    labels : ndarray of shape (n_rows, n_cols), str
        One character per cell (``S F H P G`` style, ``""`` where none).
    action_names : tuple of str, length A
    action_arrows : ndarray of shape (A, 2)
        ``(d_row, d_col)`` drawn for each action; ``(0, 0)`` for actions that
        are not moves (pick-up, drop-off, torques are drawn as text).
    axis_names : (str, str)
        What the rows and columns stand for.
    axis_ticks : (tuple of float, tuple of float), optional
        The physical value at each row and each column (bin centres of a
        discretised control problem); ``None`` where rows and columns are
        just grid positions.
    """

    shape: tuple[int, int]
    cells: np.ndarray
    labels: np.ndarray
    action_names: tuple[str, ...]
    action_arrows: np.ndarray
    axis_names: tuple[str, str] = ("row", "column")
    axis_ticks: tuple[tuple[float, ...], tuple[float, ...]] | None = None

    def __post_init__(self) -> None:
        rows, cols = _check_grid_shape(self.shape)
        if self.axis_ticks is not None:
            ticks = tuple(tuple(float(v) for v in axis) for axis in self.axis_ticks)
            if len(ticks) != 2 or (len(ticks[0]), len(ticks[1])) != (rows, cols):
                raise ValueError(f"layout axis_ticks must hold {rows} row and {cols} column values")
            object.__setattr__(self, "axis_ticks", ticks)
        cells = as_index_array(np.asarray(self.cells).reshape(-1), "layout cells").reshape(np.shape(self.cells))
        if cells.ndim != 2 or cells.shape[1] != 2:
            raise ValueError(f"layout cells must have shape (S, 2), got {cells.shape}")
        placed = cells[~_off_grid(cells)]
        if (placed < 0).any() or (placed[:, 0] >= rows).any() or (placed[:, 1] >= cols).any():
            raise ValueError(f"layout cells must lie inside the {rows}x{cols} grid (or be {OFF_GRID}: not drawn)")
        labels = np.asarray(self.labels, dtype=object)
        if labels.shape != (rows, cols):
            raise ValueError(f"layout labels must have shape {(rows, cols)}, got {labels.shape}")
        _check_names(self.action_names, "action_names")
        arrows = as_float_array(self.action_arrows, "action_arrows", ndim=2)
        if arrows.shape != (len(self.action_names), 2):
            raise ValueError("action_arrows must have shape (A, 2) matching action_names")
        object.__setattr__(self, "shape", (rows, cols))
        object.__setattr__(self, "cells", _freeze(cells))
        object.__setattr__(self, "labels", _freeze(labels))
        object.__setattr__(self, "action_names", tuple(self.action_names))
        object.__setattr__(self, "action_arrows", _freeze(arrows))

    @property
    def n_states(self) -> int:
        return self.cells.shape[0]

    @property
    def drawn(self) -> np.ndarray:
        """Whether each state has a cell, bool (S,) (``False`` for :data:`OFF_GRID` states)."""
        return ~_off_grid(self.cells)

    # Several states may share a cell.  Slice ``k`` holds, in every cell, the
    # ``k``-th state placed there in state order.  For the paper's environments
    # the state index is a mixed-radix number whose fastest digits are the
    # hidden dimensions, so a slice fixes those dimensions.

    def slice_ranks(self) -> np.ndarray:
        """Rank of each state among the states sharing its cell, in state order.

        Returns
        -------
        ndarray of shape (S,), int
            ``ranks[s] = k`` when ``s`` is the ``k``-th state placed on its cell;
            -1 for a state off the grid (in no slice).
        """
        drawn = self.drawn
        # Off-grid states share the id -1, below every cell's: they never shift a drawn state's rank.
        cell_id = np.where(drawn, self.cells[:, 0] * self.shape[1] + self.cells[:, 1], -1)
        order = np.argsort(cell_id, kind="stable")
        sorted_ids = cell_id[order]
        # Position within each run of equal cell ids = index minus the run's first index.
        first = np.searchsorted(sorted_ids, sorted_ids, side="left")
        ranks = np.empty_like(cell_id)
        ranks[order] = np.arange(cell_id.size) - first
        ranks[~drawn] = -1
        return ranks

    def n_slices(self) -> int:
        """How many states share the most crowded cell (1 for a plain grid)."""
        return max(int(self.slice_ranks().max()), 0) + 1

    def slice_states(self, slice_index: int) -> np.ndarray:
        """States of slice ``slice_index`` (one per cell at most), as an int array."""
        count = self.n_slices()
        if not 0 <= int(slice_index) < count:
            raise ValueError(f"slice_index = {slice_index}; this layout has slices 0..{count - 1}")
        return np.flatnonzero(self.slice_ranks() == int(slice_index))

    def state_labels(self, slice_names: Sequence[str] | None = None) -> list[str]:
        """Readable state names, ``s5 (1,1) H``: index, cell and the cell's character.

        Where states share a cell, their slice is named too: ``slice_names[k]``
        if given (e.g. ``passenger 2/3``), else ``#k``.
        """
        multi = self.n_slices() > 1
        ranks = self.slice_ranks()
        names = []
        for s, (r, c) in enumerate(self.cells):
            if ranks[s] < 0:
                names.append(f"s{s} (not drawn)")
                continue
            label = str(self.labels[r, c])
            text = f"s{s} ({r},{c})" + (f" {label}" if label else "")
            if multi:
                text += f", {slice_names[ranks[s]]}" if slice_names is not None else f" #{ranks[s]}"
            names.append(text)
        return names


def _check_extras(layout, feature_names, params) -> None:
    """The optional fields of a :class:`ShiftProblem` have the right types."""
    if layout is not None and not isinstance(layout, Layout):
        raise ValueError(f"layout must be an mdp.Layout or None, got {type(layout).__name__}")
    _check_names(feature_names, "feature_names")
    if not isinstance(params, Mapping):
        raise ValueError(f"params must be a mapping of keyword -> value, got {type(params).__name__}")


@dataclass(frozen=True, eq=False)
class ShiftProblem:
    """A known source MDP and a target MDP that differs only in its kernel.

    Parameters
    ----------
    source, target : TabularMDP
        Same shape, same rewards, same discount.
    features : ndarray of shape (S, M)
        State features Φ for moment side information.
    layout : Layout or None
        How the app draws the states; ``None`` if there is no grid picture.
    name : str
        Environment name (``envs.names()``).
    feature_names : tuple of str, length M
    params : mapping
        The keyword arguments that built the problem (for display and caching).
    """

    source: TabularMDP
    target: TabularMDP
    features: np.ndarray
    layout: Layout | None = None
    name: str = ""
    feature_names: tuple[str, ...] = ()
    params: Mapping[str, object] = field(default_factory=dict)

    def __post_init__(self) -> None:
        src, tgt = self.source, self.target
        if not isinstance(src, TabularMDP) or not isinstance(tgt, TabularMDP):
            raise ValueError("source and target must be TabularMDP instances")
        if src.sparse != tgt.sparse:
            raise ValueError(
                f"source kernel is {describe_kind(src.P)} but target is {describe_kind(tgt.P)}; "
                "they must be of the same kind (ibe_core.kernels.to_sparse or to_dense converts)"
            )
        if src.P.shape != tgt.P.shape:
            raise ValueError(
                f"source kernel has shape {src.P.shape} but target has {tgt.P.shape}; they must match"
            )
        if not np.array_equal(src.R, tgt.R):
            s, a = (int(i) for i in np.argwhere(src.R != tgt.R)[0])
            raise ValueError(
                f"R[{s}, {a}] is {src.R[s, a]} in the source but {tgt.R[s, a]} in the target; "
                "source and target must share their rewards"
            )
        if src.gamma != tgt.gamma:
            raise ValueError(f"source gamma {src.gamma} differs from target gamma {tgt.gamma}")
        _check_extras(self.layout, self.feature_names, self.params)
        feats = as_float_array(self.features, "features", ndim=2)
        if feats.shape[0] != src.n_states or feats.shape[1] == 0:
            raise ValueError(
                f"features has shape {feats.shape}; expected (S, M) with S = {src.n_states} and M >= 1"
            )
        object.__setattr__(self, "features", _freeze(feats))
        names = tuple(self.feature_names) or tuple(f"phi{m}" for m in range(feats.shape[1]))
        if len(names) != feats.shape[1]:
            raise ValueError(f"{len(names)} feature names for {feats.shape[1]} features")
        object.__setattr__(self, "feature_names", names)
        if self.layout is not None and self.layout.n_states != src.n_states:
            raise ValueError(
                f"layout places {self.layout.n_states} states but the MDP has {src.n_states}"
            )
        object.__setattr__(self, "params", dict(self.params))

    @property
    def n_states(self) -> int:
        return self.source.n_states

    @property
    def n_actions(self) -> int:
        return self.source.n_actions

    @property
    def R(self) -> np.ndarray:
        return self.source.R

    @property
    def gamma(self) -> float:
        return self.source.gamma
