"""ibe_core.io: problems as .npz, transitions and policies as CSV; every bad upload refused clearly."""
from __future__ import annotations

import io as stdio
import pickle
import zipfile

import numpy as np
import pytest

from ibe_core import envs, io, sampling


@pytest.fixture(scope="module")
def taxi():
    return envs.make("taxi")


def npz(**arrays) -> bytes:
    buf = stdio.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


def valid_arrays(S=3, A=2):
    P = np.full((S, A, S), 1.0 / S)
    return {"P_source": P, "P_target": P.copy(), "R": np.zeros((S, A)), "gamma": np.array(0.9)}


# ---------------------------------------------------------------- round trips


@pytest.mark.parametrize("name", ["frozen_lake", "taxi", "pendulum"])
def test_problem_round_trip(tmp_path, name):
    prob = envs.make(name)
    path = tmp_path / "problem.npz"
    io.save_problem(prob, path)
    back = io.load_problem(path)
    for a, b in ((back.source.P, prob.source.P), (back.target.P, prob.target.P), (back.R, prob.R),
                 (back.features, prob.features), (back.layout.cells, prob.layout.cells),
                 (back.layout.labels, prob.layout.labels), (back.layout.action_arrows, prob.layout.action_arrows)):
        np.testing.assert_array_equal(a, b)
    assert back.gamma == prob.gamma and back.name == prob.name
    assert back.feature_names == prob.feature_names and back.layout.axis_names == prob.layout.axis_names
    assert back.layout.action_names == prob.layout.action_names
    assert all(type(v) is str for v in back.feature_names)


def test_physics_problem_round_trip_through_bytes():
    prob = envs.make("cart_pole_physics", bins_x=2, bins_x_dot=2, bins_theta=3, bins_theta_dot=3, samples=5)
    back = io.load_problem(stdio.BytesIO(io.problem_bytes(prob)))
    np.testing.assert_array_equal(back.target.P, prob.target.P)
    assert back.layout.shape == prob.layout.shape


def test_minimal_problem_gets_index_features():
    prob = io.load_problem(npz(**valid_arrays()))
    assert prob.layout is None and prob.name == "uploaded"
    np.testing.assert_allclose(prob.features[:, 0], [0, 0.5, 1])


def test_transitions_round_trip(taxi):
    tr = sampling.sample_transitions(taxi.target.P, 300, np.random.default_rng(0))
    text = io.transitions_csv(tr)
    assert text.startswith("s,a,s_next\n")
    counts = io.load_transitions(stdio.StringIO(text), taxi.n_states, taxi.n_actions)
    np.testing.assert_array_equal(counts, sampling.counts_from_transitions(tr, taxi.n_states, taxi.n_actions))
    assert counts.sum() == 300


def test_transitions_from_a_path_with_extra_columns_and_spaces(tmp_path):
    path = tmp_path / "t.csv"
    path.write_text("t, s, a, s_next\n0, 1, 0, 2\n1, 2, 1, 0\n\n")
    counts = io.load_transitions(path, 3, 2)
    assert counts[1, 0, 2] == 1 and counts[2, 1, 0] == 1 and counts.sum() == 2


def test_estimate_and_policy_downloads(taxi):
    counts = sampling.sample_counts(taxi.target.P, 100, np.random.default_rng(1))
    data = np.load(stdio.BytesIO(io.estimate_bytes(taxi.target.P, "density_local", counts)), allow_pickle=False)
    np.testing.assert_array_equal(data["P_hat"], taxi.target.P)
    assert str(data["method"]) == "density_local" and data["counts"].sum() == 100
    pi = np.arange(taxi.n_states) % taxi.n_actions
    text = io.policy_csv(pi, [f"s{i}" for i in range(taxi.n_states)], taxi.layout.action_names)
    lines = text.splitlines()
    assert lines[0] == "state,action,state_label,action_name" and len(lines) == taxi.n_states + 1
    assert lines[2] == f"1,1,s1,{taxi.layout.action_names[1]}"
    assert io.policy_csv(np.array([1, 0])) == "state,action\n0,1\n1,0\n"


# ---------------------------------------------------------------- bad problem uploads


def with_(**changes):
    arrays = valid_arrays()
    arrays.update(changes)
    return {k: v for k, v in arrays.items() if v is not None}


@pytest.mark.parametrize("data, match", [
    (b"P_source,P_target\n1,2\n", "not an .npz archive"),
    (pickle.dumps({"P_source": 1}), "not an .npz archive"),
    (npz(**with_(R=np.array([[None, 1]] * 3, dtype=object))), "'R' holds Python objects"),
    (npz(**with_(R=None)), "lacks R"),
    (npz(**with_(extra=np.zeros(2))), "unknown keys extra"),
    (npz(**with_(P_target=np.full((2, 2, 2), 0.5))), r"P_target has shape \(2, 2, 2\) but P_source has \(3, 2, 3\)"),
    (npz(**with_(R=np.zeros((3, 3)))), r"R has shape \(3, 3\); expected \(S, A\) = \(3, 2\)"),
    (npz(**with_(P_source=np.full((3, 2, 3), 0.3))), r"P_source\[0, 0\] sums to 0.9; each row must sum to 1"),
    (npz(**with_(P_target=np.where(np.eye(3)[:, None, :] > 0, np.nan, 0.5))), r"P_target\[0, 0, 0\] is nan"),
    (npz(**with_(P_source=-valid_arrays()["P_source"])), "probabilities must be nonnegative"),
    (npz(**with_(gamma=np.array(1.0))), r"gamma must be a number in \[0, 1\)"),
    (npz(**with_(gamma=np.array([0.9, 0.9]))), "gamma must have 0 dimensions"),
    (npz(**with_(R=np.array([["a", "b"]] * 3))), "R must be a numeric array"),
    (npz(**with_(features=np.zeros((2, 1)))), r"features has shape \(2, 1\)"),
    (npz(**with_(layout_shape=np.array([1, 3]))), "a layout needs all of"),
])
def test_bad_problem_files(data, match):
    with pytest.raises(ValueError, match=match):
        io.load_problem(stdio.BytesIO(data))


def test_oversize_files_are_refused_before_reading(tmp_path):
    path = tmp_path / "big.npz"
    path.write_bytes(b"\0" * 2048)
    with pytest.raises(ValueError, match="at most 0 MB"):
        io.load_problem(path, max_bytes=1024)
    with pytest.raises(ValueError, match="larger than"):
        io.load_problem(stdio.BytesIO(b"\0" * 2048), max_bytes=1024)


def test_a_zip_bomb_is_refused_from_its_directory():
    # tiny compressed, 8 MB once decompressed
    buf = stdio.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("P_source.npy", b"\0" * (8 * 2**20))
    assert len(buf.getvalue()) < 100_000
    with pytest.raises(ValueError, match="once decompressed"):
        io.load_problem(stdio.BytesIO(buf.getvalue()), max_bytes=2**20)


def test_missing_file():
    with pytest.raises(ValueError, match="cannot read the problem file"):
        io.load_problem("no/such/file.npz")


# ---------------------------------------------------------------- bad transitions


@pytest.mark.parametrize("text, match", [
    ("", "the transitions file is empty"),
    ("\n\n", "the transitions file is empty"),
    ("s,a,s_next\n", "a header but no transitions"),
    ("0,1,2\n1,1,1\n", "lacks the column.*first line must be a header"),
    ("s,a\n0,1\n", r"lacks the column\(s\) s_next"),
    ("s,a,s_next\n0,1,2\n0,x,1\n", "line 3, column 'a': 'x' is not an integer"),
    ("s,a,s_next\n0,1.5,2\n", "line 2, column 'a': '1.5' is not an integer"),
    ("s,a,s_next\n0,1,3\n", r"line 2, column 's_next': state 3 is outside the state space 0..2"),
    ("s,a,s_next\n-1,1,0\n", r"column 's': state -1 is outside"),
    ("s,a,s_next\n0,2,0\n", r"column 'a': action 2 is outside the action space 0..1"),
    ("s,a,s_next\n0,1\n", "line 2 has 2 fields"),
])
def test_bad_transition_files(text, match):
    with pytest.raises(ValueError, match=match):
        io.load_transitions(stdio.StringIO(text), 3, 2)


def test_binary_is_not_a_transitions_file():
    with pytest.raises(ValueError, match="not a text"):
        io.load_transitions(stdio.BytesIO(b"\xff\xfe\x00\x81"), 3, 2)
    with pytest.raises(ValueError, match="larger than"):
        io.load_transitions(stdio.BytesIO(b"s,a,s_next\n" + b"0,0,0\n" * 300), 3, 2, max_bytes=1000)
