"""Compiled code built ahead or in the background: nobody waits for numba, and the answers stay the same.

``ibe_core._numba`` builds each family of compiled code once per process; a
server defers it (every call takes the numpy twin until the code is loaded),
``python -m ibe_core warm`` builds it ahead.  The twins' tolerances are those
of their own tests (``test_moment_jit``: observed coordinates 1e-8; the
forest's twin is equal to the last bit; the sparse TV twin agrees to rounding).
"""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import scipy.sparse as sp

from ibe_core import _extra_trees as trees
from ibe_core import _numba, cli, envs, estimation, sampling, side_info
from ibe_core._ibe import moment_jit
from ibe_core._planning import sparse_tv

ROOT = Path(__file__).resolve().parents[1]
OBSERVED_TOL = 1e-8
jit_only = pytest.mark.skipif(not moment_jit.ENABLED, reason="numba is not available")


@pytest.fixture
def deferring(monkeypatch):
    """The process defers, as a server's does before its compiled code is loaded; fresh, unbuilt kernels."""
    monkeypatch.setattr(_numba, "_deferring", True)
    monkeypatch.setattr(moment_jit, "_KERNELS", _numba.Kernels(moment_jit._build))
    monkeypatch.setattr(sparse_tv, "_KERNELS", _numba.Kernels(sparse_tv._compile))
    monkeypatch.setattr(trees, "_KERNELS", _numba.Kernels(trees._build))


def test_kernels_are_built_once_on_first_use():
    built = []
    kernels = _numba.Kernels(lambda: built.append(1) or "code")
    assert kernels.get() == "code" and kernels.get() == "code" and built == [1]


def test_deferred_kernels_answer_none_until_warmed(monkeypatch):
    monkeypatch.setattr(_numba, "_deferring", True)
    built = []
    kernels = _numba.Kernels(lambda: built.append(1) or "code")
    assert kernels.get() is None and built == []
    assert kernels.warm() == "code" and kernels.get() == "code" and built == [1]


def _moment_instance(name="frozen_lake", n=400):
    prob = envs.make(name)
    counts = sampling.sample_counts(prob.target.P, n=n, rng=np.random.default_rng(3))
    info = side_info.oracle("moment", prob.source.P, prob.target.P, features=prob.features)
    return counts, prob.source.P, info


@jit_only
@pytest.mark.parametrize("name", ["frozen_lake", "taxi"])
def test_moment_estimates_while_deferring_are_the_numpy_twins(name, request):
    counts, Ps, info = _moment_instance(name)
    compiled = estimation.estimate(counts, Ps, info)
    request.getfixturevalue("deferring")
    assert not moment_jit.ready()
    twin = estimation.estimate(counts, Ps, info)
    assert np.abs(twin - compiled).max(where=counts > 0, initial=0.0) <= OBSERVED_TOL
    assert not moment_jit.ready()  # (the call compiled nothing)


@jit_only
def test_forests_while_deferring_are_the_reference_twin_to_the_last_bit(request):
    rng = np.random.default_rng(0)
    X, y, Xq = rng.normal(size=(60, 3)), rng.normal(size=60), rng.normal(size=(9, 3))
    compiled = trees.forest_predict(X, y, np.ones(60), Xq, n_trees=4, seed=7)
    request.getfixturevalue("deferring")
    np.testing.assert_array_equal(trees.forest_predict(X, y, np.ones(60), Xq, n_trees=4, seed=7), compiled)


@jit_only
def test_sparse_tv_while_deferring_takes_numpy(request):
    rng = np.random.default_rng(1)
    P2 = sp.csr_matrix(rng.dirichlet(np.ones(6), size=10) * (rng.random((10, 6)) < 0.7) + 1e-3)
    P2 = sp.csr_matrix(P2.multiply(1.0 / P2.sum(axis=1)))
    V, rho = rng.normal(size=6), np.full(10, 0.2)
    compiled = sparse_tv.sigma_rows(P2, V, rho)
    request.getfixturevalue("deferring")
    assert sparse_tv._compiled() is None
    np.testing.assert_allclose(sparse_tv.sigma_rows(P2, V, rho), compiled, rtol=0, atol=1e-12)


def _signatures() -> dict[str, int]:
    import importlib

    from numba.core.registry import CPUDispatcher

    counts = {}
    for family in _numba.FAMILIES:
        module = importlib.import_module(family)
        for name, value in vars(module).items():
            if isinstance(value, CPUDispatcher):
                counts[f"{family}.{name}"] = len(value.signatures)
    return counts


@jit_only
def test_the_warm_compiles_every_signature_the_dashboard_calls():
    # once a server's deferral ends, a signature the warm missed would compile during a visit
    from ibe_core import baselines, planning

    _numba.warm_all()
    before = _signatures()
    for name in ("frozen_lake", "cart_pole_physics"):
        estimation.estimate(*_moment_instance(name, n=300))
    prob = envs.make("taxi")
    P2 = sp.csr_matrix(prob.target.P.reshape(-1, prob.target.P.shape[2]))
    planning.solve(P2, prob.R, prob.gamma, radius=0.1)
    planning.solve(prob.target.P, prob.R, prob.gamma, radius=0.1)
    small = envs.make("frozen_lake")
    moves = sampling.sample_transitions(small.target.P, 200, np.random.default_rng(0))
    baselines.fqi_values(moves, small.R, small.gamma, small.features, np.random.default_rng(0))
    assert _signatures() == before


def test_nothing_is_deferred_without_numba(monkeypatch):
    monkeypatch.setattr(_numba, "_warmed", False)
    monkeypatch.setenv("IBE_LAB_NO_JIT", "1")
    assert _numba.warm_in_background() is None and not _numba.deferring()


def test_nothing_is_deferred_once_warmed(monkeypatch):
    monkeypatch.setattr(_numba, "_warmed", True)
    assert _numba.warm_in_background() is None and not _numba.deferring()


@jit_only
@pytest.mark.slow
def test_a_server_defers_until_the_child_has_compiled():
    code = ("from ibe_core import _numba\n"
            "from ibe_core._ibe import moment_jit\n"
            "_numba.compiled_on_disk = lambda: False  # (this checkout's cache is on disk: defer all the same)\n"
            "thread = _numba.warm_in_background()\n"
            "assert _numba.deferring() and not moment_jit.ready()\n"
            "thread.join(600)\n"
            "assert not _numba.deferring() and moment_jit.ready()\n"
            "print('ok')\n")
    env = {k: v for k, v in os.environ.items() if k != "IBE_LAB_NO_JIT"}
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True,
                         timeout=900)
    assert out.stdout.strip() == "ok", out.stderr[-2000:]


def test_warm_says_where_the_cache_cannot_go(monkeypatch, capsys):
    monkeypatch.delenv("IBE_LAB_NO_JIT", raising=False)
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    monkeypatch.setattr(_numba, "_writable", lambda path: False)
    monkeypatch.setattr(_numba, "warm_all", lambda report=None: {})
    assert cli.main(["warm", "--quiet"]) == 1
    err = capsys.readouterr().err
    assert "read-only" in err and "NUMBA_CACHE_DIR" in err and len(err.strip().splitlines()) == 1


def test_warm_with_a_bad_cache_dir_names_it(monkeypatch, capsys, tmp_path):
    monkeypatch.delenv("IBE_LAB_NO_JIT", raising=False)
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(blocker / "cache"))
    monkeypatch.setattr(_numba, "warm_all", lambda report=None: {})
    assert cli.main(["warm", "--quiet"]) == 1
    assert f"NUMBA_CACHE_DIR={blocker / 'cache'} is not a writable directory" in capsys.readouterr().err


def test_warm_with_the_compiled_paths_off(monkeypatch, capsys):
    monkeypatch.setenv("IBE_LAB_NO_JIT", "1")
    assert cli.main(["warm"]) == 0
    assert "nothing to compile" in capsys.readouterr().err


def _fake_tree(root):
    """Sources and numba indexes of every family under ``root``; returns the index paths."""
    indexes = []
    for name in _numba.FAMILIES:
        source = root.joinpath(*name.split(".")).with_suffix(".py")
        source.parent.mkdir(parents=True, exist_ok=True)
        source.write_text("")
        index = source.parent / "__pycache__" / f"{source.stem}.kernel-1.py311.nbi"
        index.parent.mkdir(exist_ok=True)
        index.write_text("")
        os.utime(source, (1_000, 1_000))
        indexes.append(index)
    return indexes


def test_the_machine_code_on_disk_is_loaded_not_deferred(tmp_path, monkeypatch):
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    monkeypatch.setattr(_numba, "_PROJECT_ROOT", str(tmp_path))
    monkeypatch.setattr(_numba, "_warmed", False)
    indexes = _fake_tree(tmp_path)
    assert _numba.compiled_on_disk()
    assert _numba.warm_in_background() is None and not _numba.deferring()
    os.utime(indexes[0], (10, 10))  # an index older than its source: numba would compile again
    assert not _numba.compiled_on_disk()
    indexes[1].unlink()
    os.utime(indexes[0], None)
    assert not _numba.compiled_on_disk()
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "elsewhere"))
    indexes[1].write_text("")
    assert not _numba.compiled_on_disk()  # (numba's own layout there: not guessed)
