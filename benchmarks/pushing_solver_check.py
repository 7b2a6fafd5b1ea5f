"""Does a cheaper solver setting change the pushing physics? The box's path under a fixed push.

    python benchmarks/pushing_solver_check.py [--actions 40] [--settings 16/32 8/4 8/16 4/8]
        [--settings 16/32 8/16/120]    # a third field: physics steps per second (default 240)

The friction task's robot drives straight into the box for ``--actions`` actions (0.1 s each)
in env 0; envs 1 and 2 do the same but turn left / right for the second half. Each Newton
setting (iterations / line-search iterations) runs the same action sequence; the table gives
each env's final box position and its distance from the first (most converged) setting's. A
setting whose distances are a few centimetres is physics-neutral; the ones beyond that change
where the box goes, so they change the study. Runs on the CPU in a few minutes.
"""

from __future__ import annotations

import argparse

import jax
import jax.numpy as jnp
import numpy as np

from jaxthesis.pushing import registry
from jaxthesis.pushing.env import ACTION_NAMES


def final_box_xy(iterations: int, ls_iterations: int, hz: int, actions: jax.Array) -> np.ndarray:
    env = registry.make_env("friction", reward="physics", solver_iterations=iterations,
                            ls_iterations=ls_iterations, physics_dt=1 / hz)
    batch = actions.shape[1]
    state = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(0), batch))

    def one(state, action):
        return jax.vmap(env.step)(state, action), None

    state, _ = jax.jit(lambda s: jax.lax.scan(one, s, actions))(state)
    return np.asarray(state.obs[:, 6:8])  # [envs, 2]: the box's x, y (observation layout)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--actions", type=int, default=40)
    parser.add_argument("--settings", nargs="+", default=["16/32", "8/4", "8/16", "4/8"])
    args = parser.parse_args()
    forward, left, right = (ACTION_NAMES.index(n) for n in ("forward", "turn_left", "turn_right"))
    actions = np.full((args.actions, 3), forward)
    actions[args.actions // 2:, 1], actions[args.actions // 2:, 2] = left, right
    actions = jnp.asarray(actions)
    print(f"device: {jax.devices()[0].device_kind}, jax {jax.__version__}; {args.actions} "
          "actions\n")
    print("| Newton / line search [/ physics Hz] | box xy: straight | turn left | turn right | "
          f"distance from {args.settings[0]} (m) |")
    print("| --- | --- | --- | --- | --- |")
    reference = None
    for setting in args.settings:
        fields = [int(v) for v in setting.split("/")]
        iterations, ls_iterations, hz = (fields + [240])[:3]
        xy = final_box_xy(iterations, ls_iterations, hz, actions)
        reference = xy if reference is None else reference
        dist = np.linalg.norm(xy - reference, axis=-1)
        cells = " | ".join(f"({x:.3f}, {y:.3f})" for x, y in xy)
        print(f"| {setting} | {cells} | {', '.join(f'{d:.3f}' for d in dist)} |", flush=True)


if __name__ == "__main__":
    main()
