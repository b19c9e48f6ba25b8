"""How fast the dashboard answers: AppTest reruns of the Robust page on Taxi.

Run: ``python bench/bench_app.py [--env taxi] [--moves 8]``.

Each slider move goes to a value not seen before, so nothing comes from the
cache; the rerun time is the whole script run (sidebar, page, figures)
inside AppTest, i.e. the server-side compute of a real slider move.  The
service calls behind a move are also timed on their own, outside Streamlit.
Target (issue): under 0.3 s per radius move on Taxi.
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

from ibe_core import service  # noqa: E402


def _timed(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def _summary(name: str, times: list[float]) -> str:
    return (f"{name:<44s} median {1e3 * statistics.median(times):7.1f} ms   "
            f"min {1e3 * min(times):7.1f}   max {1e3 * max(times):7.1f}   ({len(times)} moves)")


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="taxi", choices=service.env_names())
    parser.add_argument("--moves", type=int, default=8)
    parser.add_argument("--n", type=int, default=None, help="sample budget (default: the app's)")
    parser.add_argument("--seed", type=int, default=None, help="sampling seed (default: the app's)")
    args = parser.parse_args(argv)

    at = AppTest.from_file(str(ROOT / "app.py"), default_timeout=300)
    at.session_state["env"] = args.env
    for key in ("n", "seed"):
        if getattr(args, key) is not None:
            at.session_state[key] = getattr(args, key)
    first = _timed(at.run)
    robust_first = _timed(lambda: at.switch_page("pages/robust.py").run())
    assert not at.exception, at.exception
    params, n, seed = service.default_params(args.env), at.session_state["n"], at.session_state["seed"]

    eval_values = [round(0.11 + 0.02 * k, 2) for k in range(args.moves)]
    eval_moves = []
    for r in eval_values:
        eval_moves.append(_timed(lambda r=r: at.slider(key="robust_eval_radius").set_value(r).run()))
        assert not at.exception and not at.error, (at.exception, [e.value for e in at.error])
    train_moves = []
    for r in eval_values:
        train_moves.append(_timed(lambda r=r: at.slider(key="robust_train_radius").set_value(r).run()))
        assert not at.exception and not at.error
    # The training moves ran with R fixed at its last value, so these pairs (R', R) are cached.
    cached = [_timed(lambda r=r: at.slider(key="robust_train_radius").set_value(r).run()) for r in eval_values[:3]]
    back = _timed(lambda: at.switch_page("pages/policy.py").run())
    again = _timed(lambda: at.switch_page("pages/robust.py").run())

    t_est = _timed(lambda: service.estimates(args.env, params, n, seed))
    given = service.estimates(args.env, params, n, seed)
    training = service.robust_training(args.env, params, n, seed, 0.1, given=given)
    service_eval = [_timed(lambda r=r: service.robust_evaluation(args.env, params, training, r)) for r in eval_values]
    service_train = [_timed(lambda r=r: service.robust_training(args.env, params, n, seed, r, given=given))
                     for r in eval_values]

    print(f"IBE Lab dashboard, {args.env} (n = {n}, seed {seed}), AppTest reruns")
    print(f"{'first run (Environment page)':<44s} {1e3 * first:7.1f} ms")
    print(f"{'first visit of the Robust page':<44s} {1e3 * robust_first:7.1f} ms")
    print(_summary("evaluation radius R move (rerun)", eval_moves))
    print(_summary("training radius R' move (rerun)", train_moves))
    print(_summary("move back to a seen value (cached rerun)", cached))
    print(f"{'switch to Policy page (first visit)':<44s} {1e3 * back:7.1f} ms")
    print(f"{'return to Robust page (cached)':<44s} {1e3 * again:7.1f} ms")
    print(f"{'service: the six estimates (once per n, seed)':<44s} {1e3 * t_est:7.1f} ms")
    print(_summary("service: robust_training on given estimates", service_train))
    print(_summary("service: robust_evaluation", service_eval))
    worst = max(statistics.median(eval_moves), statistics.median(train_moves))
    print(f"target: a radius move under 300 ms -> median of the slower slider {1e3 * worst:.1f} ms "
          f"({'met' if worst < 0.3 else 'NOT met'})")


if __name__ == "__main__":
    main()
