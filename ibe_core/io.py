"""Your own data in and out: problems as ``.npz``, transitions and policies as CSV.

Problem file (``.npz``, numpy's zip of arrays)
----------------------------------------------
=================  ==========================  =========================================
key                shape / dtype               meaning
=================  ==========================  =========================================
``P_source``       (S, A, S) float             known source kernel
``P_target``       (S, A, S) float             true target kernel
``R``              (S, A) float                rewards, shared by source and target
``gamma``          () float                    discount in [0, 1)
``features``       (S, M) float, optional      state features for moment side information
``feature_names``  (M,) str, optional
``layout_shape``   (2,) int, optional          grid ``(rows, cols)`` -- with the keys below
``layout_cells``   (S, 2) int                  ``(row, col)`` of every state
``layout_labels``  (rows, cols) str            one map character per cell (``""`` for none)
``action_names``   (A,) str
``layout_arrows``  (A, 2) float                arrow ``(d_row, d_col)`` of every action
``layout_axes``    (2,) str                    what rows and columns stand for
``name``           () str, optional
=================  ==========================  =========================================

Files are read with ``allow_pickle=False`` (an object array is refused, never
unpickled), at most :data:`MAX_BYTES` compressed *and* uncompressed (the zip
directory is checked before anything is decompressed), and every array is
validated by the library's own checks, whose messages name the key
(``P_target[2, 1] sums to 0.9997; each row must sum to 1``).  Without
``features`` the state index scaled to [0, 1] is used.

Transitions (CSV)
-----------------
A header line naming the columns ``s,a,s_next`` (others are ignored), then one
integer transition per line.  :func:`load_transitions` turns them into the
``(S, A, S)`` count tensor of :mod:`ibe_core.sampling`.
"""
from __future__ import annotations

import csv
import io
import os
import zipfile
from collections.abc import Sequence

import numpy as np

from ibe_core.checks import MAX_ACTIONS, MAX_STATES, as_float_array, check_gamma, check_kernel, check_rewards
from ibe_core.mdp import Layout, ShiftProblem, TabularMDP
from ibe_core.sampling import Transitions, counts_from_transitions

MAX_BYTES = 64 * 2**20
MAX_TRANSITIONS = 10**7
REQUIRED = ("P_source", "P_target", "R", "gamma")
LAYOUT_KEYS = ("layout_shape", "layout_cells", "layout_labels", "action_names", "layout_arrows", "layout_axes")
OPTIONAL = ("features", "feature_names", "name", *LAYOUT_KEYS)
TRANSITION_COLUMNS = ("s", "a", "s_next")

__all__ = ["save_problem", "problem_bytes", "load_problem", "load_transitions", "read_transitions",
           "transitions_csv", "estimate_bytes", "policy_csv", "MAX_BYTES"]


# --------------------------------------------------------------------------- reading raw bytes


def _read_bytes(source, what: str, max_bytes: int) -> bytes:
    """All bytes of a path or a binary/text buffer, refusing more than ``max_bytes``."""
    if isinstance(source, (str, os.PathLike)):
        try:
            size = os.path.getsize(source)
        except OSError as exc:
            raise ValueError(f"cannot read the {what} {os.fspath(source)!r}: {exc.strerror}") from None
        if size > max_bytes:
            raise ValueError(f"the {what} is {size / 2**20:.1f} MB; at most {max_bytes / 2**20:.0f} MB are allowed")
        with open(source, "rb") as fh:
            return fh.read()
    if isinstance(source, (bytes, bytearray)):
        data = bytes(source)
    elif hasattr(source, "read"):
        data = source.read(max_bytes + 1)
        if isinstance(data, str):
            data = data.encode()
    else:
        raise ValueError(f"the {what} must be a path or a file-like object, got {type(source).__name__}")
    if len(data) > max_bytes:
        raise ValueError(f"the {what} is larger than {max_bytes / 2**20:.0f} MB, the largest allowed")
    return data


# --------------------------------------------------------------------------- problems


def _problem_arrays(prob: ShiftProblem) -> dict[str, np.ndarray]:
    arrays = {
        "P_source": prob.source.P, "P_target": prob.target.P, "R": prob.R,
        "gamma": np.array(prob.gamma), "features": prob.features,
        "feature_names": np.array(prob.feature_names, dtype=str), "name": np.array(str(prob.name)),
    }
    lay = prob.layout
    if lay is not None:
        arrays.update({
            "layout_shape": np.array(lay.shape, dtype=np.int64), "layout_cells": lay.cells,
            "layout_labels": np.array(lay.labels, dtype=str), "action_names": np.array(lay.action_names, dtype=str),
            "layout_arrows": lay.action_arrows, "layout_axes": np.array(lay.axis_names, dtype=str),
        })
    return arrays


def save_problem(prob: ShiftProblem, path) -> None:
    """Write ``prob`` as a compressed ``.npz`` (keys: module docstring) to a path or binary buffer."""
    if not isinstance(prob, ShiftProblem):
        raise ValueError(f"prob must be a ShiftProblem, got {type(prob).__name__}")
    if prob.source.sparse:  # (np.savez would pickle the matrices, which load_problem rightly refuses)
        raise ValueError("prob holds sparse CSR kernels; a problem file stores dense (S, A, S) arrays "
                         "(convert with ibe_core.kernels.to_dense, or build the world without sparse=True)")
    np.savez_compressed(path, **_problem_arrays(prob))


def problem_bytes(prob: ShiftProblem) -> bytes:
    """The ``.npz`` of :func:`save_problem` as bytes (for a download button)."""
    buf = io.BytesIO()
    save_problem(prob, buf)
    return buf.getvalue()


def _open_npz(data: bytes, max_bytes: int):
    if not zipfile.is_zipfile(io.BytesIO(data)):
        raise ValueError("the problem file is not an .npz archive (numpy.savez); upload a file written by "
                         "numpy.savez, numpy.savez_compressed or ibe_core.io.save_problem")
    with zipfile.ZipFile(io.BytesIO(data)) as zf:
        total = sum(info.file_size for info in zf.infolist())
    if total > max_bytes:
        raise ValueError(f"the problem file holds {total / 2**20:.1f} MB of arrays once decompressed; "
                         f"at most {max_bytes / 2**20:.0f} MB are allowed")
    return np.load(io.BytesIO(data), allow_pickle=False)


def _array(npz, key: str) -> np.ndarray:
    try:
        return npz[key]
    except ValueError as exc:
        if "allow_pickle" in str(exc):
            raise ValueError(f"array {key!r} holds Python objects (a pickle); only numeric and text arrays "
                             "are accepted") from None
        raise ValueError(f"array {key!r} cannot be read: {exc}") from None
    except (OSError, zipfile.BadZipFile) as exc:
        raise ValueError(f"array {key!r} cannot be read: {exc}") from None


def _text(arr: np.ndarray, key: str, shape: tuple[int, ...] | None = None) -> np.ndarray:
    if arr.dtype.kind not in "US":
        raise ValueError(f"{key} must be an array of text, got dtype {arr.dtype}")
    if shape is not None and arr.shape != shape:
        raise ValueError(f"{key} has shape {arr.shape}; expected {shape}")
    return np.array(arr.astype(str).tolist(), dtype=object)  # plain Python str, not numpy.str_


def _numeric(arr: np.ndarray, key: str, ndim: int) -> np.ndarray:
    if arr.dtype.kind not in "biuf":
        raise ValueError(f"{key} must be a numeric array, got dtype {arr.dtype}")
    return as_float_array(arr, key, ndim=ndim)


def _layout(npz, keys: set[str], S: int, A: int) -> Layout | None:
    present = [k for k in LAYOUT_KEYS if k in keys]
    if not present:
        return None
    missing = [k for k in LAYOUT_KEYS if k not in keys]
    if missing:
        raise ValueError(f"a layout needs all of {', '.join(LAYOUT_KEYS)}; missing: {', '.join(missing)}")
    shape = _numeric(_array(npz, "layout_shape"), "layout_shape", ndim=1)
    if shape.shape != (2,) or (shape < 1).any() or (shape != np.round(shape)).any() or shape.prod() > 10**6:
        raise ValueError(f"layout_shape must be two positive integers (rows, cols), got {shape.tolist()}")
    rows, cols = (int(v) for v in shape)
    cells = _numeric(_array(npz, "layout_cells"), "layout_cells", ndim=2)
    if cells.shape != (S, 2) or (cells != np.round(cells)).any():
        raise ValueError(f"layout_cells must hold integer (row, col) pairs of shape ({S}, 2), got {cells.shape}")
    return Layout(
        shape=(rows, cols),
        cells=cells.astype(np.int64),
        labels=_text(_array(npz, "layout_labels"), "layout_labels", (rows, cols)).astype(object),
        action_names=tuple(_text(_array(npz, "action_names"), "action_names", (A,))),
        action_arrows=_numeric(_array(npz, "layout_arrows"), "layout_arrows", ndim=2),
        axis_names=tuple(_text(_array(npz, "layout_axes"), "layout_axes", (2,))),
    )


def load_problem(source, max_bytes: int = MAX_BYTES) -> ShiftProblem:
    """Read and validate a problem written by :func:`save_problem` (or by hand with ``numpy.savez``).

    Parameters
    ----------
    source : path or file-like (binary) or bytes
    max_bytes : int
        Largest file, compressed and uncompressed.

    Returns
    -------
    ShiftProblem
        ``name`` is the stored name (``"uploaded"`` if none); ``params`` is empty.

    Raises
    ------
    ValueError
        Not an ``.npz``, too large, pickled object arrays, missing or unknown
        keys, wrong shapes or dtypes, non-finite values, rows that are not
        probability vectors, a discount outside [0, 1) -- each named.
    """
    npz = _open_npz(_read_bytes(source, "problem file", max_bytes), max_bytes)
    with npz:
        keys = set(npz.files)
        missing = [k for k in REQUIRED if k not in keys]
        if missing:
            raise ValueError(f"the problem file lacks {', '.join(missing)}; it must hold "
                             f"{', '.join(REQUIRED)} (optional: {', '.join(OPTIONAL)})")
        unknown = sorted(keys - set(REQUIRED) - set(OPTIONAL))
        if unknown:
            raise ValueError(f"the problem file has unknown keys {', '.join(unknown)}; allowed: "
                             f"{', '.join(REQUIRED + OPTIONAL)}")
        Ps = check_kernel(_numeric(_array(npz, "P_source"), "P_source", ndim=3), "P_source")
        S, A, _ = Ps.shape
        Pt = _numeric(_array(npz, "P_target"), "P_target", ndim=3)
        if Pt.shape != Ps.shape:
            raise ValueError(f"P_target has shape {Pt.shape} but P_source has {Ps.shape}; they must match")
        Pt = check_kernel(Pt, "P_target")
        R = check_rewards(_numeric(_array(npz, "R"), "R", ndim=2), S, A, "R")
        gamma_arr = _numeric(_array(npz, "gamma"), "gamma", ndim=0)
        gamma = check_gamma(float(gamma_arr))
        if "features" in keys:
            phi = _numeric(_array(npz, "features"), "features", ndim=2)
            if phi.shape[0] != S or phi.shape[1] == 0:
                raise ValueError(f"features has shape {phi.shape}; expected (S, M) with S = {S} and M >= 1")
        else:
            phi = (np.arange(S, dtype=float) / max(S - 1, 1))[:, None]
        names = ()
        if "feature_names" in keys:
            names = tuple(_text(_array(npz, "feature_names"), "feature_names", (phi.shape[1],)))
        elif "features" not in keys:
            names = ("state index",)
        name = str(_text(_array(npz, "name"), "name", ())) if "name" in keys else "uploaded"
        lay = _layout(npz, keys, S, A)
    return ShiftProblem(
        source=TabularMDP(Ps, R, gamma, f"{name} source"),
        target=TabularMDP(Pt, R, gamma, f"{name} target"),
        features=phi, layout=lay, name=name, feature_names=names,
    )


# --------------------------------------------------------------------------- transitions


def _integer_column(values: list[str], column: str, first_line: int) -> np.ndarray:
    out = np.empty(len(values), dtype=np.int64)
    for i, text in enumerate(values):
        try:
            out[i] = int(text.strip())
        except ValueError:
            raise ValueError(f"line {first_line + i}, column {column!r}: {text.strip()!r} is not an integer; "
                             "states and actions are whole numbers counted from 0") from None
    return out


def read_transitions(source, n_states: int, n_actions: int, max_bytes: int = MAX_BYTES) -> Transitions:
    """Parse a CSV of transitions ``s,a,s_next`` (header required) and check them against ``(S, A)``.

    Raises
    ------
    ValueError
        Empty file, a missing column, a non-integer, a state or action out of range,
        more than :data:`MAX_TRANSITIONS` lines -- naming the line and column.
    """
    data = _read_bytes(source, "transitions file", max_bytes)
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise ValueError("the transitions file is not a text (UTF-8) CSV file") from None
    rows = [r for r in csv.reader(io.StringIO(text)) if any(cell.strip() for cell in r)]
    if not rows:
        raise ValueError("the transitions file is empty; it needs a header line s,a,s_next and one "
                         "transition per line")
    header = [h.strip() for h in rows[0]]
    missing = [c for c in TRANSITION_COLUMNS if c not in header]
    if missing:
        raise ValueError(f"the transitions file lacks the column(s) {', '.join(missing)}; its first line must "
                         f"be a header naming s, a and s_next (got {','.join(header)!r})")
    body = rows[1:]
    if not body:
        raise ValueError("the transitions file has a header but no transitions")
    if len(body) > MAX_TRANSITIONS:
        raise ValueError(f"the transitions file has {len(body)} lines; at most {MAX_TRANSITIONS} are allowed")
    columns = {}
    for column, upper in zip(TRANSITION_COLUMNS, (n_states, n_actions, n_states)):
        k = header.index(column)
        short = next((i for i, r in enumerate(body) if len(r) <= k), None)
        if short is not None:
            raise ValueError(f"line {short + 2} has {len(body[short])} fields; column {column!r} is missing there")
        values = _integer_column([r[k] for r in body], column, first_line=2)
        bad = (values < 0) | (values >= upper)
        if bad.any():
            i = int(np.argmax(bad))
            what = "action" if column == "a" else "state"
            raise ValueError(f"line {i + 2}, column {column!r}: {what} {values[i]} is outside the "
                             f"{what} space 0..{upper - 1}")
        columns[column] = values
    return Transitions(columns["s"], columns["a"], columns["s_next"])


def load_transitions(source, n_states: int, n_actions: int, max_bytes: int = MAX_BYTES) -> np.ndarray:
    """Counts ``(S, A, S)`` of the transitions in a CSV file (see :func:`read_transitions`)."""
    if not (1 <= n_states <= MAX_STATES and 1 <= n_actions <= MAX_ACTIONS):
        raise ValueError(f"n_states and n_actions must lie in [1, {MAX_STATES}] and [1, {MAX_ACTIONS}]")
    return counts_from_transitions(read_transitions(source, n_states, n_actions, max_bytes), n_states, n_actions)


def transitions_csv(tr: Transitions) -> str:
    """``s,a,s_next`` CSV text of a set of transitions (what :func:`read_transitions` reads back)."""
    if not isinstance(tr, Transitions):
        raise ValueError(f"tr must be a sampling.Transitions, got {type(tr).__name__}")
    lines = ["s,a,s_next"]
    lines.extend(f"{s},{a},{t}" for s, a, t in zip(tr.s.tolist(), tr.a.tolist(), tr.s_next.tolist()))
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------- estimates and policies


def estimate_bytes(P_hat, method: str, counts=None) -> bytes:
    """An estimated kernel as ``.npz`` bytes: ``P_hat`` (S, A, S), ``method`` and, if given, ``counts``."""
    P_hat = check_kernel(P_hat, "P_hat")
    arrays = {"P_hat": P_hat, "method": np.array(str(method))}
    if counts is not None:
        arrays["counts"] = np.asarray(counts, dtype=np.int64)
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    return buf.getvalue()


def policy_csv(policy, state_labels: Sequence[str] | None = None, action_names: Sequence[str] | None = None) -> str:
    """A deterministic policy as CSV: ``state,action`` plus ``state_label`` / ``action_name`` when given."""
    pi = np.asarray(policy)
    if pi.ndim != 1 or not np.issubdtype(pi.dtype, np.integer) or (pi < 0).any():
        raise ValueError("policy must be a one-dimensional array of nonnegative integer actions")
    if state_labels is not None and len(state_labels) != pi.shape[0]:
        raise ValueError(f"{len(state_labels)} state labels for {pi.shape[0]} states")
    if action_names is not None and pi.size and pi.max() >= len(action_names):
        raise ValueError(f"policy uses action {int(pi.max())} but only {len(action_names)} action names were given")
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    header = ["state", "action"]
    header += ["state_label"] if state_labels is not None else []
    header += ["action_name"] if action_names is not None else []
    writer.writerow(header)
    for s, a in enumerate(pi.tolist()):
        row = [s, a]
        row += [state_labels[s]] if state_labels is not None else []
        row += [action_names[a]] if action_names is not None else []
        writer.writerow(row)
    return buf.getvalue()
