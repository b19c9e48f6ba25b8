"""Work shared by a sweep's cells (ibe_core.experiments.shared) and the sweep's fast paths, against their twins."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ibe_core import envs, estimation, experiments, kernels, planning, sampling, side_info, theory
from ibe_core.experiments import cells, engine, shared
from ibe_core.mdp import ShiftProblem, TabularMDP

NOT_SECONDS = [c for c in experiments.ROW_COLUMNS if c != "seconds"]


@pytest.fixture(autouse=True)
def cold():
    shared.clear()
    yield
    shared.clear()


def _ctx(env="frozen_lake", metrics=cells.METRICS, **params):
    prob = cells.built_problem(env, params)
    return cells.EnvContext(env, 7, prob, 0.1, 3, cells.SweepConfig(), metrics=metrics,
                            digest=cells.problem_digest(prob))


@pytest.mark.parametrize("kind", side_info.KINDS)
def test_shared_oracle_is_the_oracle_and_built_once(kind):
    ctx = _ctx("cliff_walking")
    prob = ctx.problem
    info = ctx.shared().oracle(kind)
    twin = side_info.oracle(kind, prob.source.P, prob.target.P, features=prob.features)
    for name, value in vars(twin).items():
        np.testing.assert_array_equal(getattr(info, name), value)
        assert not getattr(info, name).flags.writeable
    assert ctx.shared().oracle(kind) is info


@pytest.mark.parametrize("method", estimation.METHODS)
def test_estimate_with_shared_information_is_estimate_method(method):
    ctx = _ctx("cliff_walking")
    prob = ctx.problem
    counts = sampling.sample_counts(prob.target.P, 300, np.random.default_rng(1))
    info = None if method in estimation.VANILLA else ctx.shared().oracle(method)
    twin = estimation.estimate_method(method, counts, prob.source.P, prob.target.P, features=prob.features)
    np.testing.assert_array_equal(estimation.estimate_with(method, counts, prob.source.P, info), twin)
    trusted = estimation.estimate_trusted(counts, prob.source.P, info, estimation.method_prior(method))
    np.testing.assert_array_equal(trusted, twin)


def test_the_trusted_estimate_still_checks_what_it_returns(monkeypatch):
    ctx = _ctx("cliff_walking")
    prob = ctx.problem
    counts = sampling.sample_counts(prob.target.P, 300, np.random.default_rng(1))
    monkeypatch.setattr(estimation, "solve_distance", lambda n, q, d: q + 0.5)  # rows that are not distributions
    with pytest.raises(RuntimeError, match="is not a distribution"):
        estimation.estimate_trusted(counts, prob.source.P, ctx.shared().oracle("distance"), "source")
    with pytest.raises(ValueError, match="backend 'cvxpy' needs a dense kernel"):
        estimation.estimate_trusted(counts, kernels.to_sparse(prob.source.P), None, "uniform", backend="cvxpy")


def test_estimate_with_refuses_missing_or_spurious_information():
    ctx = _ctx()
    prob = ctx.problem
    counts = np.zeros(prob.source.P.shape, dtype=int)
    with pytest.raises(ValueError, match="'distance' needs its side information"):
        estimation.estimate_with("distance", counts, prob.source.P, None)
    with pytest.raises(ValueError, match="'vanilla' needs no side information"):
        estimation.estimate_with("vanilla", counts, prob.source.P, ctx.shared().oracle("distance"))


@pytest.mark.parametrize("sampling_scheme", cells.SAMPLING)
def test_shared_sample_is_the_cells_sample_and_read_only(sampling_scheme):
    prob = cells.built_problem("frozen_lake", {})
    ctx = cells.EnvContext("frozen_lake", 7, prob, 0.1, 3, cells.SweepConfig(sampling=sampling_scheme),
                           digest=cells.problem_digest(prob))
    tr = cells.shared_target_sample(ctx, 50, 2)
    twin = cells.target_sample(ctx, 50, 2)
    for name in ("s", "a", "s_next"):
        np.testing.assert_array_equal(getattr(tr, name), getattr(twin, name))
        assert not getattr(tr, name).flags.writeable
    assert cells.shared_target_sample(ctx, 50, 2) is tr
    assert cells.shared_target_sample(ctx, 50, 1) is not tr


def test_kept_samples_stay_within_their_byte_budget(monkeypatch):
    monkeypatch.setattr(shared, "SAMPLE_BYTES", 24 * 250)  # room for 250 transitions
    ctx = _ctx()
    first = cells.shared_target_sample(ctx, 100, 0)
    cells.shared_target_sample(ctx, 100, 1)
    assert cells.shared_target_sample(ctx, 100, 0) is first  # both fit
    cells.shared_target_sample(ctx, 100, 2)  # the least recently used (run 1) goes
    assert shared._sample_bytes <= shared.SAMPLE_BYTES
    assert cells.shared_target_sample(ctx, 100, 0) is first
    big = cells.shared_target_sample(ctx, 400, 0)  # larger than the budget: drawn, not kept
    assert cells.shared_target_sample(ctx, 400, 0) is not big
    np.testing.assert_array_equal(big.s_next, cells.target_sample(ctx, 400, 0).s_next)


def test_problems_kept_are_bounded():
    for k in range(shared.PROBLEMS + 2):
        shared.shared_work(f"digest {k}", None)
    assert len(shared._WORK) == shared.PROBLEMS and "digest 0" not in shared._WORK


def test_shared_work_stays_within_its_byte_budget(monkeypatch):
    lake, cliff = _ctx("frozen_lake"), _ctx("cliff_walking")
    kernel = kernels.kernel_bytes(cliff.problem.target.P)
    monkeypatch.setattr(shared, "WORK_BYTES", 2 * kernel)
    lake.shared().oracle("density_local")
    work = cliff.shared()
    work.oracle("density_local")  # one kernel each: both fit
    work.evaluator(0.0)  # the nominal evaluator holds no kernel of its own
    assert len(shared._WORK) == 2 and work.nbytes() == kernel
    work.evaluator(0.1)
    assert work.nbytes() == 2 * kernel
    lake.shared()  # over budget: the least recently used (cliff's) goes
    assert list(shared._WORK) == [lake.digest]
    big = shared.shared_work(cliff.digest, cliff.problem)
    big.evaluator(0.3)
    big.evaluator(0.2)
    assert shared.shared_work(cliff.digest, cliff.problem) is big
    assert list(shared._WORK) == [cliff.digest]  # the most recent is kept whatever its size
    for radius in (0.4, 0.5, 0.6):
        big.evaluator(radius)
    assert len(big._evaluators) == shared.EVALUATORS and 0.3 not in big._evaluators


def test_shared_evaluator_is_evaluate():
    ctx = _ctx("cliff_walking")
    prob = ctx.problem
    pi = np.random.default_rng(0).integers(0, prob.n_actions, prob.n_states)
    for radius in (0.0, 0.1):
        np.testing.assert_array_equal(ctx.shared().evaluator(radius)(pi),
                                      planning.evaluate(pi, prob.target.P, prob.R, prob.gamma, radius=radius))
    assert ctx.shared().evaluator(0.1) is ctx.shared().evaluator(0.1)


@settings(max_examples=40)
@given(st.integers(0, 2**32 - 1), st.integers(1, 12), st.integers(1, 3), st.booleans())
def test_kernel_metrics_are_tv_errors_and_the_evaluation_bound(seed, S, A, plug_in):
    rng = np.random.default_rng(seed)
    Ps, Pt, P_hat = (rng.dirichlet(np.ones(S), size=(S, A)) for _ in range(3))
    R = rng.normal(size=(S, A)) * 10
    prob = ShiftProblem(TabularMDP(Ps, R, 0.9), TabularMDP(Pt, R, 0.9), features=np.ones((S, 1)))
    ctx = cells.EnvContext("random", 1, prob, 0.1, 0, cells.SweepConfig(), digest=cells.problem_digest(prob))
    evaluator = cells._Evaluator(ctx)
    for kernel in (P_hat, prob.source.P, prob.target.P):
        out = evaluator.kernel_metrics(kernel, plug_in)
        tv_error, max_tv = cells.tv_errors(kernel, prob.target.P)
        assert out["tv_error"] == tv_error and out["max_tv"] == max_tv
        bound = theory.evaluation_bound(kernel, prob.target.P, prob.gamma, prob.R) if plug_in else np.nan
        np.testing.assert_array_equal(out["eval_bound"], bound)


def test_kernel_metrics_not_reported_are_not_computed(monkeypatch):
    ctx = _ctx(metrics=("performance",))
    monkeypatch.setattr(cells.theory, "tv_per_pair_trusted", None)  # would fail if called
    out = cells._Evaluator(ctx).kernel_metrics(ctx.problem.target.P, True)
    assert all(np.isnan(out[m]) for m in cells.KERNEL_METRICS)


def test_sweep_rows_do_not_depend_on_what_earlier_sweeps_shared():
    kw = {"methods": ["vanilla", "moment", "density_local", "q_learning", "dro", "target_optimal"],
          "sample_sizes": [10, 100], "runs": 2, "setting": ["nonrobust", "robust"], "seed": 5}
    cold_rows = experiments.sweep("frozen_lake", **kw)
    assert shared._WORK and shared._SAMPLES
    warm = experiments.sweep("frozen_lake", **kw)
    pd.testing.assert_frame_equal(cold_rows[NOT_SECONDS], warm[NOT_SECONDS])


def test_a_sweeps_robust_values_are_the_cold_evaluations():
    rows = experiments.sweep("frozen_lake", ["vanilla", "distance"], sample_sizes=[20, 200], runs=2,
                             setting="robust", seed=2)
    prob = envs.make("frozen_lake")
    for _, row in rows.iterrows():
        counts = experiments.cell_counts("frozen_lake", row["n"], row["run"], seed=2)
        P_hat = estimation.estimate_method(row["method"], counts, prob.source.P, prob.target.P, features=prob.features)
        pi = planning.solve(P_hat, prob.R, prob.gamma, radius=0.1).policy
        cold_value = planning.evaluate(pi, prob.target.P, prob.R, prob.gamma, radius=0.1)
        assert abs(row["robust_performance"] - cold_value.mean()) <= 1e-12 * max(1.0, abs(cold_value).max())


@settings(max_examples=30)
@given(st.lists(st.tuples(st.sampled_from(["a", "b"]), st.integers(0, 10**4), st.floats(allow_nan=True)),
                min_size=0, max_size=6))
def test_frame_is_the_frame_of_records(cells_drawn):
    rows = []
    for method, n, x in cells_drawn:
        row = dict.fromkeys(experiments.ROW_COLUMNS, x)
        row.update(env="e", method=method, setting="robust", n=n, run=n % 3, seed=1)
        rows.append(row)
    pd.testing.assert_frame_equal(engine._frame(rows), engine._frame_of_records(rows))


@settings(max_examples=40)
@given(st.integers(0, 2**32 - 1), st.integers(1, 15), st.integers(1, 3), st.booleans())
def test_trusted_tv_is_the_half_l1_distance(seed, S, A, sparse):
    rng = np.random.default_rng(seed)
    P, Q = (rng.dirichlet(np.ones(S), size=(S, A)) * (rng.random((S, A, S)) < 0.7) for _ in range(2))
    P[..., 0] += 1e-3
    Q[..., 0] += 1e-3
    P, Q = P / P.sum(axis=2, keepdims=True), Q / Q.sum(axis=2, keepdims=True)
    twin = 0.5 * np.abs(P - Q).sum(axis=2)
    if sparse:
        P, Q = kernels.to_sparse(P), kernels.to_sparse(Q)
        np.testing.assert_allclose(theory.tv_per_pair_trusted(P, Q), twin, rtol=0, atol=1e-15)
    else:
        np.testing.assert_array_equal(theory.tv_per_pair_trusted(P, Q), twin)
    np.testing.assert_array_equal(theory.tv_per_pair(P, Q), theory.tv_per_pair_trusted(P, Q))
