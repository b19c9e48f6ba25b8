"""The four physics families: gymnasium's classic-control dynamics, discretised.

Each family sets the state of gymnasium's own (unwrapped) environment and
calls its ``step``; see :mod:`ibe_core.envs.physics` for how the kernels,
rewards, features and layout are built from those steps.

=====================  ==========================  =============================  ===========
name                   gymnasium                   default cells (+ terminal)     actions
=====================  ==========================  =============================  ===========
cart_pole_physics      CartPole (vector env)       3 x 3 x 7 x 7 = 441 + 1        push left / right
pendulum_physics       Pendulum (batched state)    21 x 21 = 441                  5 torques
acrobot_physics        Acrobot (one step a call)   6 x 6 x 3 x 3 = 324 + 1        torque -1 / 0 / +1
mountain_car_physics   MountainCar (one a call)    20 x 20 = 400 + 1              push left / none / right
=====================  ==========================  =============================  ===========

Modelling choices
-----------------
- **CartPole.** Cart position and pole angle span gymnasium's termination
  thresholds (±2.4 m, ±12°), so every cell is a live state and leaving the
  box is gymnasium's ``terminated``; the velocities, which gymnasium does
  not bound, get bounds ``x_dot_bound`` (2 m/s) and ``theta_dot_bound``
  (3 rad/s).  Gymnasium's ``length`` is *half* the pole's length; its
  derived ``total_mass`` and ``polemass_length`` are recomputed from the
  constants as gymnasium's constructor does.  Reward 1 per step (gymnasium's).
- **Pendulum.** Angle ``[-pi, pi)`` (0 upright; wrapped with gymnasium's
  ``angle_normalize``), angular velocity ``[-8, 8]`` (gymnasium's
  ``max_speed``).  The five actions are the *fractions* ``-1, -1/2, 0, 1/2,
  1`` of ``max_torque``, so a weaker or stronger motor (``target_max_torque``)
  scales every action.  The reward is gymnasium's ``-(angle² + 0.1 speed² +
  0.001 torque²)`` at the cell centre with the source torque.  No terminal
  state.
- **Acrobot.** Internal state ``(theta1, theta2, dtheta1, dtheta2)`` on
  gymnasium's ranges ``[-pi, pi]² x [-4 pi, 4 pi] x [-9 pi, 9 pi]``.
  Gymnasium's dynamics use the second link's length only for drawing, so a
  link's centre of mass is put at half its length (gymnasium's 0.5 for its
  1 m links); the moments of inertia stay gymnasium's 1.  Reward -1 per
  step, 0 on the step that swings the tip above the bar (gymnasium's).
- **MountainCar.** Position ``[-1.2, 0.6]`` and velocity ``[-0.07, 0.07]``
  (gymnasium's clip ranges); ``force`` and ``gravity`` are gymnasium's
  per-step constants.  Reward -1 per step; reaching the flag terminates.
- Discount ``gamma = 0.9`` everywhere, as for the paper's environments.
"""
from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING

import numpy as np

from ibe_core.envs import physics
from ibe_core.envs.physics import Axis, Constant, PhysicsSpec

if TYPE_CHECKING:  # (gymnasium is imported where a world is simulated, not with the library)
    from gymnasium.envs.classic_control.acrobot import AcrobotEnv
    from gymnasium.envs.classic_control.cartpole import CartPoleVectorEnv
    from gymnasium.envs.classic_control.mountain_car import MountainCarEnv
    from gymnasium.envs.classic_control.pendulum import PendulumEnv

# --------------------------------------------------------------------------- gymnasium calls


def cart_pole_env(constants: Mapping[str, float], num_envs: int) -> CartPoleVectorEnv:
    """Gymnasium's vector CartPole with the given constants (derived ones recomputed)."""
    from gymnasium.envs.classic_control.cartpole import CartPoleVectorEnv  # (gymnasium: only when simulating)

    env = CartPoleVectorEnv(num_envs=num_envs)
    env.reset(seed=0)
    for name, value in constants.items():
        setattr(env, name, float(value))
    env.total_mass = env.masspole + env.masscart
    env.polemass_length = env.masspole * env.length
    return env


def simulate_cart_pole(constants, states, actions):
    """One step of every ``(state, action)`` in a single call of the vector env."""
    env = cart_pole_env(constants, len(states))
    env.state = np.array(states.T, dtype=np.float64)
    _, reward, terminated, _, _ = env.step(np.asarray(actions, dtype=np.int64))
    return np.array(env.state.T), np.asarray(reward, dtype=np.float64), np.asarray(terminated, dtype=bool)


def pendulum_env(constants: Mapping[str, float]) -> PendulumEnv:
    from gymnasium.envs.classic_control.pendulum import PendulumEnv

    env = PendulumEnv(g=float(constants["g"]))
    env.m, env.l, env.max_torque = (float(constants[k]) for k in ("m", "l", "max_torque"))
    env.reset(seed=0)
    return env


PENDULUM_FRACTIONS = (-1.0, -0.5, 0.0, 0.5, 1.0)


def simulate_pendulum(constants, states, actions):
    """One step per action for all its start states at once.

    Gymnasium's pendulum ``step`` is written with numpy operations on
    ``th, thdot = self.state``, so a ``(2, N)`` state steps ``N`` pendulums
    with one scalar torque.
    """
    env = pendulum_env(constants)
    nxt = np.empty_like(states, dtype=np.float64)
    reward = np.empty(len(states))
    for a in np.unique(actions):
        rows = actions == a
        env.state = np.array(states[rows].T, dtype=np.float64)
        _, r, _, _, _ = env.step(np.array([PENDULUM_FRACTIONS[a] * env.max_torque]))
        nxt[rows] = np.asarray(env.state).T
        reward[rows] = r
    from gymnasium.envs.classic_control.pendulum import angle_normalize

    nxt[:, 0] = angle_normalize(nxt[:, 0])
    return nxt, reward, np.zeros(len(states), dtype=bool)


def acrobot_env(constants: Mapping[str, float]) -> AcrobotEnv:
    from gymnasium.envs.classic_control.acrobot import AcrobotEnv

    env = AcrobotEnv()
    env.reset(seed=0)
    env.LINK_LENGTH_1, env.LINK_LENGTH_2 = float(constants["link_length_1"]), float(constants["link_length_2"])
    env.LINK_MASS_1, env.LINK_MASS_2 = float(constants["link_mass_1"]), float(constants["link_mass_2"])
    # gymnasium's 1 m links have their centre of mass at 0.5 m; keep it at mid-link
    env.LINK_COM_POS_1, env.LINK_COM_POS_2 = env.LINK_LENGTH_1 / 2, env.LINK_LENGTH_2 / 2
    return env


def mountain_car_env(constants: Mapping[str, float]) -> MountainCarEnv:
    from gymnasium.envs.classic_control.mountain_car import MountainCarEnv

    env = MountainCarEnv()
    env.reset(seed=0)
    env.force, env.gravity = float(constants["force"]), float(constants["gravity"])
    return env


def _step_each(env, states, actions):
    """One gymnasium step per start state (environments whose ``step`` takes one state)."""
    nxt = np.empty_like(states, dtype=np.float64)
    reward = np.empty(len(states))
    terminated = np.empty(len(states), dtype=bool)
    for i, (state, action) in enumerate(zip(states, actions)):
        env.state = np.array(state, dtype=np.float64)
        _, reward[i], terminated[i], _, _ = env.step(int(action))
        nxt[i] = np.asarray(env.state, dtype=np.float64)
    return nxt, reward, terminated


def simulate_acrobot(constants, states, actions):
    # gymnasium's rk4 integrates one state vector at a time
    return _step_each(acrobot_env(constants), states, actions)


def simulate_mountain_car(constants, states, actions):
    # gymnasium's step uses Python conditionals on the state: one state at a time
    return _step_each(mountain_car_env(constants), states, actions)


# --------------------------------------------------------------------------- the families

CART_POLE = PhysicsSpec(
    env="cart_pole_physics",
    title="Cart Pole (gymnasium physics)",
    gym_id="CartPole-v1",
    axes=(
        Axis("x", "cart position (m)", -2.4, 2.4, 3),
        Axis("x_dot", "cart velocity (m/s)", -2.0, 2.0, 3, bound_key="x_dot_bound"),
        Axis("theta", "pole angle (rad)", -12 * 2 * np.pi / 360, 12 * 2 * np.pi / 360, 7),
        Axis("theta_dot", "pole angular velocity (rad/s)", -3.0, 3.0, 7, bound_key="theta_dot_bound"),
    ),
    action_names=("push left", "push right"),
    constants=(
        Constant("gravity", 9.8, "m/s²", "gravity"),
        Constant("masscart", 1.0, "kg", "cart mass"),
        Constant("masspole", 0.1, "kg", "pole mass"),
        Constant("length", 0.5, "m", "pole half-length"),
        Constant("force_mag", 10.0, "N", "push force"),
    ),
    target_change={"length": 1.0},
    samples=50,
    layout_dims=(2, 3),
    terminal=True,
    simulate=simulate_cart_pole,
)

PENDULUM = PhysicsSpec(
    env="pendulum_physics",
    title="Pendulum (gymnasium physics)",
    gym_id="Pendulum-v1",
    axes=(
        Axis("theta", "angle (rad)", -np.pi, np.pi, 21),
        Axis("theta_dot", "angular velocity (rad/s)", -8.0, 8.0, 21),
    ),
    action_names=("torque -max", "torque -max/2", "torque 0", "torque +max/2", "torque +max"),
    constants=(
        Constant("g", 10.0, "m/s²", "gravity"),
        Constant("m", 1.0, "kg", "bob mass"),
        Constant("l", 1.0, "m", "rod length"),
        Constant("max_torque", 2.0, "N m", "motor's maximum torque"),
    ),
    target_change={"m": 2.0},
    samples=100,
    layout_dims=(0, 1),
    terminal=False,
    simulate=simulate_pendulum,
)

ACROBOT = PhysicsSpec(
    env="acrobot_physics",
    title="Acrobot (gymnasium physics)",
    gym_id="Acrobot-v1",
    axes=(
        Axis("theta1", "theta1 (rad)", -np.pi, np.pi, 6),
        Axis("theta2", "theta2 (rad)", -np.pi, np.pi, 6),
        Axis("dtheta1", "dtheta1 (rad/s)", -4 * np.pi, 4 * np.pi, 3),
        Axis("dtheta2", "dtheta2 (rad/s)", -9 * np.pi, 9 * np.pi, 3),
    ),
    action_names=("torque -1", "torque 0", "torque +1"),
    constants=(
        Constant("link_length_1", 1.0, "m", "upper link length"),
        Constant("link_length_2", 1.0, "m", "lower link length"),
        Constant("link_mass_1", 1.0, "kg", "upper link mass"),
        Constant("link_mass_2", 1.0, "kg", "lower link mass"),
    ),
    target_change={"link_mass_2": 2.0},
    samples=10,
    layout_dims=(0, 1),
    terminal=True,
    simulate=simulate_acrobot,
)

MOUNTAIN_CAR = PhysicsSpec(
    env="mountain_car_physics",
    title="Mountain Car (gymnasium physics)",
    gym_id="MountainCar-v0",
    axes=(
        Axis("position", "position", -1.2, 0.6, 20),
        Axis("velocity", "velocity", -0.07, 0.07, 20),
    ),
    action_names=("push left", "no push", "push right"),
    constants=(
        Constant("force", 0.001, "", "engine force"),
        Constant("gravity", 0.0025, "", "gravity"),
    ),
    target_change={"force": 0.0007},
    samples=20,
    layout_dims=(0, 1),
    terminal=True,
    simulate=simulate_mountain_car,
)

SPECS = {spec.env: spec for spec in (CART_POLE, PENDULUM, ACROBOT, MOUNTAIN_CAR)}

#: Named target changes for the Environment page (each: the target_* keywords that differ
#: from gymnasium's values; every other constant stays nominal).
SCENARIOS: dict[str, dict[str, dict[str, float]]] = {
    "cart_pole_physics": {
        "longer pole (default)": {"target_length": 1.0},
        "heavier pole": {"target_masspole": 0.5},
        "Moon gravity": {"target_gravity": 1.62},
        "weaker push": {"target_force_mag": 5.0},
    },
    "pendulum_physics": {
        "heavier bob (default)": {"target_m": 2.0},
        "Moon gravity": {"target_g": 1.62},
        "weaker motor": {"target_max_torque": 1.0},
        "longer rod": {"target_l": 1.5},
    },
    "acrobot_physics": {
        "heavier lower link (default)": {"target_link_mass_2": 2.0},
        "longer upper link": {"target_link_length_1": 1.5},
        "lighter links": {"target_link_mass_1": 0.5, "target_link_mass_2": 0.5},
    },
    "mountain_car_physics": {
        "weaker engine (default)": {"target_force": 0.0007},
        "stronger gravity": {"target_gravity": 0.003},
    },
}


class Family:
    """The registry entry of one physics family: its ``SPEC``, ``TITLE``, ``make`` and the ``OPTIONS`` it takes."""

    def __init__(self, spec: PhysicsSpec) -> None:
        self.SPEC = spec
        self.TITLE = spec.title
        self.OPTIONS = tuple(physics.OPTIONS)
        self.make = physics.maker(spec)


FAMILIES = {name: Family(spec) for name, spec in SPECS.items()}


def scenario_params(name: str, scenario: str) -> dict[str, float]:
    """The ``target_*`` keywords of a named scenario, every constant included.

    Raises
    ------
    ValueError
        Unknown family or scenario.
    """
    from ibe_core.checks import check_choice

    spec = SPECS[check_choice(name, tuple(SPECS), "physics environment")]
    chosen = SCENARIOS[name][check_choice(scenario, tuple(SCENARIOS[name]), f"{name} scenario")]
    return {f"target_{c.name}": float(chosen.get(f"target_{c.name}", c.nominal)) for c in spec.constants}
