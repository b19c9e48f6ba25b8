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
parse (nested too deep included), names another key or fails its checksum is
deleted and the cell is recomputed, with a warning naming the file (so does a
row whose numeric columns hold something other than a number, and anything
but a regular file of at most :data:`~ibe_core.limits.MAX_CACHE_FILE_BYTES`
sitting where a cell's file belongs: a directory, a FIFO -- opened without
blocking --, a symlink, a huge file).

:meth:`CellCache.check_writable` probes the directory before a sweep
computes anything; a write or claim that fails later (a full disk) raises
``OSError`` and the engine keeps the remaining rows in memory, with one
warning; a read-only directory that already holds some of a sweep's cells
serves them and the rest is computed in memory.  Claims
(:meth:`CellCache.claim`) let two sweeps share one directory without both
computing a cell: a claim is an exclusive ``fcntl.flock`` on ``<key>.lock``,
which the kernel releases when its owner exits or is killed, so a dead owner
(or a pid reused by an unrelated process) never holds a cell.  Lock files are
deleted on release; one left by a killed sweep is reused by the next claim,
or deleted when its cell is read from the cache.
"""
from __future__ import annotations

import fcntl
import hashlib
import json
import math
import numbers
import os
import shutil
import socket
import stat
import tempfile
import warnings
from pathlib import Path

import numpy as np

from ibe_core.limits import MAX_CACHE_FILE_BYTES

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
        self._held: dict[str, int] = {}  # key -> descriptor holding its lock

    def path(self, key: str) -> Path:
        return self.directory / key[:2] / f"{key}.json"

    def check_writable(self) -> None:
        """Create the directory and write a probe file there; ``ValueError`` if that fails."""
        problem = self.write_problem()
        if problem:
            raise ValueError(
                f"cache directory {str(self.directory)!r} cannot be written ({problem}); "
                "give a writable directory, or no cache"
            )

    def write_problem(self) -> str:
        """Why the directory cannot take a file (the OS's reason), or ``""`` if a probe file was written."""
        try:
            self.directory.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(prefix=".probe-", dir=self.directory)
            try:
                os.write(fd, b"ok")
            finally:
                os.close(fd)
                os.unlink(tmp)
        except OSError as exc:
            return exc.strerror or str(exc)
        return ""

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
            text = _read_regular(path, MAX_CACHE_FILE_BYTES)
        except FileNotFoundError:
            return None
        except (OSError, UnicodeDecodeError, _NotACellFile) as exc:
            self._corrupt(path, f"unreadable: {exc}" if isinstance(exc, _NotACellFile)
                          else f"unreadable: {exc.__class__.__name__}")
            return None
        payload, problem = _payload_problem(text, key, columns, numeric)
        if problem:
            self._corrupt(path, problem)
            return None
        self._sweep_lock(key)
        return {k: (math.nan if v is None else v) for k, v in payload["row"].items()}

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
        """Take the claim on ``key`` for this process; ``False`` if another open claim holds it.

        A claim is an exclusive ``fcntl.flock`` on ``<key>.lock``, held as long as
        this cache keeps the file open.  The kernel drops the lock when its owner
        dies, however it dies, so there is nothing to judge stale: a lock file
        left behind is taken (and reused) by the next claimer.  ``OSError`` if
        the lock file cannot be created (a full or read-only disk).
        """
        if key in self._held:
            return True
        path = self.lock_path(key)
        path.parent.mkdir(parents=True, exist_ok=True)
        fd = _lock(path, create=True)
        if fd is None:
            return False
        self._held[key] = fd
        try:  # who holds it, for a person looking at the directory; the lock itself is the claim
            os.ftruncate(fd, 0)
            os.write(fd, json.dumps({"host": socket.gethostname(), "pid": os.getpid()}).encode())
        except OSError:
            pass
        return True

    def claimed_elsewhere(self, key: str) -> bool:
        """Whether an open claim other than this cache's holds ``key`` (a live process computes it)."""
        if key in self._held:
            return False
        try:
            fd = os.open(self.lock_path(key), os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK)
        except OSError:
            return False  # no lock file (or none we can open): nobody can be waited for
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            return True
        finally:
            os.close(fd)
        return False

    def release(self, key: str) -> None:
        """Give up the claim on ``key`` and delete its lock file (deleted while still locked, see :func:`_lock`)."""
        fd = self._held.pop(key, None)
        if fd is not None:
            _unlink_locked(self.lock_path(key), fd)

    def release_all(self) -> None:
        for key in list(self._held):
            self.release(key)

    def _sweep_lock(self, key: str) -> None:
        """Delete the lock file of a finished cell if nobody holds it (left by a killed sweep)."""
        path = self.lock_path(key)
        if key in self._held or not os.path.lexists(path):
            return
        try:
            fd = _lock(path, create=False)
        except OSError:
            return
        if fd is not None:
            _unlink_locked(path, fd)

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


class _NotACellFile(Exception):
    """What sits at a cell's path is not a regular file of at most the size cap."""


def _read_regular(path: Path, cap: int) -> str:
    """The text of the regular file at ``path``, refusing anything else before reading it.

    Opened without following a symlink and without blocking (a FIFO would
    otherwise wait for a writer forever); a directory, device, FIFO or a file
    larger than ``cap`` bytes raises :class:`_NotACellFile`.
    """
    fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK)
    try:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode):
            raise _NotACellFile("not a regular file")
        if info.st_size > cap:
            raise _NotACellFile(f"{info.st_size} bytes, more than the {cap} a cell file may have")
        data = os.read(fd, cap + 1)
    finally:
        os.close(fd)
    if len(data) > cap:  # grew after the fstat
        raise _NotACellFile(f"more than the {cap} bytes a cell file may have")
    return data.decode("utf-8")


def _payload_problem(text: str, key: str, columns, numeric) -> tuple[dict | None, str]:
    """The parsed ``text`` and why it is not a valid cache file for ``key`` (empty string if it is)."""
    try:
        payload = json.loads(text)
        row = payload["row"]
        if payload["key"] != key:
            return None, "it names another key"
        if payload["checksum"] != _row_checksum(row):
            return None, "checksum mismatch"
    except (ValueError, KeyError, TypeError, RecursionError):  # RecursionError: nested too deep
        return None, "not a cache entry"
    if not isinstance(row, dict):
        return None, "not a cache entry"
    missing = [c for c in columns if c not in row]
    if missing:
        return None, f"missing column {missing[0]!r}"
    for c in numeric:
        v = row.get(c)
        if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float))):
            return None, f"column {c!r} holds {v!r}, not a number"
    return payload, ""


def _lock(path: Path, create: bool) -> int | None:
    """An open descriptor of ``path`` holding its exclusive ``flock``, or ``None`` if another holds it.

    Lock files are deleted by their holder while still locked, so a descriptor
    may end up locking a file that is no longer at ``path`` (opened just before
    the delete, locked just after).  Such a lock guards nothing: it is dropped
    and the file at ``path`` is tried again, so the lock taken is always on the
    file other claimers will open.
    """
    flags = os.O_RDWR | os.O_NOFOLLOW | (os.O_CREAT if create else 0)
    for _ in range(100):
        try:
            fd = os.open(path, flags, 0o644)
        except FileNotFoundError:
            if not create:
                return None
            continue
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            return None
        except BaseException:
            os.close(fd)
            raise
        try:
            here = os.stat(path, follow_symlinks=False)
        except FileNotFoundError:
            here = None
        mine = os.fstat(fd)
        if here is not None and (here.st_ino, here.st_dev) == (mine.st_ino, mine.st_dev):
            return fd
        os.close(fd)  # locked a deleted file: try the one there now
        if not create and here is None:
            return None
    return None  # pragma: no cover -- a hundred deletes in a row between open and lock


def _unlink_locked(path: Path, fd: int) -> None:
    """Delete the lock file ``fd`` locks, then unlock it (the order :func:`_lock` relies on)."""
    try:
        os.unlink(path)
    except OSError:
        pass  # gone already, or a read-only directory: the unlocked file is reused next time
    finally:
        os.close(fd)
