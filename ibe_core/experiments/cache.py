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
recomputed, with a warning naming the file (so does a row whose numeric
columns hold something other than a number, and a directory sitting where a
cell's file belongs).

:meth:`CellCache.check_writable` probes the directory before a sweep
computes anything; a write that fails later (a full disk) is reported by
:meth:`CellCache.store` as ``OSError`` and the engine keeps the remaining
rows in memory.  Claims (:meth:`CellCache.claim`) let two sweeps share one
directory without both computing a cell: a claim is a ``<key>.lock`` file
holding the owner's host and pid; a claim whose owner has died is stale and
is taken over, atomically, by exactly one of the processes that find it so.
"""
from __future__ import annotations

import hashlib
import json
import math
import numbers
import os
import shutil
import socket
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

#: Bump when a change in the computations makes old cached rows wrong.
CODE_VERSION = "experiments-1"

#: Modules and packages whose source determines a cell's numbers; their text is
#: fingerprinted into every key, so editing any of them invalidates the cache.
NUMERIC_SOURCES = (
    "checks.py", "mdp.py", "envs", "sampling.py", "side_info.py", "estimation.py", "_ibe",
    "planning.py", "theory.py", "baselines.py", "_extra_trees.py", "experiments/cells.py",
    "kernels.py", "_planning", "_uncertainty.py", "_ties.py",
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


#: A claim written on another host cannot be checked for a live owner; it is stale after this long.
FOREIGN_CLAIM_SECONDS = 24 * 3600.0
#: An unreadable claim file younger than this may still be being written by its owner.
UNREADABLE_CLAIM_SECONDS = 10.0
#: Nesting of takeover tokens (a token whose creator died is taken over by a token of its own).
MAX_TAKEOVER_DEPTH = 3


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
        if isinstance(directory, str) and not directory.strip():
            raise ValueError("cache directory is an empty string; give a directory path, or no cache")
        self.directory = Path(directory)
        if self.directory.exists() and not self.directory.is_dir():
            raise ValueError(f"cache directory {str(self.directory)!r} exists and is not a directory")
        self._held: set[str] = set()

    def path(self, key: str) -> Path:
        return self.directory / key[:2] / f"{key}.json"

    def check_writable(self) -> None:
        """Create the directory and write a probe file there; ``ValueError`` if that fails."""
        try:
            self.directory.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(prefix=".probe-", dir=self.directory)
            try:
                os.write(fd, b"ok")
            finally:
                os.close(fd)
                os.unlink(tmp)
        except OSError as exc:
            raise ValueError(
                f"cache directory {str(self.directory)!r} cannot be written ({exc.strerror or exc}); "
                "give a writable directory, or no cache"
            ) from None

    def load(self, key: str, columns, numeric=()) -> dict | None:
        """The cached row of ``key``, or ``None`` if absent or corrupted (then deleted, with a warning).

        Parameters
        ----------
        key : str
        columns : iterable of str
            Columns a valid row must have.
        numeric : iterable of str
            Columns that must hold a number (or ``null``, read as NaN).
        """
        path = self.path(key)
        try:
            text = path.read_text(encoding="utf-8")
        except FileNotFoundError:
            return None
        except (OSError, UnicodeDecodeError) as exc:
            self._corrupt(path, f"unreadable: {exc.__class__.__name__}")
            return None
        problem = _payload_problem(text, key, columns, numeric)
        if problem:
            self._corrupt(path, problem)
            return None
        row = json.loads(text)["row"]
        return {k: (math.nan if v is None else v) for k, v in row.items()}

    def store(self, key: str, row: dict, descriptor: dict | None = None) -> None:
        """Write ``row`` for ``key`` atomically (``OSError`` if the directory cannot take it)."""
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

    # ----------------------------------------------------------------- claims

    def lock_path(self, key: str) -> Path:
        return self.directory / key[:2] / f"{key}.lock"

    def claim(self, key: str) -> bool:
        """Take the claim on ``key`` for this process; ``False`` if a live owner holds it.

        A stale claim (its owner died) is taken over by at most one of the
        processes that find it stale at once (:meth:`_acquire`).
        """
        path = self.lock_path(key)
        path.parent.mkdir(parents=True, exist_ok=True)
        if self._acquire(path, key):
            self._held.add(key)
            return True
        return False

    def _acquire(self, path: Path, key: str | None, depth: int = 0) -> bool:
        """Create ``path`` holding this process's owner record, or replace a stale one; ``True`` if we own it.

        Deleting a stale file and creating a new one would let two takers both
        win (the second deletes the first's fresh claim).  So the stale file is
        never deleted: it is *replaced* in one ``os.replace``, and only by the
        process that created, with ``O_EXCL``, the takeover token named after
        that very file (its inode and mtime).  A token whose creator died is
        itself taken over the same way, one level down.
        """
        owner = json.dumps({"host": socket.gethostname(), "pid": os.getpid()}).encode()
        try:
            fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            pass
        else:
            try:
                os.write(fd, owner)
            finally:
                os.close(fd)
            return True
        seen = _identity(path)
        if seen is None:  # released just now: try again from the start, once
            return depth < MAX_TAKEOVER_DEPTH and self._acquire(path, key, depth + 1)
        if depth >= MAX_TAKEOVER_DEPTH or not self._stale(path, key):
            return False
        token = path.with_name(f"{path.name}.takeover-{seen[0]}-{seen[1]}")
        if not self._acquire(token, None, depth + 1):
            return False  # another process is taking this stale file over
        try:
            if _identity(path) != seen:  # replaced or released meanwhile: not ours to replace
                return False
            fd, tmp = tempfile.mkstemp(prefix=".claim-", dir=path.parent)
            try:
                os.write(fd, owner)
            finally:
                os.close(fd)
            os.replace(tmp, path)
            return True
        finally:
            self._discard(token)

    def claimed_elsewhere(self, key: str) -> bool:
        """Whether a live process other than this one holds the claim on ``key``."""
        path = self.lock_path(key)
        return key not in self._held and path.exists() and not self._stale(path, key)

    def release(self, key: str) -> None:
        if key in self._held:
            self._held.discard(key)
            self._discard(self.lock_path(key))

    def release_all(self) -> None:
        for key in list(self._held):
            self.release(key)

    def _stale(self, path: Path, key: str | None) -> bool:
        """Whether the owner of the claim (or takeover token, ``key=None``) at ``path`` is gone."""
        try:
            owner = json.loads(path.read_text(encoding="utf-8"))
            host, pid = owner["host"], int(owner["pid"])
        except FileNotFoundError:
            return True
        except (OSError, ValueError, KeyError, TypeError):
            return _age(path) > UNREADABLE_CLAIM_SECONDS
        if host != socket.gethostname():
            return _age(path) > FOREIGN_CLAIM_SECONDS
        if pid == os.getpid():
            return key not in self._held  # left by an earlier process that had this pid
        return not _pid_alive(pid)

    def _corrupt(self, path: Path, why: str) -> None:
        warnings.warn(f"cache file {path} is corrupt ({why}); deleted, the cell is recomputed",
                      RuntimeWarning, stacklevel=3)
        self._discard(path)

    @staticmethod
    def _discard(path: Path) -> None:
        try:
            if path.is_dir() and not path.is_symlink():
                shutil.rmtree(path)
            else:
                path.unlink()
        except FileNotFoundError:
            pass
        except OSError:
            pass  # a read-only directory: the entry stays, and is ignored again next time


def _payload_problem(text: str, key: str, columns, numeric) -> str:
    """Why ``text`` is not a valid cache file for ``key`` (empty string if it is)."""
    try:
        payload = json.loads(text)
        row = payload["row"]
        if payload["key"] != key:
            return "it names another key"
        if payload["checksum"] != _row_checksum(row):
            return "checksum mismatch"
    except (ValueError, KeyError, TypeError):
        return "not a cache entry"
    missing = [c for c in columns if c not in row]
    if missing:
        return f"missing column {missing[0]!r}"
    for c in numeric:
        v = row.get(c)
        if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float))):
            return f"column {c!r} holds {v!r}, not a number"
    return ""


def _identity(path: Path) -> tuple[int, int] | None:
    """``(inode, mtime in ns)`` of the file at ``path`` (``None`` if absent): which file instance is there."""
    try:
        st = path.stat()
    except OSError:
        return None
    return st.st_ino, st.st_mtime_ns


def _age(path: Path) -> float:
    try:
        return time.time() - path.stat().st_mtime
    except OSError:
        return math.inf


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # exists, owned by someone else
    return True
