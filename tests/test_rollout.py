"""sampling.rollout: one episode of a policy, by inversion with common random numbers."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ibe_core import envs, kernels, planning, sampling
from ibe_core.limits import MAX_ROLLOUT_STEPS


def _sparse_kernel(seed: int, S: int, A: int) -> np.ndarray:
    """A random kernel with many zeros (about half of each row), so a wrong inversion would land on one."""
    rng = np.random.default_rng(seed)
    P = rng.random((S, A, S)) * (rng.random((S, A, S)) < 0.5)
    P[..., 0] += (P.sum(axis=2) == 0)  # every row keeps some mass
    return P / P.sum(axis=2, keepdims=True)


@pytest.fixture(scope="module")
def frozen():
    prob = envs.make("frozen_lake")
    return prob, planning.solve(prob.target.P, prob.R, prob.gamma).policy


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), S=st.integers(1, 7), A=st.integers(1, 3), steps=st.integers(1, 60),
       sparse=st.booleans())
def test_every_step_has_positive_probability_and_follows_the_policy(seed, S, A, steps, sparse):
    P = _sparse_kernel(seed, S, A)
    R = np.arange(S * A, dtype=float).reshape(S, A)
    policy = np.random.default_rng(seed + 1).integers(0, A, size=S)
    ep = sampling.rollout(kernels.to_sparse(P) if sparse else P, R, policy, seed % S, steps,
                          np.random.default_rng(seed))
    s, a, nxt = ep.states[:-1], ep.actions, ep.states[1:]
    assert len(ep) == steps and ep.states.shape == (steps + 1,) and ep.states[0] == seed % S
    assert (P[s, a, nxt] > 0).all()
    np.testing.assert_array_equal(a, policy[s])
    np.testing.assert_array_equal(ep.rewards, R[s, a])


def test_the_same_seed_gives_the_same_episode(frozen):
    prob, pi = frozen
    one = sampling.rollout(prob.target.P, prob.R, pi, 0, 200, np.random.default_rng(7))
    two = sampling.rollout(prob.target.P, prob.R, pi, 0, 200, np.random.default_rng(7))
    other = sampling.rollout(prob.target.P, prob.R, pi, 0, 200, np.random.default_rng(8))
    for field in ("states", "actions", "rewards"):
        np.testing.assert_array_equal(getattr(one, field), getattr(two, field))
    assert (one.states != other.states).any()


def test_identical_kernels_give_identical_episodes_dense_or_sparse(frozen):
    # common random numbers: the same uniform per step, so the same kernel (a copy, its CSR twin) repeats the walk
    prob, pi = frozen
    P = prob.target.P
    ref = sampling.rollout(P, prob.R, pi, 0, 500, np.random.default_rng(3))
    for twin in (P.copy(), kernels.to_sparse(P)):
        ep = sampling.rollout(twin, prob.R, pi, 0, 500, np.random.default_rng(3))
        np.testing.assert_array_equal(ep.states, ref.states)


def test_two_kernels_part_only_where_their_rows_invert_the_draw_differently(frozen):
    # Source and target from the same seed: until the first step where the two rows place u differently,
    # the episodes are one walk.
    prob, pi = frozen
    src = sampling.rollout(prob.source.P, prob.R, pi, 0, 300, np.random.default_rng(5))
    tgt = sampling.rollout(prob.target.P, prob.R, pi, 0, 300, np.random.default_rng(5))
    u = np.random.default_rng(5).random((300, 2))[:, 1]
    A = prob.n_actions
    F_s, F_t = sampling.cumulative_rows(prob.source.P), sampling.cumulative_rows(prob.target.P)
    for t in range(300):
        if src.states[t] != tgt.states[t]:
            break
        row = np.array([src.states[t] * A + src.actions[t]])
        same = sampling.inverse_cdf(F_s, row, u[t:t + 1])[0] == sampling.inverse_cdf(F_t, row, u[t:t + 1])[0]
        assert (src.states[t + 1] == tgt.states[t + 1]) == same
    assert (src.states != tgt.states).any()  # the shift shows within 300 steps


def test_a_stochastic_policy_draws_its_actions_by_their_probabilities():
    S, A, steps = 2, 3, 6000
    P = np.full((S, A, S), 0.5)
    pi = np.array([[0.2, 0.5, 0.3], [1.0, 0.0, 0.0]])
    ep = sampling.rollout(P, np.zeros((S, A)), pi, 0, steps, np.random.default_rng(0))
    from0 = ep.actions[ep.states[:-1] == 0]
    freq = np.bincount(from0, minlength=A) / from0.size
    assert np.abs(freq - pi[0]).max() < 5 * np.sqrt(0.25 / from0.size)
    assert (ep.actions[ep.states[:-1] == 1] == 0).all()


def test_next_states_follow_the_row():
    # A kernel whose rows all equal p: the visited states after the start are i.i.d. p.
    p = np.array([0.1, 0.0, 0.6, 0.3])
    P = np.broadcast_to(p, (4, 2, 4)).copy()
    ep = sampling.rollout(P, np.zeros((4, 2)), np.zeros(4, dtype=int), 1, 8000, np.random.default_rng(1))
    freq = np.bincount(ep.states[1:], minlength=4) / 8000
    assert freq[1] == 0
    assert np.abs(freq - p).max() < 5 * np.sqrt(0.25 / 8000)


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"steps": MAX_ROLLOUT_STEPS + 1}, r"steps must be a whole number in \[1, 10,000\], got 10001"),
    ({"steps": 0}, r"steps must be a whole number in \[1, 10,000\], got 0"),
    ({"start": 16}, r"start must be a whole number in \[0, 15\], got 16"),
    ({"rng": 0}, r"rng must be a numpy.random.Generator"),
    ({"policy": np.full(16, 4)}, r"policy\[0\] = 4; actions must lie in \[0, 4\)"),
    ({"R": np.zeros((16, 3))}, r"R has shape \(16, 3\); expected \(S, A\) = \(16, 4\)"),
])
def test_bad_input_is_refused_in_one_line(frozen, kwargs, match):
    prob, pi = frozen
    args = {"P": prob.target.P, "R": prob.R, "policy": pi, "start": 0, "steps": 5, "rng": np.random.default_rng(0),
            **kwargs}
    with pytest.raises(ValueError, match=match) as info:
        sampling.rollout(**args)
    assert "\n" not in str(info.value)
