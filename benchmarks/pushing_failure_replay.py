"""Why do boxes tip on the GPU? Replay each failure from its onset on another device.

    python benchmarks/pushing_failure_replay.py record failures.npz [--envs 2048] [--steps 400]
        [--setting 12/4] [--matmul-precision default]
    python benchmarks/pushing_failure_replay.py replay failures.npz

``record`` pushes at random exactly as the second table of ``pushing_solver_check.py`` (same
keys, action probabilities 0.7 / 0.15 / 0.15 / 0) and, for every env whose box first tips onto
its side or is thrown at action t, saves that env's whole state at the failure's onset (after
the last action before t that left every box upright, tilted less than ~6 degrees, but at most
20 actions before t) and the actions from there to t. ``replay`` loads those states on this
device and takes the same actions. A failure that comes back from a state recorded elsewhere
was in the state the robot reached; one that does not was made by the recording device's
arithmetic on the way. Record on the GPU, then replay on the GPU (the same program should
repeat itself) and on the CPU. Replays keep the recorded batch shape (every failure in its own
env's slot), since the arithmetic can depend on it: on the CPU at 8/4 all 9 failures of 64
envs repeat that way but only 6 in a batch of 9. The file is small: one env state (~1,000
numbers) and up to 20 actions per failure. ``--setting`` defaults to 12/4, which fails on the
GPU; the scenes' default, 12/8, tipped no box there (benchmarks/RESULTS.md).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from pushing_solver_check import Setting, box_failures, boxes_upright, make_env, random_start

from jaxthesis.core import physics

PROBS = (0.7, 0.15, 0.15, 0.0)
STOP = 3  # the action that pads the replay windows (never replayed)
MAX_WINDOW = 20  # actions replayed at most per failure (a box may lean for long before it falls)


def record(path: str, envs: int, steps: int, setting: str, precision: str) -> None:
    env = make_env("friction", precision, Setting.parse(setting))
    state, actions = random_start(env, envs, steps, PROBS)

    def per_env(mask, a, b):  # where(mask[env], a, b) for [window, envs, ...] arrays
        return jnp.where(mask.reshape((1, -1) + (1,) * (a.ndim - 2)), a, b)

    def one(carry, inputs):
        # ring: the states before the last MAX_WINDOW actions (slot t % MAX_WINDOW) and whether
        # every box stood upright in them; frozen: the ring at each env's first failure
        s, ring, ring_upright, frozen, frozen_upright, failed_at, ended = carry
        t, action = inputs
        slot = t % MAX_WINDOW
        ring = jax.tree.map(lambda r, x: r.at[slot].set(x), ring, s)
        ring_upright = ring_upright.at[slot].set(boxes_upright(env, s))
        s1 = jax.vmap(env.step)(s, action)
        tipped, thrown = box_failures(env, s, s1)
        new = ~ended & (tipped | thrown) & (failed_at < 0)
        frozen = jax.tree.map(lambda r, f: per_env(new, r, f), ring, frozen)
        frozen_upright = per_env(new, ring_upright, frozen_upright)
        failed_at = jnp.where(new, t, failed_at)
        return (s1, ring, ring_upright, frozen, frozen_upright, failed_at,
                ended | (s1.done > 0)), (tipped, thrown, s1.metrics["cost"])

    ring = jax.tree.map(lambda x: jnp.zeros((MAX_WINDOW,) + x.shape, x.dtype), state)
    upright = jnp.zeros((MAX_WINDOW, envs), bool)
    init = (state, ring, upright, ring, upright, jnp.full(envs, -1), jnp.zeros(envs, bool))
    (_, _, _, frozen, frozen_upright, failed_at, _), outputs = jax.jit(
        lambda c: jax.lax.scan(one, c, (jnp.arange(steps), actions)))(init)
    failed_at = np.asarray(failed_at)
    envs_failed = np.flatnonzero(failed_at >= 0)
    print(f"{jax.devices()[0].device_kind}: {envs} envs x {steps} actions at {setting}, "
          f"matmul {precision}: {envs_failed.size} failed")
    if envs_failed.size == 0:
        return
    when = failed_at[envs_failed]
    frozen_upright = np.asarray(frozen_upright)[:, envs_failed]  # [window, failures]
    # the onset: the latest action t0 (at most MAX_WINDOW back) from a state with every box
    # upright, or the window's first action
    start = np.maximum(when - MAX_WINDOW + 1, 0)
    for i, t in enumerate(when):
        upright_at = [t0 for t0 in range(start[i], t + 1) if frozen_upright[t0 % MAX_WINDOW, i]]
        start[i] = upright_at[-1] if upright_at else start[i]
    slots = start % MAX_WINDOW
    before = jax.tree.map(lambda f: np.asarray(f)[slots, envs_failed], frozen)
    length = when - start + 1
    window = np.full((length.max(), envs_failed.size), STOP)  # [actions, failures]
    for i, (e, t0, n) in enumerate(zip(envs_failed, start, length)):
        window[:n, i] = np.asarray(actions)[t0:t0 + n, e]
    tipped, thrown, cost = (np.asarray(a)[when, envs_failed] for a in outputs)
    meta = {"device": jax.devices()[0].device_kind, "envs": envs, "steps": steps,
            "setting": setting, "precision": precision}
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    np.savez(path, meta=json.dumps(meta), env=envs_failed, start=start, when=when,
             actions=window, tipped=tipped, thrown=thrown, cost=cost,
             **{f"leaf_{i}": a for i, a in enumerate(jax.tree.leaves(before))})
    print(f"saved {envs_failed.size} onsets to {path} (onset {length.min()}-{length.max()} "
          "actions before the failure)")


def replay(path: str) -> None:
    try:
        with np.load(path) as f:
            saved = dict(f)
        meta = json.loads(str(saved["meta"]))
    except (OSError, ValueError, KeyError) as err:
        raise SystemExit(f"{path}: not a file that `record` wrote ({err})") from None
    env = make_env("friction", meta["precision"], Setting.parse(meta["setting"]))
    n = saved["env"].size
    template = jax.vmap(env.reset)(jax.random.split(jax.random.PRNGKey(0), n))
    treedef = jax.tree.structure(template)
    leaves = [saved.get(f"leaf_{i}") for i in range(treedef.num_leaves)]
    shapes = [(n,) + a.shape[1:] for a in jax.tree.leaves(template)]
    if sum(k.startswith("leaf_") for k in saved) != len(leaves) or any(
            a is None or a.shape != shape for a, shape in zip(leaves, shapes)):
        raise SystemExit(f"{path}: its states do not match this version's friction env state "
                         f"({len(shapes)} arrays); record them again with this code")
    # the recorded batch's shape, each failure in its own env's slot (the others repeat
    # failures): the CPU's and GPU's arithmetic can depend on the batch shape
    envs, slot = meta["envs"], saved["env"]
    source = np.arange(envs) % n
    source[slot] = np.arange(n)
    before = jax.tree.unflatten(treedef, [jnp.asarray(a[source]) for a in leaves])
    length = (saved["when"] - saved["start"] + 1)[source]

    def one(carry, inputs):
        s, failed_at, cost_max = carry
        t, action = inputs
        s1 = jax.vmap(env.step)(s, action)
        tipped, thrown = box_failures(env, s, s1)
        live = t < length
        failed_at = jnp.where(live & (tipped | thrown) & (failed_at < 0), t, failed_at)
        cost_max = jnp.maximum(cost_max, jnp.where(live, s1.metrics["cost"], 0.0))
        return (s1, failed_at, cost_max), None

    window = jnp.asarray(saved["actions"][:, source])
    init = (before, jnp.full(envs, -1), jnp.zeros(envs))
    (_, failed_at, cost_max), _ = jax.jit(lambda c: jax.lax.scan(
        one, c, (jnp.arange(window.shape[0]), window)))(init)
    failed_at, cost_max = np.asarray(failed_at)[slot], np.asarray(cost_max)[slot]
    print(f"recorded on {meta['device']} ({meta['setting']}, matmul {meta['precision']}), "
          f"replayed on {jax.devices()[0].device_kind}\n")
    # where the (first) box stood at the onset: the friction bands meet at y = 0
    box = int(env.scene.box_qpos[0])
    box_xy = np.asarray(before.data.qpos)[slot, box:box + 2]
    print("| env | onset, failure action | box x, y at onset (m) | recorded: tipped, thrown, "
          "E(t) J | here: fails at action | largest E(t) here, J |")
    print("| --- | --- | --- | --- | --- | --- |")
    for i in range(n):
        here = "-" if failed_at[i] < 0 else str(saved["start"][i] + failed_at[i])
        print(f"| {saved['env'][i]} | {saved['start'][i]}, {saved['when'][i]} | "
              f"{box_xy[i, 0]:.2f}, {box_xy[i, 1]:.2f} | "
              f"{int(saved['tipped'][i])}, {int(saved['thrown'][i])}, {saved['cost'][i]:.1f} | "
              f"{here} | {cost_max[i]:.1f} |")
    print(f"\n{(failed_at >= 0).sum()} of {n} failures repeat here")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("mode", choices=("record", "replay"))
    parser.add_argument("path")
    parser.add_argument("--envs", type=int, default=2048)
    parser.add_argument("--steps", type=int, default=400)
    parser.add_argument("--setting", default="12/4",
                        help="Newton / line-search iterations [/ physics Hz [/ tolerance]]")
    parser.add_argument("--matmul-precision", default="highest", choices=physics.PRECISIONS)
    args = parser.parse_args()
    if args.mode == "record":
        record(args.path, args.envs, args.steps, args.setting, args.matmul_precision)
    else:
        replay(args.path)


if __name__ == "__main__":
    main()
