"""Radii with a guarantee: empirical coverage, the side-information bound and the certified lower bound."""
from __future__ import annotations

import numpy as np
import pytest

from ibe_core import envs, estimation, planning, radius, sampling, side_info, theory

DELTA = 0.1
DRAWS = 200


def mc_slack(delta: float, draws: int) -> float:
    """Three binomial standard deviations of an empirical coverage rate."""
    return 3.0 * np.sqrt(delta * (1 - delta) / draws)


def empirical(counts):
    n = counts.sum(axis=2, keepdims=True)
    return np.where(n > 0, counts / np.maximum(n, 1), 0.0), n[..., 0] > 0


@pytest.mark.parametrize("env", ["frozen_lake", "taxi"])
@pytest.mark.parametrize("method", radius.METHODS)
def test_joint_coverage_is_at_least_one_minus_delta(env, method):
    Pt = envs.make(env, seed=0).target.P
    S, A, _ = Pt.shape
    rng = np.random.default_rng(7)
    covered = 0
    for _ in range(DRAWS):
        counts = sampling.sample_counts(Pt, 20 * S * A, rng)
        rho = radius.concentration(counts, DELTA, method=method)
        p_hat, sampled = empirical(counts)
        tv = 0.5 * np.abs(p_hat - Pt).sum(axis=2)
        covered += bool((tv[sampled] <= rho[sampled]).all())
        assert (rho[~sampled] == 1.0).all()
    assert covered / DRAWS >= 1 - DELTA - mc_slack(DELTA, DRAWS)
    # not vacuous: with 500 draws per pair the radii are below the trivial bound (Bernstein's
    # per-coordinate additive terms add up over the next states: on Taxi's 108 it stays at 1)
    if method == "weissman" or env == "frozen_lake":
        big = radius.concentration(sampling.sample_counts(Pt, 500 * S * A, rng), DELTA, method=method)
        assert big.mean() < {"weissman": 0.5, "bernstein": 0.9}[method]


def test_weissman_radius_formula_on_one_pair():
    counts = np.zeros((2, 1, 2))
    counts[0, 0] = [30, 70]
    rho = radius.concentration(counts, 0.05, unsampled=0.25)
    # one sampled pair (no union), k = 2 outcomes: ||p_hat - p||_1 <= sqrt(2 log(2 / 0.05) / 100)
    assert rho[0, 0] == pytest.approx(0.5 * np.sqrt(2 * np.log(2 / 0.05) / 100))
    assert rho[1, 0] == 0.25
    # more data, smaller radius; a smaller delta, larger
    assert radius.concentration(4 * counts, 0.05)[0, 0] == pytest.approx(rho[0, 0] / 2)
    assert radius.concentration(counts, 0.01)[0, 0] > rho[0, 0]


def test_bernstein_is_tighter_than_weissman_on_skewed_rows_with_much_data():
    counts = np.zeros((20, 1, 20))
    counts[:, 0, 0] = 10_000  # every row deterministic: the variance term vanishes
    w = radius.concentration(counts, 0.1, method="weissman")
    b = radius.concentration(counts, 0.1, method="bernstein")
    assert (b < w).all()


def test_ibe_radius_covers_with_correct_side_information():
    prob = envs.make("frozen_lake", seed=0)
    Ps, Pt = prob.source.P, prob.target.P
    S, A, _ = Pt.shape
    rng = np.random.default_rng(3)
    for kind in ("distance", "density_global"):
        info = side_info.oracle(kind, Ps, Pt)
        covered = 0
        for _ in range(60):
            counts = sampling.sample_counts(Pt, 2 * S * A, rng)  # many pairs unsampled: the side bound matters
            P_hat = estimation.estimate(counts, Ps, info)
            rho = radius.ibe(counts, P_hat, Ps, info, DELTA)
            assert (rho <= radius.side_bound(info, Ps, P_hat) + 1e-15).all()
            covered += bool((theory.tv_per_pair(P_hat, Pt) <= rho + 1e-12).all())
        assert covered / 60 >= 1 - DELTA - mc_slack(DELTA, 60)
    # the side bound alone is deterministic: it holds on every pair of any estimate in the set
    info = side_info.oracle("distance", Ps, Pt)
    P_hat = estimation.estimate(np.zeros((S, A, S)), Ps, info)  # no data: the source itself
    assert (theory.tv_per_pair(P_hat, Pt) <= radius.side_bound(info, Ps, P_hat) + 1e-12).all()


def test_lower_bound_holds_whenever_its_assumption_holds():
    prob = envs.make("frozen_lake", seed=0)
    Ps, Pt, R, gamma = prob.source.P, prob.target.P, prob.target.R, prob.target.gamma
    S, A, _ = Pt.shape
    rng = np.random.default_rng(11)
    seen = {True: 0, False: 0}
    for draw in range(30):
        counts = sampling.sample_counts(Pt, 30 * S * A, rng)
        P_hat = estimation.estimate(counts, Ps, None, prior="source")
        rho = radius.concentration(counts, DELTA) * (1.0, 0.3, 0.05)[draw % 3]
        pi = planning.solve(P_hat, R, gamma).policy
        lb = theory.lower_bound(pi, P_hat, R, gamma, rho, Pt=Pt)
        seen[lb.assumption] += 1
        if lb.assumption:
            assert (lb.target >= lb.values).all()
            assert lb.performance <= planning.performance(lb.target)
    assert seen[True] and seen[False]  # both branches were exercised
    # with the exact per-pair distances as radii the assumption holds by construction
    exact = theory.tv_per_pair(Pt, P_hat)
    lb = theory.lower_bound(pi, P_hat, R, gamma, exact, Pt=Pt)
    assert lb.assumption and (lb.target >= lb.values).all()
    assert theory.lower_bound(pi, P_hat, R, gamma, exact).assumption is None


@pytest.mark.parametrize(
    ("call", "match"),
    [
        (lambda c: radius.concentration(c, 0.0), r"^delta must be a number in \(0, 1\), got 0.0$"),
        (lambda c: radius.concentration(c, 1.0), r"^delta must be a number in \(0, 1\), got 1.0$"),
        (lambda c: radius.concentration(c, float("nan")), r"delta must be a number in \(0, 1\), got nan"),
        (lambda c: radius.concentration(c, "0.1"), r"delta must be a number in \(0, 1\), got '0.1'"),
        (lambda c: radius.concentration(c, 10**400), r"delta must be a number in \(0, 1\), got an integer of 401"),
        (lambda c: radius.concentration(c, 0.1, method="hoeffding"), r"Unknown method 'hoeffding'; allowed: weissman"),
        (lambda c: radius.concentration(c, 0.1, unsampled=-0.5), r"unsampled has a negative entry"),
        (lambda c: radius.concentration(c, 0.1, unsampled=np.nan), r"unsampled.* must be finite"),
        (lambda c: radius.concentration(c, 0.1, n_outcomes=0), r"n_outcomes = 0; .* \[1, S\]"),
        (lambda c: radius.concentration(-c, 0.1), r"counts must be nonnegative"),
    ],
)
def test_bad_input_is_refused(call, match):
    counts = np.ones((3, 2, 3))
    with pytest.raises(ValueError, match=match):
        call(counts)
