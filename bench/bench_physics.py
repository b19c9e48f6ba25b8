"""Building the physics environments from gymnasium's dynamics.

Run from the project root::

    python bench/bench_physics.py [--repeats 3]

For every physics environment at its default size: the whole ``envs.make``
(two configurations, every (cell, action) x ``samples`` steps, binning, the
dense kernels and their validation), best of ``--repeats``.  For the two
vectorised families (CartPole through gymnasium's vector environment,
Pendulum through a batched state) the simulation is also timed against the
plain reference -- one ``step`` per start state on gymnasium's single
environment -- measured in the same run on a slice of the start states and
scaled to all of them.  Target: Pendulum at its default size in under 2 s.

Then a fine grid on the sparse path: Pendulum at ``--sparse-bins`` squared
cells (101 x 101 = 10 201 states by default) with ``sparse=True`` -- the
build's time and tracemalloc peak (against the dense kernel such a grid
would need, and per simulated step against the default dense build), moment
and distance IBE at n = 10^5 target samples (against the vanilla MLE on the
same counts), and a plain and a robust (TV 0.1) ``planning.solve`` (robust
against plain).  The compiled kernels are called once on a small problem
first, so no row includes their compilation.
"""
from __future__ import annotations

import argparse
import sys
import time
import tracemalloc
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from ibe_core import envs, estimation, kernels, limits, planning, sampling, side_info  # noqa: E402
from ibe_core.envs import physics, physics_worlds  # noqa: E402


def best_of(repeats: int, fn) -> float:
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times)


def one_by_one(spec, constants, states, actions) -> None:
    """The reference: gymnasium's single environment, one state per ``step``."""
    if spec is physics_worlds.CART_POLE:
        from gymnasium.envs.classic_control.cartpole import CartPoleEnv

        env = CartPoleEnv()
        env.reset(seed=0)
        for s, a in zip(states, actions):
            env.state = np.array(s)
            env.steps_beyond_terminated = None
            env.step(int(a))
    else:
        env = physics_worlds.pendulum_env(constants)
        for s, a in zip(states, actions):
            env.state = np.array(s)
            env.step(np.array([physics_worlds.PENDULUM_FRACTIONS[a] * env.max_torque]))


def timed(fn):
    """``(result, seconds)`` of one call."""
    t = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t


def warm_up() -> None:
    """Call the compiled estimation and planning kernels once on a small sparse problem (compiles them)."""
    prob = envs.make("pendulum_physics", bins_theta=5, bins_theta_dot=5, samples=10, sparse=True)
    counts = sampling.sample_counts(prob.target.P, 100, np.random.default_rng(0))
    for method in ("distance", "moment"):
        estimation.estimate_method(method, counts, prob.source.P, prob.target.P, features=prob.features)
    for radius in (0.0, 0.1):
        planning.solve(prob.target.P, prob.R, prob.gamma, radius=radius)


def sparse_rows(bins: int, default_build: float, n: int = 10**5) -> dict:
    """The fine sparse Pendulum: build (time, peak), estimation at ``n``, plain and robust solves."""
    warm_up()
    kw = {"bins_theta": bins, "bins_theta_dot": bins, "sparse": True}
    tracemalloc.start()
    prob, build = timed(lambda: envs.make("pendulum_physics", **kw))
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    S, A = prob.n_states, prob.n_actions
    Ps, Pt = prob.source.P, prob.target.P
    stored = kernels.kernel_bytes(Ps) + kernels.kernel_bytes(Pt)
    steps = 2 * S * A * physics_worlds.PENDULUM.samples
    default_steps = 2 * 441 * A * physics_worlds.PENDULUM.samples
    per_step = (build / steps) / (default_build / default_steps)
    print(f"\nPendulum {bins} x {bins} sparse: {S} states x {A} actions, {Ps.nnz:,} stored entries per kernel "
          f"(a dense kernel would take {limits.array_bytes(S * A * S)})")
    print(f"  build {build:.2f} s ({steps:,} steps; {per_step:.2f}x the default dense build's time per step), "
          f"tracemalloc peak {peak / 2**20:.0f} MiB = {peak / stored:.1f}x the two kernels' {stored / 2**20:.1f} MiB")
    counts = sampling.sample_counts(Pt, n, np.random.default_rng(0))
    out = {"sparse build": build, "sparse peak MiB": peak / 2**20}
    _, vanilla = timed(lambda: estimation.estimate_method("vanilla", counts, Ps, Pt))
    print(f"  estimation at n = {n:,}: vanilla MLE {vanilla * 1e3:.0f} ms (the reference)")
    for method in ("distance", "moment"):
        info = side_info.oracle(method, Ps, Pt, prob.features)
        _, seconds = timed(lambda info=info: estimation.estimate(counts, Ps, info))
        out[f"sparse {method}"] = seconds
        print(f"    {method:<9} {seconds * 1e3:>7.0f} ms ({seconds / vanilla:.1f}x vanilla; oracle side information "
              "built beforehand)")
    plain, seconds = timed(lambda: planning.solve(Pt, prob.R, prob.gamma))
    robust, robust_seconds = timed(lambda: planning.solve(Pt, prob.R, prob.gamma, radius=0.1))
    out["sparse plain solve"], out["sparse robust solve"] = seconds, robust_seconds
    print(f"  planning.solve on the target: plain {seconds * 1e3:.0f} ms (converged {plain.converged}), "
          f"robust TV 0.1 {robust_seconds * 1e3:.0f} ms (converged {robust.converged}; "
          f"{robust_seconds / seconds:.1f}x plain)")
    return out


def main(repeats: int = 3, sparse_bins: int = 101) -> dict:
    out = {}
    print(f"{'environment':<22} {'states':>6} {'actions':>7} {'samples':>7} {'steps':>8} {'make':>8}")
    for name in [n for n in envs.names() if envs.is_physics(n)]:
        prob = envs.make(name)
        spec = physics_worlds.SPECS[name]
        steps = 2 * (prob.n_states - int(spec.terminal)) * prob.n_actions * spec.samples
        seconds = best_of(repeats, lambda name=name: envs.make(name))
        out[name] = seconds
        print(f"{name:<22} {prob.n_states:>6} {prob.n_actions:>7} {spec.samples:>7} {steps:>8} {seconds:>7.2f}s")
    print()
    print(f"{'simulation (one configuration)':<32} {'vectorised':>10} {'one-by-one (scaled)':>20} {'ratio':>7}")
    for spec in (physics_worlds.CART_POLE, physics_worlds.PENDULUM):
        cfg = physics.check_params(spec, {})
        starts, actions = physics.draw_starts(cfg.dims, len(spec.action_names), cfg.samples,
                                              np.random.default_rng(0))
        k = min(5000, len(starts))

        def vectorised(spec=spec, cfg=cfg, starts=starts, actions=actions):
            spec.simulate(cfg.source, starts, actions)

        def reference(spec=spec, cfg=cfg, starts=starts[:k], actions=actions[:k]):
            one_by_one(spec, cfg.source, starts, actions)

        fast = best_of(repeats, vectorised)
        slow = best_of(1, reference) * len(starts) / k
        out[f"{spec.env} ratio"] = slow / fast
        print(f"{spec.env + f' ({len(starts)} steps)':<32} {fast * 1e3:>8.1f}ms {slow:>19.2f}s {slow / fast:>6.0f}x")
    verdict = "met" if out["pendulum_physics"] < 2.0 else "NOT met"
    print(f"\nPendulum default build {out['pendulum_physics']:.2f} s (target < 2 s: {verdict}); "
          "timings on a shared machine are noisy.")
    out.update(sparse_rows(sparse_bins, out["pendulum_physics"]))
    return out


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--sparse-bins", type=int, default=101, help="bins per dimension of the sparse Pendulum")
    args = parser.parse_args()
    main(args.repeats, args.sparse_bins)
