"""Headless reproduction of the paper's figures: ``python -m ibe_core ...``.

Commands
--------
``reproduce --figure N``
    Runs the sweep behind figure N of the paper (2, 3, 4, 7, 8, 9, 10) or the
    FIM-trace program (11) and writes ``figN.csv`` (one row per cell),
    ``figN_summary.csv`` (mean and 95 % t-interval per method and n) and
    ``figN.html`` (interactive plotly figure) into ``--out``.
``reproduce --figure STUDY``
    A study the paper does not run (``misspec``, ``iwfqi-source``, ``ties``,
    ``uncertainty``; :mod:`ibe_core.experiments.studies`), the same three
    kinds of file named after it (``misspec.csv`` ...); ``--grid`` sets its
    own axis.  ``selection`` writes how often the held-out choice of side
    information is the best one by true TV.
``sweep``
    Any grid: environments x methods x settings x sizes x runs, same outputs
    (``sweep.csv``, ``sweep_summary.csv``, and ``sweep.html`` if ``--metric``).
``methods``
    Lists the method names with their display names.
``fidelity [--quick]``
    Runs the sweeps behind every claim of the paper and writes the claims
    doc (``docs/fidelity.md``; ``--quick``: ``docs/fidelity_quick.md``,
    :mod:`ibe_core.experiments.fidelity`).

Finished cells are cached (``--cache``, default ``.ibe_cache``), so a
repeated command reloads at once and an interrupted one resumes.  Bad
arguments print one line ``error: ...`` and exit with status 2.
"""
from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import pandas as pd

from ibe_core import envs
from ibe_core._ties import TIES
from ibe_core.experiments import (
    DEFAULT_RADIUS,
    DEFAULT_RUNS,
    DEFAULT_SIZES,
    FIGURES,
    FIM_SIZES,
    KERNEL_METRICS,
    METRICS,
    REGISTRY,
    SETTINGS,
    SweepConfig,
    fim_rows,
    studies,
    summarize,
    sweep,
)
from ibe_core.experiments.cells import SAMPLING
from ibe_core.experiments.figures import STUDIES

DEFAULT_CACHE = ".ibe_cache"


class CLIError(ValueError):
    """A bad command line (reported as ``error: ...``, exit status 2)."""


# --------------------------------------------------------------------------- progress bar


class ProgressBar:
    """``progress(done, total)`` callback drawing a one-line bar on a text stream.

    Parameters
    ----------
    label : str
    stream : file-like, default ``sys.stderr``
    width : int
        Characters of the bar itself.
    """

    def __init__(self, label: str, stream=None, width: int = 30) -> None:
        self.label = label
        self.stream = sys.stderr if stream is None else stream
        self.width = width
        self._start = time.perf_counter()
        self._last = -1.0
        self._first_done: int | None = None

    def __call__(self, done: int, total: int) -> None:
        now = time.perf_counter()
        if self._first_done is None:
            self._first_done = done  # cached cells arrive at once; do not count them in the rate
        if done < total and now - self._last < 0.2:
            return
        self._last = now
        frac = done / total if total else 1.0
        filled = round(frac * self.width)
        elapsed = now - self._start
        fresh = done - self._first_done
        eta = ""
        if 0 < fresh and done < total:
            eta = f" eta {elapsed / fresh * (total - done):.0f}s"
        line = f"\r{self.label} [{'#' * filled}{'.' * (self.width - filled)}] {done}/{total} cells {elapsed:.0f}s{eta}"
        self.stream.write(line.ljust(len(line) + 8))
        if done >= total:
            self.stream.write("\n")
        self.stream.flush()


# --------------------------------------------------------------------------- argument parsing


def _int_list(text: str) -> list[int]:
    try:
        values = [int(v) for v in text.replace(",", " ").split()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a list of integers (e.g. 10,100,1000)") from None
    if not values:
        raise argparse.ArgumentTypeError("give at least one integer")
    return values


def _name_list(text: str) -> list[str]:
    names = [v for v in text.replace(",", " ").split() if v]
    if not names:
        raise argparse.ArgumentTypeError(f"{text!r} names nothing; give at least one name (comma-separated)")
    return names


def _param(text: str) -> tuple[str, object]:
    key, sep, raw = text.partition("=")
    if not sep or not key:
        raise argparse.ArgumentTypeError(f"{text!r} is not KEY=VALUE (e.g. r_t=0.9)")
    try:
        value = json.loads(raw)
    except ValueError:
        value = raw
    return key.strip(), value


#: Ids of ``reproduce --figure`` beyond the figures and studies: the side-information selection study.
SELECTION = "selection"
FIGURE_IDS = (*FIGURES, *STUDIES, SELECTION)


def _figure_arg(text: str) -> int | str:
    """``--figure``: a number (``"3"`` -> 3) or a study name, left to argparse's choice check."""
    text = text.strip()
    return int(text) if text.isdigit() else text


def _grid_list(text: str) -> list:
    """``--grid``: numbers (factors, radii, source sizes) or names (tie rules), comma- or space-separated."""
    values = []
    for v in text.replace(",", " ").split():
        try:
            values.append(json.loads(v))
        except ValueError:
            values.append(v)
    if not values:
        raise argparse.ArgumentTypeError(f"{text!r} names nothing; give at least one value (comma-separated)")
    return values


def _flatten(lists) -> list:
    return [v for chunk in (lists or []) for v in chunk]


def _add_run_options(p: argparse.ArgumentParser, runs_default: int = DEFAULT_RUNS) -> None:
    g = p.add_argument_group("grid")
    g.add_argument("--sizes", type=_int_list, nargs="+", metavar="N",
                   help="sample sizes n (numbers of target transitions), space- or comma-separated; "
                        f"default: {','.join(map(str, DEFAULT_SIZES))}")
    g.add_argument("--runs", type=int, default=runs_default, metavar="K",
                   help=f"independent runs per sample size (default {runs_default})")
    g.add_argument("--radius", type=float, default=DEFAULT_RADIUS, metavar="R",
                   help=f"TV radius of the robust setting and of robust performance (default {DEFAULT_RADIUS})")
    g.add_argument("--seed", type=int, default=0, help="base seed; each cell derives its own (default 0)")
    g.add_argument("--sampling", choices=SAMPLING, default="total",
                   help="n transitions in all with uniform pairs (default), or n for every pair (per-pair)")
    g.add_argument("--ties", choices=TIES, default="first",
                   help="tie rule of greedy policies: first (default) or random (each cell its own stream)")
    g.add_argument("--param", type=_param, action="append", default=[], metavar="KEY=VALUE",
                   help="environment parameter passed to envs.make, repeatable (e.g. --param r_t=0.9); "
                        "values are read as JSON when possible")
    x = p.add_argument_group("execution")
    x.add_argument("--out", default="out", metavar="DIR", help="output directory (default ./out)")
    x.add_argument("--jobs", type=int, default=-1, metavar="N",
                   help="worker processes (joblib); 1 runs in this process, -1 uses all cores (default)")
    x.add_argument("--scheduler", metavar="ADDRESS",
                   help="run on a Dask cluster instead, e.g. tcp://127.0.0.1:8786")
    x.add_argument("--cache", default=DEFAULT_CACHE, metavar="DIR",
                   help=f"per-cell cache directory (default {DEFAULT_CACHE}); finished cells are reused")
    x.add_argument("--no-cache", action="store_true", help="do not read or write the cache")
    x.add_argument("--quiet", action="store_true", help="no progress bar")


def build_parser() -> argparse.ArgumentParser:
    figures = ", ".join(f"{k}" for k in FIGURES)
    parser = argparse.ArgumentParser(
        prog="python -m ibe_core",
        description="Reproduce the experiments of 'Robust Policy Adaptation in MDPs under Environmental "
                    "Shift' headless: sweeps of estimators and baselines over sample sizes and runs, "
                    "written as tidy CSV and interactive HTML figures.",
        epilog="examples:\n"
               "  python -m ibe_core reproduce --figure 3\n"
               "  python -m ibe_core reproduce --figure 2 --env taxi --runs 5 --sizes 10,100,1000\n"
               "  python -m ibe_core sweep --env frozen_lake --methods vanilla,density_local,fqi "
               "--setting both --metric performance\n"
               "  python -m ibe_core reproduce --figure 8 --scheduler tcp://127.0.0.1:8786",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    rep = sub.add_parser(
        "reproduce", help="reproduce one figure of the paper, or run a study beyond it",
        description="Run the sweep behind one figure of the paper and write figN.csv (one row per "
                    "cell), figN_summary.csv (means and 95 % t-intervals) and figN.html into --out "
                    "(a study: STUDY.csv, STUDY_summary.csv, STUDY.html). "
                    "Finished cells are cached, so a rerun reloads and an interrupted run resumes.\n\n"
                    + "\n".join(f"  {k:>2}: {s.caption}" for k, s in FIGURES.items())
                    + "\n\nStudies beyond the paper (sizes default to "
                    + ",".join(map(str, studies.DEFAULT_SIZES)) + "):\n"
                    + "\n".join(f"  {k}: {s.caption}" for k, s in STUDIES.items())
                    + f"\n  {SELECTION}: how often the held-out log-likelihood picks the best side information by "
                      "true TV (default: the toy-text worlds, sizes 50,200,1000,5000)",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    rep.add_argument("--figure", type=_figure_arg, required=True, choices=FIGURE_IDS, metavar="N|STUDY",
                     help=f"figure number, one of {figures}; or a study beyond the paper: "
                          f"{', '.join(STUDIES)}, {SELECTION}")
    rep.add_argument("--grid", type=_grid_list, nargs="+", metavar="VALUES",
                     help="a study's own axis: misspec factors (e.g. 0.5,1,2), iwfqi-source source transitions "
                          "per pair (1,3,10), ties rules (first,random), uncertainty radii (0,0.05,0.1); "
                          "default: " + "; ".join(f"{k} {','.join(map(str, v))}" for k, v in studies.GRIDS.items()))
    rep.add_argument("--env", type=_name_list, nargs="+", metavar="ENV",
                     help="environments (default: the figure's own); one of " + ", ".join(envs.names()))
    rep.add_argument("--methods", type=_name_list, nargs="+", metavar="M",
                     help="methods to draw (default: the figure's own); the reference lines are always run")
    _add_run_options(rep)

    sw = sub.add_parser(
        "sweep", help="run an arbitrary grid",
        description="Run environments x methods x settings x sample sizes x runs and write "
                    "sweep.csv, sweep_summary.csv and, with --metric, sweep.html.",
    )
    sw.add_argument("--env", type=_name_list, nargs="+", required=True, metavar="ENV",
                    help="environments: " + ", ".join(envs.names()))
    sw.add_argument("--methods", type=_name_list, nargs="+", metavar="M",
                    help="methods (default: all); see 'python -m ibe_core methods'")
    sw.add_argument("--setting", choices=(*SETTINGS, "both"), default="nonrobust",
                    help="plan with radius 0 (nonrobust), with --radius (robust), or both (default nonrobust)")
    sw.add_argument("--metric", choices=("tv_error", "max_tv", "performance", "robust_performance",
                                         "eval_error", "eval_bound", "seconds"),
                    help="also draw this column against n into sweep.html")
    sw.add_argument("--name", default="sweep", help="file name stem of the outputs (default 'sweep')")
    _add_run_options(sw)

    sub.add_parser("methods", help="list the method names and what they are")
    warm = sub.add_parser("warm", help="compile the numeric kernels now (numba), so no first call waits",
                          description="Compile (or load) every numba kernel of the library now and keep the "
                                      "machine code in numba's disk cache; later processes load it in about "
                                      "a second.  NUMBA_CACHE_DIR chooses where the cache goes.")
    warm.add_argument("--quiet", action="store_true", help="print nothing but errors")
    fid = sub.add_parser("fidelity", help="run the sweeps behind every claim of the paper and write the fidelity doc",
                         description="Run the sweeps the claims table needs (cached), evaluate each claim of "
                                     "the paper as code and write DIR/fidelity.md (--quick: the small grid, "
                                     "DIR/fidelity_quick.md).")
    fid.add_argument("--quick", action="store_true", help="reduced sizes and runs (under a minute of one core)")
    fid.add_argument("--out", default="docs", metavar="DIR", help="directory of the doc (default docs/)")
    fid.add_argument("--jobs", type=int, default=1, metavar="N",
                     help="worker processes (default 1; the rows do not depend on it)")
    fid.add_argument("--cache", default=DEFAULT_CACHE, metavar="DIR",
                     help=f"per-cell cache directory (default {DEFAULT_CACHE})")
    fid.add_argument("--no-cache", action="store_true", help="do not read or write the cache")
    fid.add_argument("--quiet", action="store_true", help="no progress lines")
    app = sub.add_parser("app", help="start the dashboard (streamlit run app.py)",
                         description="Start the Streamlit dashboard of the source checkout.")
    app.add_argument("--port", type=int, default=8501, help="port to serve on (default 8501)")
    app.add_argument("--dry-run", action="store_true", help="print the streamlit command instead of running it")
    return parser


def _app(args) -> int:
    """Run ``streamlit run app.py`` from the checkout this package lives in."""
    import subprocess

    script = Path(__file__).resolve().parents[1] / "app.py"
    if not script.is_file():
        raise CLIError(f"no app.py beside the ibe_core package ({script.parent}); the dashboard runs from the "
                       "source checkout: install it with 'pip install -e .'")
    command = [sys.executable, "-m", "streamlit", "run", str(script), "--server.port", str(args.port)]
    if args.dry_run:
        print(" ".join(command))
        return 0
    return subprocess.call(command)


# --------------------------------------------------------------------------- commands


def _check_envs(names) -> list[str]:
    allowed = envs.names()
    for e in names:
        if e not in allowed:
            raise CLIError(f"unknown environment {e!r}; allowed: {', '.join(allowed)}")
    return list(dict.fromkeys(names))


def _check_stem(name: str) -> str:
    """``--name``: one plain file name, so every output stays inside ``--out``."""
    if not name or name in (".", "..") or "/" in name or (os.altsep and os.altsep in name) or os.sep in name:
        raise CLIError(f"--name {name!r} must be a plain file name (no '/', not '.' or '..'); "
                       "the outputs go into --out")
    return name


def _check_writable_dir(text: str, flag: str) -> Path:
    """Check, before any work is done, that files can be written into the directory ``text``.

    Directories created for the probe are removed again: a command refused later
    leaves nothing behind.
    """
    if not text.strip():
        raise CLIError(f"{flag} is empty; give a directory")
    path = Path(text)
    if path.exists() and not path.is_dir():
        raise CLIError(f"{flag} {text!r} exists and is not a directory")
    created = [p for p in (path, *path.parents) if not p.exists()]
    try:
        path.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=path):
            pass
    except OSError as exc:
        raise CLIError(f"{flag} {text!r} cannot be written ({exc.strerror or exc}); give a writable directory") \
            from None
    finally:
        for p in created:  # deepest first
            with contextlib.suppress(OSError):
                p.rmdir()
    return path


def _check_paths(args) -> None:
    if getattr(args, "name", None) is not None:
        _check_stem(args.name)
    if not args.no_cache and not args.cache.strip():
        raise CLIError("--cache is empty; give a directory, or --no-cache")
    _check_writable_dir(args.out, "--out")


def _run_grid(args, env_names, methods, settings, label: str, metrics=METRICS) -> pd.DataFrame:
    sizes = _flatten(args.sizes) or list(DEFAULT_SIZES)
    cache = None if args.no_cache else args.cache
    frames = []
    for env in env_names:
        bar = None if args.quiet else ProgressBar(f"{label} {env}")
        frames.append(sweep(env, methods, sample_sizes=sizes, runs=args.runs, setting=list(settings),
                            radius=args.radius, seed=args.seed, n_jobs=args.jobs,
                            env_params=dict(args.param) or None, cache_dir=cache, progress=bar,
                            scheduler=args.scheduler, config=SweepConfig(ties=args.ties, sampling=args.sampling),
                            metrics=metrics))
    return pd.concat(frames, ignore_index=True)


def _write(out: Path, stem: str, rows: pd.DataFrame, figs: dict, summary: pd.DataFrame | None = None) -> list[Path]:
    """Write ``stem.csv``, ``stem_summary.csv`` (sweeps, or ``summary`` if given) and one HTML file per figure.

    ``figs`` maps a file stem to a plotly figure.
    """
    out.mkdir(parents=True, exist_ok=True)
    paths = [out / f"{stem}.csv"]
    rows.to_csv(paths[0], index=False)
    if summary is None and "method" in rows.columns:
        summary = summarize(rows)
    if summary is not None:
        paths.append(out / f"{stem}_summary.csv")
        summary.to_csv(paths[-1], index=False)
    for name, fig in figs.items():
        paths.append(out / f"{name}.html")
        # self-contained: the page must open without network access
        fig.write_html(paths[-1], include_plotlyjs=True, full_html=True)
    return paths


def _per_env_figures(spec, rows, env_names, methods, stem: str, title: str) -> dict:
    """One figure per environment: ``stem`` for the first, ``stem_<env>`` for the others."""
    from ibe_core.figures import figure_for

    return {(stem if i == 0 else f"{stem}_{e}"): figure_for(spec, rows[rows["env"] == e], methods=methods,
                                                             title=f"{title} — {envs.title(e)}")
            for i, e in enumerate(env_names)}


def _study(args, spec) -> list[Path]:
    """``reproduce --figure STUDY``: the study's rows, their summary and its figures."""
    from ibe_core.figures import figure_for

    env_names = _check_envs(_flatten(args.env)) if args.env else list(spec.default_envs)
    methods = list(dict.fromkeys(_flatten(args.methods))) or None
    sizes = _flatten(args.sizes) or list(studies.DEFAULT_SIZES)
    grid = _flatten(args.grid) or None
    cache = None if args.no_cache else args.cache
    config = SweepConfig(ties=args.ties, sampling=args.sampling)
    frames = []
    for env in env_names:
        bar = None if args.quiet else ProgressBar(f"{spec.number} {env}")
        frames.append(studies.study_rows(spec.number, env, methods, sizes, args.runs, seed=args.seed,
                                         radius=args.radius, env_params=dict(args.param) or None, grid=grid,
                                         cache_dir=cache, progress=bar, n_jobs=args.jobs, config=config))
    rows = pd.concat(frames, ignore_index=True)
    stem, title = str(spec.number), f"{spec.label}: {spec.title}"
    shown = None if methods is None else [m for m in methods if m not in spec.references]
    if spec.number == "iwfqi-source":  # one panel per environment
        figs = {stem: figure_for(spec, rows, methods=shown, title=title)}
    else:
        figs = _per_env_figures(spec, rows, env_names, shown, stem, title)
    paths = _write(Path(args.out), stem, rows, figs, summary=studies.summarize_study(rows, spec.number))
    if spec.number == "ties":
        paths.append(Path(args.out) / "ties_conclusions.csv")
        studies.ties_conclusions(rows).to_csv(paths[-1], index=False)
    return paths


def _selection(args) -> list[Path]:
    """``reproduce --figure selection``: how often the held-out choice is the best candidate by true TV."""
    from ibe_core.experiments import selection
    from ibe_core.figures.curves import selection_figure

    env_names = _check_envs(_flatten(args.env)) if args.env else list(selection.DEFAULT_ENVS)
    sizes = _flatten(args.sizes) or list(selection.DEFAULT_SIZES)
    frames = []
    for env in env_names:
        bar = None if args.quiet else ProgressBar(f"selection {env}")
        frames.append(selection.study_frame(env, sizes, args.runs, seed=args.seed,
                                            env_params=dict(args.param) or None, progress=bar))
    rows = pd.concat(frames, ignore_index=True)
    summary = selection.hit_rates(rows)
    fig = selection_figure(summary, title="Side information chosen by held-out log-likelihood")
    return _write(Path(args.out), SELECTION, rows, {SELECTION: fig}, summary=summary)


def _reproduce(args) -> list[Path]:
    from ibe_core.figures import figure_for

    if args.grid and args.figure not in STUDIES:
        raise CLIError(f"--grid sets a study's own axis; figure {args.figure} has none "
                       f"(studies: {', '.join(STUDIES)})")
    if args.figure == SELECTION:
        return _selection(args)
    if args.figure in STUDIES:
        return _study(args, STUDIES[args.figure])
    spec = FIGURES[args.figure]
    out = Path(args.out)
    stem = f"fig{spec.number}"
    title = f"Figure {spec.number}: {spec.caption}"
    if not spec.is_sweep:
        sizes = _flatten(args.sizes) or list(FIM_SIZES)
        if any(n < 1 for n in sizes):
            raise CLIError("--sizes for figure 11 must be integers >= 1")
        rows = fim_rows(sizes)
        return _write(out, stem, rows, {stem: figure_for(spec, rows, title=title)})
    env_names = _check_envs(_flatten(args.env)) if args.env else list(spec.envs)
    methods = list(spec.methods)
    if args.methods:
        methods = list(dict.fromkeys([*_flatten(args.methods), *spec.references]))
    # Fig. 2 draws the kernels' error only: its cells plan and learn nothing (the same numbers, far faster)
    metrics = KERNEL_METRICS if spec.metric in KERNEL_METRICS else METRICS
    rows = _run_grid(args, env_names, methods, (spec.setting,), stem, metrics)
    if spec.metric == "bound":
        # one file per environment (each figure has a panel per method)
        figs = _per_env_figures(spec, rows, env_names, methods, stem, title)
    else:
        figs = {stem: figure_for(spec, rows, methods=methods, envs=env_names, title=title)}
    return _write(out, stem, rows, figs)


def _sweep(args) -> list[Path]:
    env_names = _check_envs(_flatten(args.env))
    methods = _flatten(args.methods) or None
    settings = SETTINGS if args.setting == "both" else (args.setting,)
    rows = _run_grid(args, env_names, methods, settings, args.name)
    figs = {}
    if args.metric is not None:
        from ibe_core.figures.curves import curves_figure

        setting = settings[-1] if args.metric == "robust_performance" else settings[0]
        figs[args.name] = curves_figure(rows, args.metric, envs=env_names, setting=setting,
                                        title=f"{args.metric} ({setting} setting)")
    return _write(Path(args.out), args.name, rows, figs)


def _fidelity(args) -> int:
    from ibe_core.experiments import fidelity

    if not args.no_cache and not args.cache.strip():
        raise CLIError("--cache is empty; give a directory, or --no-cache")
    out = _check_writable_dir(args.out, "--out")
    say = None if args.quiet else (lambda text: print(f"fidelity: {text}", file=sys.stderr, flush=True))
    path = fidelity.generate(quick=args.quick, out_dir=out, n_jobs=args.jobs,
                             cache_dir=None if args.no_cache else args.cache, progress=say)
    print(os.fspath(path))
    return 0


def _warm(args) -> int:
    from ibe_core import _numba

    if _numba.disabled():
        print("warm: IBE_LAB_NO_JIT is set: the compiled paths are off, nothing to compile", file=sys.stderr)
        return 0
    where = _numba.cache_location()
    if where is None:
        print(f"warm: no writable place for numba's cache ({_numba.cache_advice()}); the kernels compile, but "
              "only for this process", file=sys.stderr)
    say = None if args.quiet else (lambda name, sec: print(f"warm: {name} ready in {sec:.1f} s", file=sys.stderr))
    _numba.warm_all(report=say)
    if where is not None and not args.quiet:
        print(f"warm: compiled code cached in {where}", file=sys.stderr)
    return 0 if where is not None else 1


def _methods() -> None:
    for name, info in REGISTRY.items():
        print(f"{name:<18} {info.label:<26} {info.kind}")


def main(argv=None) -> int:
    """Entry point; returns the exit status (0 ok, 2 bad arguments, 130 interrupted)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        if args.command == "methods":
            _methods()
            return 0
        if args.command == "warm":
            return _warm(args)
        if args.command == "app":
            return _app(args)
        if args.command == "fidelity":
            return _fidelity(args)
        _check_paths(args)
        if args.scheduler is not None and args.jobs != -1:
            print("note: --jobs is ignored with --scheduler", file=sys.stderr)
        paths = _reproduce(args) if args.command == "reproduce" else _sweep(args)
    except ValueError as exc:  # bad values found by the library: one clear line, no traceback
        print(f"{parser.prog} {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("\ninterrupted; finished cells are in the cache and a rerun resumes", file=sys.stderr)
        return 130
    for p in paths:
        print(os.fspath(p))
    return 0
