"""A visitor's uploads: a problem (``.npz``, Environment page) and target transitions (CSV, sidebar).

The bytes of an accepted upload are kept in this session's ``st.session_state``
(on the server, never in the link); ``ibe_core.service.uploads`` keeps the
validated arrays by digest, and :func:`sync` registers them again if the
server dropped them.  A refused upload keeps nothing: its message is shown
under the uploader (the library's own words, in one line), and the page goes
on with what it had.  No failure of a crafted file escapes as a traceback, and
every name a visitor chose (the file's, the problem's) is shown literally
(:func:`ui.query.markdown`), never as markdown.

An uploaded problem is the environment ``service.uploads.UPLOADED``; uploaded
transitions belong to the environment (and its state and action counts) they
were checked against, and replace the simulated target sample there, except
on the sweep pages (:data:`SWEEP_PAGES`), which draw samples of many sizes
(:func:`sweep_note` says so there).  The sweep pages run on an uploaded
problem as on a built-in world (the engine keys its cells by the problem's content).
"""
from __future__ import annotations

import streamlit as st

from ibe_core import service
from ibe_core.service import uploads
from ui.query import markdown

UPLOADED = uploads.UPLOADED
PROBLEM = "_upload_problem"          # dict: name, key, data, n_states, n_actions
TRANSITIONS = "_upload_transitions"  # dict: name, key, data, env, n_states, n_actions, count
ERRORS = "_upload_errors"            # widget key -> (file id, message) of the refused file it holds
PROBLEM_WIDGET = "upload_problem_file"
TRANSITIONS_WIDGET = "upload_transitions_file"
#: Pages whose curves draw fresh target samples of many sizes (uploaded transitions do not apply there).
SWEEP_PAGES = ("Estimation", "Experiments")
PAGE = "_page_title"


def sync(state) -> None:
    """Start of a run: registered uploads are back on the server, and a forgotten problem is not chosen."""
    for slot in (PROBLEM, TRANSITIONS):
        held = state.get(slot)
        if held is None or uploads.has(held["key"]):
            continue
        try:
            if slot == PROBLEM:
                uploads.register_problem(held["data"])
            else:
                uploads.register_transitions(held["data"], held["n_states"], held["n_actions"])
        except ValueError:  # (the service refuses everything with ValueError) drop rather than fail every page
            state.pop(slot)
    if state.get("env") == UPLOADED and state.get(PROBLEM) is None:
        state["env"] = "frozen_lake"


def problem_name(state) -> str | None:
    """The file name of the uploaded problem, if one is held."""
    held = state.get(PROBLEM)
    return None if held is None else held["name"]


def problem_params(state) -> tuple:
    """The parameters of the uploaded environment (``ValueError`` if no problem is held)."""
    held = state.get(PROBLEM)
    if held is None:
        raise ValueError("no problem has been uploaded; upload an .npz file on the Environment page")
    return uploads.problem_params(held["key"])


def transitions_for(state, env: str, n_states: int, n_actions: int) -> dict | None:
    """The held transitions if they were checked against this environment and its sizes, else ``None``."""
    held = state.get(TRANSITIONS)
    if held is None or held["env"] != env or (held["n_states"], held["n_actions"]) != (n_states, n_actions):
        return None
    return held


def in_use(state, env: str, n_states: int | None, n_actions: int | None) -> list[str]:
    """What the link says is uploaded: ``"problem"`` and/or ``"transitions"``."""
    used = ["problem"] if env == UPLOADED and state.get(PROBLEM) is not None else []
    if n_states is not None and transitions_for(state, env, n_states, n_actions) is not None:
        used.append("transitions")
    return used


def sweep_page(state) -> bool:
    return state.get(PAGE) in SWEEP_PAGES


def sweep_note(state, env: str, n_states: int, n_actions: int) -> None:
    """On a sweep page: one line saying that the uploaded transitions of ``env``, if any, are not used here."""
    held = transitions_for(state, env, n_states, n_actions)
    if held is not None:
        st.info(f"The uploaded target transitions ({markdown(held['name'])}) are not used here: a sweep over n "
                "draws its own samples of every size n from the target kernel. The other pages use them.", icon="📂")


def _refuse(state, widget: str, file, exc: Exception) -> None:
    state.setdefault(ERRORS, {})[widget] = (file.file_id, f"{file.name}: {uploads.one_line(exc)}")


def _register(register, *args) -> tuple[object, Exception | None]:
    """``register(*args)`` and no error, or ``None`` and the refusal (every failure: this is a widget callback)."""
    try:
        return register(*args), None
    except Exception as exc:  # noqa: BLE001 -- the service refuses with ValueError; anything else is refused too
        return None, exc


def _accept_problem() -> None:
    state = st.session_state
    file = state.get(PROBLEM_WIDGET)
    state.setdefault(ERRORS, {}).pop(PROBLEM_WIDGET, None)
    if file is None:
        return
    data = file.getvalue()
    key, exc = _register(uploads.register_problem, data)
    if exc is not None:
        _refuse(state, PROBLEM_WIDGET, file, exc)
        return
    prob = uploads.uploaded_problem(key)
    state[PROBLEM] = {"name": file.name, "key": key, "data": data,
                      "n_states": prob.n_states, "n_actions": prob.n_actions}
    state["env"] = UPLOADED
    for key_ in ("pair_state", "pair_action", "policy_slice"):
        state[key_] = 0


def _accept_transitions(env: str, n_states: int | None, n_actions: int | None, why: str) -> None:
    state = st.session_state
    file = state.get(TRANSITIONS_WIDGET)
    state.setdefault(ERRORS, {}).pop(TRANSITIONS_WIDGET, None)
    if file is None:
        return
    if n_states is None:
        _refuse(state, TRANSITIONS_WIDGET, file, ValueError(why))
        return
    data = file.getvalue()
    key, exc = _register(uploads.register_transitions, data, n_states, n_actions)
    if exc is not None:
        _refuse(state, TRANSITIONS_WIDGET, file, exc)
        return
    state[TRANSITIONS] = {"name": file.name, "key": key, "data": data, "env": env, "n_states": n_states,
                          "n_actions": n_actions, "count": int(uploads.uploaded_counts(key).sum())}


def forget_problem() -> None:
    st.session_state.pop(PROBLEM, None)
    if st.session_state.get("env") == UPLOADED:
        st.session_state["env"] = "frozen_lake"


def forget_transitions() -> None:
    st.session_state.pop(TRANSITIONS, None)


def _show_refusal(widget: str) -> None:
    state = st.session_state
    refused = state.get(ERRORS, {}).get(widget)
    file = state.get(widget)
    if refused is not None and file is not None and file.file_id == refused[0]:
        st.error(f"Not used — {markdown(refused[1])}")


def problem_uploader() -> None:
    """Environment page: upload a problem (``.npz``), and what is held now."""
    st.file_uploader(
        "Upload your own problem (.npz)", key=PROBLEM_WIDGET, on_change=_accept_problem,
        help="numpy .npz with P_source, P_target (S x A x S), R (S x A), gamma and optionally features and a "
             f"layout (see ibe_core.io.save_problem); at most {uploads.MAX_UPLOAD_BYTES // 2**20} MB. "
             "It stays in this browser session only.")
    _show_refusal(PROBLEM_WIDGET)
    held = st.session_state.get(PROBLEM)
    if held is not None:
        c1, c2 = st.columns([3, 1])
        c1.caption(f"Uploaded problem **{markdown(held['name'])}**: {held['n_states']} states x "
                   f"{held['n_actions']} actions (choose it as the environment in the sidebar).")
        c2.button("Forget it", key="forget_problem", on_click=forget_problem)


def transitions_uploader(env: str, sizes: tuple[int, int] | None, why: str, use_here: bool) -> None:
    """Sidebar: upload target transitions for the chosen environment ``env`` of ``sizes`` = (S, A)."""
    n_states, n_actions = sizes if sizes is not None else (None, None)
    st.file_uploader(
        "Target transitions (CSV s,a,s_next)", key=TRANSITIONS_WIDGET, on_change=_accept_transitions,
        args=(env, n_states, n_actions, why),
        help="A header line naming s, a and s_next, then one observed transition per line (states and actions "
             "counted from 0). They replace the simulated target sample of this environment; they stay in this "
             "browser session only.")
    _show_refusal(TRANSITIONS_WIDGET)
    held = st.session_state.get(TRANSITIONS)
    if held is None:
        return
    if sizes is not None and transitions_for(st.session_state, env, n_states, n_actions) is not None:
        where = ("not on this page, which draws fresh samples of every size" if not use_here
                 else "as the target sample: the budget n and the seed do not apply")
        st.caption(f"In use: **{markdown(held['name'])}**, {held['count']:,} transitions, {where}.")
    else:
        st.caption(f"**{markdown(held['name'])}** belongs to {service.env_title(held['env'])} "
                   f"({held['n_states']} states x "
                   f"{held['n_actions']} actions); it is used again when that environment is chosen.")
    st.button("Forget the transitions", key="forget_transitions", on_click=forget_transitions)
