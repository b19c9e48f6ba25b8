"""The library boundary, probed table by table: every bad input gets a one-line ``ValueError`` naming it.

Two tables:

- ``SPECS``: every public function and class of the numerical modules, with
  valid arguments and the *kind* of each argument.  Each kind has a list of
  bad values (NaN, inf, huge integers, text, complex numbers, wrong shapes,
  empty and absurd sizes); the generic test replaces one argument at a time
  by each bad value of its kind and expects a ``ValueError`` whose message
  names that argument.  A new public function joins by adding one ``Spec``
  (``test_every_public_function_is_probed`` fails until it does).
- ``ROWS``: specific inputs with the exception type and message fragment
  they must produce (the size and magnitude limits, silent coercions, ...).

Besides: a numpy scalar or 0-d array holding a good value of a scalar kind
(``SCALAR_KINDS``) is accepted as that value, and a few accepted extremes
(values near 1e200 in the KL and chi-square balls, counts of 2**53, CSR
matrices with a stale canonical flag, complex sparse data with no imaginary
part, the smallest float as a tolerance) give proper answers.

Every call is on tiny problems, or refused before any work, so the module
runs in a few seconds.
"""
from __future__ import annotations

import importlib
import inspect
import io
import itertools
import re
import warnings
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
import pytest
import scipy.sparse as sp

from ibe_core import (
    baselines,
    envs,
    estimation,
    experiments,
    gym_env,
    kernels,
    planning,
    radius,
    sampling,
    service,
    side_info,
    simplex,
    theory,
)
from ibe_core import io as ibe_io
from ibe_core.baselines import FQIConfig, QLearningConfig
from ibe_core.mdp import Layout, ShiftProblem, TabularMDP
from ibe_core.sampling import Transitions

S, A = 3, 2
RNG = np.random.default_rng(0)


def _kernel(seed: int) -> np.ndarray:
    P = np.random.default_rng(seed).random((S, A, S)) + 0.1
    return P / P.sum(axis=2, keepdims=True)


PS, PT = _kernel(1), _kernel(2)
R = np.arange(S * A, dtype=np.float64).reshape(S, A)
V = np.array([0.0, 1.0, 2.0])
PHI = np.array([[0.0], [0.5], [1.0]])
COUNTS = np.ones((S, A, S))
TR = Transitions(np.array([0, 1, 2]), np.array([0, 1, 0]), np.array([1, 2, 0]))
DIST = side_info.oracle("distance", PS, PT)
DENS = side_info.oracle("density_global", PS, PT)
MOM = side_info.oracle("moment", PS, PT, features=PHI)
LAYOUT = Layout((1, 3), np.array([[0, 0], [0, 1], [0, 2]]), np.array([["S", "F", "G"]], dtype=object),
                ("left", "right"), np.array([[0, -1], [0, 1]]))
MDP_S, MDP_T = TabularMDP(PS, R, 0.9), TabularMDP(PT, R, 0.9)
ROWS_DF = pd.DataFrame({"env": ["e"] * 2, "method": ["vanilla"] * 2, "setting": ["nonrobust"] * 2, "n": [5, 5],
                        "run": [0, 1], "seed": [0, 0], "tv_error": [0.1, 0.2], "performance": [1.0, 2.0]})
HUGE = 10**400
CSV = b"s,a,s_next\n0,0,1\n1,1,2\n"
PROB = envs.make("frozen_lake")


def _big(shape) -> np.ndarray:
    """A read-only view of an absurd shape (no memory behind it): refused before any copy."""
    return np.broadcast_to(np.float64(0.5), shape)


# --------------------------------------------------------------------------- bad values per kind
_ARRAY = [
    ("nan", lambda g: _with(g, np.nan)),
    ("inf", lambda g: _with(g, -np.inf)),
    ("text", lambda g: np.full(np.shape(g), "0.5")),
    ("complex", lambda g: np.asarray(g) + 0.5j),
    ("objects", lambda g: np.full(np.shape(g), None, dtype=object)),
    ("huge int", lambda g: _object_with(g, HUGE)),
    ("extra axis", lambda g: np.asarray(g)[..., None]),
    ("empty", lambda g: np.zeros((0,) * np.ndim(g))),
    ("booleans", lambda g: np.ones(np.shape(g), dtype=bool)),
]


def _with(g, value) -> np.ndarray:
    arr = np.array(g, dtype=np.float64)
    arr.flat[0] = value
    return arr


def _rows(g) -> np.ndarray:
    """A dense kernel's ``(S*A, S)`` rows, the layout of a sparse one."""
    return np.asarray(g, dtype=np.float64).reshape(S * A, S)


def _object_with(g, value) -> np.ndarray:
    arr = np.array(g, dtype=object)
    arr.flat[0] = value
    return arr


KINDS: dict[str, list] = {
    "kernel": _ARRAY + [
        ("not stochastic", lambda g: np.asarray(g) * 2),
        ("negative", lambda g: _with(g, -0.5)),
        ("not square", lambda g: np.full((S, A, S + 1), 1 / (S + 1))),
        ("absurd", lambda g: _big((5000, 100, 5000))),
        ("sparse COO", lambda g: sp.coo_array(_rows(g))),
        ("sparse not stochastic", lambda g: sp.csr_array(_rows(g) * 2)),
        ("sparse nan", lambda g: sp.csr_array(_rows(_with(g, np.nan)))),
        ("sparse negative", lambda g: sp.csr_array(_rows(_with(g, -0.5)))),
        ("sparse wrong shape", lambda g: sp.csr_array(_rows(g)[1:])),
        ("sparse complex", lambda g: sp.csr_array(_rows(g) + 0.5j)),
        ("sparse booleans", lambda g: sp.csr_array(_rows(g) > 0)),
    ],
    "kernel shape": [
        ("not square", lambda g: np.full((S, A, S + 1), 1 / (S + 1))),
        ("extra axis", lambda g: np.asarray(g)[..., None]),
        ("sparse COO", lambda g: sp.coo_array(_rows(g))),
        ("sparse wrong shape", lambda g: sp.csr_array(_rows(g)[1:])),
    ],
    "rewards": _ARRAY + [
        ("wrong shape", lambda g: np.zeros((S + 1, A))),
        ("overflowing", lambda g: _with(g, 5e307)),
        ("absurd", lambda g: _big((10**5, 10**4))),
    ],
    "vector": _ARRAY + [("absurd", lambda g: _big((3 * 10**8,)))],
    "values": _ARRAY + [
        ("wrong length", lambda g: np.zeros(S + 1)),
        ("overflowing", lambda g: np.array([1e308, -1e308, 0.0])),
        ("absurd", lambda g: _big((3 * 10**8,))),
    ],
    "matrix": _ARRAY + [("absurd", lambda g: _big((10**5, 10**4)))],
    "bounds": _ARRAY + [
        ("negative", lambda g: _with(g, -1.0)),
        ("overflowing", lambda g: _with(g, 1e300)),
        ("absurd", lambda g: _big((10**5, 10**4) + np.shape(g)[2:])),
    ],
    "indices": [
        ("text", lambda g: np.array(["a"])), ("objects", lambda g: np.array([None], dtype=object)),
        ("uint64 max", lambda g: np.array([2**64 - 1], dtype=np.uint64)), ("fraction", lambda g: np.array([0.5])),
        ("nan", lambda g: np.array([np.nan])), ("two-dimensional", lambda g: np.zeros((1, 1), dtype=int)),
    ],
    "constraints": _ARRAY[:5] + [("wrong rows", lambda g: np.ones((S + 1, 1)))],
    "counts": _ARRAY + [
        ("negative", lambda g: _with(g, -1.0)),
        ("fraction", lambda g: _with(g, 0.5)),
        ("wrong shape", lambda g: np.ones((S + 1, A, S + 1))),
        ("past 2^53", lambda g: _with(g, 5e307)),
        ("sparse", lambda g: sp.csr_array(_rows(g))),
    ],
    "policy": [
        ("text", lambda g: np.array(["a"] * S)),
        ("objects", lambda g: np.array([None] * S, dtype=object)),
        ("out of range", lambda g: np.array([0, A, 0])),
        ("uint64 max", lambda g: np.full(S, 2**64 - 1, dtype=np.uint64)),
        ("fraction", lambda g: np.array([0.0, 0.5, 1.0])),
        ("nan", lambda g: np.array([0.0, np.nan, 1.0])),
        ("wrong length", lambda g: np.zeros(S + 1, dtype=int)),
        ("not stochastic", lambda g: np.full((S, A), 0.4)),
    ],
    "features": _ARRAY[:5] + [
        ("wrong rows", lambda g: np.ones((S + 1, 1))),
        ("one-dimensional", lambda g: np.ones(S)),
    ],
    "distribution": _ARRAY + [
        ("negative", lambda g: np.array([1.5, -0.5, 0.0])),
        ("not summing to 1", lambda g: np.array([0.5, 0.6, 0.0])),
        ("two-dimensional", lambda g: np.full((2, 2), 0.25)),
    ],
    "radius": [
        ("nan", lambda g: np.nan), ("inf", lambda g: np.inf), ("negative", lambda g: -0.1),
        ("text", lambda g: "0.5"), ("complex", lambda g: 0.1 + 1j), ("huge int", lambda g: HUGE),
        ("wrong shape", lambda g: np.zeros((S + 1, A))), ("None", lambda g: None), ("bool", lambda g: True),
        ("booleans", lambda g: np.ones((S, A), dtype=bool)),
    ],
    "scalar radius": [
        ("nan", lambda g: np.nan), ("inf", lambda g: np.inf), ("negative", lambda g: -0.1), ("above 1", lambda g: 1.5),
        ("text", lambda g: "0.5"), ("huge int", lambda g: HUGE), ("array", lambda g: np.zeros(2)), ("None", lambda g: None),
        ("bool", lambda g: True), ("array bool", lambda g: np.array(True)),
    ],
    "gamma": [
        ("nan", lambda g: np.nan), ("inf", lambda g: np.inf), ("negative", lambda g: -0.1), ("one", lambda g: 1.0),
        ("huge int", lambda g: HUGE), ("text", lambda g: "0.9"), ("bool", lambda g: True), ("None", lambda g: None),
        ("complex", lambda g: 0.5 + 0j), ("array bool", lambda g: np.array(True)), ("numpy bool", lambda g: np.bool_(False)),
    ],
    "positive int": [
        ("zero", lambda g: 0), ("negative", lambda g: -1), ("fraction", lambda g: 2.5), ("bool", lambda g: True),
        ("text", lambda g: "3"), ("None", lambda g: None), ("huge int", lambda g: HUGE),
        ("uint64 max", lambda g: np.uint64(2**64 - 1)), ("array bool", lambda g: np.array(True)),
        ("nan", lambda g: np.nan), ("array", lambda g: np.array([3])),
    ],
    "budget": [
        ("negative", lambda g: -1), ("past 10^7", lambda g: 10**7 + 1), ("huge int", lambda g: HUGE),
        ("fraction", lambda g: 2.5), ("text", lambda g: "10"), ("None", lambda g: None), ("nan", lambda g: np.nan),
        ("bool", lambda g: True), ("array bool", lambda g: np.array(True)),
    ],
    "seed": [
        ("negative", lambda g: -1), ("past 2^63", lambda g: 2**70), ("fraction", lambda g: 1.5), ("bool", lambda g: True),
        ("text", lambda g: "0"), ("None", lambda g: None), ("uint64 max", lambda g: np.uint64(2**64 - 1)),
    ],
    "factor": [
        ("nan", lambda g: np.nan), ("inf", lambda g: np.inf), ("negative", lambda g: -1.0), ("text", lambda g: "0.5"),
        ("huge int", lambda g: HUGE), ("None", lambda g: None), ("past 1e150", lambda g: 1e300),
        ("bool", lambda g: True), ("array bool", lambda g: np.array(True)),
    ],
    "draws": [
        ("zero", lambda g: 0), ("negative", lambda g: -1.0), ("nan", lambda g: np.nan), ("inf", lambda g: np.inf),
        ("subnormal", lambda g: 1e-320), ("overflowing", lambda g: 1e308), ("huge int", lambda g: HUGE),
        ("text", lambda g: "many"), ("bool", lambda g: True),
    ],
    "rng": [("int", lambda g: 0), ("None", lambda g: None), ("legacy", lambda g: np.random.RandomState(0))],
    "choice": [
        ("empty", lambda g: ""), ("unknown", lambda g: "nope"), ("int", lambda g: 5), ("list", lambda g: [g]),
    ],
    "info type": [("int", lambda g: 5), ("text", lambda g: "distance"), ("None", lambda g: None)],
    "info": [
        ("int", lambda g: 5), ("text", lambda g: "distance"),
        ("wrong shape", lambda g: side_info.Distance(np.ones((S + 1, A)))),
    ],
    "transitions": [
        ("int", lambda g: 5), ("tuple", lambda g: (g.s, g.a, g.s_next)),
        ("out of range", lambda g: Transitions([0], [A], [0])),
    ],
    "sizes": [
        ("empty", lambda g: []), ("zero", lambda g: [0]), ("fraction", lambda g: [2.5]), ("text", lambda g: "abc"),
        ("float", lambda g: 5.0), ("a million", lambda g: range(1, 10**6 + 1)), ("endless", lambda g: itertools.count(1)),
        ("huge int", lambda g: [HUGE]),
    ],
    "names": [("int", lambda g: 5), ("empty", lambda g: []), ("unknown", lambda g: ["nope"])],
    "path": [("int", lambda g: 5), ("empty", lambda g: "")],
    "callable": [("int", lambda g: 5), ("text", lambda g: "print")],
    "mapping": [("int", lambda g: 5), ("pairs", lambda g: [("r_t", 0.5)])],
    "layout": [("text", lambda g: "x"), ("int", lambda g: 5)],
    "strings": [("int", lambda g: 5), ("text", lambda g: "ab")],
    "frame": [("int", lambda g: 5), ("empty", lambda g: pd.DataFrame())],
    "level": [("zero", lambda g: 0.0), ("one", lambda g: 1.0), ("nan", lambda g: np.nan), ("text", lambda g: "0.9"),
              ("bool", lambda g: True)],
}


@dataclass(frozen=True)
class Spec:
    """A public callable, valid keyword arguments, and the kind of each argument to probe.

    ``names`` gives the word the message must contain when it differs from the argument name.
    """

    fn: object
    good: dict
    kinds: dict
    names: dict = field(default_factory=dict)

    @property
    def id(self) -> str:
        return f"{self.fn.__module__.rsplit('.', 1)[-1]}.{self.fn.__qualname__}"


def _sweep(**kw):
    args = {"env": "frozen_lake", "methods": ["vanilla"], "sample_sizes": [5], "runs": 1}
    return experiments.sweep(**{**args, **kw})


FQI = FQIConfig(n_estimators=2, iterations=2)
SPECS = [
    # mdp
    Spec(TabularMDP, {"P": PS, "R": R, "gamma": 0.9}, {"P": "kernel", "R": "rewards", "gamma": "gamma"}),
    Spec(ShiftProblem, {"source": MDP_S, "target": MDP_T, "features": PHI, "layout": LAYOUT},
         {"source": "layout", "features": "features", "layout": "layout", "feature_names": "strings",
          "params": "mapping"}),
    Spec(Layout, {"shape": (1, 3), "cells": LAYOUT.cells, "labels": LAYOUT.labels, "action_names": ("l", "r"),
                  "action_arrows": LAYOUT.action_arrows},
         {"shape": "layout", "action_names": "strings"}),
    # envs
    Spec(envs.make, {"name": "frozen_lake"}, {"name": "choice"}, {"name": "environment"}),
    Spec(envs.parameters, {"name": "taxi"}, {"name": "choice"}, {"name": "environment"}),
    Spec(envs.is_grid, {"name": "taxi"}, {"name": "choice"}, {"name": "environment"}),
    Spec(envs.title, {"name": "taxi"}, {"name": "choice"}, {"name": "environment"}),
    Spec(envs.is_physics, {"name": "taxi"}, {"name": "choice"}, {"name": "environment"}),
    Spec(envs.describe_shift, {"prob": envs.make("frozen_lake")}, {"prob": "layout"}),
    Spec(envs.from_gymnasium, {"env_id": "FrozenLake-v1"}, {"env_id": "path", "source_kwargs": "mapping",
                                                             "target_kwargs": "mapping"}),
    # kernels
    Spec(kernels.check_kernel, {"P": PT}, {"P": "kernel"}),
    Spec(kernels.check_kernel_pair, {"P": PS, "Q": PT}, {"P": "kernel", "Q": "kernel"}, {"P": "Ps", "Q": "Pt"}),
    Spec(kernels.check_counts, {"counts": COUNTS, "like": PT}, {"counts": "counts"}),
    Spec(kernels.to_dense, {"P": PT}, {"P": "kernel"}),
    Spec(kernels.to_sparse, {"P": PT}, {"P": "kernel"}),
    Spec(kernels.shape_of, {"P": PT}, {"P": "kernel shape"}),
    # sampling
    Spec(Transitions, {"s": [0], "a": [0], "s_next": [0]}, {"s": "indices", "s_next": "indices"},
         {"s": "Transitions.s", "s_next": "Transitions.s_next"}),
    Spec(sampling.check_sample_size, {"n": 5}, {"n": "budget"}),
    *[Spec(fn, {"P": PT, "n": 5, "rng": RNG}, {"P": "kernel", "n": "budget", "rng": "rng", "per_pair": "flag"})
      for fn in (sampling.sample_transitions, sampling.sample_counts)],
    Spec(sampling.rollout, {"P": PT, "R": R, "policy": np.zeros(S, dtype=int), "start": 0, "steps": 3, "rng": RNG},
         {"P": "kernel", "R": "rewards", "policy": "policy", "start": "whole", "steps": "positive int", "rng": "rng"}),
    Spec(sampling.counts_from_transitions, {"tr": TR, "n_states": S, "n_actions": A},
         {"tr": "transitions", "n_states": "positive int", "n_actions": "positive int", "sparse": "flag"}),
    # side information
    Spec(side_info.Distance, {"d": np.ones((S, A))}, {"d": "bounds"}),
    Spec(side_info.Density, {"B": np.ones((S, A))}, {"B": "bounds"}),
    Spec(side_info.Density, {"B": np.ones((S, A, S))}, {"B": "bounds"}),
    Spec(side_info.Moment, {"features": PHI, "delta": np.ones((S, A, 1))}, {"features": "features", "delta": "bounds"}),
    Spec(side_info.oracle, {"kind": "distance", "Ps": PS, "Pt": PT},
         {"kind": "choice", "Ps": "kernel", "Pt": "kernel", "slack": "factor"}, {"kind": "side-information kind"}),
    Spec(side_info.perturb, {"info": DIST, "factor": 0.5}, {"info": "info type", "factor": "factor"},
         {"info": "side information"}),
    Spec(side_info.violation, {"info": DIST, "Ps": PS, "P": PT}, {"info": "info", "Ps": "kernel", "P": "kernel"},
         {"info": "side information"}),
    Spec(side_info.contains, {"info": DIST, "Ps": PS, "P": PT}, {"Ps": "kernel", "P": "kernel", "tol": "factor"}),
    Spec(side_info.check_feasible, {"info": DENS, "Ps": PS}, {"info": "info", "Ps": "kernel"},
         {"info": "side information"}),
    Spec(side_info.check_side_info, {"info": DIST, "shape": (S, A, S)}, {"info": "info"},
         {"info": "side information"}),
    Spec(side_info.capacity, {"info": DENS, "Ps": PS}, {"info": "info", "Ps": "kernel"}, {"info": "side information"}),
    Spec(side_info.density_ratio, {"Ps": PS, "Pt": PT}, {"Ps": "kernel", "Pt": "kernel"}),
    # estimation
    Spec(estimation.estimate, {"counts": COUNTS, "Ps": PS, "info": DIST},
         {"counts": "counts", "Ps": "kernel", "info": "info", "prior": "choice", "backend": "choice"},
         {"info": "side information"}),
    Spec(estimation.estimate_method, {"method": "distance", "counts": COUNTS, "Ps": PS, "Pt": PT},
         {"method": "choice", "counts": "counts", "Ps": "kernel", "Pt": "kernel", "slack": "factor"}),
    Spec(estimation.estimate_with, {"method": "distance", "counts": COUNTS, "Ps": PS, "info": DIST},
         {"method": "choice", "counts": "counts", "Ps": "kernel", "info": "info", "backend": "choice"},
         {"info": "side information"}),
    Spec(estimation.log_likelihood, {"counts": COUNTS, "P": PT}, {"counts": "counts", "P": "kernel"}),
    # planning
    *[Spec(fn, {"P": PT, "R": R, "gamma": 0.9},
           {"P": "kernel", "R": "rewards", "gamma": "gamma", "radius": "radius", "tol": "factor",
            "max_iter": "positive int"})
      for fn in (planning.solve, planning.value_iteration)],
    Spec(planning.evaluate, {"policy": np.zeros(S, dtype=int), "P": PT, "R": R, "gamma": 0.9},
         {"policy": "policy", "P": "kernel", "R": "rewards", "gamma": "gamma", "radius": "radius"}),
    Spec(planning.PolicyEvaluator, {"P": PT, "R": R, "gamma": 0.9},
         {"P": "kernel", "R": "rewards", "gamma": "gamma", "radius": "radius", "tol": "factor",
          "max_iter": "positive int"}),
    *[Spec(fn, {"P": PT, "R": R, "gamma": 0.9, "V": V},
           {"P": "kernel", "R": "rewards", "gamma": "gamma", "V": "values", "radius": "radius"})
      for fn in (planning.q_values, planning.bellman_operator, planning.greedy_policy)],
    Spec(planning.worst_case_tv, {"P": PT, "V": V, "radius": 0.1}, {"P": "kernel", "V": "values", "radius": "radius"}),
    Spec(planning.worst_case, {"P": PT, "V": V, "radius": 0.1}, {"P": "kernel", "V": "values", "radius": "radius"}),
    Spec(planning.tied_actions, {"P": PT, "R": R, "gamma": 0.9, "V": V},
         {"P": "kernel", "R": "rewards", "gamma": "gamma", "V": "values", "radius": "radius"}),
    Spec(planning.performance, {"V": V}, {"V": "vector"}),
    Spec(planning.trace, {"P": PT, "R": R, "gamma": 0.9, "method": "pi"},
         {"P": "kernel", "R": "rewards", "gamma": "gamma", "radius": "radius", "method": "choice",
          "tol": "factor", "max_iter": "positive int"}),
    Spec(planning.adversary, {"p": PT[0, 0], "V": V, "radius": 0.1},
         {"p": "distribution", "V": "values", "radius": "factor"}),
    # theory
    Spec(theory.tv_per_pair, {"P_hat": PS, "P": PT}, {"P_hat": "kernel", "P": "kernel"}),
    Spec(theory.max_tv, {"P_hat": PS, "P": PT}, {"P_hat": "kernel", "P": "kernel"}),
    Spec(theory.reward_span, {"R": R}, {"R": "matrix"}),
    *[Spec(fn, {"P_hat": PS, "P": PT, "gamma": 0.9, "R": R},
           {"P_hat": "kernel", "P": "kernel", "gamma": "gamma", "R": "rewards"})
      for fn in (theory.training_bound, theory.evaluation_bound)],
    Spec(theory.constrained_crb, {"p": [0.5, 0.5, 0.0], "n": 10, "F": np.ones(3)},
         {"p": "distribution", "n": "draws", "F": "constraints"}),
    Spec(theory.cramer_rao_diagonal, {"p": [0.5, 0.5, 0.0], "n": 10, "features": PHI},
         {"p": "distribution", "n": "draws", "features": "constraints"}),
    Spec(theory.fim_trace, {"n": 10, "moments_bound": [0.3], "support": [0.0, 0.5, 1.0]},
         {"n": "draws", "moments_bound": "vector", "support": "vector"}),
    Spec(theory.fim_trace_unconstrained, {"n": 10, "k": 3}, {"n": "draws", "k": "positive int"}),
    Spec(theory.lower_bound, {"policy": np.zeros(S, dtype=int), "P_hat": PS, "R": R, "gamma": 0.9, "radius": 0.1},
         {"policy": "policy", "P_hat": "kernel", "R": "rewards", "gamma": "gamma", "radius": "radius"},
         {"P_hat": "P"}),
    # baselines
    Spec(QLearningConfig, {}, {"passes": "positive int"}),
    Spec(FQIConfig, {}, {"n_estimators": "positive int", "iterations": "positive int",
                         "min_samples_leaf": "positive int", "backend": "choice"}, {"backend": "FQI backend"}),
    Spec(baselines.check_transitions, {"transitions": TR, "n_states": S, "n_actions": A},
         {"transitions": "transitions"}),
    Spec(baselines.greedy_policy, {"Q": R}, {"Q": "matrix"}),
    *[Spec(fn, {"transitions": TR, "R": R, "gamma": 0.9, "rng": RNG, "config": QLearningConfig(passes=1)},
           {"transitions": "transitions", "R": "matrix", "gamma": "gamma", "rng": "rng"})
      for fn in (baselines.q_learning, baselines.q_learning_values)],
    *[Spec(fn, {"transitions": TR, "R": R, "gamma": 0.9, "features": PHI, "rng": RNG, "config": FQI},
           {"transitions": "transitions", "R": "rewards", "gamma": "gamma", "features": "features", "rng": "rng"})
      for fn in (baselines.fqi, baselines.fqi_values)],
    *[Spec(fn, {"target_transitions": TR, "source_transitions": TR, "Ps": PS, "Pt": PT, "R": R, "gamma": 0.9,
                "features": PHI, "rng": RNG, "config": FQI},
           {"target_transitions": "transitions", "source_transitions": "transitions", "Ps": "kernel", "Pt": "kernel",
            "R": "rewards", "gamma": "gamma", "features": "features", "rng": "rng"},
           {"target_transitions": "transitions", "source_transitions": "source transitions"})
      for fn in (baselines.iwfqi, baselines.iwfqi_values)],
    Spec(baselines.importance_weights, {"transitions": TR, "Ps": PS, "Pt": PT},
         {"transitions": "transitions", "Ps": "kernel", "Pt": "kernel"}),
    Spec(baselines.pair_inputs, {"features": PHI, "n_actions": A}, {"features": "matrix", "n_actions": "positive int"}),
    Spec(baselines.dro_policy, {"Ps": PS, "R": R, "gamma": 0.9, "radius": 0.1},
         {"Ps": "kernel", "R": "rewards", "gamma": "gamma", "radius": "radius"}, {"Ps": "P"}),
    Spec(baselines.over_conservative_radius, {"Ps": PS, "Pt": PT, "radius": 0.1},
         {"Ps": "kernel", "Pt": "kernel", "radius": "radius"}),
    Spec(baselines.over_conservative_dro_policy, {"Ps": PS, "Pt": PT, "R": R, "gamma": 0.9, "radius": 0.1},
         {"Ps": "kernel", "Pt": "kernel", "R": "rewards", "gamma": "gamma", "radius": "radius"}),
    Spec(baselines.source_optimal_policy, {"Ps": PS, "R": R, "gamma": 0.9},
         {"Ps": "kernel", "R": "rewards", "gamma": "gamma", "radius": "radius"}, {"Ps": "P"}),
    Spec(baselines.target_optimal_policy, {"Pt": PT, "R": R, "gamma": 0.9},
         {"Pt": "kernel", "R": "rewards", "gamma": "gamma", "radius": "radius"}, {"Pt": "P"}),
    # radius
    Spec(radius.check_delta, {"delta": 0.05}, {"delta": "probability"}),
    Spec(radius.concentration, {"counts": COUNTS, "delta": 0.05},
         {"counts": "counts alone", "delta": "probability", "method": "choice", "unsampled": "radius",
          "n_outcomes": "outcomes"}),
    Spec(radius.side_bound, {"info": DIST, "Ps": PS, "P_hat": PT}, {"info": "info", "Ps": "kernel", "P_hat": "kernel"},
         {"info": "side information"}),
    Spec(radius.ibe, {"counts": COUNTS, "P_hat": PT, "Ps": PS, "info": DIST, "delta": 0.05},
         {"counts": "counts", "P_hat": "kernel", "Ps": "kernel", "info": "info", "delta": "probability",
          "method": "choice"}, {"info": "side information"}),
    Spec(radius.data_bound, {"counts": COUNTS, "P_hat": PT, "delta": 0.05},
         {"counts": "counts", "P_hat": "kernel", "delta": "probability", "method": "choice"}),
    # io
    Spec(ibe_io.load_problem, {"source": ibe_io.problem_bytes(PROB)}, {"source": "file", "max_bytes": "positive int"},
         {"source": "problem file"}),
    Spec(ibe_io.save_problem, {"prob": PROB, "path": io.BytesIO()}, {"prob": "problem", "path": "out path"}),
    Spec(ibe_io.problem_bytes, {"prob": PROB}, {"prob": "problem"}),
    *[Spec(fn, {"source": CSV, "n_states": S, "n_actions": A},
           {"source": "file", "n_states": "positive int", "n_actions": "positive int", "max_bytes": "positive int",
            "max_lines": "positive int"}, {"source": "transitions file"})
      for fn in (ibe_io.read_transitions, ibe_io.load_transitions)],
    Spec(ibe_io.transitions_csv, {"tr": TR}, {"tr": "transitions record"}),
    Spec(ibe_io.estimate_bytes, {"P_hat": PT, "method": "distance", "counts": COUNTS},
         {"P_hat": "kernel", "method": "text", "counts": "counts"}),
    Spec(ibe_io.policy_csv, {"policy": np.array([0, 1, 0]), "state_labels": ["a", "b", "c"],
                             "action_names": ["l", "r"]},
         {"policy": "action list", "state_labels": "labels", "action_names": "labels"}),
    # gym_env
    Spec(gym_env.TabularEnv, {"P": PT, "R": R}, {"P": "kernel", "R": "rewards", "gamma": "gamma",
                                                  "initial": "start", "render_mode": "choice"}),
    # experiments
    Spec(_sweep, {}, {"env": "choice", "methods": "names", "sample_sizes": "sizes", "runs": "positive int",
                      "setting": "names", "radius": "scalar radius", "seed": "seed", "env_params": "mapping",
                      "cache_dir": "path", "progress": "callable", "config": "int-like", "metrics": "names"},
         {"env": "environment", "sample_sizes": "sample size|sample_sizes", "methods": "method",
          "metrics": "metric"}),
    Spec(experiments.check_methods, {"methods": ["vanilla"]}, {"methods": "names"}, {"methods": "method"}),
    Spec(experiments.method_info, {"name": "vanilla"}, {"name": "choice"}, {"name": "method"}),
    Spec(experiments.figure_spec, {"number": 2}, {"number": "choice"}, {"number": "figure"}),
    Spec(experiments.fim_rows, {"sizes": [1, 10]}, {"sizes": "sizes"}, {"sizes": "size"}),
    Spec(experiments.cell_counts, {"env": "frozen_lake", "n": 10, "run": 0},
         {"env": "choice", "n": "positive int", "run": "whole", "seed": "seed", "env_params": "mapping"},
         {"env": "environment", "n": "sample size"}),
    Spec(experiments.select_side_info, {"transitions": TR, "Ps": PS, "candidates": {"vanilla": None}, "folds": 2,
                                        "rng": RNG},
         {"transitions": "transitions", "Ps": "kernel", "rng": "rng"}),
    Spec(experiments.summarize, {"rows": ROWS_DF}, {"rows": "frame", "level": "level"}),
    Spec(experiments.study_rows, {"study": "misspec", "env": "frozen_lake", "methods": ["distance"],
                                  "sample_sizes": [5], "runs": 1, "grid": [1.0]},
         {"study": "choice", "env": "choice", "methods": "names", "sample_sizes": "sizes", "runs": "positive int",
          "seed": "seed", "radius": "scalar radius", "env_params": "mapping", "cache_dir": "path",
          "progress": "callable"},
         {"env": "environment", "sample_sizes": "sample size|sample_sizes", "methods": "method"}),
    Spec(experiments.study_total, {"study": "ties", "methods": ["vanilla"], "sample_sizes": [5], "runs": 1},
         {"study": "choice", "methods": "names", "sample_sizes": "sizes", "runs": "positive int"},
         {"sample_sizes": "sample size|sample_sizes", "methods": "method"}),
    Spec(experiments.summarize_study, {"rows": ROWS_DF.assign(ties="first"), "study": "ties"},
         {"rows": "frame", "study": "choice", "level": "level"}),
    Spec(experiments.markdown_table, {"rows": ROWS_DF, "sizes": (5,)}, {"rows": "frame", "level": "level"}),
    Spec(experiments.SweepConfig, {}, {"iwfqi_source_per_pair": "whole", "estimation_backend": "choice"},
         {"estimation_backend": "backend"}),
    # drawing side information on a simplex slice
    Spec(simplex.region_on_simplex, {"info": DIST, "Ps": PS, "s": 0, "a": 0, "states": (0, 1, 2)},
         {"info": "info", "Ps": "kernel", "s": "whole", "a": "whole", "states": "names"},
         {"info": "side information"}),
    Spec(simplex.make_slice, {"base": PS[0, 0], "states": (0, 1, 2)}, {"base": "distribution", "states": "names"}),
    Spec(simplex.loglik_levels, {"counts_row": np.ones(S), "states": (0, 1, 2)},
         {"counts_row": "vector", "n_rays": "positive int"}, {"counts_row": "counts|states"}),
]
KINDS["whole"] = [k for k in KINDS["positive int"] if k[0] != "zero"] + [("negative", lambda g: -1)]
KINDS["probability"] = [k for k in KINDS["gamma"] if k[0] != "one"] + [("zero", lambda g: 0.0), ("one", lambda g: 1.0),
                                                                     ("array", lambda g: np.full(2, 0.05))]
KINDS["file"] = [("int", lambda g: 5), ("None", lambda g: None), ("list", lambda g: [g]),
                 ("directory", lambda g: "."), ("missing file", lambda g: "no/such/file"), ("device", lambda g: "/dev/zero")]
KINDS["counts alone"] = [k for k in KINDS["counts"] if k[0] != "wrong shape"] + [
    ("not square", lambda g: np.ones((S, A, S + 1)))]
KINDS["outcomes"] = [k for k in KINDS["positive int"] if k[0] != "None"] + [("past S", lambda g: S + 1)]
KINDS["transitions record"] = [k for k in KINDS["transitions"] if k[0] != "out of range"]
KINDS["flag"] = [("int", lambda g: 1), ("text", lambda g: "yes"), ("None", lambda g: None),
                 ("matrix", lambda g: np.zeros((2, 2)))]
KINDS["out path"] = [("int", lambda g: 5), ("None", lambda g: None), ("empty", lambda g: ""),
                     ("directory", lambda g: "."), ("under /proc", lambda g: "/proc/ibe_probe.npz"),
                     ("text buffer", lambda g: io.StringIO())]
KINDS["problem"] = [("int", lambda g: 5), ("text", lambda g: "frozen_lake"), ("mdp", lambda g: MDP_S)]
KINDS["text"] = [("int", lambda g: 5), ("None", lambda g: None), ("bytes", lambda g: b"x")]
KINDS["labels"] = [("int", lambda g: 5), ("text", lambda g: "ab"), ("too few", lambda g: list(g)[:1]),
                   ("objects", lambda g: [None] * len(g))]
KINDS["action list"] = [k for k in KINDS["policy"] if k[0] not in ("out of range", "wrong length", "not stochastic")] + [
    ("booleans", lambda g: np.array([True, False, True])), ("negative", lambda g: np.array([0, -1, 0])),
    ("out of range", lambda g: np.array([0, 5, 0])), ("two-dimensional", lambda g: np.zeros((S, 1), dtype=int))]
KINDS["start"] = [("nan", lambda g: np.array([np.nan, 0.5, 0.5])), ("complex", lambda g: np.array([0.5 + 1j, 0.5, 0])),
                  ("text", lambda g: "abc"), ("out of range", lambda g: S), ("bool", lambda g: True),
                  ("wrong length", lambda g: np.full(S + 1, 1 / (S + 1))), ("not summing to 1", lambda g: np.ones(S)),
                  ("objects", lambda g: [None] * S), ("ragged", lambda g: [[0.5], [0.5, 0]])]
KINDS["int-like"] = [("int", lambda g: 5), ("dict", lambda g: {"fqi": 1})]

#: Public names that take no user input, or are documented to trust already-checked arrays.
EXEMPT = {
    "envs.names": "takes no arguments",
    "sampling.cumulative_rows": "inner kernel on a checked kernel (documented)",
    "sampling.cumulative_entries": "inner kernel on a checked sparse kernel (documented)",
    "kernels.is_sparse": "a predicate on any object",
    "kernels.describe_kind": "a label for messages, of any object",
    "kernels.row_label": "formats a row index for messages",
    "kernels.rows_of": "a view of a checked kernel (documented)",
    "kernels.from_rows": "reshapes rows built from a checked kernel (documented)",
    "kernels.freeze": "a read-only version of a checked kernel (documented)",
    "kernels.kernel_bytes": "the size of a checked kernel (documented)",
    "kernels.row_sums": "inner helper on checked matrices (documented)",
    "kernels.row_ids": "inner helper on the row pointers of a checked matrix (documented)",
    "kernels.segment_cumsum": "inner helper on the entries of a checked matrix (documented)",
    "kernels.row_max": "inner helper on checked matrices (documented)",
    "kernels.check_sparse_bounds": "the sparse branch of side_info.Density (its messages: tests/test_sparse_kernels.py)",
    "sampling.inverse_cdf": "inner kernel on checked arrays (documented)",
    "sampling.Episode": "a result record built by rollout",
    "side_info.excess": "documented as the unchecked twin of violation()",
    "side_info.InfeasibleSideInformation": "an exception type",
    "planning.PlanResult": "a result record built by the solvers",
    "planning.Trace": "a result record built by trace()",
    "planning.Adversary": "a result record built by adversary()",
    "theory.LowerBound": "a result record built by lower_bound",
    "estimation.estimate_trusted": "the unchecked twin of estimate, for inputs a sweep made (documented)",
    "estimation.method_prior": "a lookup on a method name checked by its callers",
    "theory.tv_per_pair_trusted": "the unchecked twin of tv_per_pair, on checked kernels (documented)",
    "theory.training_bound_of": "arithmetic on the checked pieces of training_bound (documented)",
    "theory.tv_radius": "entrywise formula on a radius of any shape and size (KL radii may exceed 1)",
    "experiments.Selection": "a result record built by select_side_info",
    "experiments.selection_study": "a study over registered environments; its arguments reach checked functions",
    "baselines.fitted_q_values": "documented to take validated transition arrays",
    "experiments.MethodInfo": "a registry record",
    "experiments.CellCache": "built by sweep(), which checks cache_dir first",
    "experiments.FigureSpec": "a registry record",
    "experiments.sweep_figure_numbers": "takes no arguments",
    "experiments.fim_priors": "a keyword table; theory.fim_trace checks the bounds it holds",
    "simplex.half_planes": "inner step of region_on_simplex, on its checked arguments",
    "simplex.clip_polygon": "inner step of region_on_simplex, on the half-planes it built",
    "simplex.polygon_area": "geometry of a polygon the module built (for drawing)",
    "simplex.to_cartesian": "geometry of points the module built (for drawing)",
    "simplex.Region": "a result record",
    "simplex.Slice": "a result record built by make_slice",
    "simplex.LevelSets": "a result record",
    "io.csv_cell": "takes any value (text that would start a formula is quoted, anything else returned as is)",
    "gym_env.register": "takes no arguments",
}
PROBED_MODULES = ("mdp", "envs", "kernels", "sampling", "side_info", "estimation", "planning", "theory", "baselines",
                  "experiments", "simplex", "radius", "io", "gym_env")


def _cases():
    for spec in SPECS:
        for arg, kind in spec.kinds.items():
            yield pytest.param(spec, arg, kind, id=f"{spec.id}-{arg}")


def _mentions(message: str, words: str) -> bool:
    """Whether the message names one of ``words`` ("a|b"), as a word (a plural counts)."""
    return any(re.search(rf"(?<![A-Za-z_]){re.escape(w)}s?(?![a-z_])", message, flags=re.IGNORECASE)
               for w in words.split("|"))


@pytest.mark.parametrize("spec, arg, kind", list(_cases()))
def test_bad_argument_is_refused_naming_it(spec, arg, kind):
    """Each bad value of the argument's kind, in turn: a one-line ValueError that names the argument."""
    good = spec.good.get(arg, _default(spec.fn, arg))
    word = spec.names.get(arg, arg)
    problems = []
    for label, make in KINDS[kind]:
        problem = _probe(spec.fn, {**spec.good, arg: make(good)}, word)
        if problem:
            problems.append(f"{label}: {problem}")
    assert not problems, f"{spec.id}({arg}=...):\n  " + "\n  ".join(problems)


def _probe(fn, kwargs, word: str) -> str | None:
    """What is wrong with the way ``fn(**kwargs)`` fails, or None if it fails as it should."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a RuntimeWarning or ComplexWarning is a silent failure here
        try:
            fn(**kwargs)
        except ValueError as exc:
            message = str(exc)
        except Exception as exc:  # any other exception is what the probe looks for
            return f"raw {type(exc).__name__}: {exc}"
        else:
            return "accepted"
    if "\n" in message:
        return f"message spans several lines: {message!r}"
    if not _mentions(message, word):
        return f"message does not name {word!r}: {message}"
    return None


def _default(fn, arg):
    target = experiments.sweep if fn is _sweep else fn
    param = inspect.signature(target).parameters[arg]
    return None if param.default is inspect.Parameter.empty else param.default


def test_every_public_function_is_probed():
    probed = [spec.fn for spec in SPECS] + [experiments.sweep]
    missing = []
    for short in PROBED_MODULES:
        module = importlib.import_module(f"ibe_core.{short}")
        # names a module re-exports in its __all__ (from private modules) are public too
        exported = set(getattr(module, "__all__", ()))
        for name in list(getattr(module, "__all__", dir(module))):
            obj = getattr(module, name)
            home = getattr(obj, "__module__", "") or ""
            if name.startswith("_") or not callable(obj) or not (home.startswith(f"ibe_core.{short}") or name in exported):
                continue
            if not any(obj is fn for fn in probed) and f"{short}.{name}" not in EXEMPT:
                missing.append(f"{short}.{name}")
    assert not missing, f"add a Spec (or an EXEMPT reason) for: {', '.join(missing)}"


def test_the_good_arguments_are_accepted():
    for spec in SPECS:
        spec.fn(**spec.good)


#: Kinds of scalar arguments: a numpy scalar or a 0-d array holding a good value is that value.
SCALAR_KINDS = ("gamma", "positive int", "whole", "budget", "seed", "factor", "draws", "level", "probability",
                "scalar radius", "radius", "outcomes")


def _numpy_forms(value) -> list:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return []
    scalar = np.int64(value) if isinstance(value, int) else np.float64(value)
    return [scalar, np.array(value)]


def test_numpy_scalars_and_zero_dimensional_arrays_are_the_numbers_they_hold():
    problems = []
    for spec in SPECS:
        for arg, kind in spec.kinds.items():
            if kind not in SCALAR_KINDS:
                continue
            for form in _numpy_forms(spec.good.get(arg, _default(spec.fn, arg))):
                try:
                    with warnings.catch_warnings():
                        warnings.simplefilter("error")
                        spec.fn(**{**spec.good, arg: form})
                except Exception as exc:  # noqa: BLE001 -- every refusal is a finding here
                    problems.append(f"{spec.id}({arg}={form!r}): {type(exc).__name__}: {exc}")
    assert not problems, "\n".join(problems)


# --------------------------------------------------------------------------- specific rows
def _grid_problem_with(**kw):
    prob = envs.make("frozen_lake")
    return ShiftProblem(prob.source, prob.target, prob.features, **kw)


ROWS = [
    # allocation bombs: refused before allocating, the message gives the size asked and the limit
    (lambda: sampling.counts_from_transitions(TR, 10**5, 100), ValueError, r"n_states must be a whole number in \[1, 5,000\]"),
    (lambda: sampling.counts_from_transitions(TR, 5000, 100), ValueError,
     r"5,000 x 100 x 5,000 = 2,500,000,000 entries \(18.6 GiB\); at most 134,217,728 \(1 GiB\)"),
    (lambda: theory.constrained_crb(np.full(40_000, 1 / 40_000), 10, np.ones(40_000)), ValueError,
     r"Cramér–Rao matrix would have 40,000 x 40,000 = 1,600,000,000 entries"),
    (lambda: experiments.sweep("frozen_lake", runs=10**8), ValueError, r"x 100000000 runs = \d+ cells; at most 200,000"),
    (lambda: TabularMDP(_big((5000, 100, 5000)), np.zeros((5000, 100)), 0.9), ValueError,
     r"P would have 5,000 x 100 x 5,000 = 2,500,000,000 entries"),
    (lambda: kernels.check_kernel(sp.csr_array((np.ones(3), [0, 1, 2], [0, 1, 2, 3]), shape=(3, 10**8))), ValueError,
     r"rows are not a multiple of its 100,000,000 columns"),
    (lambda: sampling.counts_from_transitions(TR, 10**8, 1, sparse=True), ValueError,
     r"n_states must be a whole number in \[1, 10,000,000\]"),
    # sparse kernels: located messages, no mixing of kinds
    (lambda: side_info.oracle("distance", PS, kernels.to_sparse(PT)), ValueError,
     r"Ps is a dense \(S, A, S\) array but Pt is a scipy.sparse CSR \(S·A, S\) matrix"),
    (lambda: ShiftProblem(MDP_S, TabularMDP(kernels.to_sparse(PT), R, 0.9), PHI), ValueError,
     r"source kernel is a dense .* but target is a scipy.sparse CSR"),
    (lambda: sampling.sample_counts(sp.csr_array(_rows(PT) * np.array([[1.0]] * 5 + [[0.98]])), 5, RNG), ValueError,
     r"^P row 5 \(s=2, a=1\) sums to 0.98; each row must sum to 1$"),
    # moment side information: the feature count sizes the exact solver's work (refused before any moment)
    (lambda: side_info.Moment(np.ones((4, 20_000)), np.full((4, 3, 20_000), 0.01)), ValueError,
     r"features has 20,000 columns \(features M\); at most 256 are supported"),
    (lambda: side_info.Moment(np.broadcast_to(1.0, (5000, 200)), np.broadcast_to(0.01, (5000, 2, 200))), ValueError,
     r"needs S x A x M x M = 200,000,000 numbers"),
    (lambda: side_info.oracle("moment", PS, PT, features=np.ones((S, 300))), ValueError,
     r"features has 300 columns \(features M\); at most 256"),
    (lambda: baselines.fqi(TR, R, 0.9, PHI, RNG, config=QLearningConfig()), ValueError,
     r"config must be a baselines.FQIConfig, got QLearningConfig"),
    (lambda: baselines.check_transitions(TR, 0, A), ValueError, r"n_states must be a whole number"),
    # hangs: capped (and the FIM program solved through its dual, fast up to the cap)
    (lambda: theory.fim_trace(10, [0.2], support=np.linspace(0, 1, 30_000)), ValueError,
     r"support has 30,000 points; at most 20,000"),
    (lambda: theory.fim_trace(10, [0.2], support=np.linspace(0, 1, 600), backend="cvxpy"), ValueError,
     r"support has 600 points; at most 500 are supported with backend='cvxpy'"),
    (lambda: _sweep(sample_sizes=range(1, 10**6 + 1)), ValueError, r"sample_sizes must hold at most 100 sizes, got 1,000,000"),
    # overflow from finite input
    (lambda: planning.solve(PT, np.full((S, A), 5e307), 0.9), ValueError, r"R\[0, 0\] is 5e\+307; entries must lie in"),
    (lambda: planning.evaluate(np.zeros(S, int), PT, np.full((S, A), 5e307), 0.9), ValueError, r"R\[0, 0\] is 5e\+307"),
    (lambda: planning.worst_case_tv(PT, np.array([1e308, -1e308, 0.0]), 0.1), ValueError,
     r"V\[0\] is 1e\+308; entries must lie in \[-1e\+200, 1e\+200\]"),
    (lambda: theory.training_bound(PS, PT, 0.9, np.array([[1e308, -1e308]] * S)), ValueError, r"R\[0, 0\] is 1e\+308"),
    (lambda: theory.cramer_rao_diagonal([0.5, 0.5], 1e-320), ValueError, r"got 1e-320"),
    (lambda: theory.fim_trace(10, [0.0]), ValueError, r"has every entry at least 1e-09 and meets E\[x\^1\] <= 0"),
    (lambda: theory.fim_trace(10, [0.5], support=[0.0, 1e200]), ValueError, r"rescale the support"),
    # huge Python integers
    (lambda: planning.solve(PT, R, 10**400), ValueError, r"gamma must be a number in \[0, 1\), got an integer of 401 digits"),
    (lambda: side_info.perturb(DIST, 10**400), ValueError, r"factor must be a number in \(0, 1e\+150\]"),
    (lambda: _sweep(seed=2**70), ValueError, r"seed must be a whole number ≥ 0 below 2\^63"),
    # wrong types reaching internals
    (lambda: _grid_problem_with(params=5), ValueError, r"params must be a mapping"),
    (lambda: _grid_problem_with(feature_names=5), ValueError, r"feature_names must be a tuple of strings"),
    (lambda: _grid_problem_with(layout="x"), ValueError, r"layout must be an mdp.Layout or None, got str"),
    (lambda: planning.evaluate(np.array([None] * S, dtype=object), PT, R, 0.9), ValueError, r"policy must be a numeric"),
    (lambda: planning.evaluate(np.array(["0"] * S), PT, R, 0.9), ValueError, r"policy must be a numeric array, got text"),
    (lambda: _sweep(methods=5), ValueError, r"methods must be a name or a list of names"),
    (lambda: _sweep(setting=None), ValueError, r"setting must be a name or a list of names"),
    (lambda: _sweep(setting=5), ValueError, r"setting must be a name or a list of names"),
    (lambda: _sweep(cache_dir=5), ValueError, r"cache_dir must be a directory path"),
    (lambda: _sweep(progress=5), ValueError, r"progress must be a function"),
    # silent coercions
    (lambda: TabularMDP(PT + 0.5j, R, 0.9), ValueError, r"entries must be real \(no imaginary part\)"),
    (lambda: planning.solve(PT, R, 0.9, radius="0.5"), ValueError, r"radius must be a numeric array, got text '0.5'"),
    (lambda: estimation.estimate(COUNTS, PS, None, prior=""), ValueError, r"Unknown prior ''; allowed: uniform, source"),
    (lambda: Transitions(np.array([2**64 - 1], dtype=np.uint64), [0], [0]), ValueError,
     r"Transitions.s\[0\] = 18446744073709551615 does not fit a signed 64-bit integer"),
    # maps count rows and columns from 1
    (lambda: envs.make("frozen_lake", desc=["SFX", "FFG"]), ValueError, r"unknown character 'X' at row 1, column 3"),
    (lambda: envs.make("frozen_lake", desc=["SF", "FFG"]), ValueError, r"map row 2 has 3 characters, row 1 has 2"),
    (lambda: envs.make("frozen_lake", desc=["SS", "FG"]), ValueError, r"at \(row 1, column 1\), \(row 1, column 2\)"),
    (lambda: envs.make("frozen_lake", goal_reward=1e308), ValueError, r"goal_reward must be a number in \[-1e\+150, 1e\+150\]"),
    # uploads and downloads of the dashboard's service layer
    (lambda: service.register_problem("P_source"), ValueError, r"the problem file must be bytes, got str"),
    (lambda: service.register_problem(b"PK"), ValueError, r"the problem file is not an .npz archive"),
    (lambda: service.register_transitions(b"s,a,s_next\n0,0,9\n", 3, 2), ValueError,
     r"line 2, column 's_next': state 9 is outside the state space 0..2"),
    (lambda: service.problem(service.UPLOADED, ()), ValueError, r"named by its parameter 'problem' alone"),
    (lambda: service.problem(service.UPLOADED, service.problem_params("f" * 64)), ValueError,
     r"uploaded problem is no longer on the server"),
    (lambda: service.transitions_from_counts(-COUNTS), ValueError, r"counts must be nonnegative whole numbers"),
    (lambda: service.transitions_from_counts(COUNTS[0]), ValueError, r"counts"),
    # raw errors and wrong names of the boundary probe (issue 22), now one line naming the field
    (lambda: radius.concentration(COUNTS, 10**400), ValueError, r"^delta must be a number in \(0, 1\), got an integer"),
    (lambda: gym_env.TabularEnv(PT, R, initial=[0.5 + 1j, 0.5, 0.0]), ValueError,
     r"^initial\[0\] is \(0.5\+1j\); entries must be real"),
    (lambda: theory.lower_bound(np.zeros(S, int), PS, R, 0.9, 0.1, Pt=np.full((S, A, S), np.nan)), ValueError,
     r"^Pt\[0, 0, 0\] is nan"),
    (lambda: ibe_io.read_transitions(CSV, np.nan, A), ValueError, r"^n_states must be a whole number in \[1, "),
    (lambda: ibe_io.read_transitions(CSV, S, A, max_bytes="64"), ValueError, r"^max_bytes must be a whole number"),
    (lambda: ibe_io.save_problem(PROB, "/proc/ibe_probe.npz"), ValueError, r"^cannot write the problem file to path"),
    (lambda: kernels.check_kernel(sp.csr_array(_rows(PT)) * (1 + 0.5j)), ValueError,
     r"^P row 0 \(s=0, a=0\), column 0 is .*; entries must be real"),
    (lambda: radius.concentration(sp.csr_array(_rows(COUNTS)), 0.05), ValueError,
     r"^counts is a scipy.sparse matrix; this function needs a dense array$"),
    # a value whose repr spans lines is shown on one
    (lambda: planning.solve(PT, R, np.eye(2)), ValueError, r"^gamma must be a number in \[0, 1\), got array\(\[\[1\., 0\.\], \[0\., 1\.\]\]\)$"),
    (lambda: planning.solve(PT, R, sp.csr_array(np.eye(2))), ValueError, r"^gamma must be a number in \[0, 1\), got <Compressed"),
]


@pytest.mark.parametrize("call, error, fragment", ROWS, ids=[f"row{i}" for i in range(len(ROWS))])
def test_specific_inputs(call, error, fragment):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(error, match=fragment):
            call()


def test_accepted_extremes_give_finite_results():
    """At the magnitude limits the computations stay finite."""
    big_R = np.full((S, A), 1e150) * np.array([1.0, -1.0])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        V_big, _ = planning.solve(PT, big_R, 0.999999, tol=1e140)
        assert np.isfinite(V_big).all()
        assert np.isfinite(planning.worst_case_tv(PT, np.array([1e200, -1e200, 0.0]), 0.3)).all()
        assert np.isfinite(theory.training_bound(PS, PT, 1 - 2**-52, big_R))
        assert np.isfinite(theory.cramer_rao_diagonal([0.5, 0.5, 0.0], 1e-150, np.array([[1e150], [-1e150], [0]]))).all()
        assert np.isfinite(theory.constrained_crb([0.5, 0.5], 1e150, np.array([[1e150], [1.0]]))).all()
        assert np.isfinite(theory.fim_trace(1e150, [0.4], support=[0.0, 0.5, 1.0]))


@pytest.mark.parametrize("uncertainty", ["kl", "chi2"])
@pytest.mark.parametrize("sparse", [False, True], ids=["dense", "sparse"])
def test_divergence_worst_cases_at_the_value_limits_are_the_unit_ones_rescaled(uncertainty, sparse):
    """Both worst cases are affine-equivariant in V: at |V| up to 1e200 they are those of V mapped to [0, 1]."""
    P = kernels.to_sparse(PT) if sparse else PT
    unit = np.array([1.0, 0.0, 0.5])
    sigma_unit = planning.q_values(P, np.zeros((S, A)), 0.5, unit, 0.3, uncertainty) / 0.5
    Q_unit = kernels.to_dense(planning.worst_case(P, unit, 0.3, uncertainty))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for low, span in [(-1e160, 2e160), (-1e200, 2e200), (0.0, 1e-300), (-5e-301, 1e-300)]:
            sigma = planning.q_values(P, np.zeros((S, A)), 0.5, low + span * unit, 0.3, uncertainty) / 0.5
            np.testing.assert_allclose((sigma - low) / span, sigma_unit, rtol=0, atol=1e-9)
            Q = kernels.to_dense(planning.worst_case(P, low + span * unit, 0.3, uncertainty))
            np.testing.assert_allclose(Q, Q_unit, rtol=0, atol=1e-9)
        V_big, _ = planning.solve(P, np.array([[1e150, -1e150]] * S), 0.9, radius=0.3, uncertainty=uncertainty,
                                  tol=1e140)
        assert np.isfinite(V_big).all()


@pytest.mark.parametrize("sparse", [False, True], ids=["dense", "sparse"])
def test_a_count_of_2_53_is_estimated_like_any_other(sparse):
    """Counts up to 2**53 are accepted: every estimator returns distributions (density local summed them exactly)."""
    counts = COUNTS.copy()
    counts[0, 0, 0] = 2.0**53
    Ps, Pt = (kernels.to_sparse(PS), kernels.to_sparse(PT)) if sparse else (PS, PT)
    c = sp.csr_array(_rows(counts)) if sparse else counts
    for kind in ("distance", "density_global", "density_local", "moment"):
        if sparse and kind == "moment":
            continue
        info = side_info.oracle(kind, Ps, Pt, **({"features": PHI} if kind == "moment" else {}))
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            P_hat = estimation.estimate(c, Ps, info)
        np.testing.assert_allclose(kernels.to_dense(P_hat).sum(axis=2), 1.0, atol=1e-12)
        assert side_info.contains(info, Ps, P_hat, tol=1e-9).all(), kind


def _stale(M, swap: bool = True):
    """A CSR whose ``has_canonical_format`` flag says sorted and unique while row 0 is not."""
    indices, data = M.indices.copy(), M.data.copy()
    if swap:  # unsorted
        indices[[0, 1]], data[[0, 1]] = indices[[1, 0]], data[[1, 0]]
    else:  # a repeated column (its two entries add up)
        indices[1] = indices[0]
    out = sp.csr_array((data, indices, M.indptr.copy()), shape=M.shape)
    out.has_canonical_format = True
    return out


def test_a_stale_canonical_flag_is_not_trusted():
    Ps, Pt = kernels.to_sparse(PS), kernels.to_sparse(PT)
    checked = kernels.check_kernel(_stale(Ps))
    assert (np.diff(checked.indices[: checked.indptr[1]]) > 0).all()
    np.testing.assert_array_equal(kernels.to_dense(checked), PS)
    merged = kernels.check_kernel(_stale(Ps, swap=False))  # two entries of row 0 in one column: their sum
    assert merged.nnz == Ps.nnz - 1 and merged[[0]].toarray()[0, 0] == pytest.approx(Ps.data[0] + Ps.data[1])
    info = side_info.oracle("density_local", Ps, Pt)
    counts = sp.csr_array(_rows(COUNTS))
    reference = estimation.estimate(counts, Ps, info).toarray()
    np.testing.assert_array_equal(estimation.estimate(counts, _stale(Ps), info).toarray(), reference)
    np.testing.assert_array_equal(estimation.estimate(counts, Ps, side_info.Density(_stale(info.B))).toarray(),
                                  reference)


def test_complex_sparse_data_with_no_imaginary_part_is_real():
    checked = kernels.check_kernel(sp.csr_array(_rows(PT)).astype(np.complex128))
    assert checked.dtype == np.float64
    counts = kernels.check_counts(sp.csr_array(_rows(COUNTS)).astype(np.complex128), kernels.to_sparse(PT))
    assert counts.dtype == np.float64


def test_failure_probabilities_and_tolerances_down_to_the_smallest_float():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for method in ("weissman", "bernstein"):
            rho = radius.concentration(COUNTS, 5e-324, method)
            assert ((rho > 0) & (rho <= 1)).all()
        assert radius.concentration(COUNTS, np.array(0.05))[0, 0] == radius.concentration(COUNTS, 0.05)[0, 0]
        result = planning.solve(PT, R, 0.9, tol=5e-324)
        np.testing.assert_allclose(result.values, planning.solve(PT, R, 0.9).values, atol=1e-7)


def test_a_zero_dimensional_array_is_the_number_it_holds():
    V, pi = planning.solve(PT, R, np.array(0.9), radius=np.array(0.1))
    V_ref, pi_ref = planning.solve(PT, R, 0.9, radius=0.1)
    np.testing.assert_array_equal(V, V_ref)
    with pytest.raises(ValueError, match=r"gamma must be a number in \[0, 1\)"):
        planning.solve(PT, R, np.array(True))


# (policy iteration on a small dense problem solves each policy exactly and is certified in a few steps)
@pytest.mark.parametrize("solver", ["value_iteration", "evaluate"])
def test_a_solve_stops_at_its_time_budget_and_says_so(monkeypatch, solver):
    from ibe_core._planning import solvers

    monkeypatch.setattr(solvers, "MAX_SOLVE_SECONDS", 0.0)
    P = np.full((50, 2, 50), 1 / 50)  # (50 states: above the exact-solve shortcut of a tiny problem)
    rewards = np.linspace(0, 1, 100).reshape(50, 2)
    with pytest.warns(RuntimeWarning, match=r"time budget of 0 s \(ibe_core.limits.MAX_SOLVE_SECONDS\)"):
        if solver == "evaluate":
            planning.evaluate(np.zeros(50, int), P, rewards, 0.999999, radius=0.3, tol=1e-14, max_iter=10**6)
        else:
            result = getattr(planning, solver)(P, rewards, 0.999999, radius=0.3, tol=1e-14, max_iter=10**6)
            assert not result.converged
