"""On-disk cache of finished sweep cells: one small JSON file per cell.

A cell is one row of a sweep, ``(env + params, method, setting, radius, n,
run, seed)`` plus the method's hyper-parameters, :data:`CODE_VERSION` and a
fingerprint of the numerical source code (:func:`source_fingerprint`), so a
change in any estimator, planner or environment recomputes the cells.
Its *descriptor* (a JSON-able dict of all that) is hashed with SHA-256; the
hex digest names the file ``<dir>/<digest[:2]>/<digest>.json``.

Writes are atomic (a temporary file in the same directory, then
``os.replace``), so an interrupted sweep leaves only whole files and resumes
from them.  Each file carries the SHA-256 of its row; a file that does not
parse, names another key or fails its checksum is deleted and the cell is
recomputed.
"""
from __future__ import annotations

import hashlib
import json
import math
import numbers
import os
import tempfile
from pathlib import Path

import numpy as np

#: Bump when a change in the computations makes old cached rows wrong.
CODE_VERSION = "experiments-1"

#: Modules and packages whose source determines a cell's numbers; their text is
#: fingerprinted into every key, so editing any of them invalidates the cache.
NUMERIC_SOURCES = (
    "checks.py", "mdp.py", "envs", "sampling.py", "side_info.py", "estimation.py", "_ibe",
    "planning.py", "theory.py", "baselines.py", "experiments/cells.py",
)


def source_fingerprint() -> str:
    """SHA-256 of the source files listed in :data:`NUMERIC_SOURCES` (sorted by path)."""
    root = Path(__file__).resolve().parents[1]
    files: list[Path] = []
    for name in NUMERIC_SOURCES:
        path = root / name
        files.extend(sorted(path.rglob("*.py")) if path.is_dir() else [path])
    digest = hashlib.sha256()
    for f in files:
        if f.exists():
            digest.update(str(f.relative_to(root)).encode())
            digest.update(f.read_bytes())
    return digest.hexdigest()


def canonical(value):
    """A JSON-able, order-independent copy of ``value`` (numpy scalars, tuples, mappings)."""
    if isinstance(value, dict):
        return {str(k): canonical(value[k]) for k in sorted(value, key=str)}
    if isinstance(value, (list, tuple)):
        return [canonical(v) for v in value]
    if isinstance(value, np.ndarray):
        return canonical(value.tolist())
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, numbers.Integral):
        return int(value)
    if isinstance(value, numbers.Real):
        return float(value)
    if value is None or isinstance(value, str):
        return value
    raise ValueError(f"cannot use {value!r} ({type(value).__name__}) in a cache key; use numbers, strings and lists")


def _dumps(value) -> str:
    return json.dumps(canonical(value), sort_keys=True, separators=(",", ":"), allow_nan=True)


def cell_key(descriptor: dict, fingerprint: str = "") -> str:
    """SHA-256 hex digest of a cell descriptor, :data:`CODE_VERSION` and a source fingerprint."""
    payload = {"code_version": CODE_VERSION, "source": fingerprint, **descriptor}
    return hashlib.sha256(_dumps(payload).encode()).hexdigest()


def _row_checksum(row: dict) -> str:
    return hashlib.sha256(_dumps(row).encode()).hexdigest()


class CellCache:
    """A directory of cached cells.

    Parameters
    ----------
    directory : str or Path
        Created on first write.
    """

    def __init__(self, directory) -> None:
        self.directory = Path(directory)
        if self.directory.exists() and not self.directory.is_dir():
            raise ValueError(f"cache directory {str(self.directory)!r} exists and is not a directory")

    def path(self, key: str) -> Path:
        return self.directory / key[:2] / f"{key}.json"

    def load(self, key: str, columns) -> dict | None:
        """The cached row of ``key``, or ``None`` if absent or corrupted (then deleted).

        Parameters
        ----------
        key : str
        columns : iterable of str
            Columns a valid row must have.
        """
        path = self.path(key)
        try:
            text = path.read_text(encoding="utf-8")
        except FileNotFoundError:
            return None
        except (OSError, UnicodeDecodeError):
            self._discard(path)
            return None
        try:
            payload = json.loads(text)
            row = payload["row"]
            ok = (
                payload["key"] == key
                and payload["checksum"] == _row_checksum(row)
                and all(c in row for c in columns)
            )
        except (ValueError, KeyError, TypeError):
            ok = False
        if not ok:
            self._discard(path)
            return None
        return {k: (math.nan if v is None else v) for k, v in row.items()}

    def store(self, key: str, row: dict, descriptor: dict | None = None) -> None:
        """Write ``row`` for ``key`` atomically."""
        path = self.path(key)
        path.parent.mkdir(parents=True, exist_ok=True)
        row = canonical(row)
        payload = {"key": key, "checksum": _row_checksum(row), "row": row, "descriptor": canonical(descriptor or {})}
        fd, tmp = tempfile.mkstemp(prefix=".tmp-", suffix=".json", dir=path.parent)
        try:
            with os.fdopen(fd, "w", encoding="utf-8") as fh:
                fh.write(json.dumps(payload, sort_keys=True, allow_nan=True))
            os.replace(tmp, path)
        except BaseException:
            try:
                os.unlink(tmp)
            except FileNotFoundError:
                pass
            raise

    @staticmethod
    def _discard(path: Path) -> None:
        try:
            path.unlink()
        except FileNotFoundError:
            pass
