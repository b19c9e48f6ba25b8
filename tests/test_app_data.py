"""Your own data in the dashboard: uploads through the file uploaders, downloads' bytes, the link's flag.

The uploads go through AppTest's ``file_uploader`` (the same callback a browser
upload triggers); the downloads are the service's bytes read back by
``ibe_core.io``; the physics worlds' shift description is checked on the
service and on the Environment page with a physics world offered.
"""
from __future__ import annotations

import io as pyio
import math
import re
import zipfile
from pathlib import Path

import numpy as np
import pytest
import streamlit as st
from streamlit.testing.v1 import AppTest

from ibe_core import envs, io, planning, service
from ibe_core.service import uploads as service_uploads
from ui import cache, links, sidebar, uploads

APP = str(Path(__file__).resolve().parents[1] / "app.py")
PAGES = ("environment", "side_information", "estimation", "policy", "planning", "robust", "experiments")
USES_SAMPLE = ("side_information", "policy", "planning", "robust")


@pytest.fixture(autouse=True)
def _fresh_caches():
    st.cache_data.clear()
    yield


def npz(**arrays) -> bytes:
    buf = pyio.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


LAKE = envs.make("frozen_lake", r_t=0.6)
GOOD = io.problem_bytes(LAKE)
_ARRAYS = {"P_source": LAKE.source.P, "P_target": LAKE.target.P, "R": LAKE.R, "gamma": np.array(0.9)}
NAN_P = LAKE.target.P.copy()
NAN_P[0, 0, 0] = np.nan
SHORT = LAKE.target.P.copy()
SHORT[2, 1] *= 0.5


def _pickled() -> bytes:
    buf = pyio.BytesIO()
    np.savez(buf, **{**_ARRAYS, "R": np.array([object()] * 4, dtype=object)})
    return buf.getvalue()


def _not_npz_zip() -> bytes:
    buf = pyio.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        zf.writestr("hello.txt", "not arrays")
    return buf.getvalue()


BAD_PROBLEMS = {
    "text file": (b"P_source,P_target\n1,2\n", "not an .npz archive"),
    "empty file": (b"", "not an .npz archive"),
    "zip without arrays": (_not_npz_zip(), "unknown keys hello.txt"),
    "pickled objects": (_pickled(), "Python objects"),
    "wrong key": (npz(**_ARRAYS, rewards=LAKE.R), "unknown keys rewards"),
    "missing key": (npz(P_source=LAKE.source.P, R=LAKE.R, gamma=np.array(0.9)), "lacks P_target"),
    "mismatched shapes": (npz(**{**_ARRAYS, "P_target": LAKE.target.P[:, :2]}), "P_target has shape"),
    "not stochastic": (npz(**{**_ARRAYS, "P_target": SHORT}), "P_target[2, 1]"),
    "NaN": (npz(**{**_ARRAYS, "P_target": NAN_P}), "P_target"),
    "gamma 1": (npz(**{**_ARRAYS, "gamma": np.array(1.0)}), "gamma"),
}

BAD_TRANSITIONS = {
    "empty file": (b"", "empty"),
    "header only": (b"s,a,s_next\n", "no transitions"),
    "missing column": (b"s,a\n0,0\n", "lacks the column(s) s_next"),
    "non-integer": (b"s,a,s_next\n0,0,1.5\n", "not an integer"),
    "state out of range": (b"s,a,s_next\n0,0,16\n", "state 16 is outside the state space 0..15"),
    "action out of range": (b"s,a,s_next\n0,4,1\n", "action 4 is outside the action space 0..3"),
    "binary": (GOOD, "not a text (UTF-8) CSV"),
}


def start(page: str = "environment", **state) -> AppTest:
    at = AppTest.from_file(APP, default_timeout=120)
    for key, value in {"est_sizes": [10], "est_runs": 1, "exp_sizes": [10], "exp_runs": 1, **state}.items():
        at.session_state[key] = value
    at.run()
    at.switch_page(f"pages/{page}.py").run()
    assert not at.exception, at.exception
    return at


def upload_problem(at: AppTest, name: str, data: bytes) -> AppTest:
    at.file_uploader(key=uploads.PROBLEM_WIDGET).set_value((name, data, "application/octet-stream")).run()
    assert not at.exception, at.exception
    return at


def upload_transitions(at: AppTest, name: str, data: bytes) -> AppTest:
    at.file_uploader(key=uploads.TRANSITIONS_WIDGET).set_value((name, data, "text/csv")).run()
    assert not at.exception, at.exception
    return at


def errors(at: AppTest) -> list[str]:
    # The page shows the message literally (markdown-escaped); compare the text a visitor reads.
    return [re.sub(r"\\(.)", r"\1", e.value) for e in at.error]


def metric(at: AppTest, label: str) -> str:
    return next(m.value for m in at.metric if m.label.startswith(label))


# --------------------------------------------------------------------------- the service layer


def test_an_uploaded_problem_is_the_same_problem_on_every_entry_point():
    params = service.problem_params(service.register_problem(GOOD))
    prob = service.problem(service.UPLOADED, params)
    np.testing.assert_array_equal(prob.target.P, LAKE.target.P)
    view = service.environment_view(service.UPLOADED, params)
    assert view["n_states"] == 16 and view["layout"] is not None and view["changes"] == []
    assert service.default_params(service.UPLOADED) == ()
    assert not service.is_grid(service.UPLOADED) and not service.is_physics(service.UPLOADED)
    # the estimate of the uploaded problem is that of the same problem built by name
    built = service.estimate("frozen_lake", service.params_key({**envs.parameters("frozen_lake"), "r_t": 0.6}),
                             200, 3, "distance")
    np.testing.assert_allclose(service.estimate(service.UPLOADED, params, 200, 3, "distance"), built)


def test_uploaded_transitions_replace_the_sample_whatever_n_and_seed():
    csv = b"s,a,s_next\n0,0,1\n0,0,1\n5,2,6\n"
    key = service.register_transitions(csv, 16, 4)
    params = service.with_transitions(service.default_params("frozen_lake"), key)
    prob = service.problem("frozen_lake", params)
    for n, seed in ((500, 0), (10, 7)):
        counts = service.target_counts(prob, n, seed)
        assert counts.sum() == 3 and counts[0, 0, 1] == 2 and counts[5, 2, 6] == 1
    # the parameters without the item are the built-in problem again
    plain = service.problem("frozen_lake", service.default_params("frozen_lake"))
    assert service.target_counts(plain, 500, 0).sum() == 500
    with pytest.raises(ValueError, match="count 16 states x 4 actions; this problem has 38 x 4"):
        service.problem("cliff_walking", service.with_transitions(service.default_params("cliff_walking"), key))


def test_a_dropped_upload_says_to_upload_again():
    with pytest.raises(ValueError, match="no longer on the server; upload the file again"):
        service.problem(service.UPLOADED, service.problem_params("0" * 64))


@pytest.mark.parametrize("transitions", [False, True], ids=["simulated", "uploaded"])
def test_downloads_read_back_through_io(transitions):
    params = service.default_params("frozen_lake")
    if transitions:
        params = service.with_transitions(params, service.register_transitions(b"s,a,s_next\n3,1,7\n3,1,2\n", 16, 4))
    n, seed, method = 300, 5, "density_local"
    prob = service.problem("frozen_lake", params)
    back = io.load_problem(service.problem_file("frozen_lake", params))
    for a, b in ((back.source.P, prob.source.P), (back.target.P, prob.target.P), (back.R, prob.R)):
        np.testing.assert_array_equal(a, b)
    assert back.gamma == prob.gamma and back.layout is not None
    counts = io.load_transitions(pyio.StringIO(service.transitions_file("frozen_lake", params, n, seed)), 16, 4)
    np.testing.assert_array_equal(counts, service.target_counts(prob, n, seed))
    with np.load(pyio.BytesIO(service.estimate_file("frozen_lake", params, n, seed, method)),
                 allow_pickle=False) as f:
        np.testing.assert_array_equal(f["P_hat"], service.estimate("frozen_lake", params, n, seed, method))
        np.testing.assert_array_equal(f["counts"], counts)
        assert str(f["method"]) == method
    lines = service.policy_file("frozen_lake", params, n, seed, method).splitlines()
    assert lines[0] == "state,action,state_label,action_name"
    planned = planning.solve(service.estimate("frozen_lake", params, n, seed, method), prob.R, prob.gamma).policy
    assert [int(line.split(",")[1]) for line in lines[1:]] == list(planned)


def test_transitions_from_counts_is_the_inverse_of_counting():
    counts = np.zeros((3, 2, 3), dtype=np.int64)
    counts[0, 1, 2], counts[2, 0, 0] = 3, 1
    tr = service.transitions_from_counts(counts)
    assert len(tr.s) == 4
    with pytest.raises(ValueError, match="nonnegative whole numbers"):
        service.transitions_from_counts(counts - 1)


def test_physics_worlds_say_what_changed():
    params = service.default_params("cart_pole_physics")
    view = service.environment_view("cart_pole_physics", params)
    assert view["changes"] == envs.describe_shift(service.problem("cart_pole_physics", params))
    assert view["changes"] and "0.5 → 1" in view["changes"][0]
    heavier = service.params_key({**dict(params), "target_length": 0.5, "target_masspole": 0.5})
    assert service.environment_view("cart_pole_physics", heavier)["changes"] == ["pole mass 0.1 → 0.5 kg (5×)"]
    assert service.environment_view("frozen_lake", service.default_params("frozen_lake"))["changes"] == []


# --------------------------------------------------------------------------- uploads through the page


def test_a_good_problem_upload_drives_every_page():
    at = upload_problem(start(), "lake.npz", GOOD)
    assert at.session_state["env"] == service.UPLOADED and not errors(at)
    assert at.query_params["data"] == "problem" and "env" not in at.query_params
    assert any("lake.npz" in c.value for c in at.caption)
    assert any("Uploaded data are in use" in c.value for c in at.sidebar.caption)
    assert metric(at, "states |S|") == "16"
    for page in PAGES[1:]:
        at.switch_page(f"pages/{page}.py").run()
        assert not at.exception and not errors(at), (page, at.exception, errors(at))
    at.switch_page("pages/policy.py").run()
    assert {b.label for b in at.get("download_button")} >= {"Download its policy (CSV)"}


def test_a_bare_problem_without_layout_or_features_drives_every_page():
    rng = np.random.default_rng(4)
    Ps, Pt = rng.random((6, 3, 6)) + 0.05, rng.random((6, 3, 6)) + 0.05
    bare = npz(P_source=Ps / Ps.sum(axis=2, keepdims=True), P_target=Pt / Pt.sum(axis=2, keepdims=True),
               R=rng.random((6, 3)), gamma=np.array(0.8))
    at = upload_problem(start(), "bare.npz", bare)
    assert at.session_state["env"] == service.UPLOADED and not errors(at)
    assert any("no grid picture" in i.value for i in at.info)
    for page in USES_SAMPLE:
        at.switch_page(f"pages/{page}.py").run()
        assert not at.exception and not errors(at), (page, at.exception, errors(at))


@pytest.mark.parametrize("case", list(BAD_PROBLEMS))
def test_a_bad_problem_upload_is_refused_with_the_library_message(case):
    data, fragment = BAD_PROBLEMS[case]
    at = upload_problem(start(), "mine.npz", data)
    shown = errors(at)
    assert len(shown) == 1 and fragment in shown[0] and "mine.npz" in shown[0], shown
    assert at.session_state["env"] == "frozen_lake" and uploads.PROBLEM not in at.session_state
    assert metric(at, "states |S|") == "16"  # the page goes on with the built-in problem


def test_a_file_of_another_kind_gets_the_library_message_not_an_exception():
    at = upload_problem(start(), "notes.txt", b"hello")
    assert any("notes.txt: the problem file is not an .npz archive" in e for e in errors(at))
    upload_transitions(at, "table.xlsx", GOOD)
    assert any("table.xlsx: the transitions file is not a text (UTF-8) CSV" in e for e in errors(at))
    assert uploads.PROBLEM not in at.session_state and uploads.TRANSITIONS not in at.session_state


def test_an_oversize_problem_is_refused(monkeypatch):
    monkeypatch.setattr(service_uploads, "MAX_UPLOAD_BYTES", 1000)
    at = upload_problem(start(), "big.npz", GOOD)
    assert any("MB" in e for e in errors(at)) and uploads.PROBLEM not in at.session_state


def test_a_bad_upload_keeps_the_good_one_before_it():
    at = upload_problem(start(), "lake.npz", GOOD)
    upload_problem(at, "other.npz", b"nonsense")
    assert at.session_state[uploads.PROBLEM]["name"] == "lake.npz"
    assert at.session_state["env"] == service.UPLOADED and len(errors(at)) == 1


def test_forgetting_the_problem_goes_back_to_a_built_in_world():
    at = upload_problem(start(), "lake.npz", GOOD)
    at.button(key="forget_problem").click().run()
    assert at.session_state["env"] == "frozen_lake" and uploads.PROBLEM not in at.session_state
    assert "data" not in at.query_params


def test_uploaded_transitions_are_the_sample_of_the_sample_pages():
    at = upload_transitions(start("policy"), "log.csv", b"s,a,s_next\n0,1,4\n4,1,8\n8,2,9\n")
    assert not errors(at) and at.query_params["data"] == "transitions"
    assert any(m.label.endswith("n = 3") for m in at.metric)
    assert at.sidebar.number_input(key="n").disabled
    for page in USES_SAMPLE:
        at.switch_page(f"pages/{page}.py").run()
        assert not at.exception and not errors(at), page
    at.switch_page("pages/side_information.py").run()
    assert int(metric(at, "samples of this pair")) == 0  # pair (0, 0) is not in the log
    at.switch_page("pages/estimation.py").run()
    assert not errors(at) and not at.sidebar.number_input(key="n").disabled
    assert any("not on this page" in c.value for c in at.sidebar.caption)
    # another environment: not used there, used again on return
    at.sidebar.selectbox(key="env").set_value("taxi").run()
    assert "data" not in at.query_params and any("belongs to Frozen Lake" in c.value for c in at.sidebar.caption)
    at.sidebar.selectbox(key="env").set_value("frozen_lake").run()
    assert at.query_params["data"] == "transitions"


@pytest.mark.parametrize("case", list(BAD_TRANSITIONS))
def test_bad_transitions_are_refused_with_the_library_message(case):
    data, fragment = BAD_TRANSITIONS[case]
    at = upload_transitions(start("policy"), "log.csv", data)
    shown = errors(at)
    assert len(shown) == 1 and fragment in shown[0], shown
    assert uploads.TRANSITIONS not in at.session_state and "data" not in at.query_params
    assert any(m.label.endswith("n = 500") for m in at.metric)


def test_too_many_transitions_are_refused(monkeypatch):
    monkeypatch.setattr(service_uploads, "MAX_UPLOAD_TRANSITIONS", 2)
    at = upload_transitions(start("policy"), "log.csv", b"s,a,s_next\n0,0,0\n0,0,0\n0,0,0\n")
    assert any("at most 2" in e for e in errors(at)) and uploads.TRANSITIONS not in at.session_state


def test_uploads_dropped_by_the_server_are_registered_again_from_the_session():
    at = upload_problem(start(), "lake.npz", GOOD)
    upload_transitions(at, "log.csv", b"s,a,s_next\n0,1,4\n1,1,5\n")
    service_uploads._problems.clear()
    service_uploads._counts.clear()
    at.switch_page("pages/policy.py").run()
    assert not at.exception and not errors(at)
    assert any(m.label.endswith("n = 2") for m in at.metric)


def test_transitions_for_an_uploaded_problem():
    at = upload_problem(start(), "lake.npz", GOOD)
    upload_transitions(at, "log.csv", b"s,a,s_next\n0,1,4\n")
    assert at.query_params["data"] == "problem,transitions"
    at.switch_page("pages/robust.py").run()
    assert not at.exception and not errors(at)


# --------------------------------------------------------------------------- the link


@pytest.mark.parametrize("flag, words", [("problem", "an uploaded problem"),
                                         ("problem,transitions", "an uploaded problem and uploaded target")])
def test_a_link_made_with_uploads_falls_back_with_a_warning(flag, words):
    at = AppTest.from_file(APP, default_timeout=120)
    at.query_params["data"] = flag
    at.query_params["r_t"] = "0.6"
    at.run()
    assert not at.exception
    shown = [w.value for w in at.warning]
    assert any(words in w and "built-in environment" in w for w in shown), shown
    assert at.session_state["env"] == "frozen_lake" and at.session_state["param_r_t"] == 0.6


def test_a_malformed_data_flag_is_refused_like_any_setting():
    at = AppTest.from_file(APP, default_timeout=120)
    at.query_params["data"] = "weights"
    at.run()
    assert any("data=weights" in w.value for w in at.warning)


# --------------------------------------------------------------------------- small constants in the sidebar


def _float_params():
    for env in envs.names():
        for name, value in envs.parameters(env).items():
            if isinstance(value, float):
                yield env, name, value


@pytest.mark.parametrize("env, name, value", list(_float_params()))
def test_every_float_default_displays_exactly(env, name, value):
    fmt, step = sidebar.float_format(value)
    assert float(fmt % value) == value, (fmt % value)
    assert 0 < step <= max(abs(value), 0.05)


def test_small_constants_get_their_own_digits():
    assert sidebar.float_format(0.0007) == ("%.6f", 1e-4)
    assert sidebar.float_format(0.0025)[0] == "%.5f"
    assert sidebar.float_format(0.5) == ("%.3f", 0.05) == sidebar.float_format(0.0)
    assert sidebar.float_format(math.inf) == ("%.3f", 0.05)


def test_a_small_constant_round_trips_through_the_link(monkeypatch):
    """MountainCar's target force 0.0007 (offered here by hand) survives the link, not rounded to 0.001."""
    monkeypatch.setattr(cache, "env_names", lambda: [*service.env_names(), "mountain_car_physics"])
    at = AppTest.from_file(APP, default_timeout=120)
    at.query_params["env"] = "mountain_car_physics"
    at.query_params["target_force"] = "0.00071"
    at.run()
    assert not at.exception, at.exception
    assert at.session_state["param_target_force"] == 0.00071
    assert at.query_params["target_force"] == "0.00071"
    box = at.sidebar.number_input(key="param_target_force")
    assert box.value == 0.00071 and box.proto.format == "%.6f"


def test_the_environment_page_shows_a_physics_shift(monkeypatch):
    monkeypatch.setattr(cache, "env_names", lambda: [*service.env_names(), "cart_pole_physics"])
    at = start(env="cart_pole_physics")
    at.session_state["param_target_length"] = 0.5
    at.session_state["param_target_masspole"] = 0.5
    at.run()
    assert not at.exception, at.exception
    text = " ".join(m.value for m in at.markdown)
    assert "What changed physically" in text and "pole mass 0.1 → 0.5 kg (5×)" in text
    assert at.get_by_key("env_tv_cells") is not None
    assert links.DATA_URL not in at.query_params
