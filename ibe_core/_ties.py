"""Tie-breaking for greedy policies, made explicit.

A greedy policy takes ``argmax_a Q[s, a]``; when several actions are equally
good the choice is arbitrary, and conclusions can hinge on it (a planner
whose every continuation value is equal is greedy on reward alone, and
``argmax`` sends its ties to action 0).  Two rules:

``"first"``
    The deterministic choice of the caller: the first maximiser (policy
    iteration keeps its incumbent among actions tied within rounding).
``"random"``
    Uniform among the actions whose value is within a tolerance ``tol`` of
    the best, from the generator ``rng``.  The generator is used for exactly
    one call ``rng.random((S, A))`` whatever the ties, so the stream a caller
    spawns for ties gives the same policy wherever it runs.

The tolerance is the caller's: :func:`ibe_core.planning.solve` uses twice its
certified accuracy ``tol`` (two actions with equal exact values may differ by
that much in computed values); learned action values use
:func:`relative_tolerance`.
"""
from __future__ import annotations

import numpy as np

from ibe_core.checks import check_choice, check_rng

TIES = ("first", "random")
#: Relative tolerance for learned action values: ties within ``1e-9 (1 + max |Q|)``.
RELATIVE_TIE_TOL = 1e-9


def check_ties(ties, rng):
    """Validate a tie rule and, for ``"random"``, its generator; returns ``(ties, rng)``."""
    check_choice(ties, TIES, "ties")
    if ties == "random":
        if rng is None:
            raise ValueError("ties='random' needs rng, a numpy.random.Generator (e.g. numpy.random.default_rng(0))")
        rng = check_rng(rng)
    return ties, rng


def relative_tolerance(Q: np.ndarray) -> float:
    """``RELATIVE_TIE_TOL (1 + max |Q|)`` for an (S, A) array of action values."""
    return RELATIVE_TIE_TOL * (1.0 + float(np.abs(Q).max(initial=0.0)))


def tied(Q: np.ndarray, tol: float) -> np.ndarray:
    """Actions within ``tol`` of each state's best, shape (S, A) bool."""
    return Q >= Q.max(axis=1, keepdims=True) - tol


def break_ties(Q: np.ndarray, policy: np.ndarray, ties: str, rng, tol: float) -> np.ndarray:
    """``policy`` (``"first"``) or a uniform choice among the tied actions of ``Q`` (``"random"``), shape (S,) int64."""
    if ties == "first":
        return np.asarray(policy, dtype=np.int64)
    keys = rng.random(Q.shape)
    keys[~tied(Q, tol)] = -1.0
    return keys.argmax(axis=1).astype(np.int64)
