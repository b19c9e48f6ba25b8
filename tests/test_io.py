"""ibe_core.io: problems as .npz, transitions and policies as CSV; every bad upload refused clearly."""
from __future__ import annotations

import io as stdio
import os
import pickle
import struct
import time
import zipfile

import numpy as np
import pytest

from ibe_core import envs, io, sampling
from ibe_core.limits import MAX_FEATURES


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


def test_oversize_files_are_refused_after_reading_at_most_the_limit(tmp_path):
    path = tmp_path / "big.npz"
    path.write_bytes(b"\0" * 2048)
    with pytest.raises(ValueError, match="larger than 1 KB"):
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


# ---------------------------------------------------------------- hostile files: refused fast, in one line


def members(arrays: dict[str, bytes], compression=zipfile.ZIP_STORED) -> bytes:
    """A zip of raw members ``<key>.npy`` (bytes as given, so they may be anything)."""
    buf = stdio.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=compression) as zf:
        for key, raw in arrays.items():
            zf.writestr(f"{key}.npy", raw)
    return buf.getvalue()


def npy(arr: np.ndarray) -> bytes:
    buf = stdio.BytesIO()
    np.save(buf, arr)
    return buf.getvalue()


def raw_members(**changes) -> dict[str, bytes]:
    raw = {k: npy(v) for k, v in valid_arrays().items()}
    raw.update(changes)
    return raw


def patch_headers(data: bytes, offsets: dict[bytes, tuple[int, bytes]]) -> bytes:
    """``data`` with bytes written at an offset after every local / central header signature."""
    out = bytearray(data)
    for signature, (offset, value) in offsets.items():
        at = out.find(signature)
        while at >= 0:
            out[at + offset:at + offset + len(value)] = value
            at = out.find(signature, at + 4)
    return bytes(out)


def huge_shape_member() -> bytes:
    header = np.lib.format.header_data_from_array_1_0(np.zeros((3, 2)))
    header["shape"] = (10**6, 10**6)
    buf = stdio.BytesIO()
    np.lib.format.write_array_header_1_0(buf, header)
    return buf.getvalue() + np.zeros(6).tobytes()


def encrypted() -> bytes:
    # The "encrypted" flag (bit 0) in every local and central header: zipfile would ask for a password.
    return patch_headers(members(raw_members()), {b"PK\x03\x04": (6, b"\x01"), b"PK\x01\x02": (8, b"\x01")})


def aes() -> bytes:
    # Compression method 99 (WinZip AES), which zipfile cannot read.
    method = struct.pack("<H", 99)
    return patch_headers(members(raw_members()), {b"PK\x03\x04": (8, method), b"PK\x01\x02": (10, method)})


def many_members(count: int) -> bytes:
    buf = stdio.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        for i in range(count):
            zf.writestr(f"x{i}.npy", b"")
    return buf.getvalue()


@pytest.mark.parametrize("make, match", [
    (encrypted, "'P_source' is encrypted"),
    (aes, "compression method 99"),
    (lambda: members(raw_members(R=pickle.dumps([[0, 0]] * 3))), "'R' is not a numpy .npy array"),
    (lambda: members(raw_members(R=npy(np.array([[None, 1]] * 3, dtype=object)))), "'R' holds Python objects"),
    (lambda: members(raw_members(R=huge_shape_member())), r"'R' declares shape \(1000000, 1000000\) \(7.28 TB\)"),
    (lambda: members(raw_members(R=npy(np.zeros(3, dtype=[("x", float)])))), "'R' has dtype"),
    (lambda: members(raw_members(R=npy(np.zeros((3, 2)))[:-8])), "'R' cannot be read"),
    (lambda: members(raw_members(R=b"\x93NUMPY\x01\x00\xff\xffgarbage")), "'R'"),
    (lambda: many_members(200), "holds 200 arrays; a problem file holds at most 13"),
    (lambda: members({"P_source": b"", "P_source\x00": b""}), "unknown keys"),
    (lambda: members(raw_members(name=npy(np.array("x" * 5000)))), "at most 200 characters"),
    (lambda: members(raw_members(features=npy(np.zeros((3, MAX_FEATURES + 1))))),
     f"features has {MAX_FEATURES + 1:,} columns; moment side information uses at most {MAX_FEATURES}"),
])
def test_hostile_problem_files_are_one_line_value_errors(make, match):
    with pytest.raises(ValueError, match=match) as info:
        io.load_problem(make())
    assert "\n" not in str(info.value) and len(str(info.value)) < 400


def test_a_wide_feature_upload_is_refused_quickly():
    # 2 500 and 20 000 feature columns (75 KiB and 591 KiB compressed): the moment program's cost grows with M.
    for m in (2_500, 20_000):
        buf = stdio.BytesIO()
        np.savez_compressed(buf, **valid_arrays(), features=np.random.default_rng(0).random((3, m)))
        t0 = time.perf_counter()
        with pytest.raises(ValueError, match=f"features has {m:,} columns"):
            io.load_problem(buf.getvalue())
        assert time.perf_counter() - t0 < 1.0


def test_200_000_members_are_refused_from_the_end_record_with_a_short_message():
    data = many_members(200_000)
    t0 = time.perf_counter()
    with pytest.raises(ValueError, match="65,535 or more arrays") as info:
        io.load_problem(data)
    assert time.perf_counter() - t0 < 0.5 and len(str(info.value)) < 200


def test_a_device_or_a_fifo_is_not_read(tmp_path):
    t0 = time.perf_counter()
    with pytest.raises(ValueError, match="'/dev/zero' is not a regular file"):
        io.load_problem("/dev/zero")
    fifo = tmp_path / "pipe.npz"
    os.mkfifo(fifo)
    with pytest.raises(ValueError, match="is not a regular file"):
        io.load_problem(fifo)  # (opened without waiting for a writer)
    with pytest.raises(ValueError, match="not a regular file"):
        io.load_transitions(tmp_path, 3, 2)
    assert time.perf_counter() - t0 < 1.0


def test_estimate_bytes_checks_counts_before_allocating(taxi):
    t0 = time.perf_counter()
    with pytest.raises(ValueError, match=r"counts has shape \(100000, 100000, 100000\)"):
        io.estimate_bytes(taxi.target.P, "m", counts=np.broadcast_to(0.0, (10**5,) * 3))
    assert time.perf_counter() - t0 < 1.0
    bad = np.zeros(taxi.target.P.shape)
    bad[0, 0, 0] = np.nan
    with pytest.raises(ValueError, match=r"counts\[0, 0, 0\] is nan"):
        io.estimate_bytes(taxi.target.P, "m", counts=bad)
    bad[0, 0, 0] = 0.5
    with pytest.raises(ValueError, match="whole numbers"):
        io.estimate_bytes(taxi.target.P, "m", counts=bad)
    with pytest.raises(ValueError, match="method must be"):
        io.estimate_bytes(taxi.target.P, None)


def test_a_csv_past_the_line_cap_is_refused_before_parsing():
    data = b"s,a,s_next\n" + b"0,0,0\n" * 2_000_000  # 12 MB of the shortest lines
    t0 = time.perf_counter()
    with pytest.raises(ValueError, match="2,000,001 lines; at most 1,000,000 transitions"):
        io.load_transitions(data, 3, 2, max_lines=1_000_000)
    assert time.perf_counter() - t0 < 0.5
    with pytest.raises(ValueError, match="line 2 of the transitions file is 5,000 bytes long"):
        io.load_transitions(b"s,a,s_next\n" + b"," * 5000 + b"\n", 3, 2)
    with pytest.raises(ValueError, match="not an integer"):
        io.load_transitions(b"s,a,s_next\n0,1_0,0\n", 3, 2)
    with pytest.raises(ValueError, match="line 2"):  # a quoted field of 70 000 short lines
        io.load_transitions(b's,a,s_next\n"' + b"0\n" * 70_000, 3, 2)


def test_a_large_csv_is_read_in_chunks_and_an_error_deep_inside_is_located():
    body = b"1,0,2\n" * 100_000
    counts = io.load_transitions(b"s,a,s_next\n\n" + body + b"\n" + body, 3, 2)
    assert counts[1, 0, 2] == 200_000 and counts.sum() == 200_000
    t0 = time.perf_counter()
    with pytest.raises(ValueError, match=r"line 150,003, column 's_next': state 3 is outside|line 150003, column"):
        io.load_transitions(b"s,a,s_next\n\n" + body + b"\n" + body[:6 * 49_999] + b"1,0,3\n" + body, 3, 2)
    with pytest.raises(ValueError, match=r"line 3, column 'a': 'x' is not an integer"):
        io.load_transitions(b"s,a,s_next\n0,0,0\n0,x,0\n" + body, 3, 2)
    assert time.perf_counter() - t0 < 5.0


@pytest.mark.parametrize("n_states", [float("nan"), 2.5, True, 0, "3"])
def test_transition_sizes_must_be_positive_integers(n_states):
    with pytest.raises(ValueError, match=r"n_states must be a whole number in \[1, 10,000,000\], got "):
        io.read_transitions(b"s,a,s_next\n0,0,0\n", n_states, 2)


def test_policy_csv_neutralises_formulas_but_not_numbers():
    import csv

    names = ['=HYPERLINK("http://x","y")', "+1+1", "-2", "@SUM(A1)", "\tx", "up"]
    labels = ["\r0", "-1", "-x", "3", "=4", "5\n5"]
    rows = list(csv.reader(stdio.StringIO(io.policy_csv(np.arange(6), labels, names), newline="")))[1:]
    assert [r[:2] for r in rows] == [[str(i), str(i)] for i in range(6)]
    assert [r[2] for r in rows] == [" 0", "-1", "'-x", "3", "'=4", "5 5"]  # one line per state
    assert [r[3] for r in rows] == ["'" + names[0], "'+1+1", "-2", "'@SUM(A1)", "'\tx", "up"]
    assert io.csv_cell(-3) == -3 and io.csv_cell("-1e-3") == "-1e-3" and io.csv_cell("+.5") == "+.5"
