"""The files the pages offer for download, as bytes or text (``ibe_core.io`` formats, read back by it).

- :func:`problem_file`: the current problem, ``.npz`` (:func:`ibe_core.io.load_problem`);
- :func:`transitions_file`: the pages' target sample as ``s,a,s_next`` CSV
  (:func:`ibe_core.io.load_transitions` gives back :func:`~ibe_core.service.params.target_counts`);
- :func:`estimate_file`: one estimator's kernel with the counts it saw, ``.npz``;
- :func:`policy_file`: the plan on that estimate, ``state,action`` CSV with names;
- :func:`table_csv`: a page's table of results (Estimation, Experiments) as CSV.

Every CSV is safe to open in a spreadsheet: a text cell that would start a
formula (``=``, ``+``, ``-``, ``@``, a tab or carriage return; an uploaded action
name may be ``=HYPERLINK(...)``) gets a leading ``'`` (:func:`ibe_core.io.csv_cell`);
numbers, negative ones included, stay numbers.
"""
from __future__ import annotations

import numpy as np
import pandas as pd

from ibe_core import checks, io, planning, sampling
from ibe_core.sampling import Transitions
from ibe_core.service import uploads
from ibe_core.service.environment import action_names, state_labels
from ibe_core.service.params import Params, check_budget, problem, target_counts
from ibe_core.service.policy import estimate


def problem_file(env: str, params: Params) -> bytes:
    """The problem ``(env, params)`` as ``.npz`` bytes (``io.save_problem``)."""
    return io.problem_bytes(problem(env, params))


def transitions_from_counts(counts: np.ndarray) -> Transitions:
    """One transition per count, ordered by ``(s, a, s_next)``: the sample behind a count tensor.

    Parameters
    ----------
    counts : ndarray of shape (S, A, S), nonnegative integers
    """
    counts = checks.as_float_array(counts, "counts", ndim=3)
    if (counts < 0).any() or (counts != np.round(counts)).any():
        raise ValueError("counts must be nonnegative whole numbers")
    s, a, t = np.nonzero(counts)
    reps = counts[s, a, t].astype(np.int64)
    return Transitions(np.repeat(s, reps), np.repeat(a, reps), np.repeat(t, reps))


def target_transitions(env: str, params: Params, n: int, seed: int) -> Transitions:
    """The pages' target sample as transitions (whose counts are ``target_counts``).

    Simulated: ``sampling.sample_transitions(Pt, n, default_rng(seed))``, in drawing order;
    uploaded: one line per observed transition, ordered by ``(s, a, s_next)``.
    """
    prob = problem(env, params)
    if uploads.attached_counts(prob) is not None:
        return transitions_from_counts(target_counts(prob, n, seed))
    rng = np.random.default_rng(checks.check_seed(seed, "sampling seed"))
    return sampling.sample_transitions(prob.target.P, check_budget(n), rng)


def transitions_file(env: str, params: Params, n: int, seed: int) -> str:
    """:func:`target_transitions` as ``s,a,s_next`` CSV text."""
    return io.transitions_csv(target_transitions(env, params, n, seed))


def estimate_file(env: str, params: Params, n: int, seed: int, method: str) -> bytes:
    """The estimate of ``method`` (``P_hat``), its name and the counts it was computed from, ``.npz`` bytes."""
    prob = problem(env, params)
    return io.estimate_bytes(estimate(env, params, n, seed, method), method, target_counts(prob, n, seed))


def policy_file(env: str, params: Params, n: int, seed: int, method: str) -> str:
    """The policy planned on ``method``'s estimate (as on the Policy page), CSV with state and action names."""
    prob = problem(env, params)
    policy = planning.solve(estimate(env, params, n, seed, method), prob.R, prob.gamma).policy
    return io.policy_csv(np.asarray(policy), state_labels(prob), action_names(prob))


def table_csv(table: pd.DataFrame) -> str:
    """``table`` as CSV text (no index), every text cell through :func:`ibe_core.io.csv_cell`.

    Numeric columns are written as they are; only object / string columns are looked at.
    """
    if not isinstance(table, pd.DataFrame):
        raise ValueError(f"table must be a pandas DataFrame, got {type(table).__name__}")
    safe = table.copy(deep=False)
    for column in safe.columns:
        if not (pd.api.types.is_numeric_dtype(safe[column]) or pd.api.types.is_bool_dtype(safe[column])):
            safe[column] = safe[column].map(io.csv_cell)
    safe.columns = [io.csv_cell(str(c)) for c in safe.columns]
    return safe.to_csv(index=False)
