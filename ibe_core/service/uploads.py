"""A visitor's own data behind the pages' hashable arguments: an uploaded problem and uploaded target transitions.

Every page entry point takes ``(env, params)`` and builds the problem with
:func:`~ibe_core.service.params.problem`.  Uploaded data join that scheme
through a content digest:

- an uploaded problem is the environment :data:`UPLOADED` with parameters
  ``(("problem", digest),)`` (:func:`problem_params`);
- uploaded target transitions add the item ``("transitions", key)`` to the
  parameters of any environment (:func:`with_transitions`); the pages'
  target sample (:func:`~ibe_core.service.params.target_counts`) is then these
  counts instead of a simulated sample, whatever the budget and seed.

The bytes themselves stay with the visitor (the app keeps them in its
session state); this module keeps the validated arrays of the last few
uploads, by digest, and the caller registers them again (:func:`register_problem`,
:func:`register_transitions`) whenever :func:`has` says they were dropped.
A digest is the SHA-256 of the file, so an entry is reachable only by whoever
holds the same bytes.
"""
from __future__ import annotations

import copy
import hashlib
import threading
import weakref
from collections import OrderedDict

import numpy as np

from ibe_core import io
from ibe_core.mdp import ShiftProblem

#: The environment name of an uploaded problem.
UPLOADED = "uploaded"
#: Parameter names that carry a digest, not an ``envs.make`` keyword.
PROBLEM_KEY = "problem"
TRANSITIONS_KEY = "transitions"
#: Largest uploaded file (bytes), problem or transitions.
MAX_UPLOAD_BYTES = io.MAX_BYTES
#: The same in MB (2**20 bytes), the unit of Streamlit's ``server.maxUploadSize``, which is set to it.
MAX_UPLOAD_MB = MAX_UPLOAD_BYTES // 2**20
#: Largest number of uploaded transitions: the pages' sample budget.
MAX_UPLOAD_TRANSITIONS = 1_000_000
#: Uploads kept in this process (least recently used dropped first; the caller registers them again).
MAX_KEPT = 8

_lock = threading.Lock()
_problems: OrderedDict[str, ShiftProblem] = OrderedDict()
_counts: OrderedDict[str, np.ndarray] = OrderedDict()
# Problems built by service.problem for parameters that carry transitions -> the key of those counts.
_attached: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def digest(data: bytes) -> str:
    """The SHA-256 hex digest of ``data`` (the name of an upload)."""
    if not isinstance(data, (bytes, bytearray)):
        raise ValueError(f"an upload must be bytes, got {type(data).__name__}")
    return hashlib.sha256(bytes(data)).hexdigest()


def _keep(table: OrderedDict, key: str, value) -> None:
    with _lock:
        table[key] = value
        table.move_to_end(key)
        while len(table) > MAX_KEPT:
            table.popitem(last=False)


def _get(table: OrderedDict, key: str, what: str):
    with _lock:
        if key not in table:
            raise ValueError(f"the uploaded {what} is no longer on the server; upload the file again")
        table.move_to_end(key)
        return table[key]


def _check_size(data: bytes, what: str) -> bytes:
    if not isinstance(data, (bytes, bytearray)):
        raise ValueError(f"the {what} must be bytes, got {type(data).__name__}")
    if len(data) > MAX_UPLOAD_BYTES:
        raise ValueError(f"the {what} is {len(data) / 2**20:.1f} MB; at most {MAX_UPLOAD_BYTES / 2**20:g} MB "
                         "are allowed")
    return bytes(data)


#: Characters of a refusal message (the library's are one short line; this bounds any other).
MAX_MESSAGE = 300


def one_line(exc: BaseException, limit: int = MAX_MESSAGE) -> str:
    """An exception's message as one line of at most ``limit`` characters."""
    text = " ".join(str(exc).split()) or type(exc).__name__
    return text if len(text) <= limit else text[: limit - 1] + "…"


def _read(what: str, read, *args):
    """``read(*args)``, with every failure turned into a one-line ``ValueError`` (the upload boundary).

    The library refuses bad files with ``ValueError``; anything else that a
    crafted file might still raise (``MemoryError``, ``RecursionError``, a zip
    or numpy internal error) is refused the same way instead of reaching the page.
    """
    try:
        return read(*args)
    except ValueError as exc:
        raise ValueError(one_line(exc)) from None
    except Exception as exc:  # noqa: BLE001 -- the boundary: no traceback reaches a visitor
        raise ValueError(f"the {what} cannot be read ({type(exc).__name__}: {one_line(exc, 120)})") from None


def has(key: str) -> bool:
    """Whether an upload (problem digest or transitions key) is still kept here."""
    with _lock:
        return key in _problems or key in _counts


def register_problem(data: bytes) -> str:
    """Validate an uploaded ``.npz`` (:func:`ibe_core.io.load_problem`) and keep it; returns its digest.

    Raises
    ------
    ValueError
        The library's message, in one line: not an ``.npz``, too large, too many
        members, encrypted or pickled members, a declared shape its bytes cannot
        hold, wrong keys or shapes, more than ``MAX_FEATURES`` features, rows
        that are not probability vectors, NaN, ...; any other failure too.
    """
    data = _check_size(data, "problem file")
    key = digest(data)
    if key not in _problems:
        _keep(_problems, key, _read("problem file", io.load_problem, data, MAX_UPLOAD_BYTES))
    return key


def register_transitions(data: bytes, n_states: int, n_actions: int) -> str:
    """Validate uploaded transitions (:func:`ibe_core.io.load_transitions`) for ``(S, A)``; returns their key.

    The key names the file and the state and action counts it was checked
    against.

    Raises
    ------
    ValueError
        The library's message (a missing column, a non-integer, a state or action
        outside the problem, an empty file, more than :data:`MAX_UPLOAD_TRANSITIONS`
        lines), in one line; any other failure too.
    """
    data = _check_size(data, "transitions file")
    key = f"{digest(data)}-{int(n_states)}x{int(n_actions)}"
    if key not in _counts:
        # The line cap is checked on the raw bytes, before a single row is parsed.
        counts = _read("transitions file", io.load_transitions, data, n_states, n_actions, MAX_UPLOAD_BYTES,
                       MAX_UPLOAD_TRANSITIONS)
        counts.setflags(write=False)
        _keep(_counts, key, counts)
    return key


def uploaded_problem(key: str) -> ShiftProblem:
    """The problem kept under ``key`` (``ValueError`` if it was dropped: upload it again)."""
    return _get(_problems, key, "problem")


def uploaded_counts(key: str) -> np.ndarray:
    """The read-only counts ``(S, A, S)`` kept under ``key`` (``ValueError`` if they were dropped)."""
    return _get(_counts, key, "transitions")


def problem_params(key: str) -> tuple[tuple[str, object], ...]:
    """The parameters of the environment :data:`UPLOADED` for the problem kept under ``key``."""
    return ((PROBLEM_KEY, key),)


def with_transitions(params: tuple, key: str) -> tuple:
    """``params`` (a ``params_key``) with the uploaded transitions ``key`` as the pages' target sample."""
    return tuple(sorted([*(item for item in params if item[0] != TRANSITIONS_KEY), (TRANSITIONS_KEY, key)]))


def split_transitions(params: tuple) -> tuple[tuple, str | None]:
    """``params`` without the transitions item, and its key (``None`` if there is none)."""
    key = dict(params).get(TRANSITIONS_KEY)
    return tuple(item for item in params if item[0] != TRANSITIONS_KEY), key


def attach(prob: ShiftProblem, key: str) -> ShiftProblem:
    """``prob`` marked as sampled by the uploaded transitions ``key`` (checked against its shape).

    The mark goes on a shallow copy (the arrays shared): ``prob`` itself may be
    the process's built problem, which other sessions use without uploads.
    """
    counts = uploaded_counts(key)
    if counts.shape[:2] != (prob.n_states, prob.n_actions):
        raise ValueError(f"the uploaded transitions count {counts.shape[0]} states x {counts.shape[1]} actions; "
                         f"this problem has {prob.n_states} x {prob.n_actions}")
    prob = copy.copy(prob)  # (no revalidation: the copy shares the validated arrays)
    with _lock:
        _attached[prob] = key
    return prob


def attached_counts(prob: ShiftProblem) -> np.ndarray | None:
    """The uploaded counts attached to ``prob`` by :func:`attach`, or ``None``."""
    with _lock:
        key = _attached.get(prob)
    return None if key is None else uploaded_counts(key)
