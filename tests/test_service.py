"""The service layer: pure, hashable entry points, checked against the core they wrap."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from ibe_core import envs, estimation, experiments, planning, service, side_info, theory

LAKE = ("frozen_lake", service.default_params("frozen_lake"))


def test_params_key_is_hashable_sorted_and_round_trips():
    key = service.params_key({"r_t": 0.8, "desc": ["SF", "FG"], "alpha": np.float64(0.7)})
    assert key == (("alpha", 0.7), ("desc", ("SF", "FG")), ("r_t", 0.8))
    hash(key)
    prob = service.problem("frozen_lake", key)
    assert prob.n_states == 4 and prob.params["r_t"] == 0.8


def test_default_params_are_the_environments_defaults():
    for env in envs.names():
        assert dict(service.default_params(env)).keys() == envs.parameters(env).keys()


def test_parse_map_accepts_spaces_and_blank_lines():
    assert service.parse_map("S F F\n\n F H G \n") == ("SFF", "FHG")
    assert service.format_map(("SF", "FG")) == "SF\nFG"


def test_parse_map_rejects_an_empty_map():
    with pytest.raises(ValueError, match="the map is empty"):
        service.parse_map("  \n ")


def test_a_malformed_map_reports_the_cores_message():
    params = service.params_key({**dict(LAKE[1]), "desc": ("SFX", "FFG")})
    with pytest.raises(ValueError, match="unknown character 'X' at row 1, column 3"):
        service.environment_view("frozen_lake", params)


def test_unknown_environment():
    with pytest.raises(ValueError, match="Unknown environment 'mars'"):
        service.problem("mars", ())


@pytest.mark.parametrize("n, match", [(0, r"\[1, 1,000,000\]"), (-3, r"sample budget n must be a whole number in \[1, 1,000,000\], got -3"),
                                      (10**9, r"sample budget n must be a whole number in .*, got 1000000000"),
                                      (2.5, "whole number"), (True, "whole number")])
def test_absurd_budgets_are_rejected(n, match):
    with pytest.raises(ValueError, match=match):
        service.check_budget(n)


def test_environment_view_matches_the_problem():
    view = service.environment_view(*LAKE)
    prob = envs.make("frozen_lake")
    tv = 0.5 * np.abs(prob.source.P - prob.target.P).sum(axis=2)
    np.testing.assert_allclose(view["tv"], tv)
    assert view["n_states"] == 16 and len(view["state_labels"]) == 16
    assert view["mean_tv"] == pytest.approx(tv.mean()) and view["max_tv"] == pytest.approx(tv.max())
    assert view["meanings"]["H"] == "hole"
    assert view["slices"] == ["slice 1"]


def test_taxi_slices_are_named_by_the_passenger_status():
    view = service.environment_view("taxi", service.default_params("taxi"))
    assert view["slices"] == ["passenger 1/3", "passenger 2/3", "passenger 3/3"]


def test_kernel_rows_are_the_kernels_rows():
    rows = service.kernel_rows(*LAKE, 5, 2)
    prob = envs.make("frozen_lake")
    np.testing.assert_array_equal(rows["source"], prob.source.P[5, 2])
    np.testing.assert_array_equal(rows["target"], prob.target.P[5, 2])
    assert rows["reward"] == prob.R[5, 2]


def test_pair_out_of_range():
    with pytest.raises(ValueError, match=r"state s must be a whole number in \[0, 15\], got 16"):
        service.kernel_rows(*LAKE, 16, 0)


@pytest.mark.parametrize("kind", side_info.KINDS)
def test_oracle_side_information_contains_the_target_and_the_estimate_obeys_it(kind):
    res = service.side_info_view(*LAKE, kind, service.ALL_FEATURES, "oracle", 0.0, 200, 1, 5, 2)
    assert res["inside"] and res["inside_share"] == 1.0
    prob = envs.make("frozen_lake")
    info = service.build_side_info(prob, kind)
    counts = service.target_counts(prob, 200, 1)
    P_hat = estimation.estimate(counts, prob.source.P, info)
    assert side_info.contains(info, prob.source.P, P_hat).all()
    np.testing.assert_allclose(res["rows"]["constrained estimate"], P_hat[5, 2])
    np.testing.assert_array_equal(res["rows"]["target"], prob.target.P[5, 2])
    assert res["pair_samples"] == counts[5, 2].sum()


def test_mis_specified_distance_leaves_the_target_outside():
    res = service.side_info_view(*LAKE, "distance", service.ALL_FEATURES, "mis-specified", 0.5, 200, 1, 5, 2)
    assert not res["inside"] and res["inside_share"] == 0.0


def test_loosened_side_information_is_a_superset():
    prob = envs.make("frozen_lake")
    tight = service.build_side_info(prob, "distance")
    loose = service.build_side_info(prob, "distance", mode="loosened", amount=0.5)
    np.testing.assert_allclose(loose.d, 1.5 * tight.d)


def test_infeasible_density_information_is_reported():
    with pytest.raises(side_info.InfeasibleSideInformation):
        service.side_info_view(*LAKE, "density_global", service.ALL_FEATURES, "mis-specified", 0.05, 200, 1, 0, 0)


def test_feature_maps():
    prob = envs.make("frozen_lake")
    maps = service.feature_maps(*LAKE)
    assert maps == [service.ALL_FEATURES, "row", "column", service.ONE_HOT]
    np.testing.assert_array_equal(service.feature_matrix(prob, "column"), prob.features[:, [1]])
    np.testing.assert_array_equal(service.feature_matrix(prob, service.ONE_HOT), np.eye(16))
    with pytest.raises(ValueError, match="Unknown feature map 'colour'"):
        service.feature_matrix(prob, "colour")


def test_tv_error_runs_are_reproducible_and_exact():
    rows = service.tv_error_runs(*LAKE, ["vanilla", "distance"], [10, 100], 2, 3)
    again = service.tv_error_runs(*LAKE, ["vanilla", "distance"], [100, 10], 2, 3)
    pd.testing.assert_frame_equal(rows, again)
    assert set(rows["method"]) == {"vanilla", "distance", "source_optimal"}
    assert len(rows) == 2 * 2 * 3 and list(rows.columns) == list(service.TV_COLUMNS)
    prob = envs.make("frozen_lake")
    counts = experiments.cell_counts("frozen_lake", 100, 1, seed=3)
    assert counts.sum() == 100
    P_hat = estimation.estimate_method("distance", counts, prob.source.P, prob.target.P, features=prob.features)
    expected = 0.5 * np.abs(P_hat - prob.target.P).sum(axis=2).mean()
    got = rows.query("method == 'distance' and n == 100 and run == 1")["tv_error"].item()
    assert got == pytest.approx(expected, abs=1e-15)
    gap = rows.query("method == 'source_optimal'")["tv_error"]
    assert np.allclose(gap, service.environment_view(*LAKE)["mean_tv"])


@pytest.mark.parametrize("env, params", [LAKE, ("taxi", (("r_t", 0.9),))])
def test_fig2_on_the_estimation_and_experiments_pages_is_one_data_path(env, params):
    """Same (env, n, seed, run): identical counts behind, identical TV errors on both pages."""
    methods = ["vanilla", "moment", "density_local"]
    tv_rows = service.tv_error_runs(env, params, methods, [5, 50], 3, 7)
    sweep_rows = service.sweep_rows(env, params, 2, methods, [5, 50], 3, 7)
    prob = service.problem(env, params)
    key = ["method", "n", "run"]
    both = tv_rows.merge(sweep_rows, on=key, suffixes=("_est", "_exp"), validate="one_to_one")
    assert len(both) == len(tv_rows) == len(sweep_rows) == (len(methods) + 1) * 2 * 3
    np.testing.assert_array_equal(both["tv_error_est"], both["tv_error_exp"])
    kwargs = dict(seed=7, env_params=service.params.make_kwargs(params))
    for n in (5, 50):
        for run in range(3):
            counts = experiments.cell_counts(env, n, run, **kwargs)
            assert counts.sum() == n
            for m in methods:
                P_hat = estimation.estimate_method(m, counts, prob.source.P, prob.target.P, features=prob.features)
                cell = both.query("method == @m and n == @n and run == @run")
                assert cell["tv_error_est"].item() == theory.tv_per_pair(P_hat, prob.target.P).mean()
    # Another cell draws another sample.
    assert not np.array_equal(experiments.cell_counts(env, 50, 0, **kwargs), experiments.cell_counts(env, 50, 1, **kwargs))


def test_tv_error_runs_progress_reaches_one():
    seen = []
    service.tv_error_runs(*LAKE, ["vanilla"], [5, 10], 2, 0, progress=lambda f, t: seen.append(f))
    assert seen == sorted(seen) and seen[-1] == 1.0 and len(seen) == 2


@pytest.mark.parametrize("kwargs, match", [({"methods": []}, "at least one estimator"),
                                           ({"sizes": []}, "sample sizes is empty"),
                                           ({"runs": 0}, r"runs must be a whole number in \[1, 100\], got 0"),
                                           ({"methods": ["magic"]}, "Unknown method 'magic'")])
def test_tv_error_runs_bad_arguments(kwargs, match):
    args = {"methods": ["vanilla"], "sizes": [10], "runs": 1, **kwargs}
    with pytest.raises(ValueError, match=match):
        service.tv_error_runs(*LAKE, args["methods"], args["sizes"], args["runs"], 0)


def test_policy_view_evaluates_each_policy_on_the_target():
    res = service.policy_view(*LAKE, "density_local", 300, 0)
    prob = envs.make("frozen_lake")
    labels = list(res["panels"])
    assert labels[1:] == ["Target-optimal", "Source-optimal"]
    best = res["panels"]["Target-optimal"]
    for panel in res["panels"].values():
        V = planning.evaluate(panel["policy"], prob.target.P, prob.R, prob.gamma)
        np.testing.assert_allclose(panel["values"], V)
        assert panel["performance"] == pytest.approx(planning.performance(V))
        # The target optimum is optimal in every state, hence on average.
        assert np.all(panel["values"] <= best["values"] + 1e-6)
    assert 0.0 <= res["agreement"] <= 1.0


def test_robust_training_and_evaluation():
    training = service.robust_training(*LAKE, 300, 0, 0.1)
    assert set(training) >= {service.DRO, service.OVER_CONSERVATIVE, service.method_label("distance")}
    table = service.robust_evaluation(*LAKE, training, 0.1)
    assert table.iloc[0]["policy"] == service.TARGET_OPTIMAL and table.iloc[0]["error"] == 0.0
    prob = envs.make("frozen_lake")
    v_star = planning.solve(prob.target.P, prob.R, prob.gamma, radius=0.1).values
    for _, row in table.iloc[1:].iterrows():
        V = planning.evaluate(training[row["policy"]]["policy"], prob.target.P, prob.R, prob.gamma, radius=0.1)
        assert row["value"] == pytest.approx(planning.performance(V))
        assert row["error"] == pytest.approx(np.abs(V - v_star).max())
        assert row["value"] <= table.iloc[0]["value"] + 1e-6
    # Thm 5 with R' = R: every plug-in policy's error is within its bound.
    checked = table.dropna(subset=["bound"])
    assert checked["within_bound"].all()
    assert np.isnan(table.set_index("policy").loc[service.OVER_CONSERVATIVE, "bound"])


def test_robust_bound_is_the_theorys():
    training = service.robust_training(*LAKE, 300, 0, 0.0)
    prob = envs.make("frozen_lake")
    counts = service.target_counts(prob, 300, 0)
    P_hat = estimation.estimate_method("moment", counts, prob.source.P, prob.target.P, features=prob.features)
    expected = theory.evaluation_bound(P_hat, prob.target.P, prob.gamma, prob.R)
    assert training[service.method_label("moment")]["bound"] == pytest.approx(expected)


def test_robust_values_fall_as_the_evaluation_radius_grows():
    training = service.robust_training(*LAKE, 300, 0, 0.1)
    small = service.robust_evaluation(*LAKE, training, 0.05).set_index("policy")["value"]
    large = service.robust_evaluation(*LAKE, training, 0.3).set_index("policy")["value"]
    assert (large <= small + 1e-9).all() and (large < small).any()


@pytest.mark.parametrize("radius", [-0.1, 1.5, "big"])
def test_bad_radius(radius):
    with pytest.raises(ValueError, match=r"must be a number in \[0, 1\], got"):
        service.robust_training(*LAKE, 100, 0, radius)


def test_sweep_figures_are_the_clis_sweeps():
    figures = service.sweep_figures()
    assert list(figures) == [2, 3, 4, 7, 8, 9, 10, *experiments.STUDIES]
    assert figures[4].startswith("Fig. 4 — ") and "R =" not in figures[4]
    options, defaults = service.figure_methods(3)
    assert defaults == options[: len(defaults)] and "source_optimal" not in options
    with pytest.raises(ValueError, match="Unknown figure 11"):
        service.figure_spec(11)


def test_sweep_rows_runs_the_sweep_with_its_references():
    seen = []
    rows = service.sweep_rows(*LAKE, 2, ["vanilla"], [10], 1, 0, progress=lambda f, t: seen.append(f))
    assert set(rows["method"]) == {"vanilla", "source_optimal"}
    assert (rows["setting"] == "nonrobust").all() and seen[-1] == 1.0
    with pytest.raises(ValueError, match="at least one method"):
        service.sweep_rows(*LAKE, 2, [], [10], 1, 0)


def test_fim_view_prior_raises_the_worst_case_information():
    fim = service.fim_view([1, 10], 0.3)
    np.testing.assert_allclose(fim["without prior"], [100.0, 1000.0])  # n k^2 on 10 points
    # The prior constrains the minimisation, so the worst-case information can only grow.
    assert np.all(fim["with prior"] > fim["without prior"])
    assert fim["gain"] == pytest.approx(fim["with prior"][1] / fim["without prior"][1], rel=1e-6)
    # A prior the uniform law meets carries no information (E[x] = 0.5, E[x^2] = 0.35 there).
    assert service.fim_view([5], 0.5, 1.0)["gain"] == pytest.approx(1.0)
    # At Fig. 11's bounds the view is Fig. 11.
    pd.testing.assert_frame_equal(service.fim_view([1, 10], service.FIM_MEAN_BOUND)["rows"],
                                  experiments.fim_rows([1, 10]))


def test_fim_view_infeasible_prior():
    with pytest.raises(ValueError):
        service.fim_view([5], -0.1)


def test_cramer_rao_view_traces():
    res = service.cramer_rao_view(*LAKE, 5, 2, 100)
    prob = envs.make("frozen_lake")
    p = prob.target.P[5, 2]
    assert res["trace_plain"] == pytest.approx(float(np.sum(theory.cramer_rao_diagonal(p, 100))))
    assert res["trace_moment"] <= res["trace_plain"] + 1e-12
    assert len(res["states"]) == len(res["plain"]) == len(res["moment"])


def test_robust_view_is_training_then_evaluation():
    table = service.robust_view(*LAKE, 200, 2, 0.1, 0.2)
    training = service.robust_training(*LAKE, 200, 2, 0.1)
    pd.testing.assert_frame_equal(table, service.robust_evaluation(*LAKE, training, 0.2))


def test_a_negative_sampling_seed_is_named_in_the_page_message():
    prob = service.problem("frozen_lake", service.default_params("frozen_lake"))
    with pytest.raises(ValueError, match=r"sampling seed must be a whole number ≥ 0, got -1"):
        service.target_counts(prob, 10, -1)


def test_physics_worlds_are_offered_with_the_control_figures_first():
    names = service.env_names()
    assert [n for n in names if envs.is_physics(n)] == ["cart_pole_physics", "pendulum_physics", "acrobot_physics",
                                                       "mountain_car_physics"]
    assert service.paper_figures("cart_pole_physics") == []  # the paper never draws them
    assert service.nearest_figures("cart_pole_physics") == service.paper_figures("cart_pole") == [7, 8]
    assert service.nearest_figures("frozen_lake") == service.paper_figures("frozen_lake")
    assert service.nearest_figures("uploaded") == []


def test_a_built_problem_is_shared_but_an_upload_marks_a_copy():
    params = service.default_params("cart_pole_physics")
    prob = service.problem("cart_pole_physics", params)
    assert service.problem("cart_pole_physics", params) is prob  # simulated once per process
    csv = b"s,a,s_next\n0,0,1\n"
    key = service.register_transitions(csv, prob.n_states, prob.n_actions)
    marked = service.problem("cart_pole_physics", service.with_transitions(params, key))
    assert marked is not prob and marked.target.P is prob.target.P
    assert service.target_counts(marked, 50, 0).sum() == 1 and service.target_counts(prob, 50, 0).sum() == 50


def test_every_built_in_world_stays_built():
    # switching worlds in a lecture must not simulate a physics world again (up to a second each)
    from ibe_core.experiments import cells, shared

    assert min(cells.BUILT_PROBLEMS, shared.PROBLEMS) >= len(service.env_names())


def test_a_problem_the_environment_refuses_is_tried_once(monkeypatch):
    # a TypeError from envs.make itself is its message, not a sign of keywords without a cache key
    from ibe_core import envs

    calls = []

    def refuse(env, **kwargs):
        calls.append(kwargs)
        raise TypeError("frozen_lake() got an unexpected keyword")

    monkeypatch.setattr(envs, "make", refuse)
    with pytest.raises(TypeError, match="unexpected keyword"):
        service.problem("frozen_lake", service.params_key({"r_s": 0.3141}))
    assert len(calls) == 1


def test_importing_the_service_layer_starts_no_thread():
    # headless users import the library without side effects; the dashboard's caching layer warms numba up
    import subprocess
    import sys
    from pathlib import Path

    code = ("import threading, ibe_core.service; "
            "print(sorted(t.name for t in threading.enumerate() if t.name != 'MainThread'))")
    out = subprocess.run([sys.executable, "-c", code], cwd=Path(__file__).resolve().parents[1], capture_output=True,
                         text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "moment-ibe-warm-up" not in out.stdout
