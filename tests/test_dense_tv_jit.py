"""The compiled worst-case rows of a dense kernel against their numpy twin, bit for bit."""
from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ibe_core import envs, planning
from ibe_core._planning import TVWorstCase, dense_tv_jit

pytestmark = pytest.mark.skipif(not dense_tv_jit.warm(), reason="numba is off")


def _instance(rng, S, A, radius, ties):
    P2 = rng.dirichlet(np.full(S, 0.3), size=S * A) * (rng.random((S * A, S)) < 0.6)
    P2[:, rng.integers(0, S)] += 1e-3
    P2 /= P2.sum(axis=1, keepdims=True)
    rho = rng.uniform(0, 0.5, S * A) * (rng.random(S * A) < 0.8) if radius == "mixed" else np.full(S * A, radius)
    V = rng.integers(0, 4, S).astype(float) if ties else rng.normal(size=S)
    return P2, rho, V


@settings(max_examples=150)
@given(st.integers(0, 2**32 - 1), st.integers(1, 150), st.integers(1, 4),
       st.sampled_from([0.01, 0.1, 0.4, 1.0, "mixed"]), st.booleans(), st.sampled_from([1, 16, 64]))
def test_compiled_worst_rows_are_the_numpy_rows_bit_for_bit(seed, S, A, radius, ties, hint):
    rng = np.random.default_rng(seed)
    P2, rho, V = _instance(rng, S, A, radius, ties)
    engine = TVWorstCase(P2, rho)
    engine._k_hint = min(S, hint)
    order = np.argsort(-V, kind="stable")
    for rows in (np.arange(S * A), rng.integers(0, S * A, S)):
        fast = dense_tv_jit.worst_rows(P2[rows], order, rho[rows], min(S, hint))
        assert np.array_equal(engine.worst_rows(V, rows), fast)
        twin = engine._worst_rows_numpy(P2[rows], order, rho[rows], min(S, hint))
        assert np.array_equal(fast, twin)
        assert np.array_equal(np.signbit(fast), np.signbit(twin))


def test_the_compiled_rows_wait_for_warm(monkeypatch):
    monkeypatch.setattr(dense_tv_jit, "_ready", False)
    assert dense_tv_jit.worst_rows(np.ones((1, 1)), np.zeros(1, dtype=int), np.ones(1), 1) is None


def test_a_robust_evaluation_is_the_same_without_numba():
    prob = envs.make("frozen_lake")
    pi = np.random.default_rng(1).integers(0, prob.n_actions, prob.n_states)
    here = planning.evaluate(pi, prob.target.P, prob.R, prob.gamma, radius=0.2)
    code = ("import numpy as np; from ibe_core import envs, planning; prob = envs.make('frozen_lake'); "
            f"pi = np.array({pi.tolist()}); "
            "print(repr(planning.evaluate(pi, prob.target.P, prob.R, prob.gamma, radius=0.2).tolist()))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         env={**os.environ, "IBE_LAB_NO_JIT": "1"}, cwd=os.path.dirname(os.path.dirname(__file__)))
    assert np.array_equal(np.array(eval(out.stdout)), here)
