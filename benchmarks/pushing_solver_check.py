"""Does a cheaper solver setting change the pushing physics? The box's path under a fixed push.

    python benchmarks/pushing_solver_check.py [--actions 40] [--settings 16/32 8/4 8/16 4/8]
        [--settings 16/32 8/16/120]    # a third field: physics steps per second (default 240)
        [--settings 12/4/240/0]        # a fourth: the solver's early-stopping tolerance
                                       # (default MuJoCo's 1e-8; 0 runs every iteration)
        [--task mass]                  # the two-box scene (configuration 0)
        [--matmul-precision default]   # MJX's products at XLA's default (TF32 on an H100)
        [--action-probs 0.25 0.25 0.25 0.25]   # random pushes' forward, left, right, stop

The robot drives straight ahead for ``--actions`` actions (0.1 s each) in env 0 (in the
friction task, into the box); envs 1 and 2 do the same but turn left / right for the second
half. Each Newton setting (iterations / line-search iterations) runs the same action sequence;
the table gives each env's final position of the (first) box and its distance from the first
(most converged) setting's. A
setting whose distances are a few centimetres is physics-neutral; the ones beyond that change
where the box goes, so they change the study. Runs on the CPU in a few minutes.

A second table pushes at random (``--random-envs`` episodes of ``--random-steps`` actions:
by default forward 70 %, each turn 15 %, the same keys for every setting) and counts the solver's
failures that a straight push does not show, over every box of the scene: boxes tipped onto
their side (own z axis more than 45 degrees off vertical), boxes thrown (centre above 0.45 m,
the upright box's is 0.36 m, or faster than 2 m/s, four times the robot's top speed), and
steps whose cost E(t) exceeds 6 J (an ordinary push costs about 1 J).
"""

from __future__ import annotations

import argparse
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxthesis.core import physics
from jaxthesis.pushing import cost as cost_lib
from jaxthesis.pushing import registry
from jaxthesis.pushing import scene as scene_lib
from jaxthesis.pushing.env import ACTION_NAMES


class Setting(NamedTuple):
    """A solver setting, written ``iterations/ls_iterations[/hz[/tolerance]]``."""

    iterations: int
    ls_iterations: int
    hz: int = 240
    tolerance: float = scene_lib.SOLVER_TOLERANCE

    @classmethod
    def parse(cls, text: str) -> Setting:
        fields = text.split("/")
        if not 2 <= len(fields) <= 4:
            raise SystemExit(f"setting {text!r}: expected iterations/ls_iterations[/hz"
                             "[/tolerance]], e.g. 12/4 or 12/4/240/0")
        return cls(*(int(v) for v in fields[:3]), *(float(v) for v in fields[3:]))


def make_env(task: str, precision: str, setting: Setting):
    return registry.make_env(task, reward="physics", solver_iterations=setting.iterations,
                             ls_iterations=setting.ls_iterations, physics_dt=1 / setting.hz,
                             solver_tolerance=setting.tolerance, matmul_precision=precision)


def final_box_xy(task: str, precision: str, setting: Setting, actions: jax.Array) -> np.ndarray:
    env = make_env(task, precision, setting)
    batch = actions.shape[1]
    state = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(0), batch))

    def one(state, action):
        return jax.vmap(env.step)(state, action), None

    state, _ = jax.jit(lambda s: jax.lax.scan(one, s, actions))(state)
    box = int(env.scene.box_qpos[0])
    return np.asarray(state.data.qpos[:, box:box + 2])  # [envs, 2]: the first box's x, y


THROWN_HEIGHT = 0.45  # m: a box centre above this is in the air (upright: 0.36 m)
THROWN_SPEED = 2.0  # m/s: four times the robot's top speed
UPRIGHT_COS = 0.995  # a box tilted less than ~6 degrees still stands upright


def _box_qpos(env, state) -> jax.Array:
    """[envs, boxes, 7] every box's free-joint qpos in a batched env state."""
    return state.data.qpos[:, env.scene.box_qpos[:, None] + np.arange(7)]


def boxes_upright(env, state) -> jax.Array:
    """[envs] bools: every box stands upright (tilted less than ~6 degrees)."""
    return (cost_lib.tilt_cos(_box_qpos(env, state)[..., 3:]) >= UPRIGHT_COS).all(-1)


def box_failures(env, before, after) -> tuple[jax.Array, jax.Array]:
    """[envs] bools: a box tipped onto its side / thrown in the action from ``before`` to
    ``after`` (batched env states)."""
    q0, q1 = _box_qpos(env, before), _box_qpos(env, after)
    speed = jnp.linalg.norm(q1[..., :2] - q0[..., :2], axis=-1) / env.config.action_dt
    thrown = (q1[..., 2].max(-1) > THROWN_HEIGHT) | (speed.max(-1) > THROWN_SPEED)
    return after.metrics["box_tipped"] > 0, thrown


def random_start(env, envs: int, steps: int, probs: tuple[float, ...]):
    """The second table's reset states and [steps, envs] random actions: the same keys for
    every setting and device."""
    state = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(0), envs))
    actions = jax.vmap(lambda k: jax.random.choice(k, 4, shape=(envs,), p=jnp.array(probs)))(
        jax.random.split(jax.random.PRNGKey(1), steps))
    return state, actions


def random_pushes(env, envs: int, steps: int, probs: tuple[float, ...]):
    """The random pushes of the second table: [steps, envs] cost, tipped, thrown and done."""
    state, actions = random_start(env, envs, steps, probs)

    def one(s, action):
        s1 = jax.vmap(env.step)(s, action)
        return s1, (s1.metrics["cost"], *box_failures(env, s, s1), s1.done)

    _, out = jax.jit(lambda s: jax.lax.scan(one, s, actions))(state)
    return tuple(np.asarray(a) for a in out)


def first_episode(done: np.ndarray) -> np.ndarray:
    """[steps, envs] True for the steps of each env's first episode."""
    return (np.cumsum(done, 0) - done) == 0


def random_push_failures(task: str, precision: str, setting: Setting, envs: int, steps: int,
                         probs: tuple[float, ...]) -> dict:
    env = make_env(task, precision, setting)
    cost, tipped, thrown, done = random_pushes(env, envs, steps, probs)
    live = first_episode(done)
    return {"tipped": int((live & tipped).any(0).sum()),
            "thrown": int((live & thrown).any(0).sum()), "big": int((live & (cost > 6.0)).sum()),
            "max_cost": float(cost[live].max()), "steps": int(live.sum())}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--actions", type=int, default=40)
    parser.add_argument("--settings", nargs="+", default=["16/32", "8/4", "8/16", "4/8"])
    parser.add_argument("--random-envs", type=int, default=64)
    parser.add_argument("--random-steps", type=int, default=300)
    parser.add_argument("--action-probs", nargs=4, type=float, default=[0.7, 0.15, 0.15, 0.0],
                        metavar=("FORWARD", "LEFT", "RIGHT", "STOP"))
    parser.add_argument("--task", choices=("friction", "mass"), default="friction")
    parser.add_argument("--matmul-precision", choices=physics.PRECISIONS,
                        default=physics.PHYSICS_MATMUL_PRECISION)
    args = parser.parse_args()
    if min(args.action_probs) < 0 or abs(sum(args.action_probs) - 1) > 1e-6:
        parser.error(f"--action-probs: {args.action_probs} must be 4 non-negative numbers "
                     "summing to 1")
    forward, left, right = (ACTION_NAMES.index(n) for n in ("forward", "turn_left", "turn_right"))
    actions = np.full((args.actions, 3), forward)
    actions[args.actions // 2:, 1], actions[args.actions // 2:, 2] = left, right
    actions = jnp.asarray(actions)
    print(f"device: {jax.devices()[0].device_kind}, jax {jax.__version__}; {args.task} task, "
          f"{args.actions} actions, matmul precision {args.matmul_precision}\n")
    print("| Newton / line search [/ physics Hz [/ tolerance]] | box xy: straight | turn left | "
          f"turn right | distance from {args.settings[0]} (m) |")
    print("| --- | --- | --- | --- | --- |")
    reference = None
    settings = [Setting.parse(s) for s in args.settings]
    for text, setting in zip(args.settings, settings):
        xy = final_box_xy(args.task, args.matmul_precision, setting, actions)
        reference = xy if reference is None else reference
        dist = np.linalg.norm(xy - reference, axis=-1)
        cells = " | ".join(f"({x:.3f}, {y:.3f})" for x, y in xy)
        print(f"| {text} | {cells} | {', '.join(f'{d:.3f}' for d in dist)} |", flush=True)
    print(f"\nrandom pushes: {args.random_envs} episodes of up to {args.random_steps} actions, "
          f"action probabilities {args.action_probs}\n")
    print("| Newton / line search [/ physics Hz [/ tolerance]] | steps | episodes with a tipped "
          "box | with a thrown box | steps with E(t) > 6 J | largest E(t) (J) |")
    print("| --- | --- | --- | --- | --- | --- |")
    for text, setting in zip(args.settings, settings):
        f = random_push_failures(args.task, args.matmul_precision, setting, args.random_envs,
                                 args.random_steps, tuple(args.action_probs))
        print(f"| {text} | {f['steps']} | {f['tipped']} | {f['thrown']} | {f['big']} | "
              f"{f['max_cost']:.1f} |", flush=True)


if __name__ == "__main__":
    main()
