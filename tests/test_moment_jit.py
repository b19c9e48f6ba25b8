"""The compiled moment-IBE path against its numpy twin, and its behaviour in a fresh process."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_estimation import _compare, instances

from ibe_core import estimation as est
from ibe_core import side_info as si
from ibe_core._ibe import moment, moment_jit

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
from bench_moment_soak import instance  # noqa: E402

OBSERVED_TOL = 1e-8   # observed coordinates are unique: both methods stop on the same central path at τ ≈ 1e-13
UNOBSERVED_TOL = 1e-2  # unobserved ones, where tied, are split to the precision of prices of order τ
ROOT = Path(__file__).resolve().parents[1]

pytestmark = pytest.mark.skipif(not moment_jit.ENABLED, reason="numba is not available")
if moment_jit.ENABLED:
    moment_jit.warm()  # (some tests call the compiled routines directly)


def _both(counts, Ps, info, monkeypatch):
    fast = est.estimate(counts, Ps, info)
    with monkeypatch.context() as patch:
        patch.setattr(moment_jit, "ENABLED", False)
        twin = est.estimate(counts, Ps, info)
    return fast, twin


def _assert_twins(counts, Ps, info, monkeypatch):
    fast, twin = _both(counts, Ps, info, monkeypatch)
    observed = counts > 0
    assert np.abs(fast - twin).max(where=observed, initial=0.0) <= OBSERVED_TOL
    assert np.abs(fast - twin).max(initial=0.0) <= UNOBSERVED_TOL


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                  HealthCheck.function_scoped_fixture])
@given(instances("moment"))
def test_compiled_matches_numpy_twin(monkeypatch, instance):
    _assert_twins(*instance, monkeypatch)


@pytest.mark.parametrize("seed", range(50_000, 50_060))
def test_compiled_matches_numpy_twin_on_soak_instances(seed, monkeypatch):
    counts, Ps, info, _ = instance(seed)
    _assert_twins(counts, Ps, info, monkeypatch)


def _grid_problem(seed):
    """A 6x5 grid of two features (the Pendulum case), 2 actions: features, source, target, counts."""
    rng = np.random.default_rng(seed)
    S, A = 30, 2
    phi = np.stack([np.arange(S) % 6, np.arange(S) // 6], axis=1).astype(float)
    Ps = rng.dirichlet(np.ones(S), size=(S, A))
    Pt = 0.5 * Ps + 0.5 * rng.dirichlet(np.ones(S), size=(S, A))
    counts = np.stack([[rng.multinomial(8, Pt[s, a]) for a in range(A)] for s in range(S)])
    return phi, Ps, Pt, counts


def test_compiled_path_is_taken_and_matches_reference_on_a_grid(monkeypatch):
    # every sampled row goes through the compiled loop
    phi, Ps, Pt, counts = _grid_problem(3)
    calls = []
    solve_open = moment_jit.solve_open

    def spy(*args):
        ok = solve_open(*args)
        calls.append(int(ok.sum()))
        return ok

    monkeypatch.setattr(moment_jit, "solve_open", spy)
    _compare(counts, Ps, si.oracle("moment", Ps, Pt, features=phi))
    assert calls and calls[0] > 0


def test_fresh_process_gives_the_known_answer():
    # a new interpreter loads (or compiles, then caches) the compiled code and must agree
    code = ("import numpy as np; from ibe_core import estimation, side_info; "
            "q = np.full((3, 1, 3), 1 / 3); n = np.zeros((3, 1, 3)); n[0, 0, 2] = 5; "
            "info = side_info.Moment(np.array([[0.0], [1.0], [2.0]]), np.full((3, 1, 1), 0.1)); "
            "print(estimation.estimate(n, q, info)[0, 0].round(9).tolist())")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=900)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip() == "[0.45, 0.0, 0.55]"


def test_without_a_cache_location_it_compiles_in_memory(monkeypatch):
    calls = []

    def fake_njit(cache=False, **options):
        calls.append(cache)
        if cache:
            raise RuntimeError("cannot cache function: no locator available")
        return lambda fn: fn

    import numba

    monkeypatch.setattr(numba, "njit", fake_njit)
    double = moment_jit._compiled(lambda x: 2 * x)
    assert double(3) == 6 and calls == [True, False]


def test_disabled_by_the_environment():
    code = "from ibe_core._ibe import moment_jit; print(moment_jit.ENABLED)"
    env = dict(os.environ, IBE_LAB_NO_JIT="1")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True,
                         timeout=120)
    assert out.stdout.strip() == "False"


def _with_some_equalities(instance, seed):
    """``instance`` with a random half of its moment bounds set to 0 (the source still meets them)."""
    counts, Ps, info = instance
    rng = np.random.default_rng(seed)
    delta = np.where(rng.random(info.delta.shape) < 0.5, 0.0, info.delta)
    return counts, Ps, si.Moment(info.features, delta)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                  HealthCheck.function_scoped_fixture])
@given(instances("moment"), st.integers(0, 2**32 - 1))
def test_compiled_matches_numpy_twin_with_some_equalities(monkeypatch, instance, seed):
    _assert_twins(*_with_some_equalities(instance, seed), monkeypatch)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(instances("moment"), st.integers(0, 2**32 - 1))
def test_compiled_equalities_match_the_reference(instance, seed):
    _compare(*_with_some_equalities(instance, seed))


def test_equalities_take_the_compiled_path(monkeypatch):
    # a zero bound pins its coordinate inside the compiled loop: the numpy method is not needed
    phi, Ps, Pt, counts = _grid_problem(5)
    info = si.oracle("moment", Ps, Pt, features=phi)
    info = si.Moment(phi, np.where(np.arange(2) == 0, 0.0, info.delta))  # the first feature's mean is pinned
    groups = []
    monkeypatch.setattr(moment, "_solve_group", lambda grp, seeds: groups.append(grp) or grp.q.copy())
    P = est.estimate(counts, Ps, info)
    assert not groups
    np.testing.assert_allclose(P[..., :] @ phi[:, 0], Ps @ phi[:, 0], atol=1e-10)


def test_repair_restores_the_equations_when_the_gram_matrix_is_singular():
    # mass on fewer columns than equations (the others at rounding size): the x² Cholesky solve
    # mostly fails, and the minimum-norm solves in the metrics x², x, x + |residual| take over, as in numpy
    K, rho = 12, 4
    L, rhs, corr, after = np.empty((rho + 1, rho + 1)), np.empty(rho + 1), np.empty(rho + 1), np.empty(rho + 1)
    cholesky_failed = 0
    for seed in range(20):
        rng = np.random.default_rng(seed)
        F = rng.normal(size=(K, rho))
        exact = np.full(K, 1e-13)
        exact[:2] = rng.dirichlet(np.ones(2)) * (1.0 - exact[2:].sum())
        m, r = F.T @ exact - 1e-3, np.full(rho, 1e-3)
        x = exact * (1.0 + 1e-9 * rng.normal(size=K))  # the interior point's last digits
        cholesky_failed += not moment_jit._repair_once(F, x.copy(), m, r, 0, True, L, rhs, corr, after, np.empty(K))
        repaired = x.copy()
        assert moment_jit._repair_row(F, repaired, m, r, L, rhs, corr, after, np.empty(K)), seed
        assert (repaired >= 0).all() and abs(repaired.sum() - 1.0) <= 1e-10
        np.testing.assert_allclose(F.T @ repaired, m + r, rtol=0, atol=1e-10)
        np.testing.assert_allclose(repaired, x, rtol=0, atol=1e-8)  # a correction of the residual's size
    assert cholesky_failed >= 10
