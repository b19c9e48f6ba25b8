"""How fast the dashboard answers: first visits of every page on every environment, and radius moves.

Run: ``python bench/bench_app.py [--envs taxi pendulum] [--pages robust policy] [--moves 6] [--markdown]``.

A *first visit* is a fresh AppTest session opening the page as its first
run with every Streamlit cache and the server's cell cache emptied, i.e. what
a new visitor waits for on a freshly started server (the server-side compute;
the browser adds about a second of rendering).  A *radius move* is a rerun
of the Robust page after its evaluation radius moved to a value not seen
before.  Each time is reported with its ratio to the reference measured in
the same run: one rerun of the lesson page, which computes nothing (so the
ratio says how much of a visit is the page's own work, whatever the load of
the machine).  Targets: Estimation on Taxi under 2 s, every other first
visit under 1 s, a radius move under 0.3 s.  On Taxi the Robust page's newer
controls are timed too (:func:`robust_controls`).
"""
from __future__ import annotations

import argparse
import shutil
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import streamlit as st  # noqa: E402
from streamlit.testing.v1 import AppTest  # noqa: E402

from ibe_core import service  # noqa: E402
from ibe_core.envs import physics  # noqa: E402
from ibe_core.experiments import cells, shared  # noqa: E402
from ui import cache  # noqa: E402

APP = str(ROOT / "app.py")
PAGES = ("environment", "side_information", "estimation", "policy", "planning", "robust", "experiments")


def target(env: str, page: str) -> float:
    return 2.0 if (env, page) == ("taxi", "estimation") else 1.0


def _fresh() -> None:
    shared.clear()  # the work sweeps share in a process (oracle side information, samples): a new server has none
    cells._built.cache_clear()  # (the process's built problems: a physics world is simulated again)
    cells._built_digest.cache_clear()
    physics._simulations.clear()  # (and the process's kept simulations)
    st.cache_data.clear()
    st.cache_resource.clear()
    shutil.rmtree(cache.cell_dir(), ignore_errors=True)
    st.cache_resource.clear()  # a new cell directory for the next visit


def first_visit(env: str, page: str) -> float:
    _fresh()
    at = AppTest.from_file(APP, default_timeout=900)
    at.session_state["env"] = env
    if env != "frozen_lake":
        # What the environment choice in the sidebar does: its own figure on the Experiments page.
        at.session_state["exp_figure"] = service.nearest_figures(env)[0]
    at.switch_page(f"pages/{page}.py")
    t0 = time.perf_counter()
    at.run()
    elapsed = time.perf_counter() - t0
    if at.exception:
        raise RuntimeError(f"{page} on {env}: {at.exception}")
    return elapsed


def lesson_rerun() -> float:
    at = AppTest.from_file(APP, default_timeout=60).run()
    times = []
    for _ in range(3):
        t0 = time.perf_counter()
        at.run()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def radius_moves(env: str, moves: int) -> list[float]:
    _fresh()
    at = AppTest.from_file(APP, default_timeout=900)
    at.session_state["env"] = env
    at.switch_page("pages/robust.py").run()
    times = []
    for k in range(moves):
        t0 = time.perf_counter()
        at.slider(key="robust_eval_radius").set_value(round(0.11 + 0.02 * k, 2)).run()
        times.append(time.perf_counter() - t0)
        if at.exception:
            raise RuntimeError(str(at.exception))
    return times


def _rerun(at: AppTest, act) -> float:
    t0 = time.perf_counter()
    act()
    at.run()
    elapsed = time.perf_counter() - t0
    if at.exception or at.error:  # an error page is fast but is not the figure
        raise RuntimeError(str(at.exception or [e.value for e in at.error]))
    return elapsed


def robust_controls(env: str) -> list[tuple[str, str, float, float]]:
    """The Robust page's newer controls, each a rerun after one change on a page already drawn.

    Set selector (KL, χ², back to TV: cached), data-driven R′ and a new δ, the
    price-of-robustness curve drawn the first time (six estimators and both DROs
    over 21 radii, TV; the page's estimates are cached by then) and a KL line
    added to it; the Policy page with its tied-state marks.  Target: 1 s per new
    figure, 3 s for the TV curve (the KL line has no target: it is reported).
    """
    _fresh()
    at = AppTest.from_file(APP, default_timeout=900)
    at.session_state["env"] = env
    at.switch_page("pages/robust.py").run()
    rows = [
        ("Robust: set → KL (rerun, plans 8 policies)", env,
         _rerun(at, lambda: at.radio(key="robust_uncertainty").set_value("kl")), 1.0),
        ("Robust: set → χ² (rerun, plans 8 policies)", env,
         _rerun(at, lambda: at.radio(key="robust_uncertainty").set_value("chi2")), 1.0),
        ("Robust: set → TV again (rerun, cached)", env,
         _rerun(at, lambda: at.radio(key="robust_uncertainty").set_value("tv")), 0.3),
        ("Robust: data-driven R′ on (rerun)", env,
         _rerun(at, lambda: at.radio(key="robust_radius_mode").set_value("data")), 1.0),
        ("Robust: data-driven δ moves (rerun)", env,
         _rerun(at, lambda: at.select_slider(key="robust_delta").set_value(0.2)), 1.0),
    ]
    at.radio(key="robust_radius_mode").set_value("slider").run()
    rows.append(("Robust: price curve, TV, first time (rerun)", env,
                 _rerun(at, lambda: at.toggle(key="price_show").set_value(True)), 3.0))
    rows.append(("Robust: price curve, evaluation radius moves", env,
                 _rerun(at, lambda: at.slider(key="robust_eval_radius").set_value(0.17)), 1.0))
    rows.append(("Robust: price curve, KL line added (rerun)", env,
                 _rerun(at, lambda: at.multiselect(key="price_sets").set_value(["tv", "kl"])), float("inf")))
    at.switch_page("pages/policy.py").run()
    rows.append(("Policy: estimator changes, tied marks (rerun)", env,
                 _rerun(at, lambda: at.selectbox(key="policy_method").set_value("vanilla")), 1.0))
    return rows


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--envs", nargs="+", default=service.env_names(), choices=service.env_names())
    parser.add_argument("--pages", nargs="+", default=list(PAGES), choices=PAGES)
    parser.add_argument("--moves", type=int, default=6)
    parser.add_argument("--markdown", action="store_true", help="print the table as Markdown")
    args = parser.parse_args(argv)

    reference = lesson_rerun()
    rows = []
    for env in args.envs:
        for page in args.pages:
            t = first_visit(env, page)
            rows.append((f"first visit: {page}", env, t, target(env, page)))
        if args.moves > 0:
            moves = radius_moves(env, args.moves)
            rows.append(("Robust: evaluation radius move (median)", env, statistics.median(moves), 0.3))
        if env == "taxi" and "robust" in args.pages:
            rows += robust_controls(env)

    if args.markdown:
        print(f"Reference: one rerun of the lesson page, {1e3 * reference:.0f} ms.\n")
        print("| what | environment | time (s) | × reference | target (s) | met |")
        print("| --- | --- | ---: | ---: | ---: | --- |")
        for what, env, t, goal in rows:
            met = "—" if goal == float("inf") else ("yes" if t < goal else "no")
            print(f"| {what} | {env} | {t:.2f} | {t / reference:.0f} | {goal:g} | {met} |")
    else:
        print(f"reference: lesson page rerun {1e3 * reference:.1f} ms")
        for what, env, t, goal in rows:
            met = "(no target)" if goal == float("inf") else ("met" if t < goal else "NOT met")
            print(f"{what:<46s} {env:<14s} {t:7.2f} s  x{t / reference:6.0f}  target {goal:g} s  {met}")
    if "taxi" in args.envs:
        from bench_maths import report  # reruns of the newer figures and the price-of-robustness curve, on Taxi

        report("taxi")


if __name__ == "__main__":
    main()
