"""The sweep engine: env x method x setting x sample size x run -> tidy DataFrame.

:func:`sweep` enumerates the cells, takes finished ones from the on-disk cache
(:mod:`.cache`), groups the missing ones by ``(n, run)`` -- one group draws the
target sample once and serves every method and setting of that pair -- and
runs the groups in-process (``n_jobs=1``, one row at a time), on joblib
worker processes (``n_jobs != 1``) or on a ``dask.distributed`` cluster
(``scheduler=``), in batches sized by measured time (:mod:`.tasks`).
Every finished cell is written to the cache as soon as it arrives, so an
interrupted sweep resumes where it stopped.  Rows are identical for any
``n_jobs`` or backend (only ``seconds`` is a measurement): each cell's
randomness comes from ``SeedSequence(seed, spawn_key=(env_id, n, run, ...))``.
"""
from __future__ import annotations

import numbers
import time
import warnings
from collections.abc import Callable, Iterator, Mapping

import numpy as np
import pandas as pd

from ibe_core import checks
from ibe_core._planning.blas import single_threaded_blas
from ibe_core.experiments.cache import (
    CellCache,
    cell_key,
    source_fingerprint,
)
from ibe_core.experiments.cells import (
    METRICS,
    ROW_COLUMNS,
    SETTINGS,
    SweepConfig,
    build_context,
    check_metrics,
    task_rows,
)
from ibe_core.experiments.registry import check_methods
from ibe_core.experiments.tasks import TaskQueue, TaskStats, run_batch, run_batch_in_worker
from ibe_core.experiments.worlds import World, resolve_world
from ibe_core.experiments.worlds import resolved_env_params as resolved_env_params  # importable from here too
from ibe_core.limits import MAX_SAMPLES, MAX_SWEEP_CELLS, MAX_SWEEP_SIZES

#: The sizes the paper lists ({1, 5, 10, 50, 100, 150, ..., 10^4}) and 500, 1000, 5000 between them: not every
#: step the ellipsis may mean (the paper's grid is not given in full).
DEFAULT_SIZES = (1, 5, 10, 50, 100, 150, 500, 1000, 5000, 10000)
DEFAULT_RUNS = 20
DEFAULT_RADIUS = 0.1

Progress = Callable[[int, int], object]
#: How long to wait for a Dask scheduler before giving up.
DASK_CONNECT_TIMEOUT = "10s"


def check_sizes(sample_sizes) -> tuple[int, ...]:
    """Sample sizes: at most ``MAX_SWEEP_SIZES`` whole numbers in [1, 10^7] (sorted, repeats dropped)."""
    return checks.check_sizes(sample_sizes, "sample_sizes", 1, MAX_SAMPLES, MAX_SWEEP_SIZES)


def check_settings(setting) -> tuple[str, ...]:
    """``"nonrobust"``, ``"robust"``, or a list of them -> tuple in :data:`SETTINGS` order."""
    settings = checks.check_choices(setting, SETTINGS, "setting", "setting")
    return tuple(s for s in SETTINGS if s in settings)


def check_sweep_radius(radius) -> float:
    """A TV radius in [0, 1]."""
    return checks.check_scalar_radius(radius, "radius")


def check_cells(n_methods: int, n_settings: int, n_sizes: int, runs) -> int:
    """Runs: a whole number >= 1 such that the grid has at most ``MAX_SWEEP_CELLS`` cells."""
    runs = checks.check_positive_int(runs, "runs")
    cells = n_methods * n_settings * n_sizes * runs
    if cells > MAX_SWEEP_CELLS:
        raise ValueError(
            f"the sweep would have {n_methods} methods x {n_settings} settings x {n_sizes} sizes x "
            f"{checks.show(runs)} runs = {checks.show(cells)} cells; at most {MAX_SWEEP_CELLS:,} are supported "
            "(see ibe_core.limits)"
        )
    return runs


def _check_n_jobs(n_jobs) -> int:
    if isinstance(n_jobs, bool) or not isinstance(n_jobs, numbers.Integral) or n_jobs == 0 or n_jobs < -1:
        raise ValueError(f"n_jobs must be a whole number ≥ 1, or -1 for all cores, got {checks.show(n_jobs)}")
    return int(n_jobs)


def _execute_sequential(ctx, tasks: TaskQueue) -> Iterator[dict]:
    """In this process, one row at a time as each cell finishes (per-cell progress)."""
    with single_threaded_blas():
        for group in tasks.groups:
            t0 = time.perf_counter()
            yield from task_rows(ctx, *group)
            tasks.done(1, time.perf_counter() - t0)


def _execute_joblib(ctx, tasks: TaskQueue, n_jobs: int) -> Iterator[dict]:
    """On ``n_jobs`` loky worker processes, in batches of groups (:class:`TaskQueue`)."""
    from joblib import Parallel, delayed

    tasks.workers = n_jobs
    # joblib draws the batches lazily (two per worker ahead), so their sizes follow the reports
    results = Parallel(n_jobs=n_jobs, backend="loky", return_as="generator_unordered", batch_size=1,
                       pre_dispatch="2 * n_jobs")(delayed(run_batch_in_worker)(ctx, b) for b in tasks.batches())
    try:
        for rows, n_groups, seconds in results:
            tasks.done(n_groups, seconds)
            yield from rows
    finally:
        results.close()


def check_scheduler(scheduler):
    """``None``, a ``dask.distributed.Client``, or an address ``"protocol://host:port"``."""
    if scheduler is None or (isinstance(scheduler, str) and "://" in scheduler):
        return scheduler
    if type(scheduler).__name__ == "Client" and hasattr(scheduler, "submit"):
        return scheduler
    raise ValueError(
        f"scheduler = {scheduler!r}; give a Dask scheduler address such as 'tcp://127.0.0.1:8786' "
        "(or a dask.distributed.Client)"
    )


def _dask_client(scheduler):
    from dask.distributed import Client

    if isinstance(scheduler, Client):
        return scheduler, False
    try:
        return Client(scheduler, timeout=DASK_CONNECT_TIMEOUT, set_as_default=False), True
    except (OSError, TimeoutError) as exc:
        raise ValueError(f"cannot connect to the Dask scheduler at {scheduler}: {exc}") from None


def _execute_dask(ctx, tasks: TaskQueue, scheduler) -> Iterator[dict]:
    """On a Dask cluster: the context scattered to every worker once, batches kept two per thread."""
    from dask.distributed import as_completed

    client, owned = _dask_client(scheduler)
    futures = []
    try:
        tasks.workers = max(1, sum(client.nthreads().values()))
        ctx_future = client.scatter(ctx, broadcast=True)

        def submit():
            """The future of the next batch (``None`` once every group was handed out)."""
            batch = tasks.take()
            if not batch:
                return None
            futures.append(client.submit(run_batch, ctx_future, batch, pure=False))
            return futures[-1]

        first = [submit() for _ in range(2 * tasks.workers)]
        running = as_completed([f for f in first if f is not None], loop=client.loop)
        for future in running:
            rows, n_groups, seconds = future.result()
            tasks.done(n_groups, seconds)
            if (following := submit()) is not None:
                running.add(following)
            yield from rows
    finally:
        if futures:
            client.cancel(futures)
        if owned:
            client.close()


def worker_count(n_jobs: int, n_tasks: int) -> int:
    """Worker processes for ``n_tasks`` tasks: ``n_jobs`` (joblib's negative convention), capped
    at the task count and at the cores this process may use."""
    if n_jobs == 1:  # this process: no need to ask how many cores there are
        return 1
    from joblib import cpu_count

    cores = max(1, cpu_count())
    wanted = n_jobs if n_jobs > 0 else cores + 1 + n_jobs
    return max(1, min(wanted, cores, n_tasks))


def _groups(missing) -> list[tuple]:
    """Group cells by ``(n, run)``: one group draws the sample once for all its methods and settings."""
    by_pair: dict[tuple, list] = {}
    for m, s, n, r in missing:
        by_pair.setdefault((n, r), []).append((m, s))
    # heavy (large-n) tasks first, so the workers finish together
    return [(n, r, tuple(w)) for (n, r), w in sorted(by_pair.items(), key=lambda kv: (-kv[0][0], kv[0][1]))]


#: Seconds between looks at cells that another sweep on the same cache is computing.
CLAIM_POLL_SECONDS = 0.2
_NUMERIC_COLUMNS = tuple(c for c in ROW_COLUMNS if c not in ("env", "method", "setting"))


class _CellStore:
    """The cache as the sweep sees it: load, claim, store (or keep in memory if writes fail).

    Without a cache every missing cell is computed here.  With one, a missing
    cell is computed only after this process claimed it; cells claimed by a
    live process elsewhere are awaited and read back from the cache when they
    appear (or taken over if that process dies).
    """

    def __init__(self, cache: CellCache | None, keys: dict, descriptors: dict) -> None:
        self.cache, self.keys, self.descriptors = cache, keys, descriptors
        self.writable = cache is not None

    def load_all(self, cells) -> dict[tuple, dict]:
        if self.cache is None:
            return {}
        loaded = ((c, self.cache.load(self.keys[c], ROW_COLUMNS, _NUMERIC_COLUMNS)) for c in cells)
        return {c: row for c, row in loaded if row is not None}

    def fill(self, cells, rows: dict, compute: Callable) -> Iterator[dict]:
        """Yield a row for every cell not in ``rows``: computed (``compute(cells)``) or awaited."""
        pending = [c for c in cells if c not in rows]
        if pending and self.cache is not None:
            if not rows:
                self.cache.check_writable()  # before computing anything: a clear error, no lost work
            elif problem := self.cache.write_problem():
                self._stop_writing(problem)  # a read-only cache holding part of the grid serves that part
        claiming, idle = self.writable, 0
        while pending:
            mine = self._claim(pending) if claiming else pending
            if mine:
                computed = compute(mine)
                try:
                    for row in computed:
                        self._store(row)
                        yield row
                finally:
                    computed.close()
            done = set(mine)
            for c in pending:
                if c not in done and (row := self._wait_for(c)) is not None:
                    done.add(c)
                    yield row
            # A round without progress is normal once (an owner died: its claims are taken over
            # next round); twice means claims that can be neither taken nor awaited: ignore them.
            idle = 0 if done else idle + 1
            claiming = claiming and idle < 2 and self.writable
            pending = [c for c in pending if c not in done]

    def _claim(self, pending) -> list:
        """Claim what nobody computes; a cell finished elsewhere in the meantime is read instead."""
        mine = []
        for c in pending:
            try:
                claimed = self.cache.claim(self.keys[c])
            except OSError as exc:  # a full or read-only disk: like a failed store, compute in memory
                self._stop_writing(exc.strerror or str(exc))
                return list(pending)
            if claimed:
                if self.cache.load(self.keys[c], ROW_COLUMNS, _NUMERIC_COLUMNS) is None:
                    mine.append(c)
                else:  # stored and released just before our claim: _wait_for reads it
                    self.cache.release(self.keys[c])
        return mine

    def _wait_for(self, c) -> dict | None:
        """The row another process computes for ``c``, or ``None`` if it stopped without it."""
        key = self.keys[c]
        while True:
            row = self.cache.load(key, ROW_COLUMNS, _NUMERIC_COLUMNS)
            if row is not None:
                return row
            if not self.cache.claimed_elsewhere(key):
                row = self.cache.load(key, ROW_COLUMNS, _NUMERIC_COLUMNS)  # finished just now?
                return row
            time.sleep(CLAIM_POLL_SECONDS)

    def _store(self, row: dict) -> None:
        c = (row["method"], row["setting"], row["n"], row["run"])
        if self.cache is None:
            return
        if not self.writable:
            self.cache.release(self.keys[c])
            return
        try:
            self.cache.store(self.keys[c], row, self.descriptors[c])
        except OSError as exc:
            self._stop_writing(exc.strerror or str(exc))
        self.cache.release(self.keys[c])

    def _stop_writing(self, why: str) -> None:
        """Keep the remaining rows in memory from now on, with one warning saying why."""
        if self.writable:
            self.writable = False
            warnings.warn(f"cache directory {str(self.cache.directory)!r} stopped taking writes "
                          f"({why}); the remaining cells are kept in memory only",
                          RuntimeWarning, stacklevel=3)

    def release(self) -> None:
        if self.cache is not None:
            self.cache.release_all()


def sweep(
    env: str,
    methods=None,
    sample_sizes=DEFAULT_SIZES,
    runs: int = DEFAULT_RUNS,
    setting="nonrobust",
    radius: float = DEFAULT_RADIUS,
    seed: int = 0,
    n_jobs: int = 1,
    env_params: Mapping | None = None,
    cache_dir=None,
    progress: Progress | None = None,
    scheduler=None,
    config: SweepConfig | None = None,
    only_cached: bool = False,
    metrics=METRICS,
) -> pd.DataFrame:
    """Run every cell of a grid and return one row per cell.

    Parameters
    ----------
    env : str or ShiftProblem
        One of ``envs.names()``, or a problem given as it is (e.g.
        ``io.load_problem`` of a file): its cells are keyed and seeded by its
        content (:mod:`.worlds`), and its rows' ``env`` is its ``name``.
    methods : list of str, optional
        Names from ``experiments.METHOD_NAMES`` (default: all of them).
    sample_sizes : list of int >= 1
        Numbers of target transitions ``n`` (default :data:`DEFAULT_SIZES`).
    runs : int >= 1
        Independent repetitions per sample size (default 20).
    setting : {"nonrobust", "robust"} or a list of both
        Planning radius 0 or ``radius`` (see :mod:`.cells`); a list runs both
        and shares the sample and the model-free policies between them.
    radius : float in [0, 1]
        TV radius ``R`` of the robust setting and of ``robust_performance``.
    seed : int >= 0
    n_jobs : int
        1 runs in this process; otherwise joblib worker processes (-1: all
        cores).  Ignored when ``scheduler`` is given.
    env_params : mapping, optional
        Keyword arguments of ``envs.make(env, ...)`` (none for a given problem).
    cache_dir : str or Path, optional
        Directory of the per-cell cache (no caching if ``None``).
    progress : callable(done, total), optional
        Called once with the cells found in the cache, then once per
        finished cell (in this process as each cell finishes; from workers
        as their batches return).  If it raises, the sweep stops; finished
        cells stay in the cache.
    scheduler : str or dask.distributed.Client, optional
        Run the tasks on this Dask cluster (address like ``"tcp://host:8786"``).
    config : SweepConfig, optional
        Hyper-parameters of the baselines.
    only_cached : bool
        Compute nothing: return the rows of the cells already in the cache
        (needs ``cache_dir``), e.g. to show what a stopped sweep finished.
    metrics : list of str, optional
        The metrics to report (default: all of :data:`METRICS`); the others are
        NaN.  Asking only for kernel metrics (``("tv_error",)``) plans and
        learns nothing, so such a sweep costs one estimate per cell; the
        values are the same as in a full sweep.

    Returns
    -------
    pandas.DataFrame
        Columns :data:`ROW_COLUMNS`, one row per ``(method, setting, n, run)``,
        sorted in that order (methods in the order given).  ``attrs["tasks"]``
        says how the missing cells ran: ``backend``, ``workers``, ``tasks``,
        ``groups``, ``task_seconds`` (computing inside the tasks) and
        ``wall_seconds`` (from building the context to the last row).
    """
    world = resolve_world(env, env_params)
    methods = check_methods(methods)
    sizes = check_sizes(sample_sizes)
    settings = check_settings(setting)
    runs = check_cells(len(methods), len(settings), len(sizes), runs)
    radius = check_sweep_radius(radius)
    seed = checks.check_seed(seed, "seed")
    n_jobs = _check_n_jobs(n_jobs)
    cache_dir = checks.check_path(cache_dir, "cache_dir")
    progress = checks.check_callable(progress, "progress")
    scheduler = check_scheduler(scheduler)
    config = SweepConfig() if config is None else config
    if not isinstance(config, SweepConfig):
        raise ValueError(
            f"config must be an experiments.SweepConfig, got {type(config).__name__}")
    metrics = check_metrics(metrics)
    cache = CellCache(cache_dir) if cache_dir is not None else None

    cells = [(m, s, n, r) for m in methods for s in settings for n in sizes for r in range(runs)]
    descriptors = {
        c: {**world.descriptor(), "method": c[0], "setting": c[1], "radius": radius,
            "n": c[2], "run": c[3], "seed": seed, "method_params": config.method_params(c[0])}
        for c in cells
    }
    if metrics != METRICS:  # a cell reporting fewer metrics is another cache entry
        for d in descriptors.values():
            d["metrics"] = list(metrics)
    keys = {}
    if cache is not None:
        fingerprint = source_fingerprint()
        keys = {c: cell_key(d, fingerprint) for c, d in descriptors.items()}
    store = _CellStore(cache, keys, descriptors)
    rows = store.load_all(cells)
    total = len(cells)
    if only_cached:
        if cache is None:
            raise ValueError("only_cached needs a cache_dir to read the finished cells from")
        return _frame([rows[c] for c in cells if c in rows])
    if progress is not None:
        progress(len(rows), total)

    log = {"backend": "cache", "workers": 0, **TaskStats().as_dict(), "wall_seconds": 0.0}

    def compute(missing) -> Iterator[dict]:
        t0 = time.perf_counter()
        with single_threaded_blas():  # small solves: threaded BLAS only adds contention
            ctx = build_context(world.env, world.params, radius, seed, config, world.env_id,
                                {(m, s) for m, s, _, _ in missing}, metrics, world.given)
        tasks = TaskQueue(_groups(missing))
        if scheduler is not None:
            backend, results = "dask", _execute_dask(ctx, tasks, scheduler)
        else:
            workers = worker_count(n_jobs, len(tasks))
            backend, results = (("sequential", _execute_sequential(ctx, tasks)) if workers == 1 else
                                ("joblib", _execute_joblib(ctx, tasks, workers)))
        try:
            yield from results
        finally:
            results.close()
            log.update(backend=backend, workers=tasks.workers, **tasks.stats.as_dict())
            log["wall_seconds"] += time.perf_counter() - t0

    try:
        for row in store.fill(cells, rows, compute):
            c = (row["method"], row["setting"], row["n"], row["run"])
            rows[c] = row
            if progress is not None:
                progress(len(rows), total)
    finally:
        store.release()
    frame = _frame([rows[c] for c in cells])
    frame.attrs["tasks"] = log
    return frame


def world_counts(world: World, n: int, run: int, seed: int):
    """The ``(S, A, S)`` counts of the target sample that cell ``(n, run)`` of a sweep on ``world`` draws."""
    from ibe_core import sampling
    from ibe_core.experiments.cells import EnvContext, target_sample

    prob = world.problem
    ctx = EnvContext(world.env, world.env_id, prob, 0.0, seed, SweepConfig())
    return sampling.counts_from_transitions(target_sample(ctx, n, run), prob.n_states, prob.n_actions)


def cell_counts(env, n: int, run: int, seed: int = 0, env_params: Mapping | None = None):
    """The target sample a sweep's cell ``(env, n, run)`` draws, as ``(S, A, S)`` counts.

    Every method of that cell sees these counts, in any sweep with the same
    ``seed`` and ``env_params``, whatever else the sweep runs.  ``env`` is a
    name or a ``ShiftProblem``, as in :func:`sweep`.
    """
    world = resolve_world(env, env_params)
    n = check_sizes([n])[0]
    run = checks.check_int(run, "run", 0, MAX_SWEEP_CELLS - 1)  # a sweep never has more runs than cells
    return world_counts(world, n, run, checks.check_seed(seed))


_INT_COLUMNS = ("n", "run", "seed")
_TEXT_COLUMNS = ("env", "method", "setting")


def _frame(rows: list[dict]) -> pd.DataFrame:
    """The rows as a frame of :data:`ROW_COLUMNS`: text, int64 and float64 columns."""
    if not rows:
        return _frame_of_records(rows)
    # column by column: a few times faster than from records (a sweep of a few cells is mostly this)
    data = {}
    for col in ROW_COLUMNS:
        values = [row[col] for row in rows]
        data[col] = values if col in _TEXT_COLUMNS else np.array(
            values, dtype=np.int64 if col in _INT_COLUMNS else np.float64)
    return pd.DataFrame(data, columns=list(ROW_COLUMNS))


def _frame_of_records(rows: list[dict]) -> pd.DataFrame:
    """:func:`_frame` the simple way (its twin in the tests, and the empty frame)."""
    df = pd.DataFrame(rows, columns=list(ROW_COLUMNS))
    for col in ("n", "run", "seed"):
        df[col] = df[col].astype("int64")
    for col in ROW_COLUMNS:
        if col not in ("env", "method", "setting", "n", "run", "seed"):
            df[col] = df[col].astype("float64")
    return df.reset_index(drop=True)
