"""The sweep cache under faults: unwritable or full directories, odd entries, two sweeps, killed sweeps."""
from __future__ import annotations

import errno
import json
import os
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import pandas as pd
import pytest

from ibe_core import experiments
from ibe_core.experiments import cache as cache_mod
from ibe_core.experiments import engine
from ibe_core.experiments.cache import CellCache

ROOT = Path(__file__).resolve().parents[1]
ENV = "frozen_lake"
KW = {"methods": ["vanilla", "q_learning"], "sample_sizes": [10], "runs": 3, "seed": 4}
NOT_SECONDS = [c for c in experiments.ROW_COLUMNS if c != "seconds"]


@pytest.fixture(scope="module")
def reference():
    return experiments.sweep(ENV, **KW)


def _files(directory: Path) -> list[Path]:
    return sorted(directory.glob("*/*.json"))


def _fail_writes(monkeypatch, err: int, after: int = 0):
    """Make the cache's temporary files fail with ``err`` after ``after`` successful ones."""
    real = cache_mod.tempfile.mkstemp
    count = {"n": 0}

    def mkstemp(*args, **kwargs):
        count["n"] += 1
        if count["n"] > after:
            raise OSError(err, os.strerror(err))
        return real(*args, **kwargs)

    monkeypatch.setattr(cache_mod.tempfile, "mkstemp", mkstemp)


# --------------------------------------------------------------------------- unwritable / full


def test_unwritable_cache_is_refused_before_computing(tmp_path, monkeypatch):
    started = []
    monkeypatch.setattr(engine, "build_context", lambda *a, **k: started.append(1) or pytest.fail("computed"))
    _fail_writes(monkeypatch, errno.EROFS)
    with pytest.raises(ValueError, match=r"cache directory '.*' cannot be written \(Read-only file system\)"):
        experiments.sweep(ENV, cache_dir=tmp_path / "c", **KW)
    assert not started


def test_cache_under_proc_is_refused_in_one_line():
    with pytest.raises(ValueError, match="cannot be written") as info:
        experiments.sweep(ENV, cache_dir="/proc/ibe-cache-test", **KW)
    assert "\n" not in str(info.value)


def _count_computed(monkeypatch) -> list:
    computed = []
    real = engine.task_rows
    monkeypatch.setattr(engine, "task_rows", lambda ctx, n, run, wanted: computed.extend(wanted) or
                        real(ctx, n, run, wanted))
    return computed


def test_read_only_partial_cache_serves_its_cells_and_computes_the_rest_in_memory(tmp_path, monkeypatch,
                                                                                    reference):
    experiments.sweep(ENV, cache_dir=tmp_path, **{**KW, "runs": 1})
    cached = len(_files(tmp_path))
    _fail_writes(monkeypatch, errno.EROFS)  # as root a chmod would not stop the writes: simulate them
    computed = _count_computed(monkeypatch)
    with pytest.warns(RuntimeWarning, match="stopped taking writes .*Read-only file system.*kept in memory") as w:
        rows = experiments.sweep(ENV, cache_dir=tmp_path, **KW)
    assert len([x for x in w if "stopped taking writes" in str(x.message)]) == 1
    pd.testing.assert_frame_equal(rows[NOT_SECONDS], reference[NOT_SECONDS])
    assert len(computed) == len(reference) - cached  # the cached cells were served, not recomputed
    assert len(_files(tmp_path)) == cached and not list(tmp_path.glob("*/*.lock"))


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only directories")
def test_chmod_read_only_partial_cache_serves_its_cells(tmp_path, reference):
    experiments.sweep(ENV, cache_dir=tmp_path, **{**KW, "runs": 1})
    dirs = [tmp_path, *tmp_path.iterdir()]
    for d in dirs:
        os.chmod(d, 0o555)
    try:
        with pytest.warns(RuntimeWarning, match="kept in memory"):
            rows = experiments.sweep(ENV, cache_dir=tmp_path, **KW)
    finally:
        for d in dirs:
            os.chmod(d, 0o755)
    pd.testing.assert_frame_equal(rows[NOT_SECONDS], reference[NOT_SECONDS])


def test_complete_read_only_cache_still_serves(tmp_path, monkeypatch, reference):
    first = experiments.sweep(ENV, cache_dir=tmp_path, **KW)
    _fail_writes(monkeypatch, errno.EROFS)
    again = experiments.sweep(ENV, cache_dir=tmp_path, **KW)  # nothing to compute, nothing to write
    pd.testing.assert_frame_equal(again, first)


def test_full_disk_mid_sweep_keeps_rows_in_memory(tmp_path, monkeypatch, reference):
    _fail_writes(monkeypatch, errno.ENOSPC, after=3)  # the probe and two cells fit
    with pytest.warns(RuntimeWarning, match="stopped taking writes .*No space left.*kept in memory"):
        rows = experiments.sweep(ENV, cache_dir=tmp_path, **KW)
    pd.testing.assert_frame_equal(rows[NOT_SECONDS], reference[NOT_SECONDS])
    assert len(_files(tmp_path)) == 2
    assert not list(tmp_path.glob("*/*.lock"))


def test_cli_full_disk_still_writes_the_csv(tmp_path, monkeypatch, capsys):
    from ibe_core import cli

    _fail_writes(monkeypatch, errno.ENOSPC, after=2)
    with pytest.warns(RuntimeWarning, match="kept in memory"):
        code = cli.main(["sweep", "--env", ENV, "--methods", "vanilla", "--runs", "3", "--sizes", "10",
                         "--jobs", "1", "--quiet", "--out", str(tmp_path / "o"), "--cache", str(tmp_path / "c")])
    assert code == 0, capsys.readouterr().err
    assert len(pd.read_csv(tmp_path / "o" / "sweep.csv")) == 3


# --------------------------------------------------------------------------- odd entries


def test_directory_in_place_of_a_cache_file_is_a_corrupt_entry(tmp_path, reference):
    experiments.sweep(ENV, cache_dir=tmp_path, **KW)
    victim = _files(tmp_path)[0]
    victim.unlink()
    victim.mkdir()
    (victim / "inner").write_text("x")
    with pytest.warns(RuntimeWarning, match=f"cache file {victim}.*corrupt"):
        rows = experiments.sweep(ENV, cache_dir=tmp_path, **KW)
    pd.testing.assert_frame_equal(rows[NOT_SECONDS], reference[NOT_SECONDS])
    assert victim.is_file() and json.loads(victim.read_text())["row"]


@pytest.mark.parametrize("value", ["abc", True, [1.0], {"x": 1}])
def test_non_numeric_value_with_a_valid_checksum_is_recomputed(tmp_path, reference, value):
    experiments.sweep(ENV, cache_dir=tmp_path, **KW)
    victim = _files(tmp_path)[0]
    payload = json.loads(victim.read_text())
    payload["row"]["performance"] = value
    payload["checksum"] = cache_mod._row_checksum(payload["row"])  # a consistent, but wrong, entry
    victim.write_text(json.dumps(payload))
    with pytest.warns(RuntimeWarning, match=f"cache file {victim} is corrupt.*'performance'"):
        rows = experiments.sweep(ENV, cache_dir=tmp_path, **KW)
    pd.testing.assert_frame_equal(rows[NOT_SECONDS], reference[NOT_SECONDS])
    assert isinstance(json.loads(victim.read_text())["row"]["performance"], float)


def _sweep_with_alarm(seconds: int, **kwargs):
    """A sweep that fails instead of hanging the test run if something blocks."""
    def timeout(*_):
        raise TimeoutError(f"the sweep blocked for {seconds} s")

    old = signal.signal(signal.SIGALRM, timeout)
    signal.alarm(seconds)
    try:
        return experiments.sweep(ENV, **kwargs)
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


def test_fifo_at_a_cell_path_is_recomputed_without_blocking(tmp_path, reference):
    experiments.sweep(ENV, cache_dir=tmp_path, **KW)
    victim = _files(tmp_path)[0]
    victim.unlink()
    os.mkfifo(victim)
    with pytest.warns(RuntimeWarning, match=f"cache file {victim} is corrupt .*not a regular file"):
        rows = _sweep_with_alarm(60, cache_dir=tmp_path, **KW)
    pd.testing.assert_frame_equal(rows[NOT_SECONDS], reference[NOT_SECONDS])
    assert victim.is_file() and json.loads(victim.read_text())["row"]


@pytest.mark.parametrize("text", ["[" * 100_000 + "]" * 100_000, '{"row": ' + "[" * 50_000 + "]" * 50_000 + "}"])
def test_deeply_nested_json_cell_file_is_recomputed(tmp_path, reference, text):
    experiments.sweep(ENV, cache_dir=tmp_path, **KW)
    victim = _files(tmp_path)[0]
    victim.write_text(text)
    with pytest.warns(RuntimeWarning, match=f"cache file {victim} is corrupt .*not a cache entry"):
        rows = experiments.sweep(ENV, cache_dir=tmp_path, **KW)
    pd.testing.assert_frame_equal(rows[NOT_SECONDS], reference[NOT_SECONDS])
    assert json.loads(victim.read_text())["row"]


def test_cell_file_past_the_size_cap_is_recomputed_unread(tmp_path, reference):
    experiments.sweep(ENV, cache_dir=tmp_path, **KW)
    victim = _files(tmp_path)[0]
    with open(victim, "r+b") as fh:  # sparse: huge, costs nothing
        fh.truncate(cache_mod.MAX_CACHE_FILE_BYTES * 1024)
    with pytest.warns(RuntimeWarning, match=f"cache file {victim} is corrupt .*more than the"):
        rows = experiments.sweep(ENV, cache_dir=tmp_path, **KW)
    pd.testing.assert_frame_equal(rows[NOT_SECONDS], reference[NOT_SECONDS])
    assert victim.stat().st_size < cache_mod.MAX_CACHE_FILE_BYTES


def test_empty_cache_dir_is_refused():
    with pytest.raises(ValueError, match="empty string"):
        experiments.sweep(ENV, cache_dir="", **KW)


# --------------------------------------------------------------------------- claims


def test_claim_is_exclusive_and_released(tmp_path):
    a, b = CellCache(tmp_path), CellCache(tmp_path)
    key = "ab" * 32
    assert a.claim(key)
    assert not a.claimed_elsewhere(key)
    owner = json.loads(a.lock_path(key).read_text())
    assert owner["pid"] == os.getpid()
    # another process of this host: simulate with a live foreign pid
    a.lock_path(key).write_text(json.dumps({**owner, "pid": os.getppid()}))
    assert not b.claim(key) and b.claimed_elsewhere(key)
    a.lock_path(key).write_text(json.dumps(owner))
    a.release(key)
    assert not a.lock_path(key).exists()
    assert b.claim(key)
    b.release_all()
    assert not b.lock_path(key).exists()


def _dead_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def test_stale_claim_of_a_dead_process_is_taken_over(tmp_path, reference):
    experiments.sweep(ENV, cache_dir=tmp_path, **KW)
    victims = _files(tmp_path)[:2]
    dead = _dead_pid()
    cache = CellCache(tmp_path)
    for f in victims:
        f.unlink()
        key = f.stem
        cache.lock_path(key).write_text(json.dumps({"host": os.uname().nodename, "pid": dead}))
    start = time.perf_counter()
    rows = experiments.sweep(ENV, cache_dir=tmp_path, **KW)
    assert time.perf_counter() - start < 30
    pd.testing.assert_frame_equal(rows[NOT_SECONDS], reference[NOT_SECONDS])
    assert all(f.exists() for f in victims) and not list(tmp_path.glob("*/*.lock"))


TAKEOVER_SCRIPT = textwrap.dedent("""
    import json, os, sys, time
    from ibe_core.experiments.cache import CellCache
    from pathlib import Path
    directory, keys = Path(sys.argv[1]), sys.argv[2:]
    (directory / f"ready-{os.getpid()}").touch()  # start together, so the two claim the same files at once
    deadline = time.monotonic() + 20
    while len(list(directory.glob("ready-*"))) < 2 and time.monotonic() < deadline:
        time.sleep(0.001)
    cache = CellCache(directory)
    print(json.dumps([k for k in keys if cache.claim(k)]), flush=True)
    sys.stdin.read()  # hold the claims until told to exit
""")


def test_two_processes_claiming_left_over_lock_files_leave_exactly_one_owner(tmp_path):
    dead = _dead_pid()
    keys = [f"{i:02x}" * 32 for i in range(12)]
    cache = CellCache(tmp_path)
    for key in keys:
        cache.lock_path(key).parent.mkdir(parents=True, exist_ok=True)
        cache.lock_path(key).write_text(json.dumps({"host": os.uname().nodename, "pid": dead}))
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    procs = [subprocess.Popen([sys.executable, "-c", TAKEOVER_SCRIPT, str(tmp_path), *keys], cwd=ROOT, env=env,
                              stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for _ in range(2)]
    try:
        won = [set(json.loads(p.stdout.readline())) for p in procs]
        assert not won[0] & won[1]  # never two owners
        assert won[0] | won[1] == set(keys)  # and every left-over file has one
        owners = {json.loads(cache.lock_path(k).read_text())["pid"] for k in keys}
        assert owners == {p.pid for p, w in zip(procs, won) if w}
        assert all(cache.claimed_elsewhere(k) and not cache.claim(k) for k in keys)
    finally:
        outs = [p.communicate("", timeout=60) for p in procs]
    assert all(p.returncode == 0 for p in procs), [o[1][-2000:] for o in outs]
    assert all(cache.claim(k) for k in keys)  # their exit released every claim
    cache.release_all()
    assert not list(tmp_path.glob("*/*.lock"))


def test_a_claim_file_naming_a_live_unrelated_pid_does_not_block(tmp_path, monkeypatch, reference):
    """What a lock file says is only a note: a reused pid (here: our parent's) holds nothing."""
    experiments.sweep(ENV, cache_dir=tmp_path, **KW)
    victim = _files(tmp_path)[0]
    victim.unlink()
    CellCache(tmp_path).lock_path(victim.stem).write_text(
        json.dumps({"host": os.uname().nodename, "pid": os.getppid()}))
    computed = _count_computed(monkeypatch)
    start = time.perf_counter()
    rows = experiments.sweep(ENV, cache_dir=tmp_path, **KW)
    assert time.perf_counter() - start < 30
    pd.testing.assert_frame_equal(rows[NOT_SECONDS], reference[NOT_SECONDS])
    assert len(computed) == 1 and victim.exists() and not list(tmp_path.glob("*/*.lock"))


def test_second_sweep_waits_for_cells_the_first_claimed(tmp_path, monkeypatch, reference):
    """A live claim is awaited, not recomputed; when its owner stores the row, the waiter reads it."""
    experiments.sweep(ENV, cache_dir=tmp_path, **KW)
    victim = _files(tmp_path)[0]
    stored = victim.read_text()
    victim.unlink()
    owner = CellCache(tmp_path)  # another open claim: flock excludes it as it would another process
    assert owner.claim(victim.stem)
    computed = _count_computed(monkeypatch)
    monkeypatch.setattr(engine, "CLAIM_POLL_SECONDS", 0.01)

    def owner_finishes():
        time.sleep(0.5)
        staged = victim.with_suffix(".staged")  # as CellCache.store does: whole file in one os.replace
        staged.write_text(stored)
        os.replace(staged, victim)
        owner.release(victim.stem)

    t = threading.Thread(target=owner_finishes)
    t.start()
    rows = experiments.sweep(ENV, cache_dir=tmp_path, **KW)
    t.join()
    pd.testing.assert_frame_equal(rows, experiments.sweep(ENV, cache_dir=tmp_path, **KW))
    pd.testing.assert_frame_equal(rows[NOT_SECONDS], reference[NOT_SECONDS])
    assert computed == []  # the claimed cell was awaited, every other one came from the cache


HOLD_SCRIPT = textwrap.dedent("""
    import sys, time
    from ibe_core.experiments.cache import CellCache
    cache = CellCache(sys.argv[1])
    assert all(cache.claim(k) for k in sys.argv[2:])
    print("held", flush=True)
    time.sleep(300)
""")


def _holder(directory, keys) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen([sys.executable, "-c", HOLD_SCRIPT, str(directory), *keys], cwd=ROOT, env=env,
                            stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "held"
    return proc


def test_a_claim_whose_owner_is_killed_while_awaited_is_taken_over(tmp_path, monkeypatch, reference):
    experiments.sweep(ENV, cache_dir=tmp_path, **KW)
    victim = _files(tmp_path)[0]
    victim.unlink()
    holder = _holder(tmp_path, [victim.stem])
    monkeypatch.setattr(engine, "CLAIM_POLL_SECONDS", 0.01)
    computed = _count_computed(monkeypatch)
    killer = threading.Timer(0.3, lambda: os.kill(holder.pid, signal.SIGKILL))
    killer.start()
    try:
        rows = experiments.sweep(ENV, cache_dir=tmp_path, **KW)
    finally:
        killer.join()
        holder.wait(timeout=30)
    pd.testing.assert_frame_equal(rows[NOT_SECONDS], reference[NOT_SECONDS])
    assert len(computed) == 1 and victim.exists()  # taken over and stored, not computed without the cache
    assert not list(tmp_path.glob("*/*.lock"))


def test_lock_files_left_by_a_killed_owner_do_not_accumulate(tmp_path, reference):
    experiments.sweep(ENV, cache_dir=tmp_path, **KW)
    files = _files(tmp_path)
    missing = files[0]
    missing.unlink()
    holder = _holder(tmp_path, [f.stem for f in files])  # a sweep killed between its stores and releases
    os.kill(holder.pid, signal.SIGKILL)
    holder.wait(timeout=30)
    assert len(list(tmp_path.glob("*/*.lock"))) == len(files)
    rows = experiments.sweep(ENV, cache_dir=tmp_path, **KW)
    pd.testing.assert_frame_equal(rows[NOT_SECONDS], reference[NOT_SECONDS])
    assert missing.exists() and not list(tmp_path.glob("*/*.lock"))


def test_claims_on_a_full_disk_keep_the_rows_in_memory(tmp_path, monkeypatch, reference):
    real = os.open

    def full(path, flags, *args, **kwargs):  # the probe passes; creating a lock file finds no space
        if str(path).endswith(".lock") and flags & os.O_CREAT:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))
        return real(path, flags, *args, **kwargs)

    monkeypatch.setattr(cache_mod.os, "open", full)
    with pytest.warns(RuntimeWarning, match="stopped taking writes .*No space left.*kept in memory") as w:
        rows = experiments.sweep(ENV, cache_dir=tmp_path, **KW)
    assert len([x for x in w if "stopped taking writes" in str(x.message)]) == 1
    pd.testing.assert_frame_equal(rows[NOT_SECONDS], reference[NOT_SECONDS])
    assert not list(tmp_path.glob("*/*.lock"))


def test_cli_full_disk_on_claims_still_writes_the_csv(tmp_path, monkeypatch, capsys):
    from ibe_core import cli

    real = os.open
    monkeypatch.setattr(cache_mod.os, "open", lambda path, flags, *a, **k: (
        _raise(OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))) if str(path).endswith(".lock")
        else real(path, flags, *a, **k)))
    with pytest.warns(RuntimeWarning, match="kept in memory"):
        code = cli.main(["sweep", "--env", ENV, "--methods", "vanilla", "--runs", "3", "--sizes", "10",
                         "--jobs", "1", "--quiet", "--out", str(tmp_path / "o"), "--cache", str(tmp_path / "c")])
    assert code == 0, capsys.readouterr().err
    assert len(pd.read_csv(tmp_path / "o" / "sweep.csv")) == 3


def _raise(exc):
    raise exc


SWEEP_SCRIPT = textwrap.dedent("""
    import sys, time
    from ibe_core import experiments
    from ibe_core.experiments import engine
    computed = []
    real = engine.task_rows
    engine.task_rows = lambda ctx, n, run, wanted: computed.extend(wanted) or real(ctx, n, run, wanted)
    rows = experiments.sweep("frozen_lake", ["vanilla", "density_local", "q_learning"],
                             sample_sizes=[5, 50, 500], runs=6, seed=int(sys.argv[2]), n_jobs=int(sys.argv[3]),
                             cache_dir=sys.argv[1] if sys.argv[1] != "-" else None)
    rows.drop(columns="seconds").to_csv(sys.stdout, index=False)
    print("DONE", len(computed), flush=True)
    if len(sys.argv) > 4:
        time.sleep(float(sys.argv[4]))
""")


def _sweep_process(*args) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.Popen([sys.executable, "-c", SWEEP_SCRIPT, *map(str, args)], cwd=ROOT, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def test_two_concurrent_sweeps_share_the_cells(tmp_path):
    procs = [_sweep_process(tmp_path, 7, 1) for _ in range(2)]
    outs = [p.communicate(timeout=300) for p in procs]
    assert all(p.returncode == 0 for p in procs), [o[1][-2000:] for o in outs]
    total = 3 * 3 * 6
    tables = [o[0].rsplit("DONE", 1) for o in outs]
    assert tables[0][0] == tables[1][0]
    assert sum(int(t[1]) for t in tables) == total  # every cell computed once, by one of the two
    assert len(_files(tmp_path)) == total
    assert not list(tmp_path.glob("*/*.lock"))
    alone = _sweep_process("-", 7, 1).communicate(timeout=300)[0]
    assert alone.rsplit("DONE", 1)[0] == tables[0][0]


# --------------------------------------------------------------------------- killed sweeps


def _children(pid: int) -> set[int]:
    out = set()
    for task in Path(f"/proc/{pid}/task").iterdir():
        text = (task / "children").read_text().split()
        out.update(int(c) for c in text)
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except FileNotFoundError:
        return False
    return state != "Z"


def test_workers_exit_when_the_sweep_is_killed(tmp_path):
    proc = _sweep_process("-", 3, 2, 300)
    try:
        for line in proc.stdout:  # the sweep ran on two worker processes, which now sit idle
            if line.startswith("DONE"):
                break
        workers = _children(proc.pid)
        assert len(workers) >= 2
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline and any(_alive(w) for w in workers):
        time.sleep(0.1)
    left = [w for w in workers if _alive(w)]
    for w in left:  # do not leave them behind even when the test fails
        os.kill(w, signal.SIGKILL)
    assert not left
