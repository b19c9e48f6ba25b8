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

Files are read at most :data:`MAX_BYTES` compressed *and* uncompressed, and
checked from the outside in before any array is built: the zip directory
(at most :data:`MAX_MEMBERS` members, each a ``<key>.npy`` of the table above,
stored or deflated, not encrypted), then every member's ``.npy`` header (a
numeric or text dtype -- never a pickle or Python objects -- and a declared
shape that the member's bytes can hold).  Every array is then validated by the
library's own checks, whose messages name the key (``P_target[2, 1] sums to
0.9997; each row must sum to 1``).  Without ``features`` the state index
scaled to [0, 1] is used; with them, at most :data:`~ibe_core.limits.MAX_FEATURES`
columns.

Transitions (CSV)
-----------------
A header line naming the columns ``s,a,s_next`` (others are ignored), then one
integer transition per line.  :func:`load_transitions` turns them into the
``(S, A, S)`` count tensor of :mod:`ibe_core.sampling`.  The number of lines
(``max_lines``) and the length of every line (:data:`MAX_LINE_BYTES`) are
checked on the raw bytes before any row is parsed, and rows are parsed one at
a time into integer columns, so a file costs about its own size in memory.
"""
from __future__ import annotations

import csv
import io
import math
import os
import re
import stat
import struct
import warnings
import zipfile
from collections.abc import Sequence

import numpy as np

from ibe_core.checks import (
    MAX_ACTIONS,
    MAX_STATES,
    as_float_array,
    check_counts,
    check_gamma,
    check_kernel,
    check_positive_int,
    check_rewards,
)
from ibe_core.limits import MAX_FEATURES, MAX_FILE_BYTES, MAX_SPARSE_STATES
from ibe_core.mdp import Layout, ShiftProblem, TabularMDP
from ibe_core.sampling import Transitions, counts_from_transitions

MAX_BYTES = 64 * 2**20
MAX_TRANSITIONS = 10**7
#: Longest line of a transitions CSV (bytes): ``s,a,s_next`` and a few more columns fit many times over.
MAX_LINE_BYTES = 1024
REQUIRED = ("P_source", "P_target", "R", "gamma")
LAYOUT_KEYS = ("layout_shape", "layout_cells", "layout_labels", "action_names", "layout_arrows", "layout_axes")
OPTIONAL = ("features", "feature_names", "name", *LAYOUT_KEYS)
#: Members of a problem file: one per key, so a directory with more is refused before it is parsed.
MAX_MEMBERS = len(REQUIRED) + len(OPTIONAL)
#: Bytes of a problem file's zip directory (a member's entry is under 150 bytes; this is ample).
MAX_DIRECTORY_BYTES = 64 * 2**10
#: Characters of one name or label in a problem file (a map cell, an action, a feature, the problem).
MAX_TEXT = 200
#: dtype kinds a problem array may have: bool, integers, floats and text (never objects or records).
ARRAY_KINDS = "biufUS"
TRANSITION_COLUMNS = ("s", "a", "s_next")

__all__ = ["save_problem", "problem_bytes", "load_problem", "load_transitions", "read_transitions",
           "transitions_csv", "estimate_bytes", "policy_csv", "csv_cell", "MAX_BYTES", "MAX_LINE_BYTES",
           "MAX_MEMBERS"]


# --------------------------------------------------------------------------- reading raw bytes


def _read_path(path, what: str, max_bytes: int) -> bytes:
    """At most ``max_bytes`` of a regular file (a device, FIFO or directory is refused before reading).

    The size is what is read, not what ``stat`` says: ``/dev/zero`` or a file
    that grows while it is read cannot make this read more than ``max_bytes + 1``.
    """
    name = os.fspath(path)
    try:
        # O_NONBLOCK: opening a FIFO must not wait for a writer; it is refused just below.
        fd = os.open(name, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
    except OSError as exc:
        raise ValueError(f"cannot read the {what} {name!r}: {exc.strerror}") from None
    try:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            raise ValueError(f"the {what} {name!r} is not a regular file; only regular files are read")
        chunks, left = [], max_bytes + 1
        while left > 0:  # (a regular file gives all it has; a short read only at its end)
            chunk = os.read(fd, min(left, 2**24))
            if not chunk:
                break
            chunks.append(chunk)
            left -= len(chunk)
        return b"".join(chunks)
    except OSError as exc:
        raise ValueError(f"cannot read the {what} {name!r}: {exc.strerror}") from None
    finally:
        os.close(fd)


def _read_bytes(source, what: str, max_bytes: int) -> bytes:
    """All bytes of a path or a binary/text buffer, refusing more than ``max_bytes``."""
    max_bytes = check_positive_int(max_bytes, "max_bytes", MAX_FILE_BYTES)
    if isinstance(source, (str, os.PathLike)):
        data = _read_path(source, what, max_bytes)
    elif isinstance(source, (bytes, bytearray, memoryview)):
        data = bytes(source)
    elif hasattr(source, "read"):
        data = source.read(max_bytes + 1)
        if isinstance(data, str):
            data = data.encode()
        if not isinstance(data, (bytes, bytearray)):
            raise ValueError(f"the {what} must give bytes or text when read, got {type(data).__name__}")
    else:
        raise ValueError(f"the {what} must be a path or a file-like object, got {type(source).__name__}")
    if len(data) > max_bytes:
        raise ValueError(f"the {what} is larger than {_megabytes(max_bytes)}, the largest allowed")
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
    if isinstance(path, (str, os.PathLike)):
        name = os.fspath(path)
        if not name or os.path.isdir(name):
            raise ValueError(f"path must name a file to write, got {name!r}")
    elif not hasattr(path, "write") or isinstance(path, io.TextIOBase):
        raise ValueError(f"path must be a file path or a binary buffer, got {type(path).__name__}")
    try:
        np.savez_compressed(path, **_problem_arrays(prob))
    except OSError as exc:
        raise ValueError(f"cannot write the problem file to path {_short(str(path))}: "
                         f"{exc.strerror or _first_line(exc)}") from None


def problem_bytes(prob: ShiftProblem) -> bytes:
    """The ``.npz`` of :func:`save_problem` as bytes (for a download button)."""
    buf = io.BytesIO()
    save_problem(prob, buf)
    return buf.getvalue()


def _megabytes(n: float) -> str:
    """A byte count for a message: "180 B", "7.3 MB", "7.3 TB" (powers of 1024, as Streamlit's MB)."""
    for unit in ("B", "KB", "MB", "GB", "TB"):
        if n < 1024 or unit == "TB":
            return f"{n:.3g} {unit}"
        n /= 1024
    return f"{n:.3g} TB"  # pragma: no cover


def _not_npz() -> ValueError:
    return ValueError("the problem file is not an .npz archive (numpy.savez); upload a file written by "
                      "numpy.savez, numpy.savez_compressed or ibe_core.io.save_problem")


def _too_many_members(count: int) -> ValueError:
    many = f"{count:,}" if count < 0xFFFF else "65,535 or more"  # (a Zip64 archive says 0xFFFF)
    return ValueError(f"the problem file holds {many} arrays; a problem file holds at most {MAX_MEMBERS}, "
                      "one per key (see ibe_core.io)")


def _check_end_record(data: bytes) -> None:
    """Refuse, from the zip's end record alone, an archive with too many members or too large a directory.

    Parsing a directory of 200 000 entries takes seconds, so its declared size
    is checked first; the directory itself is counted again once parsed.
    """
    tail = data[-(22 + 0xFFFF):]  # the end record (22 bytes) and a comment of at most 64 KiB
    at = tail.rfind(b"PK\x05\x06")
    if at < 0 or len(tail) - at < 22:
        raise _not_npz()
    _, _, _, _, members, directory, _, _ = struct.unpack("<4s4H2LH", tail[at:at + 22])
    if members > MAX_MEMBERS:  # (0xFFFF, a Zip64 archive, is far past it too)
        raise _too_many_members(members)
    if directory > MAX_DIRECTORY_BYTES:
        raise ValueError(f"the problem file's zip directory is {_megabytes(directory)}; a problem file's "
                         f"is at most {MAX_DIRECTORY_BYTES // 2**10} KiB")


def _short(text: str, limit: int = 40) -> str:
    return repr(text if len(text) <= limit else text[: limit - 1] + "…")


def _members(zf: zipfile.ZipFile, max_bytes: int) -> dict[str, zipfile.ZipInfo]:
    """The archive's members by key, each checked: a known key, not encrypted, stored or deflated."""
    infos = zf.infolist()
    if len(infos) > MAX_MEMBERS:
        raise _too_many_members(len(infos))
    allowed = REQUIRED + OPTIONAL
    unknown = [i.filename for i in infos if not (i.filename.endswith(".npy") and i.filename[:-4] in allowed)]
    if unknown:
        names = ", ".join(_short(n.removesuffix(".npy"))[1:-1] for n in unknown[:5]) + (", …" if unknown[5:] else "")
        raise ValueError(f"the problem file has unknown keys {names}; allowed: {', '.join(allowed)} "
                         "(each stored as <key>.npy)")
    members: dict[str, zipfile.ZipInfo] = {}
    for info in infos:
        key = info.filename[:-4]
        if key in members:
            raise ValueError(f"the problem file holds {key!r} twice; each key is stored once")
        if info.flag_bits & 0x1:
            raise ValueError(f"array {key!r} is encrypted; a problem file is a plain numpy .npz archive")
        if info.compress_type not in (zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED):
            raise ValueError(f"array {key!r} uses zip compression method {info.compress_type}; only stored or "
                             "deflated members (numpy.savez, numpy.savez_compressed) are read")
        members[key] = info
    total = sum(info.file_size for info in infos)
    if total > max_bytes:
        raise ValueError(f"the problem file holds {_megabytes(total)} of arrays once decompressed; "
                         f"at most {_megabytes(max_bytes)} are allowed")
    return members


def _check_header(zf: zipfile.ZipFile, info: zipfile.ZipInfo, key: str) -> None:
    """Refuse, from its ``.npy`` header alone, a member that is not a numeric or text array its bytes can hold."""
    fmt = np.lib.format
    with zf.open(info) as fh:
        try:
            version = fmt.read_magic(fh)
        except ValueError:
            raise ValueError(f"array {key!r} is not a numpy .npy array (a pickle or other data); only numeric "
                             "and text arrays are accepted") from None
        if version not in ((1, 0), (2, 0)):
            raise ValueError(f"array {key!r} is in .npy format version {version}; versions 1.0 and 2.0 are read")
        reader = fmt.read_array_header_1_0 if version == (1, 0) else fmt.read_array_header_2_0
        shape, _fortran, dtype = reader(fh)
    if dtype.hasobject:
        raise ValueError(f"array {key!r} holds Python objects (a pickle); only numeric and text arrays are accepted")
    if dtype.kind not in ARRAY_KINDS or dtype.fields is not None or dtype.subdtype is not None:
        raise ValueError(f"array {key!r} has dtype {dtype}; only numbers and text are accepted")
    if any(d < 0 for d in shape):
        raise ValueError(f"array {key!r} declares the shape {shape}; dimensions must be nonnegative")
    declared = math.prod(shape) * dtype.itemsize
    if declared > info.file_size:
        raise ValueError(f"array {key!r} declares shape {shape} ({_megabytes(declared)}) but holds only "
                         f"{_megabytes(info.file_size)}")


def _read_member(zf: zipfile.ZipFile, info: zipfile.ZipInfo, key: str) -> np.ndarray:
    try:
        _check_header(zf, info, key)
        with zf.open(info) as fh:
            return np.lib.format.read_array(fh, allow_pickle=False)
    except ValueError as exc:
        if str(exc).startswith(f"array {key!r}"):
            raise
        raise ValueError(f"array {key!r} cannot be read: {_first_line(exc)}") from None
    except Exception as exc:  # noqa: BLE001 -- a damaged member (bad CRC, truncated stream, ...) in one line
        raise ValueError(f"array {key!r} cannot be read ({type(exc).__name__}: {_first_line(exc)})") from None


def _first_line(exc: BaseException, limit: int = 160) -> str:
    text = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
    return text if len(text) <= limit else text[: limit - 1] + "…"


def _open_npz(data: bytes, max_bytes: int) -> dict[str, np.ndarray]:
    """Every array of an ``.npz``, each member checked (module docstring) before it is decompressed."""
    _check_end_record(data)
    try:
        zf = zipfile.ZipFile(io.BytesIO(data))
    except (zipfile.BadZipFile, ValueError, OSError, EOFError, struct.error):
        raise _not_npz() from None
    with zf:
        members = _members(zf, max_bytes)
        return {key: _read_member(zf, info, key) for key, info in members.items()}


def _text(arr: np.ndarray, key: str, shape: tuple[int, ...] | None = None) -> np.ndarray:
    if arr.dtype.kind not in "US":
        raise ValueError(f"{key} must be an array of text, got dtype {arr.dtype}")
    if shape is not None and arr.shape != shape:
        raise ValueError(f"{key} has shape {arr.shape}; expected {shape}")
    if arr.dtype.itemsize > MAX_TEXT * (4 if arr.dtype.kind == "U" else 1):
        raise ValueError(f"{key} holds texts of up to {arr.dtype.itemsize:,} bytes; a name or label has at most "
                         f"{MAX_TEXT} characters")
    return np.array(arr.astype(str).tolist(), dtype=object)  # plain Python str, not numpy.str_


def _numeric(arr: np.ndarray, key: str, ndim: int) -> np.ndarray:
    if arr.dtype.kind not in "biuf":
        raise ValueError(f"{key} must be a numeric array, got dtype {arr.dtype}")
    return as_float_array(arr, key, ndim=ndim)


def _features(raw: np.ndarray, S: int) -> np.ndarray:
    """Uploaded features ``(S, M)``: ``M`` in ``[1, MAX_FEATURES]`` (moment side information costs grow with M)."""
    if raw.ndim == 2 and raw.shape[1] > MAX_FEATURES:
        raise ValueError(f"features has {raw.shape[1]:,} columns; moment side information uses at most "
                         f"{MAX_FEATURES:,} features (M)")
    phi = _numeric(raw, "features", ndim=2)
    if phi.shape[0] != S or phi.shape[1] == 0:
        raise ValueError(f"features has shape {phi.shape}; expected (S, M) with S = {S} and M >= 1")
    return phi


def _layout(npz, keys: set[str], S: int, A: int) -> Layout | None:
    present = [k for k in LAYOUT_KEYS if k in keys]
    if not present:
        return None
    missing = [k for k in LAYOUT_KEYS if k not in keys]
    if missing:
        raise ValueError(f"a layout needs all of {', '.join(LAYOUT_KEYS)}; missing: {', '.join(missing)}")
    shape = _numeric(npz["layout_shape"], "layout_shape", ndim=1)
    if shape.shape != (2,) or (shape < 1).any() or (shape != np.round(shape)).any() or shape.prod() > 10**6:
        raise ValueError(f"layout_shape must be two positive integers (rows, cols), got {shape.tolist()}")
    rows, cols = (int(v) for v in shape)
    cells = _numeric(npz["layout_cells"], "layout_cells", ndim=2)
    if cells.shape != (S, 2) or (cells != np.round(cells)).any():
        raise ValueError(f"layout_cells must hold integer (row, col) pairs of shape ({S}, 2), got {cells.shape}")
    return Layout(
        shape=(rows, cols),
        cells=cells.astype(np.int64),
        labels=_text(npz["layout_labels"], "layout_labels", (rows, cols)).astype(object),
        action_names=tuple(_text(npz["action_names"], "action_names", (A,))),
        action_arrows=_numeric(npz["layout_arrows"], "layout_arrows", ndim=2),
        axis_names=tuple(_text(npz["layout_axes"], "layout_axes", (2,))),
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
    keys = set(npz)
    missing = [k for k in REQUIRED if k not in keys]
    if missing:
        raise ValueError(f"the problem file lacks {', '.join(missing)}; it must hold "
                         f"{', '.join(REQUIRED)} (optional: {', '.join(OPTIONAL)})")
    Ps = check_kernel(_numeric(npz["P_source"], "P_source", ndim=3), "P_source")
    S, A, _ = Ps.shape
    Pt = _numeric(npz["P_target"], "P_target", ndim=3)
    if Pt.shape != Ps.shape:
        raise ValueError(f"P_target has shape {Pt.shape} but P_source has {Ps.shape}; they must match")
    Pt = check_kernel(Pt, "P_target")
    R = check_rewards(_numeric(npz["R"], "R", ndim=2), S, A, "R")
    gamma_arr = _numeric(npz["gamma"], "gamma", ndim=0)
    gamma = check_gamma(float(gamma_arr))
    if "features" in keys:
        phi = _features(npz["features"], S)
    else:
        phi = (np.arange(S, dtype=float) / max(S - 1, 1))[:, None]
    names = ()
    if "feature_names" in keys:
        names = tuple(_text(npz["feature_names"], "feature_names", (phi.shape[1],)))
    elif "features" not in keys:
        names = ("state index",)
    name = str(_text(npz["name"], "name", ())) if "name" in keys else "uploaded"
    lay = _layout(npz, keys, S, A)
    return ShiftProblem(
        source=TabularMDP(Ps, R, gamma, f"{name} source"),
        target=TabularMDP(Pt, R, gamma, f"{name} target"),
        features=phi, layout=lay, name=name, feature_names=names,
    )


# --------------------------------------------------------------------------- transitions


def _check_lines(data: bytes, max_lines: int) -> np.ndarray:
    """Refuse, on the raw bytes, more than ``max_lines`` transitions or a line past :data:`MAX_LINE_BYTES`.

    Counting newlines and measuring the gaps between them runs at memory
    speed; building a row per line is what costs (a 64 MB file of short lines
    would be 10 million rows), so it happens only after these checks.

    Returns
    -------
    ndarray of shape (L + 1,), int
        Byte offset where every line starts, and ``len(data)`` last.
    """
    lines = data.count(b"\n") + (0 if data.endswith(b"\n") else 1)
    if lines > max_lines + 1:  # (+ 1: the header)
        raise ValueError(f"the transitions file has {lines:,} lines; at most {max_lines:,} transitions "
                         "(one per line, after the header) are allowed")
    ends = np.flatnonzero(np.frombuffer(data, dtype=np.uint8) == ord("\n"))
    starts = np.concatenate(([0], ends + 1))
    if starts[-1] == len(data) and len(starts) > 1:
        starts = starts[:-1]  # (a final newline ends the last line; it does not start one)
    bounds = np.concatenate((starts, [len(data)]))
    lengths = np.diff(bounds) - 1
    if lengths.size and lengths.max() > MAX_LINE_BYTES:
        line = int(np.argmax(lengths > MAX_LINE_BYTES)) + 1
        raise ValueError(f"line {line} of the transitions file is {int(lengths[line - 1]):,} bytes long; a line "
                         f"has at most {MAX_LINE_BYTES:,}")
    return bounds


def _text_rows(data: bytes):
    """A CSV reader over ``data``, decoded as it is read (no str of the whole file is built)."""
    return csv.reader(io.TextIOWrapper(io.BytesIO(data), encoding="utf-8-sig", newline=""))


def _header(reader) -> list[str]:
    for row in reader:
        if any(cell.strip() for cell in row):
            return [h.strip() for h in row]
    raise ValueError("the transitions file is empty; it needs a header line s,a,s_next and one "
                     "transition per line")


def _whole_number(text: str, line: int, column: str) -> int:
    text = text.strip()
    # int() alone would also take "1_000" and non-ASCII digits.
    if not (text.isascii() and (text.isdigit() or (text[:1] in "+-" and text[1:].isdigit()))):
        raise ValueError(f"line {line}, column {column!r}: {_short(text)} is not an integer; "
                         "states and actions are whole numbers counted from 0")
    return int(text)


def _parse_rows(reader, index: list[int], uppers: tuple[int, ...], first_line: int) -> list[list[int]]:
    """The columns ``s, a, s_next`` of the rows of ``reader``, one row at a time, with located messages.

    ``first_line`` is the file's line number of the reader's first line.
    """
    need = max(index) + 1
    columns: list[list[int]] = [[] for _ in TRANSITION_COLUMNS]
    start = first_line  # where the next row starts (a quoted field may span lines)
    for row in reader:
        line, start = start, first_line + reader.line_num
        if not any(cell.strip() for cell in row):
            continue
        if len(row) < need:
            missing = next(c for c, k in zip(TRANSITION_COLUMNS, index) if k >= len(row))
            raise ValueError(f"line {line} has {len(row)} fields; column {missing!r} is missing there")
        for out, column, k, upper in zip(columns, TRANSITION_COLUMNS, index, uppers):
            value = _whole_number(row[k], line, column)
            if not 0 <= value < upper:
                what = "action" if column == "a" else "state"
                raise ValueError(f"line {line}, column {column!r}: {what} {value} is outside the "
                                 f"{what} space 0..{upper - 1}")
            out.append(value)
    return columns


#: Lines parsed by numpy at a time; a chunk that numpy refuses is read again row by row for the message.
CHUNK_LINES = 2**15


def _chunk_columns(data: bytes, index: list[int], uppers: tuple[int, ...], first_line: int) -> np.ndarray:
    """``(n, 3)`` int64 ``s, a, s_next`` of the lines in ``data`` (numpy's C parser; row by row on a refusal)."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # (an all-blank chunk is "empty input": zero rows)
            rows = np.loadtxt(io.BytesIO(data), delimiter=",", dtype=np.int64, usecols=index, ndmin=2,
                              comments=None, quotechar='"', encoding="utf-8")
        if ((rows >= 0) & (rows < np.asarray(uppers))).all():
            return rows
    except Exception:  # noqa: BLE001 -- numpy refused a line: the row-by-row reader says which and why
        pass
    columns = _parse_rows(_text_rows(data), index, uppers, first_line)
    return np.array(columns, dtype=np.int64).T.reshape(-1, len(TRANSITION_COLUMNS))


def read_transitions(source, n_states: int, n_actions: int, max_bytes: int = MAX_BYTES,
                     max_lines: int = MAX_TRANSITIONS) -> Transitions:
    """Parse a CSV of transitions ``s,a,s_next`` (header required) and check them against ``(S, A)``.

    Parameters
    ----------
    source : path, file-like or bytes
    n_states, n_actions : int
        ``S`` and ``A``: states are in ``0..S-1``, actions in ``0..A-1``.
    max_bytes : int
        Largest file.
    max_lines : int
        Most transitions (lines after the header), checked before parsing.

    Raises
    ------
    ValueError
        Empty file, a missing column, a non-integer, a state or action out of range,
        too many or too long lines -- naming the line and column.
    """
    n_states, n_actions = _whole_count(n_states, "n_states"), _whole_count(n_actions, "n_actions")
    max_lines = check_positive_int(max_lines, "max_lines", MAX_TRANSITIONS)
    data = _read_bytes(source, "transitions file", max_bytes)
    bounds = _check_lines(data, max_lines)
    uppers = (n_states, n_actions, n_states)
    reader = _text_rows(data)
    try:
        header = _header(reader)
        missing = [c for c in TRANSITION_COLUMNS if c not in header]
        if missing:
            got = _short(",".join(header), 80)
            raise ValueError(f"the transitions file lacks the column(s) {', '.join(missing)}; its first line must "
                             f"be a header naming s, a and s_next (got {got})")
        index = [header.index(c) for c in TRANSITION_COLUMNS]
        first = reader.line_num  # the lines after the header, in chunks
        chunks = [_chunk_columns(data[bounds[a]:bounds[min(a + CHUNK_LINES, len(bounds) - 1)]], index, uppers, a + 1)
                  for a in range(first, len(bounds) - 1, CHUNK_LINES)]
    except csv.Error as exc:
        raise ValueError(f"line {reader.line_num} of the transitions file is not valid CSV ({exc})") from None
    except UnicodeDecodeError:
        raise ValueError("the transitions file is not a text (UTF-8) CSV file") from None
    rows = np.concatenate(chunks) if chunks else np.empty((0, 3), dtype=np.int64)
    if not len(rows):
        raise ValueError("the transitions file has a header but no transitions")
    return Transitions(*(np.ascontiguousarray(rows[:, j]) for j in range(3)))


def _whole_count(value, name: str) -> int:
    """A number of states or actions: a whole number (a float, bool or NaN would make every range check lie).

    At most the states of a sparse kernel and :data:`~ibe_core.limits.MAX_ACTIONS` actions.
    """
    return check_positive_int(value, name, MAX_SPARSE_STATES if name == "n_states" else MAX_ACTIONS)


def load_transitions(source, n_states: int, n_actions: int, max_bytes: int = MAX_BYTES,
                     max_lines: int = MAX_TRANSITIONS) -> np.ndarray:
    """Counts ``(S, A, S)`` of the transitions in a CSV file (see :func:`read_transitions`)."""
    n_states, n_actions = _whole_count(n_states, "n_states"), _whole_count(n_actions, "n_actions")
    if not (n_states <= MAX_STATES and n_actions <= MAX_ACTIONS):
        raise ValueError(f"n_states and n_actions must lie in [1, {MAX_STATES}] and [1, {MAX_ACTIONS}]")
    transitions = read_transitions(source, n_states, n_actions, max_bytes, max_lines)
    return counts_from_transitions(transitions, n_states, n_actions)


def transitions_csv(tr: Transitions) -> str:
    """``s,a,s_next`` CSV text of a set of transitions (what :func:`read_transitions` reads back)."""
    if not isinstance(tr, Transitions):
        raise ValueError(f"tr must be a sampling.Transitions, got {type(tr).__name__}")
    lines = ["s,a,s_next"]
    lines.extend(f"{s},{a},{t}" for s, a, t in zip(tr.s.tolist(), tr.a.tolist(), tr.s_next.tolist()))
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------- estimates and policies


def estimate_bytes(P_hat, method: str, counts=None) -> bytes:
    """An estimated kernel as ``.npz`` bytes: ``P_hat`` (S, A, S), ``method`` and, if given, ``counts``.

    Parameters
    ----------
    P_hat : ndarray of shape (S, A, S)
        A kernel (every row a probability vector), within the library's size limits.
    method : str
        The estimator's name.
    counts : ndarray of shape (S, A, S), optional
        Whole numbers in ``[0, 2**53]`` (:func:`ibe_core.checks.check_counts`), the shape of ``P_hat``;
        checked before anything is allocated for them.
    """
    P_hat = check_kernel(P_hat, "P_hat")
    if not isinstance(method, str):
        raise ValueError(f"method must be a method name (text), got {type(method).__name__}")
    arrays = {"P_hat": P_hat, "method": np.array(method)}
    if counts is not None:
        shape = np.shape(counts)
        if tuple(shape) != P_hat.shape:  # (before any copy: a broadcast view can be petabytes once copied)
            raise ValueError(f"counts has shape {tuple(shape)}; expected {P_hat.shape} to match P_hat")
        arrays["counts"] = check_counts(counts, P_hat.shape).astype(np.int64)
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    return buf.getvalue()


#: First characters that make a spreadsheet read a cell as a formula (``=HYPERLINK(...)``, ``@SUM(...)``, ...).
FORMULA_STARTS = ("=", "+", "-", "@", "\t", "\r")
_PLAIN_NUMBER = re.compile(r"[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?")


def csv_cell(value):
    """``value`` safe to open in a spreadsheet: text that would start a formula gets a leading ``'``.

    Numbers, and text that is just a number (``"-2.5"``), are returned as they are.
    """
    if not isinstance(value, str) or not value.startswith(FORMULA_STARTS):
        return value
    return value if _PLAIN_NUMBER.fullmatch(value) else "'" + value


def _text_cell(value) -> str:
    # One line per row whatever the text holds (csv.writer leaves a lone "\r" unquoted), then no formula.
    return csv_cell(re.sub(r"[\r\n]+", " ", str(value)))


def _labels(labels, name: str) -> list[str] | None:
    """``None``, or a sequence of texts as a list (one text is not a sequence of labels here)."""
    if labels is None:
        return None
    if isinstance(labels, (str, bytes)) or not isinstance(labels, (Sequence, np.ndarray)):
        raise ValueError(f"{name} must be a list of texts, got {type(labels).__name__}")
    items = list(labels)
    bad = [x for x in items if not isinstance(x, str)]
    if bad:
        raise ValueError(f"{name} must be a list of texts, got an entry of type {type(bad[0]).__name__}")
    return items


def policy_csv(policy, state_labels: Sequence[str] | None = None, action_names: Sequence[str] | None = None) -> str:
    """A deterministic policy as CSV: ``state,action`` plus ``state_label`` / ``action_name`` when given.

    Labels and names go through :func:`csv_cell` (an uploaded action name may be a formula).
    """
    pi = np.asarray(policy)
    if pi.ndim != 1 or not np.issubdtype(pi.dtype, np.integer) or (pi < 0).any():
        raise ValueError("policy must be a one-dimensional array of nonnegative integer actions")
    state_labels, action_names = _labels(state_labels, "state_labels"), _labels(action_names, "action_names")
    if state_labels is not None and len(state_labels) != pi.shape[0]:
        raise ValueError(f"state_labels has {len(state_labels)} labels for {pi.shape[0]} states")
    if action_names is not None and pi.size and pi.max() >= len(action_names):
        raise ValueError(f"policy uses action {int(pi.max())} but action_names has only {len(action_names)} names")
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    header = ["state", "action"]
    header += ["state_label"] if state_labels is not None else []
    header += ["action_name"] if action_names is not None else []
    writer.writerow(header)
    for s, a in enumerate(pi.tolist()):
        row = [s, a]
        row += [_text_cell(state_labels[s])] if state_labels is not None else []
        row += [_text_cell(action_names[a])] if action_names is not None else []
        writer.writerow(row)
    return buf.getvalue()
