"""The lock: the exact versions the suite passes with, and a check for drift against the newest allowed ones.

Run from the repository's root:

``python bench/lock.py``
    installs the *newest* versions ``requirements.in`` allows into a
    throwaway virtual environment, runs the test suite there, and reports
    every package whose version differs from ``requirements.txt`` and
    whether the suite passed.  Nothing in the repository changes.
``python bench/lock.py --write``
    the same, and if the suite passed, writes what that environment holds
    (``pip freeze``) to ``requirements.txt``: the one command that refreshes
    the lock on purpose.
``python bench/lock.py --no-tests``
    only the version comparison (a minute): which packages would move.

Anything after ``--`` goes to pytest (``python bench/lock.py -- -x -q``).
The lock is made on, and for, Python 3.11 on Linux x86_64 (the suite's
machine); a lock written elsewhere says so in its header.
"""
from __future__ import annotations

import argparse
import platform
import re
import subprocess
import sys
import tempfile
import time
import venv
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RANGES = ROOT / "requirements.in"
LOCK = ROOT / "requirements.txt"
# Installers, not requirements: never pinned.
_UNPINNED = {"pip", "setuptools", "wheel"}
_PIN = re.compile(r"^([A-Za-z0-9][A-Za-z0-9._-]*)==(\S+)")


def canonical(name: str) -> str:
    """A distribution name as pip compares them (``Farama_Notifications`` = ``farama-notifications``)."""
    return re.sub(r"[-_.]+", "-", name).lower()


def read_pins(text: str) -> dict[str, tuple[str, str]]:
    """``{canonical name: (name as written, version)}`` of every ``name==version`` line of ``text``."""
    pins = {}
    for line in text.splitlines():
        match = _PIN.match(line.strip())
        if match:
            pins[canonical(match[1])] = (match[1], match[2])
    return pins


def drift(locked: dict[str, tuple[str, str]], newest: dict[str, tuple[str, str]]) -> list[tuple[str, str, str]]:
    """``(name, locked version or '-', newest version or '-')`` for every package that differs, by name."""
    rows = []
    for key in sorted(set(locked) | set(newest)):
        old = locked.get(key, (None, "-"))
        new = newest.get(key, (None, "-"))
        if old[1] != new[1]:
            rows.append((new[0] or old[0], old[1], new[1]))
    return rows


def lock_text(pins: dict[str, tuple[str, str]]) -> str:
    """The ``requirements.txt`` of ``pins``: a header saying where it comes from, then one pin per line."""
    where = f"Python {platform.python_version_tuple()[0]}.{platform.python_version_tuple()[1]}, " \
            f"{platform.system()} {platform.machine()}"
    header = [
        f"# The locked set of exact versions the test suite passed with ({where}).",
        "# Generated from requirements.in by: python bench/lock.py --write   (do not edit by hand)",
    ]
    lines = [f"{name}=={version}" for name, version in sorted(pins.values(), key=lambda p: canonical(p[0]))]
    return "\n".join(header + lines) + "\n"


def _run(cmd: list[str], **kwargs) -> subprocess.CompletedProcess:
    print("$", " ".join(str(c) for c in cmd), flush=True)
    return subprocess.run(cmd, **kwargs)


def newest_environment(folder: Path) -> tuple[Path, float]:
    """A new virtual environment in ``folder`` with the newest versions ``requirements.in`` allows.

    Returns its interpreter and the install's wall time in seconds.
    """
    venv.EnvBuilder(with_pip=True).create(folder)
    python = folder / "bin" / "python"
    start = time.perf_counter()
    _run([str(python), "-m", "pip", "install", "--quiet", "--upgrade", "--upgrade-strategy", "eager",
          "-r", str(RANGES)], check=True)
    return python, time.perf_counter() - start


def frozen(python: Path) -> dict[str, tuple[str, str]]:
    """The environment's distributions as pins, installers left out."""
    out = subprocess.run([str(python), "-m", "pip", "freeze", "--all"], check=True, capture_output=True,
                         text=True).stdout
    return {key: pin for key, pin in read_pins(out).items() if key not in _UNPINNED}


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    pytest_args = argv[argv.index("--") + 1:] if "--" in argv else []
    own = argv[:argv.index("--")] if "--" in argv else argv
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--write", action="store_true", help="write requirements.txt if the suite passes")
    parser.add_argument("--no-tests", action="store_true", help="only compare versions (cannot --write)")
    args = parser.parse_args(own)
    if args.write and args.no_tests:
        parser.error("--write needs the suite to pass; drop --no-tests")
    with tempfile.TemporaryDirectory(prefix="ibe-lock-") as tmp:
        python, install_s = newest_environment(Path(tmp) / "venv")
        newest = frozen(python)
        print(f"\ninstalled the newest allowed versions in {install_s:.0f} s")
        rows = drift(read_pins(LOCK.read_text(encoding="utf-8")), newest)
        if rows:
            width = max(len(r[0]) for r in rows)
            print(f"{len(rows)} packages differ from requirements.txt:")
            for name, old, new in rows:
                print(f"  {name:<{width}}  {old:>14} -> {new}")
        else:
            print("the newest allowed versions are the locked ones")
        if args.no_tests:
            return 0
        start = time.perf_counter()
        passed = _run([str(python), "-m", "pytest", *pytest_args], cwd=ROOT).returncode == 0
        print(f"\nsuite on the newest allowed versions: {'passed' if passed else 'FAILED'} "
              f"({(time.perf_counter() - start) / 60:.1f} min)")
        if args.write and passed:
            LOCK.write_text(lock_text(newest), encoding="utf-8")
            print(f"wrote {LOCK.name}: {len(newest)} pins")
        elif args.write:
            print("requirements.txt left as it is: the suite must pass first")
        return 0 if passed else 1


if __name__ == "__main__":
    sys.exit(main())
