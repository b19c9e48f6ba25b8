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
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from ibe_core import envs  # noqa: E402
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


def main(repeats: int = 3) -> dict:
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
    return out


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    main(parser.parse_args().repeats)
