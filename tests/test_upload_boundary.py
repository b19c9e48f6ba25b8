"""The upload boundary: every failure of a crafted file is one line, the server's limits agree, names stay text."""
from __future__ import annotations

import io as pyio
import re
import struct
import time
import tomllib
import tracemalloc
import zipfile
from pathlib import Path

import numpy as np
import pytest
import streamlit as st
from streamlit import config as st_config
from streamlit.testing.v1 import AppTest

from ibe_core import envs, io
from ibe_core.service import uploads as service_uploads
from ui import query, uploads

ROOT = Path(__file__).resolve().parents[1]
APP = str(ROOT / "app.py")
CONFIG = tomllib.loads((ROOT / ".streamlit" / "config.toml").read_text())
GOOD = io.problem_bytes(envs.make("frozen_lake", r_t=0.6))


@pytest.fixture(autouse=True)
def _fresh_caches():
    st.cache_data.clear()
    yield


def test_streamlit_refuses_what_the_app_refuses():
    # Streamlit's MB is 2**20 bytes (its upload route multiplies by 1024 * 1024).
    assert CONFIG["server"]["maxUploadSize"] == service_uploads.MAX_UPLOAD_MB
    assert service_uploads.MAX_UPLOAD_MB * 2**20 == service_uploads.MAX_UPLOAD_BYTES


def test_no_visitor_sees_a_traceback():
    value = CONFIG["client"]["showErrorDetails"]
    assert value == st_config.ShowErrorDetailsConfigOptions.NONE == "none"


def _members(**raw: bytes) -> bytes:
    buf = pyio.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        for key, data in raw.items():
            zf.writestr(f"{key}.npy", data)
    return buf.getvalue()


def _encrypted() -> bytes:
    data = bytearray(GOOD)
    for signature, offset in ((b"PK\x03\x04", 6), (b"PK\x01\x02", 8)):
        at = data.find(signature)
        while at >= 0:
            data[at + offset] |= 1
            at = data.find(signature, at + 4)
    return bytes(data)


def _aes() -> bytes:
    data = bytearray(GOOD)
    for signature, offset in ((b"PK\x03\x04", 8), (b"PK\x01\x02", 10)):
        at = data.find(signature)
        while at >= 0:
            data[at + offset:at + offset + 2] = struct.pack("<H", 99)
            at = data.find(signature, at + 4)
    return bytes(data)


HOSTILE = {
    "encrypted": (_encrypted, "is encrypted"),
    "aes": (_aes, "compression method 99"),
    "bare pickle": (lambda: _members(P_source=b"\x80\x04K\x01."), "not a numpy .npy array"),
    "huge shape": (lambda: _members(P_source=_header((100_000, 100, 100_000))), r"declares shape .* \(7.28 TB\)"),
    "wide features": (lambda: _wide(20_000), "features has 20,000 columns"),
}


def _header(shape: tuple[int, ...]) -> bytes:
    """A float64 ``.npy`` header declaring ``shape``, and no data."""
    buf = pyio.BytesIO()
    np.lib.format.write_array_header_1_0(buf, {"descr": "<f8", "fortran_order": False, "shape": shape})
    return buf.getvalue()


def _wide(m: int) -> bytes:
    buf = pyio.BytesIO()
    prob = envs.make("frozen_lake")
    np.savez_compressed(buf, P_source=prob.source.P, P_target=prob.target.P, R=prob.R, gamma=np.array(0.9),
                        features=np.random.default_rng(0).random((16, m)))
    return buf.getvalue()


@pytest.mark.parametrize("case", list(HOSTILE))
def test_hostile_problem_files_are_refused_in_one_line(case):
    make, fragment = HOSTILE[case]
    t0 = time.perf_counter()
    with pytest.raises(ValueError, match=fragment) as info:
        service_uploads.register_problem(make())
    assert time.perf_counter() - t0 < 1.0
    assert "\n" not in str(info.value) and len(str(info.value)) <= service_uploads.MAX_MESSAGE


@pytest.mark.parametrize("error", [MemoryError(), RecursionError("deep"), RuntimeError("a\nb\nc"),
                                   NotImplementedError("That compression method is not supported")])
def test_any_other_failure_of_the_reader_is_a_one_line_refusal(monkeypatch, error):
    def boom(*args, **kwargs):
        raise error

    monkeypatch.setattr(io, "load_problem", boom)
    with pytest.raises(ValueError, match=f"the problem file cannot be read \\({type(error).__name__}") as info:
        service_uploads.register_problem(b"x" * 10)
    assert "\n" not in str(info.value)


def test_a_64_mb_csv_is_refused_cheaply():
    data = b"s,a,s_next\n" + b"0,0,0\n" * ((64 * 2**20 - 20) // 6)  # the most lines 64 MB can hold
    tracemalloc.start()
    t0 = time.perf_counter()
    with pytest.raises(ValueError, match=r"lines; at most 1,000,000 transitions"):
        service_uploads.register_transitions(data, 16, 4)
    elapsed = time.perf_counter() - t0
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert elapsed < 1.0 and peak < 2**20, (elapsed, peak)


def test_the_largest_accepted_csv_parses_in_bounded_time():
    # 1 000 000 transitions, the pages' budget, with a comment column: 57 MB, near the 64 MB limit.
    line = b"3,1,7," + b"x" * 50 + b"\n"
    data = b"s,a,s_next,note\n" + line * service_uploads.MAX_UPLOAD_TRANSITIONS
    assert len(data) < service_uploads.MAX_UPLOAD_BYTES
    t0 = time.perf_counter()
    counts = io.load_transitions(data, 16, 4, max_lines=service_uploads.MAX_UPLOAD_TRANSITIONS)
    elapsed = time.perf_counter() - t0
    assert counts[3, 1, 7] == service_uploads.MAX_UPLOAD_TRANSITIONS
    assert elapsed < 10.0, elapsed  # (about 1 s on a quiet core: numpy's parser, not a row object per line)


def test_parsing_costs_about_the_file_not_a_row_object_per_line():
    data = b"s,a,s_next,note\n" + (b"3,1,7," + b"x" * 50 + b"\n") * 100_000
    tracemalloc.start()
    io.load_transitions(data, 16, 4)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert peak < 3 * len(data), peak


# --------------------------------------------------------------------------- through the page (AppTest)


def _start() -> AppTest:
    at = AppTest.from_file(APP, default_timeout=120)
    at.run()
    at.switch_page("pages/environment.py").run()
    assert not at.exception, at.exception
    return at


def test_a_crafted_file_with_a_markdown_name_is_one_literal_error_line():
    at = _start()
    name = "[Log in again](http://attacker.example) ![x](http://attacker.example/p.png).npz"
    at.file_uploader(key=uploads.PROBLEM_WIDGET).set_value((name, _aes(), "application/octet-stream")).run()
    assert not at.exception, at.exception
    (shown,) = [e.value for e in at.error]
    assert "compression method 99" in shown and "\n" not in shown
    assert not set(re.sub(r"\\.", "", shown.removeprefix("Not used — "))) & set("[]()!<>:")
    assert name in re.sub(r"\\(.)", r"\1", shown).replace(query.WORD_JOINER, "")  # (as the visitor reads it)
    assert uploads.PROBLEM not in at.session_state


def test_an_accepted_file_with_a_markdown_name_is_named_literally():
    at = _start()
    name = "**bold** <b>x</b> [a](http://attacker.example).npz"
    at.file_uploader(key=uploads.PROBLEM_WIDGET).set_value((name, GOOD, "application/octet-stream")).run()
    assert not at.exception and not at.error
    (caption,) = [c.value for c in at.caption if c.value.startswith("Uploaded problem")]
    assert "\\*\\*bold\\*\\*" in caption and "\\<b\\>" in caption and "\\[a\\]\\(http\\:" in caption


# --------------------------------------------------------------------------- downloads: no formula from user text


def test_the_policy_csv_of_an_uploaded_problem_neutralises_formula_action_names():
    import csv

    from ibe_core import service

    arrays = dict(np.load(pyio.BytesIO(GOOD), allow_pickle=False))
    arrays["action_names"] = np.array(['=HYPERLINK("http://attacker.example","x")', "+1", "-1", "@SUM(A1)"])
    buf = pyio.BytesIO()
    np.savez(buf, **arrays)
    key = service_uploads.register_problem(buf.getvalue())
    text = service.policy_file(service.UPLOADED, service_uploads.problem_params(key), 50, 0, "vanilla")
    rows = list(csv.DictReader(pyio.StringIO(text, newline="")))
    names = {r["action_name"] for r in rows}
    assert names <= {"'" + arrays["action_names"][0], "+1", "-1", "'@SUM(A1)"}, names  # (numbers stay)
    assert all(not r["action_name"].startswith(("=", "@")) for r in rows)


def test_a_results_table_keeps_numbers_and_neutralises_text():
    import pandas as pd

    from ibe_core import service

    table = pd.DataFrame({"method": ["=cmd|' /C calc'!A0", "vanilla", "-x"], "value": [-1.5, 2.0, 3.0],
                          "n": [1, 2, 3], "label": ["\t1", "@x", "1e-3"]})
    text = service.table_csv(table)
    assert text.splitlines() == ["method,value,n,label", "'=cmd|' /C calc'!A0,-1.5,1,'\t1",
                                 "vanilla,2.0,2,'@x", "'-x,3.0,3,1e-3"]
