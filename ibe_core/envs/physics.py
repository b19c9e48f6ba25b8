"""Physics-based shift: source and target kernels simulated from gymnasium's dynamics.

A family (:mod:`.physics_worlds`) supplies a :class:`PhysicsSpec`: the state
dimensions to discretise, the physical constants of the gymnasium
environment, and a ``simulate`` function that sets the unwrapped
gymnasium environment's state and calls its own ``step`` -- the equations
of motion are gymnasium's, never re-typed here.  The source runs at
gymnasium's nominal constants, the target at changed ones; each constant is
a keyword ``source_<name>`` / ``target_<name>`` of ``envs.make``.

Kernel estimation
-----------------
The state box is cut into equal bins per dimension (a *cell* is one bin
combination, numbered in C order, the last dimension fastest).  For every
``(cell, action)`` we draw ``samples`` start states uniformly in the cell
(from ``seed``), take **one** gymnasium step from each and bin the next
states; a coordinate beyond the box counts in the edge bin, and a step that
gymnasium reports as ``terminated`` goes to the extra **terminal state**
(the last state, absorbing, reward 0) of the families that have one.  The
source and the target step from the *same* start states (common random
numbers), so the difference between their kernels is the physics, not the
draw.

Counts become probabilities with ``pseudo_count`` added on every next state
that *either* configuration reaches from the pair:
``P[s, a, j] = (c[s, a, j] + beta [j reached by source or target]) / total``.
Source and target then share their support, so every density ratio
``Pt / Ps`` is finite and the density side information of the paper applies;
with ``pseudo_count = 0`` the kernels are the raw frequencies (the density
oracles then refuse pairs where the target reaches a cell the source never
does).  The kernels stay sparse: a handful of next states per pair.

Dense or sparse
---------------
By default the kernels are dense ``(S, A, S)`` arrays, for at most
:data:`MAX_STATES` states.  With ``sparse=True`` they are ``scipy.sparse``
CSR matrices of shape ``(S*A, S)`` (row ``s*A + a``, see
:mod:`ibe_core.kernels`) holding the *same* probabilities: the counts are
taken straight from the sorted keys ``pair * S + next cell`` of the
simulated steps (nothing of size ``S*A*S`` is ever allocated), the
simulation runs in chunks of cells (the start states are drawn from the one
stream in the same order, so the draw is the dense path's), and the
pseudo-count is added on the same union of supports -- source and target
then share one CSR structure (with ``pseudo_count = 0`` each kernel keeps
its own support).  ``.toarray()`` of a sparse kernel equals the dense
kernel bit for bit whenever the row totals are exact in float64 (counts
plus a pseudo-count that is a multiple of a power of two, such as the
default 0.5); for other pseudo-counts the row totals are summed in another
order and the two agree to a few units in the last place.  Fine grids (e.g.
Pendulum at 101 x 101 = 10 201 states) need the sparse path: up to
:data:`ibe_core.limits.MAX_SPARSE_STATES` states and :data:`MAX_SPARSE_STEPS`
simulated steps.

Rewards
-------
``R[s, a]`` is the reward gymnasium returns for one step with action ``a``
from the centre of cell ``s`` **at the source constants**; it is computed
once and shared by the target, so rewards never depend on the kernel (as in
every other environment).  The terminal state pays 0.

Features and layout
-------------------
Features are the cell centres scaled to [0, 1] by each dimension's range,
plus, for families with a terminal state, a ``terminal`` indicator (the
terminal state has 0 in every coordinate and 1 there).  The layout draws two
chosen dimensions as the grid, labelled with their bin centres; the terminal
state is not drawn (``mdp.OFF_GRID``).
"""
from __future__ import annotations

import inspect
import math
import numbers
import threading
from collections import OrderedDict
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from ibe_core import limits
from ibe_core.checks import check_gamma, show
from ibe_core.envs.control import Dimension
from ibe_core.envs.params import check_seed
from ibe_core.mdp import OFF_GRID, Layout, ShiftProblem, TabularMDP

#: Largest number of states (cells + terminal) of a physics problem with dense kernels: the dense
#: (S, A, S) kernels of the estimators and planners stay below a few tens of megabytes.
MAX_STATES = 1000
#: Largest number of gymnasium steps one dense build may take (cells x actions x samples x 2).
MAX_STEPS = 4_000_000
#: Largest number of gymnasium steps one sparse build may take.  Pendulum and CartPole step about
#: 4 million states a second (batched), Acrobot and MountainCar 20-100 thousand (one call each).
#: Each configuration reaches at most ``samples`` cells per pair, so a CSR kernel stores at most
#: ``MAX_SPARSE_STEPS`` entries (plus one per action for the terminal state), well inside
#: ``limits.MAX_NONZEROS``.
MAX_SPARSE_STEPS = 20_000_000
MAX_SAMPLES = 10_000
MAX_BINS = 1000
#: Start states simulated at once by a sparse build (its working memory is a few arrays of this length).
CHUNK_STEPS = 2**17

#: ``simulate(constants, states (N, D), actions (N,) int) -> (next_states (N, D), rewards (N,), terminated (N,) bool)``
Simulator = Callable[[Mapping[str, float], np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray]]


@dataclass(frozen=True)
class Constant:
    """One physical constant of a gymnasium environment.

    Attributes
    ----------
    name : str
        Keyword stem: ``source_<name>`` and ``target_<name>``.
    nominal : float
        Gymnasium's value (the source default).
    unit : str
    label : str
        Words for the Environment page ("pole half-length").
    """

    name: str
    nominal: float
    unit: str
    label: str


@dataclass(frozen=True)
class Axis:
    """A state dimension: its key (for ``bins_<key>``), display name, default bins and range.

    ``bound_key`` names the keyword of a symmetric bound ``[-b, b]`` that the
    user may change (velocities gymnasium does not bound); ``None`` when the
    range is fixed by gymnasium (angles, clipped positions, thresholds).
    """

    key: str
    name: str
    low: float
    high: float
    bins: int
    bound_key: str | None = None


@dataclass(frozen=True)
class PhysicsSpec:
    """What distinguishes one physics family from another.

    Attributes
    ----------
    env, title : str
        Registry name and display title.
    gym_id : str
        The gymnasium environment whose dynamics are used.
    axes : tuple of Axis
    action_names : tuple of str
    constants : tuple of Constant
    target_change : mapping
        Default target values of the constants that change (the rest stay nominal).
    samples : int
        Default number of start states per pair.
    layout_dims : (int, int)
        The two dimensions drawn as grid rows and columns.
    terminal : bool
        Whether gymnasium can terminate an episode (then one absorbing terminal state).
    simulate : Simulator
    gamma : float
        Default discount.
    """

    env: str
    title: str
    gym_id: str
    axes: tuple[Axis, ...]
    action_names: tuple[str, ...]
    constants: tuple[Constant, ...]
    target_change: Mapping[str, float]
    samples: int
    layout_dims: tuple[int, int]
    terminal: bool
    simulate: Simulator
    gamma: float = 0.9


# --------------------------------------------------------------------------- keywords


def defaults(spec: PhysicsSpec) -> dict[str, object]:
    """Every keyword of ``make`` with its default, in a fixed order."""
    out: dict[str, object] = {}
    for c in spec.constants:
        out[f"source_{c.name}"] = c.nominal
    for c in spec.constants:
        out[f"target_{c.name}"] = float(spec.target_change.get(c.name, c.nominal))
    for ax in spec.axes:
        out[f"bins_{ax.key}"] = ax.bins
    for ax in spec.axes:
        if ax.bound_key is not None:
            out[ax.bound_key] = ax.high
    out["samples"] = spec.samples
    out["pseudo_count"] = 0.5
    out["gamma"] = spec.gamma
    out["seed"] = 0
    return out


#: Keywords ``make`` accepts besides :func:`defaults`: how the problem is stored, not what it is.
#: They are not among ``envs.parameters`` (which the dashboard offers); ``prob.params`` records
#: one only where it differs from its default here, so ``make(name, **prob.params)`` rebuilds the kind.
OPTIONS: dict[str, object] = {"sparse": False}


def _positive(value, name: str, unit: str = "") -> float:
    """A positive finite real number (a physical constant, a bound)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value):
        raise ValueError(f"{name} must be a positive finite number{f' ({unit})' if unit else ''}, got {show(value)}")
    if value <= 0:
        raise ValueError(f"{name} = {value}; it must be a positive finite number{f' ({unit})' if unit else ''}")
    return float(value)


def _count(value, name: str, low: int, high: int) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise ValueError(f"{name} must be an integer in [{low}, {high}], got {show(value)}")
    if not low <= value <= high:
        raise ValueError(f"{name} = {value}; it must be an integer in [{low}, {high}]")
    return int(value)


def _flag(value, name: str) -> bool:
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name} must be True or False, got {show(value)}")
    return bool(value)


def _nonnegative(value, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value) or value < 0:
        raise ValueError(f"{name} must be a finite number >= 0, got {show(value)}")
    return float(value)


@dataclass(frozen=True)
class Config:
    """Validated keywords of one build."""

    source: dict[str, float]
    target: dict[str, float]
    dims: tuple[Dimension, ...]
    samples: int
    pseudo_count: float
    gamma: float
    seed: int
    sparse: bool = False

    @property
    def n_cells(self) -> int:
        return math.prod(d.bins for d in self.dims)


def check_params(spec: PhysicsSpec, params: Mapping[str, object]) -> Config:
    """Validate ``make``'s keywords (all of :func:`defaults`, filled in) and size the build."""
    allowed = {**defaults(spec), **OPTIONS}
    unknown = [k for k in params if k not in allowed]
    if unknown:
        raise ValueError(f"Unknown {spec.env} parameter {unknown[0]!r}; allowed: {', '.join(allowed)}")
    p = {**allowed, **params}
    source = {c.name: _positive(p[f"source_{c.name}"], f"source_{c.name}", c.unit) for c in spec.constants}
    target = {c.name: _positive(p[f"target_{c.name}"], f"target_{c.name}", c.unit) for c in spec.constants}
    dims = []
    for ax in spec.axes:
        bins = _count(p[f"bins_{ax.key}"], f"bins_{ax.key}", 1, MAX_BINS)
        low, high = ax.low, ax.high
        if ax.bound_key is not None:
            high = _positive(p[ax.bound_key], ax.bound_key)
            low = -high
        dims.append(Dimension(ax.name, low, high, bins))
    samples = _count(p["samples"], "samples", 1, MAX_SAMPLES)
    cfg = Config(source, target, tuple(dims), samples, _nonnegative(p["pseudo_count"], "pseudo_count"),
                 check_gamma(p["gamma"]), check_seed(p["seed"]), _flag(p["sparse"], "sparse"))
    _check_size(spec, cfg)
    return cfg


def _check_size(spec: PhysicsSpec, cfg: Config) -> None:
    """Refuse a build past the state and step limits of its kind (before anything is allocated)."""
    n_states = cfg.n_cells + int(spec.terminal)
    steps = 2 * cfg.n_cells * len(spec.action_names) * cfg.samples
    max_states, max_steps = (limits.MAX_SPARSE_STATES, MAX_SPARSE_STEPS) if cfg.sparse else (MAX_STATES, MAX_STEPS)
    fits_sparse = n_states <= limits.MAX_SPARSE_STATES and steps <= MAX_SPARSE_STEPS
    kind = "sparse" if cfg.sparse else "dense"
    if n_states > max_states:
        hint = " or sparse=True" if fits_sparse and not cfg.sparse else ""
        raise ValueError(
            f"{spec.env}: {' x '.join(str(d.bins) for d in cfg.dims)} bins give {n_states} states; "
            f"at most {max_states} are allowed with {kind} kernels (choose fewer bins{hint})"
        )
    if steps > max_steps:
        hint = ", or sparse=True" if fits_sparse and not cfg.sparse else ""
        raise ValueError(
            f"{spec.env}: {cfg.n_cells} cells x {len(spec.action_names)} actions x {cfg.samples} samples x 2 "
            f"configurations = {steps} simulated steps; at most {max_steps} are allowed with {kind} kernels "
            f"(lower samples or bins{hint})"
        )


# --------------------------------------------------------------------------- discretisation


def cell_coordinates(dims: tuple[Dimension, ...], cells: slice = slice(None)) -> np.ndarray:
    """Per-dimension bin index of every cell (or of the cells ``cells``), shape ``(C, D)``, C order."""
    shape = tuple(d.bins for d in dims)
    return np.column_stack(np.unravel_index(np.arange(*cells.indices(math.prod(shape))), shape))


def cell_centres(dims: tuple[Dimension, ...]) -> np.ndarray:
    """Centre of every cell, shape ``(C, D)``."""
    idx = cell_coordinates(dims)
    return np.column_stack([d.centres[idx[:, k]] for k, d in enumerate(dims)])


def bin_states(dims: tuple[Dimension, ...], states: np.ndarray) -> np.ndarray:
    """Cell index of each state, shape ``(N,)``; coordinates beyond the box go to the edge bin."""
    idx = np.empty(states.shape, dtype=np.int64)
    for k, d in enumerate(dims):
        width = (d.high - d.low) / d.bins
        idx[:, k] = np.clip(np.floor((states[:, k] - d.low) / width), 0, d.bins - 1)
    return np.ravel_multi_index(tuple(idx.T), tuple(d.bins for d in dims))


def draw_starts(dims: tuple[Dimension, ...], n_actions: int, samples: int,
                rng: np.random.Generator, cells: slice = slice(None)) -> tuple[np.ndarray, np.ndarray]:
    """``samples`` uniform start states in every cell (or the cells ``cells``), for every action.

    Drawing the cells in consecutive slices from one ``rng`` gives the same
    states as drawing them all at once (one uniform per coordinate, in order).

    Returns
    -------
    states : ndarray of shape (C * A * K, D)
        Ordered by cell, then action, then sample.
    actions : ndarray of shape (C * A * K,), int
    """
    low = np.array([d.low for d in dims])
    width = np.array([(d.high - d.low) / d.bins for d in dims])
    corner = low + width * cell_coordinates(dims, cells)                 # (C, D)
    u = rng.random((corner.shape[0], n_actions, samples, len(dims)))
    states = corner[:, None, None, :] + u * width
    actions = np.broadcast_to(np.arange(n_actions)[None, :, None], u.shape[:3])
    return states.reshape(-1, len(dims)), actions.reshape(-1).copy()


def transition_keys(spec: PhysicsSpec, cfg: Config, constants: Mapping[str, float], starts: np.ndarray,
                    actions: np.ndarray, first_pair: int = 0) -> np.ndarray:
    """Simulate one step from every start state; the key ``pair * S + next state`` of each step.

    ``starts`` are :func:`draw_starts`' states of consecutive pairs, the
    first being flat pair ``first_pair = cell * A + action``.

    Returns
    -------
    ndarray of shape (N,), int64
        Nondecreasing in the pair; the next state is the terminal one for a
        step gymnasium reports as ``terminated``.
    """
    n_cells = cfg.n_cells
    S = n_cells + int(spec.terminal)
    nxt, _, terminated = spec.simulate(constants, starts, actions)
    cells = bin_states(cfg.dims, nxt)
    if spec.terminal:
        cells = np.where(terminated, n_cells, cells)
    pair = np.repeat(np.arange(first_pair, first_pair + len(starts) // cfg.samples), cfg.samples)
    return pair * S + cells


def count_transitions(spec: PhysicsSpec, cfg: Config, constants: Mapping[str, float],
                      starts: np.ndarray, actions: np.ndarray) -> np.ndarray:
    """Simulate one step from every start state and count the next states.

    Returns
    -------
    ndarray of shape (S, A, S), float
        Counts; rows of live cells sum to ``samples``; the terminal row (if
        any) is left empty.
    """
    return _counts_of_keys(spec, cfg, transition_keys(spec, cfg, constants, starts, actions))


def _counts_of_keys(spec: PhysicsSpec, cfg: Config, keys: np.ndarray) -> np.ndarray:
    """:func:`transition_keys`' keys counted into an ``(S, A, S)`` array (the terminal row empty)."""
    n_cells, A = cfg.n_cells, len(spec.action_names)
    S = n_cells + int(spec.terminal)
    counts = np.bincount(keys, minlength=n_cells * A * S).astype(np.float64)
    out = np.zeros((S, A, S))
    out[:n_cells] = counts.reshape(n_cells, A, S)
    return out


#: Simulations a process keeps (their transition keys, 8 bytes a step): a build whose source or target constants
#: were simulated before on the same grid, samples and seed reuses them, so changing a target constant
#: simulates the target only.
SIMULATIONS_KEPT = 8
_simulations: OrderedDict = OrderedDict()
_simulations_lock = threading.Lock()


def _simulation(spec: PhysicsSpec, cfg: Config, constants: Mapping[str, float], starts: np.ndarray,
                actions: np.ndarray) -> np.ndarray:
    """:func:`count_transitions`, the simulation kept for the last :data:`SIMULATIONS_KEPT` ones.

    ``starts`` and ``actions`` are :func:`draw_starts`' for ``cfg`` (determined
    by the grid, the samples and the seed), so they need no place in the key.
    """
    key = (spec.env, cfg.dims, cfg.samples, cfg.seed, tuple(sorted(constants.items())))
    with _simulations_lock:
        keys = _simulations.get(key)
        if keys is not None:
            _simulations.move_to_end(key)
    if keys is None:
        keys = transition_keys(spec, cfg, constants, starts, actions)
        keys.flags.writeable = False
        with _simulations_lock:
            _simulations[key] = keys
            while len(_simulations) > SIMULATIONS_KEPT:
                _simulations.popitem(last=False)
    return _counts_of_keys(spec, cfg, keys)


def smoothed_kernels(Cs: np.ndarray, Ct: np.ndarray, pseudo_count: float) -> tuple[np.ndarray, np.ndarray]:
    """Counts to kernels with ``pseudo_count`` on the union of the two supports (see module docstring)."""
    union = (Cs + Ct) > 0
    kernels = []
    for C in (Cs, Ct):
        C = C + pseudo_count * union
        kernels.append(C / C.sum(axis=2, keepdims=True))
    return kernels[0], kernels[1]


#: Sorted distinct keys ``pair * S + next state`` and how often each occurs (both shape (nnz,)).
KeyCounts = tuple[np.ndarray, np.ndarray]


def sparse_counts(spec: PhysicsSpec, cfg: Config, rng: np.random.Generator) -> tuple[KeyCounts, KeyCounts]:
    """The source's and the target's transition counts as sorted keys, simulated chunk by chunk.

    Every chunk of cells draws its start states from ``rng`` in turn (the
    dense path's draw), steps both configurations from them and keeps the
    distinct keys; chunks cover consecutive pairs, so their keys concatenate
    in order.  The terminal state (if any) gets one absorbing count per action.
    """
    n_cells, A = cfg.n_cells, len(spec.action_names)
    S = n_cells + int(spec.terminal)
    per_chunk = max(1, CHUNK_STEPS // (A * cfg.samples))
    parts: tuple[list, list] = ([], [])
    for first in range(0, n_cells, per_chunk):
        starts, actions = draw_starts(cfg.dims, A, cfg.samples, rng, slice(first, first + per_chunk))
        for part, constants in zip(parts, (cfg.source, cfg.target)):
            part.append(np.unique(transition_keys(spec, cfg, constants, starts, actions, first * A),
                                  return_counts=True))
        del starts, actions
    if spec.terminal:
        absorbing = (np.arange(n_cells * A, S * A) * S + n_cells, np.ones(A, dtype=np.int64))
        for part in parts:
            part.append(absorbing)
    source, target = (tuple(np.concatenate(x) for x in zip(*part)) for part in parts)
    return source, target


def _csr_rows(keys: np.ndarray, n_rows: int, n_cols: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Flat row of each sorted, distinct key, and the CSR ``indices`` and ``indptr`` they make."""
    rows = keys // n_cols
    dtype = np.int32 if max(len(keys), n_rows, n_cols) < 2**31 else np.int64
    indptr = np.zeros(n_rows + 1, dtype=dtype)
    np.cumsum(np.bincount(rows, minlength=n_rows), out=indptr[1:])
    return rows, (keys % n_cols).astype(dtype), indptr


def _csr_kernel(values: np.ndarray, rows: np.ndarray, indices: np.ndarray, indptr: np.ndarray,
                shape: tuple[int, int]) -> sp.csr_array:
    """Values normalised per row into a read-only canonical CSR kernel (``indices``/``indptr`` shared)."""
    data = values / np.bincount(rows, weights=values, minlength=shape[0])[rows]
    for x in (data, indices, indptr):
        x.setflags(write=False)
    out = sp.csr_array((data, indices, indptr), shape=shape, copy=False)
    out.has_canonical_format = True  # from sorted, distinct keys
    return out


def sparse_kernels(source: KeyCounts, target: KeyCounts, n_states: int, n_actions: int,
                   pseudo_count: float) -> tuple[sp.csr_array, sp.csr_array]:
    """:func:`smoothed_kernels` on key counts: CSR ``(S*A, S)`` kernels, ``pseudo_count`` on the union.

    With a positive pseudo-count both kernels live on the union of the two
    supports and share its ``indices`` and ``indptr``; with 0 each keeps its
    own support (the dense kernels' zeros are not stored).
    """
    shape = (n_states * n_actions, n_states)
    if pseudo_count == 0:
        return tuple(_csr_kernel(c.astype(np.float64), *_csr_rows(k, *shape), shape) for k, c in (source, target))
    union = np.union1d(source[0], target[0])
    structure = _csr_rows(union, *shape)
    out = []
    for keys, counts in (source, target):
        values = np.zeros(len(union))
        values[np.searchsorted(union, keys)] = counts
        values += pseudo_count          # the dense path's c + pseudo_count on the union, entry for entry
        out.append(_csr_kernel(values, *structure, shape))
    return out[0], out[1]


def state_rewards(spec: PhysicsSpec, cfg: Config) -> np.ndarray:
    """``R[s, a]``: gymnasium's reward of one step from each cell centre at the source constants."""
    centres = cell_centres(cfg.dims)
    A = len(spec.action_names)
    states = np.repeat(centres, A, axis=0)
    actions = np.tile(np.arange(A), centres.shape[0])
    _, reward, _ = spec.simulate(cfg.source, states, actions)
    R = np.asarray(reward, dtype=np.float64).reshape(centres.shape[0], A)
    if spec.terminal:
        R = np.vstack([R, np.zeros((1, A))])
    return R


def features(spec: PhysicsSpec, cfg: Config) -> tuple[np.ndarray, tuple[str, ...]]:
    """Scaled cell centres (plus the terminal indicator), shape ``(S, M)``, and their names."""
    low = np.array([d.low for d in cfg.dims])
    high = np.array([d.high for d in cfg.dims])
    phi = (cell_centres(cfg.dims) - low) / (high - low)
    names = tuple(d.name for d in cfg.dims)
    if spec.terminal:
        phi = np.vstack([np.column_stack([phi, np.zeros(len(phi))]), np.r_[np.zeros(len(cfg.dims)), 1.0]])
        names = (*names, "terminal")
    return phi, names


def layout(spec: PhysicsSpec, cfg: Config) -> Layout:
    """Two chosen dimensions as the grid, ticks at their bin centres; the terminal state is not drawn.

    The terminal state has no position in the state space (it is "the episode is over"), so it gets
    :data:`ibe_core.mdp.OFF_GRID` rather than a row of its own that the axis would call an angle.
    """
    row_dim, col_dim = spec.layout_dims
    idx = cell_coordinates(cfg.dims)[:, [row_dim, col_dim]]
    rows, cols = cfg.dims[row_dim].bins, cfg.dims[col_dim].bins
    if spec.terminal:
        idx = np.vstack([idx, [OFF_GRID]])
    return Layout(
        shape=(rows, cols),
        cells=idx,
        labels=np.full((rows, cols), "", dtype=object),
        action_names=spec.action_names,
        action_arrows=np.zeros((len(spec.action_names), 2)),
        axis_names=(cfg.dims[row_dim].name, cfg.dims[col_dim].name),
        axis_ticks=(tuple(cfg.dims[row_dim].centres), tuple(cfg.dims[col_dim].centres)),
    )


def physics_kernels(spec: PhysicsSpec, cfg: Config):
    """Source and target kernels of a build: dense ``(S, A, S)`` arrays, or CSR ``(S*A, S)`` with ``sparse``."""
    rng = np.random.default_rng(cfg.seed)
    A = len(spec.action_names)
    if cfg.sparse:
        source, target = sparse_counts(spec, cfg, rng)
        return sparse_kernels(source, target, cfg.n_cells + int(spec.terminal), A, cfg.pseudo_count)
    starts, actions = draw_starts(cfg.dims, A, cfg.samples, rng)
    Cs = _simulation(spec, cfg, cfg.source, starts, actions)
    Ct = _simulation(spec, cfg, cfg.target, starts, actions)
    if spec.terminal:
        Cs[-1, :, -1] = Ct[-1, :, -1] = 1.0       # absorbing
    return smoothed_kernels(Cs, Ct, cfg.pseudo_count)


def make_physics(spec: PhysicsSpec, **params) -> ShiftProblem:
    """Build the source/target pair of a physics family (keywords: :func:`defaults`)."""
    cfg = check_params(spec, params)
    Ps, Pt = physics_kernels(spec, cfg)
    R = state_rewards(spec, cfg)
    phi, names = features(spec, cfg)
    title = f"{spec.title} ({'x'.join(str(d.bins) for d in cfg.dims)})"
    return ShiftProblem(
        source=TabularMDP(Ps, R, cfg.gamma, f"{title} source"),
        target=TabularMDP(Pt, R, cfg.gamma, f"{title} target"),
        features=phi,
        layout=layout(spec, cfg),
        name=spec.env,
        feature_names=names,
        params=recorded_params(spec, cfg, params),
    )


def recorded_params(spec: PhysicsSpec, cfg: Config, params: Mapping[str, object]) -> dict[str, object]:
    """``prob.params``: every keyword of :func:`defaults`, and the :data:`OPTIONS` that are not at their default."""
    out = {**defaults(spec), **{k: v for k, v in params.items() if k not in OPTIONS}}
    if cfg.sparse:
        out["sparse"] = True
    return out


# --------------------------------------------------------------------------- what changed


@dataclass(frozen=True)
class Change:
    """One physical constant that differs between source and target."""

    label: str
    source: float
    target: float
    unit: str

    def __str__(self) -> str:
        unit = f" {self.unit}" if self.unit else ""
        return f"{self.label} {self.source:g} → {self.target:g}{unit} ({self.target / self.source:.3g}×)"


def changes(spec: PhysicsSpec, params: Mapping[str, object]) -> list[Change]:
    """The constants whose source and target values differ, in the spec's order."""
    cfg = check_params(spec, params)
    return [Change(c.label, cfg.source[c.name], cfg.target[c.name], c.unit)
            for c in spec.constants if cfg.source[c.name] != cfg.target[c.name]]


def maker(spec: PhysicsSpec):
    """The ``make`` function of one physics family, its defaults in its signature.

    :func:`ibe_core.envs.parameters` reads the defaults from the signature, so
    every keyword and default lives in :func:`defaults` only.
    """

    def make(**params) -> ShiftProblem:
        return make_physics(spec, **params)

    make.__signature__ = inspect.Signature(
        [inspect.Parameter(k, inspect.Parameter.KEYWORD_ONLY, default=v) for k, v in defaults(spec).items()],
        return_annotation=ShiftProblem,
    )
    consts = "\n".join(f"    source_{c.name}, target_{c.name} : float > 0\n        {c.label} ({c.unit or 'no unit'}); "
                       f"gymnasium's value {c.nominal:g}" for c in spec.constants)
    bins = ", ".join(f"bins_{ax.key}={ax.bins}" for ax in spec.axes)
    make.__doc__ = f"""Build the {spec.title} shift problem from gymnasium's {spec.gym_id} dynamics.

    Parameters
    ----------
{consts}
    bins_* : int in [1, {MAX_BINS}]
        Bins per dimension ({bins}).
    samples : int, default {spec.samples}
        Start states per (cell, action).
    pseudo_count : float >= 0, default 0.5
        Added on the union of source and target supports of each pair.
    gamma : float in [0, 1), default {spec.gamma}
    seed : int >= 0
        Draws the start states (shared by source and target).
    sparse : bool, default False
        CSR ``(S*A, S)`` kernels instead of dense ``(S, A, S)`` ones, with the
        same probabilities; needed past {MAX_STATES} states (up to
        ``limits.MAX_SPARSE_STATES`` states and {MAX_SPARSE_STEPS:,} simulated steps).

    Returns
    -------
    ShiftProblem
        See :mod:`ibe_core.envs.physics` for the construction.
    """
    return make
