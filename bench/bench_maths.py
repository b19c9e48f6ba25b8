"""How fast the "see the mathematics" figures answer on Taxi (called by bench_app.py, or run alone).

Run: ``python bench/bench_maths.py [--env taxi] [--moves 4]``.

AppTest reruns after one control moves (a value not seen before, so nothing
comes from the cache), for each new figure: the ternary plot (a corner
changes), the adversary (the state changes), the Planning page (the
iteration changes; then the radius, which re-traces).  The price-of-robustness
curve is timed at the service level, first time, six estimators and both DRO
baselines over 21 radii, against the estimates it starts from (cached in
the app), and against one ``planning.solve`` measured in the same run.
Targets: each rerun under 1 s; the curve under 3 s.
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from streamlit.testing.v1 import AppTest  # noqa: E402

from ibe_core import planning, service  # noqa: E402
from ibe_core.service import maths as views  # noqa: E402


def _timed(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def _line(name: str, times: list[float]) -> str:
    return (f"{name:<46s} median {1e3 * statistics.median(times):7.1f} ms   max {1e3 * max(times):7.1f}"
            f"   ({len(times)} moves)")


def _moves(at: AppTest, kind: str, key: str, values) -> list[float]:
    out = []
    for v in values:
        out.append(_timed(lambda v=v: getattr(at, kind)(key=key).set_value(v).run()))
        assert not at.exception, at.exception
    return out


def report(env: str = "taxi", moves: int = 4) -> None:
    """Print the rerun times of the new figures and the price-of-robustness timing."""
    at = AppTest.from_file(str(ROOT / "app.py"), default_timeout=300)
    at.session_state["env"] = env
    at.run()
    params, n, seed = service.default_params(env), at.session_state["n"], at.session_state["seed"]
    print(f"'see the mathematics' figures, {env} (n = {n}, seed {seed}); the machine is shared, timings are noisy")
    at.switch_page("pages/side_information.py").run()
    corners = [j for j in range(3, 3 + moves)]
    print(_line("ternary plot: a corner changes (rerun)", _moves(at, "selectbox", "si_corner_2", corners)))
    print(_line("ternary plot: slack moves (rerun)",
                _moves(at, "radio", "si_mode", ["loosened"]) + _moves(at, "slider", "si_slack",
                                                                       [0.3 + 0.1 * k for k in range(moves)])))
    at.switch_page("pages/robust.py").run()
    steps = list(range(1, moves + 1))
    print(_line("adversary: the state changes (rerun)", _moves(at, "selectbox", "adv_state", steps)))
    at.switch_page("pages/planning.py").run()
    print(_line("planning: the iteration moves (rerun)", _moves(at, "slider", "plan_iter", steps)))
    print(_line("planning: the radius moves, re-trace (rerun)",
                _moves(at, "slider", "plan_radius", [round(0.05 + 0.05 * k, 2) for k in range(moves)])))

    given = service.estimates(env, params, n, seed)
    prob = service.problem(env, params)
    one = statistics.median(_timed(lambda: planning.solve(given["distance"], prob.R, prob.gamma, radius=0.1))
                            for _ in range(5))
    methods = list(service.ESTIMATORS)
    t_train = _timed(lambda: views.robust_policies_over_radii(env, params, n, seed, methods, given=given))
    training = views.robust_policies_over_radii(env, params, n, seed, methods, given=given)
    t_eval = _timed(lambda: views.price_of_robustness(env, params, training, 0.1))
    total = t_train + t_eval
    print(f"{'price of robustness: train 8 x 21 policies':<46s} {1e3 * t_train:7.1f} ms")
    print(f"{'price of robustness: judge them (nominal, R)':<46s} {1e3 * t_eval:7.1f} ms")
    print(f"{'one robust planning.solve (reference)':<46s} {1e3 * one:7.1f} ms  -> curve = {total / one:.0f} solves")
    print(f"target: the curve under 3 s -> {total:.2f} s ({'met' if total < 3 else 'NOT met'})")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="taxi", choices=service.env_names())
    parser.add_argument("--moves", type=int, default=4)
    args = parser.parse_args()
    report(args.env, args.moves)
