"""``jaxthesis expert SUITE``: one task-conditioned PPO expert per locomotion family.

Appendix B.2.3's Cheetah-Velocity and Ant-Direction data came from one SAC agent per task; the
original files are not obtainable, so jaxthesis trains **one** expert per family with the
project's PPO (:mod:`jaxthesis.rl.ppo`, Gaussian policy) in MJX and lets only the expert see the
goal: :class:`GoalConditioned` appends the goal features (cheetah: v_goal; ant: cos g, sin g)
to the observation, and every reset of every env draws a task uniformly from all 40 / 50 tasks
(``task_sampling="all"``, the default: the expert generates the test tasks' data and their
reference returns too, as the per-task SAC agents did; ``"train"`` restricts it to the
training tasks).

PPO settings (:class:`ExpertConfig`) are Brax's locomotion recipe rather than table A.5's
RLlib one: 4,096 envs x 32 steps per batch, 4 epochs of 16 minibatches, Adam 3e-4, clip 0.2,
no KL penalty, GAE lambda 0.95, observation normalisation and rewards scaled by 0.1 for the
value net; 2 x 256 tanh layers, so an exported policy is ~300 KB.

The run directory holds DESIGN.md's files: ``config.json``, ``metrics.jsonl`` (per chunk:
env steps, throughput, training return, and every ``eval_every`` chunks the deterministic
evaluation return over all tasks, ``eval_episodes`` per task), ``checkpoints/`` (resumable),
``snapshots/chunk_<k>.npz`` (the policy at each evaluation, with its mean return), and at the
end ``expert_params/<suite>_{expert,medium}.npz`` and ``metrics.json``: per-task returns and
success of the final expert, of a uniform random policy and of the medium policy. "Medium"
(table B.2) is the snapshot whose mean return is closest to ``medium_score`` (default 50) on
the normalised score 100 (R - R_random) / (R_expert - R_random) (eq. 2.2): half-way between
the random policy and the final expert.

Success (per episode): Cheetah-Velocity, the mean |v_x - v_goal| over the second half of the
episode is at most 0.2 m/s; Ant-Direction, the episode did not terminate and the torso ended at
least 2 m from the origin along the goal direction (0.2 m/s over 10 s; a random ant drifts
~0 m).
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from jaxthesis.control import expert_policy, registry
from jaxthesis.control.locomotion import LocomotionEnv
from jaxthesis.core import distributed
from jaxthesis.core.checkpoint import NonEmptyLeaves
from jaxthesis.core.config import ConfigError, param, validate
from jaxthesis.core.run import (
    RunDir,
    already_finished,
    number,
    prepare_run_dir,
    read_curves,
    read_json,
    releases_run_locks,
    run_chunks,
    write_json,
)
from jaxthesis.core.sharding import batch_mesh, gather
from jaxthesis.core.trainer import Trainer
from jaxthesis.rl import ppo
from jaxthesis.rl.env import Env, State

SUITES = ("cheetah-velocity", "ant-direction")
EVAL_KEY = 1_000_003  # folded into the seed for evaluation episodes
SUCCESS_VELOCITY_ERROR = 0.2  # cheetah: m/s, mean over the episode's second half
SUCCESS_DISTANCE = 2.0  # ant: m along the goal direction at the end of the episode


class GoalConditioned(Env):
    """``env`` with its goal features appended to the observation and a task per episode.

    ``reset(key)`` draws the task uniformly from ``tasks``; ``reset(key, params=goal)`` uses
    ``goal``. The training wrapper's auto-reset calls :meth:`reset_from`, which draws a new
    task, so every env changes task at every episode.
    """

    discrete = False

    def __init__(self, env: LocomotionEnv, tasks: np.ndarray):
        self.env = env
        self._tasks = np.asarray(tasks, np.float32).reshape(-1, 1)
        self._inner_size = env.observation_size

    @property
    def observation_size(self) -> int:
        return self._inner_size + self.env.goal_feature_size

    @property
    def action_size(self) -> int:
        return self.env.action_size

    def _with_goal(self, state: State) -> State:
        features = self.env.goal_features(state.info["goal"])
        return state.replace(obs=jnp.concatenate([state.obs, features]))

    def reset(self, key: jax.Array, *, params: jax.Array | None = None) -> State:
        key_task, key_env = jax.random.split(key)
        if params is None:
            tasks = jnp.asarray(self._tasks)
            params = tasks[jax.random.randint(key_task, (), 0, tasks.shape[0])]
        return self._with_goal(self.env.reset(key_env, params=params))

    def reset_from(self, state: State, key: jax.Array) -> State:
        """A fresh episode on a freshly drawn task."""
        return self.reset(key)

    def step(self, state: State, action: jax.Array) -> State:
        inner = state.replace(obs=state.obs[: self._inner_size])
        return self._with_goal(self.env.step(inner, action))


@dataclasses.dataclass(frozen=True)
class ExpertConfig:
    """A task-conditioned expert run (defaults: Brax's PPO recipe for MJX locomotion)."""

    suite: str = param("cheetah-velocity", "the locomotion family", choices=SUITES)
    seed: int = param(0, "PRNG seed of the run", low=0)
    task_sampling: str = param("all", "tasks drawn at each reset: all 40/50, or the training "
                               "tasks only", choices=("all", "train"))
    # --- PPO (jaxthesis.rl.ppo.PPOConfig fields) ---
    num_envs: int = param(4096, "parallel envs; train batch = num_envs x unroll_length", low=1)
    unroll_length: int = param(32, "steps per env per iteration", low=1)
    minibatch_size: int = param(8192, "SGD minibatch size", low=1)
    num_epochs: int = param(4, "passes over each train batch", low=1)
    learning_rate: float = param(3e-4, "Adam learning rate", low=0, low_inclusive=False)
    gamma: float = param(0.99, "discount factor", low=0, high=1)
    gae_lambda: float = param(0.95, "GAE lambda", low=0, high=1)
    clip_param: float = param(0.2, "surrogate clip eps", low=0, low_inclusive=False)
    kl_coeff: float = param(0.0, "initial KL penalty beta (0: no penalty, as Brax)", low=0)
    entropy_coeff: float = param(0.0, "weight of the entropy bonus", low=0)
    vf_clip_param: float = param(1e4, "RLlib's clip on the squared value error (1e4: off)",
                                 low=0, low_inclusive=False)
    grad_clip: float | None = param(1.0, "global-norm gradient clip; None: off", low=0,
                                    low_inclusive=False)
    reward_scaling: float = param(0.1, "factor on the rewards GAE sees", low=0,
                                  low_inclusive=False)
    normalize_observations: bool = param(True, "standardise the networks' inputs (Brax)")
    hidden_size: int = param(256, "width of each hidden layer (policy and value)", low=1)
    hidden_layers: int = param(2, "tanh hidden layers per network", low=1)
    init_log_std: float = param(-0.5, "initial log-std of the Gaussian policy", low=-5, high=2)
    num_iterations: int = param(400, "PPO iterations; env steps = this x train batch "
                                "(400: 52M at the default batch)", low=1)
    iterations_per_chunk: int = param(10, "iterations per jitted chunk (progress, curves)",
                                      low=1)
    checkpoint_every: int = param(5, "save the train state every this many chunks", low=1)
    # --- evaluation and export ---
    eval_every: int = param(5, "evaluate and snapshot the policy every this many chunks "
                            "(and after the last)", low=1)
    eval_episodes: int = param(2, "deterministic evaluation episodes per task", low=1)
    data_parallel: bool = param(False, "split the envs over every visible device (one run, "
                                "gradients all-reduced); num_envs must divide the device count")
    final_eval_rounds: int = param(5, "evaluation rounds of the final expert, medium and random "
                                   "policies (each eval_episodes per task)", low=1)
    medium_score: float = param(50.0, "normalised score (eq. 2.2) the medium snapshot is "
                                "chosen closest to", low=0, high=100)

    def check(self) -> None:
        if self.num_iterations % self.iterations_per_chunk:
            raise ConfigError(f"num_iterations: {self.num_iterations} must be a multiple of "
                              f"iterations_per_chunk = {self.iterations_per_chunk}")
        validate(self.ppo_config())

    @property
    def num_chunks(self) -> int:
        return self.num_iterations // self.iterations_per_chunk

    def ppo_config(self) -> ppo.PPOConfig:
        names = {f.name for f in dataclasses.fields(ppo.PPOConfig)}
        values = {n: getattr(self, n) for n in names if hasattr(self, n)}
        episode_length = registry.get_default_config(self.suite).episode_length
        return ppo.PPOConfig(**values, episode_length=episode_length)


def make_env(config: ExpertConfig) -> LocomotionEnv:
    return registry.make_env(config.suite)


def training_tasks(config: ExpertConfig) -> np.ndarray:
    """[n, 1] the goals that training draws from."""
    suite = registry.task_suite(config.suite)
    if config.task_sampling == "train":
        return suite.params[list(suite.train)]
    return suite.params


# --- evaluation -------------------------------------------------------------------------------
@struct.dataclass
class EvalResult:
    """Evaluation episodes, [n_tasks, E] leaves (numpy after ``device_get``)."""

    returns: jax.Array
    lengths: jax.Array  # actions before termination or the time limit
    late: dict  # per-step metrics averaged over the second half of the alive steps
    final: dict  # metrics at the last alive step


def make_evaluate(env: LocomotionEnv, suite: str, goals: np.ndarray, *, episodes: int):
    """``evaluate(arrays, key, random) -> EvalResult`` over every goal x ``episodes``.

    ``arrays`` are an exported policy's (:func:`expert_policy.policy_arrays`), acted on
    deterministically; with ``random`` (a bool scalar, traced: one program serves both) the
    actions are uniform in [-1, 1] instead. Episodes stop at termination or at the suite's
    ``episode_length``.
    """
    goals = jnp.asarray(np.repeat(np.asarray(goals, np.float32), episodes, axis=0))  # [n E, 1]
    n_tasks = goals.shape[0] // episodes
    horizon = env.config.episode_length
    half = horizon // 2

    def episode(arrays, key, goal, random):
        key_reset, key_actions = jax.random.split(key)
        state = env.reset(key_reset, params=goal)

        def step(carry, t):
            state, alive, total, late_sum, late_n, final = carry
            action = jnp.where(random,
                               jax.random.uniform(jax.random.fold_in(key_actions, t),
                                                  (env.action_size,), minval=-1.0, maxval=1.0),
                               expert_policy.apply_policy(suite, arrays, state.obs, goal))
            nxt = env.step(state, action)
            total = total + alive * nxt.reward
            in_late = alive * (t >= half)
            late_sum = {k: late_sum[k] + in_late * v for k, v in nxt.metrics.items()}
            final = {k: jnp.where(alive > 0, v, final[k]) for k, v in nxt.metrics.items()}
            length_inc = alive
            alive = alive * (1.0 - nxt.done)
            return (nxt, alive, total, late_sum, late_n + in_late, final), length_inc

        zeros = {k: jnp.zeros_like(v) for k, v in state.metrics.items()}
        carry = (state, jnp.float32(1.0), jnp.float32(0.0), zeros, jnp.float32(0.0), zeros)
        (_, _, total, late_sum, late_n, final), alive_steps = jax.lax.scan(
            step, carry, jnp.arange(horizon))
        late = {k: v / jnp.maximum(late_n, 1.0) for k, v in late_sum.items()}
        return EvalResult(returns=total, lengths=jnp.sum(alive_steps), late=late, final=final)

    def evaluate(arrays, key: jax.Array, random: jax.Array) -> EvalResult:
        keys = jax.random.split(key, goals.shape[0])
        out = jax.vmap(episode, in_axes=(None, 0, 0, None))(arrays, keys, goals, random)
        return jax.tree.map(lambda x: x.reshape((n_tasks, episodes) + x.shape[1:]), out)

    return evaluate


def success(suite: str, result: EvalResult, goals: np.ndarray) -> np.ndarray:
    """[n_tasks, E] 1.0 where an episode succeeded (module docstring)."""
    if suite == "cheetah-velocity":
        return (np.asarray(result.late["velocity_error"]) <= SUCCESS_VELOCITY_ERROR) * 1.0
    g = np.asarray(goals, np.float64).reshape(-1, 1)
    along = (np.asarray(result.final["x_position"]) * np.cos(g)
             + np.asarray(result.final["y_position"]) * np.sin(g))
    horizon = registry.get_default_config(suite).episode_length
    return ((along >= SUCCESS_DISTANCE) & (np.asarray(result.lengths) >= horizon)) * 1.0


def _state_arrays(state: ppo.TrainState) -> dict:
    """The exportable policy arrays of a train state (identity standardisation without stats)."""
    policy = state.params["policy"]
    stats = state.obs_stats
    if stats is None:
        size = policy["params"]["mlp"]["Dense_0"]["kernel"].shape[0]
        return expert_policy.policy_arrays(policy, jnp.zeros(size), jnp.ones(size))
    return expert_policy.policy_arrays(policy, stats.mean, stats.std)


def summarize(suite_split: np.ndarray):
    """A chunk's curves from its metrics ([I] each) and, on evaluation chunks, the eval."""

    def summarize_chunk(m: dict) -> dict:
        row = {"env_steps": int(np.asarray(m["env_steps"])[-1]),
               "seconds": m["seconds"], "env_steps_per_second": m["env_steps_per_second"]}
        episodes = np.asarray(m["episodes"], np.float64)
        weighted = np.nan_to_num(np.asarray(m["episode_return"]) * episodes).sum()
        row["episode_return"] = weighted / episodes.sum() if episodes.sum() else None
        for name in ("kl", "entropy", "vf_explained_var", "policy_loss", "vf_loss"):
            if name in m:
                row[name] = float(np.mean(m[name]))
        for name, value in m.items():
            if name.startswith("env/reward/"):
                row[name[4:]] = float(np.mean(value))
        if "eval_returns" in m:
            per_task = np.asarray(m["eval_returns"]).mean(-1)
            row["eval_return"] = float(per_task.mean())
            row["eval_return_train"] = float(per_task[~suite_split].mean())
            row["eval_return_test"] = float(per_task[suite_split].mean())
            row["eval_return_per_task"] = per_task.round(2).tolist()
        return row

    return summarize_chunk


# --- the study ---------------------------------------------------------------------------------
def _block(tree):
    return jax.block_until_ready(tree)


def chunk_program(trainer: Trainer):
    """The jitted training chunk: ``chunk(state) -> (state, metrics)``."""
    return jax.jit(trainer.chunk)


def _make_chunk(config: ExpertConfig, run: RunDir, trainer, evaluate, eval_key: jax.Array):
    """``state -> (state, metrics)``: a timed training chunk and, on evaluation chunks, the
    evaluation and its snapshot in ``snapshots/``."""

    train_chunk = chunk_program(trainer)
    batch = config.ppo_config().train_batch_size * config.iterations_per_chunk

    def chunk(state: ppo.TrainState) -> tuple[ppo.TrainState, dict]:
        start = time.perf_counter()
        state, metrics = _block(train_chunk(state))
        seconds = time.perf_counter() - start
        metrics = {**metrics, "seconds": seconds, "env_steps_per_second": batch / seconds}
        done = int(state.iteration) // config.iterations_per_chunk  # chunks done
        if done % config.eval_every == 0 or done == config.num_chunks:
            arrays = _local_arrays(state)
            if distributed.is_main():  # over several processes, process 0 evaluates alone
                metrics["eval_returns"] = _snapshot(config, run, evaluate, eval_key, done,
                                                    arrays, int(state.env_steps))
            distributed.barrier("evaluated")  # the others wait here, not in a collective
        return state, metrics

    chunk.lower = train_chunk.lower  # run_chunks compiles it on every process before chunk 1
    return chunk


def _snapshot(config: ExpertConfig, run: RunDir, evaluate, eval_key: jax.Array, done: int,
              arrays: dict, env_steps: int) -> jax.Array:
    """[n_tasks, E] the evaluation returns of the policy ``arrays`` after chunk ``done``, its
    snapshot written."""
    result = evaluate(arrays, jax.random.fold_in(eval_key, done), jnp.bool_(False))
    # Written here, before run_chunks checkpoints this chunk: a run killed in between
    # recomputes the chunk, and its snapshot, on --resume.
    per_task = np.asarray(result.returns).mean(-1)
    expert_policy.save_expert(
        run.path / "snapshots" / f"chunk_{done:04d}.npz", arrays,
        {"suite": config.suite, "chunk": done, "env_steps": env_steps,
         "mean_return": float(per_task.mean()), "per_task_return": per_task.tolist(),
         "eval_episodes": config.eval_episodes})
    return result.returns


def _local_arrays(state: ppo.TrainState) -> dict:
    """The policy arrays of ``state``; over several processes, whole on this process's own
    device (every process must call it: the pieces are gathered), so that process 0 evaluates
    them alone."""
    arrays = _state_arrays(state)
    if not distributed.joined():
        return arrays
    return jax.device_put(jax.tree.map(gather, arrays), jax.local_devices()[0])


def _placement(config: ExpertConfig):
    """``state -> state`` on the devices: the envs sharded (``data_parallel`` over several
    devices; one splits nothing and runs the plain programs), from the host as a restored
    checkpoint is (device_put slices numpy arrays, where device arrays would compile a slicing
    program per leaf shape); else committed to the device, as a restored checkpoint is, so
    that a resumed run reuses the compiled chunk."""
    if config.data_parallel and jax.device_count() > 1:
        mesh = batch_mesh()
        return lambda state: ppo.shard_envs(jax.device_get(state), mesh)
    return lambda state: jax.device_put(state, jax.devices()[0])


def _saved_and_back(place, layout: NonEmptyLeaves):
    """(to_saved, from_saved) of run_chunks: ``layout``'s non-empty leaves on the host, placed
    back on restore; over several processes as they lie on the mesh, each process saving its
    own envs' pieces (orbax), restored in that layout. Either restores on any process count."""
    if distributed.joined():
        return layout.pack, layout.unpack
    return (lambda state: jax.device_get(layout.pack(state))), (
        lambda kept: place(layout.unpack(kept)))


@releases_run_locks
def run_study(config: ExpertConfig, *, out: str | None = None, resume: bool = False,
              after_chunk=None) -> RunDir:
    """Trains the expert, snapshots it, evaluates expert / medium / random, writes the run.

    ``after_chunk(index, state)``, if given, is called after each chunk (tests: a run stopped
    part-way)."""
    validate(config)
    devices = jax.device_count()
    if distributed.joined() and not config.data_parallel:
        raise ConfigError(f"data_parallel: off, but an expert run is one member and only "
                          f"its envs span the {jax.process_count()} processes; pass "
                          "--data-parallel")
    if config.data_parallel and config.num_envs % devices:
        raise ConfigError(f"num_envs: {config.num_envs} does not split over the {devices} "
                          f"devices of --data-parallel; use a multiple of {devices}")
    run = prepare_run_dir(out, f"expert-{config.suite}", config, resume=resume)
    if already_finished(run, resume=resume):
        return run
    env = make_env(config)
    suite = registry.task_suite(config.suite)
    goals = suite.params
    train_env = GoalConditioned(env, training_tasks(config))
    trainer = ppo.make_train(config.ppo_config(), train_env)
    place = _placement(config)
    state = place(jax.jit(trainer.init)(jax.random.PRNGKey(config.seed)))
    evaluate = jax.jit(make_evaluate(env, config.suite, goals, episodes=config.eval_episodes))
    eval_key = jax.random.fold_in(jax.random.PRNGKey(config.seed), EVAL_KEY)
    to_saved, from_saved = _saved_and_back(place, NonEmptyLeaves.of(state))
    state = run_chunks(state=state, chunk=_make_chunk(config, run, trainer, evaluate, eval_key),
                       num_chunks=config.num_chunks, run=run,
                       checkpoint_every=config.checkpoint_every, resume=resume,
                       summarize=summarize(suite.split_array()),
                       desc=f"expert {config.suite}", after_chunk=after_chunk,
                       to_saved=to_saved, from_saved=from_saved, finite=lambda s: s.params)
    if distributed.joined():  # process 0 reports alone, on its own device
        state = jax.device_put(jax.tree.map(gather, state.replace(env_state=None)),
                               jax.local_devices()[0])
        if not distributed.is_main():
            return run
    # last: it marks the run finished
    write_json(run.metrics, final_report(config, run, evaluate, eval_key, state))
    return run


def _evaluate_rounds(evaluate, arrays, key, random: bool, rounds: int) -> EvalResult:
    results = [jax.device_get(evaluate(arrays, jax.random.fold_in(key, r), jnp.bool_(random)))
               for r in range(rounds)]
    return jax.tree.map(lambda *xs: np.concatenate(xs, axis=1), *results)


def _policy_report(suite_name: str, result: EvalResult, goals: np.ndarray, test: np.ndarray):
    per_task = result.returns.mean(-1)
    ok = success(suite_name, result, goals).mean(-1)
    return {"mean_return": float(per_task.mean()),
            "train_mean_return": float(per_task[~test].mean()),
            "test_mean_return": float(per_task[test].mean()),
            "success_rate": float(ok.mean()), "per_task_return": per_task.tolist(),
            "per_task_return_std": result.returns.std(-1).tolist(),
            "per_task_success": ok.tolist(),
            "per_task_length": result.lengths.mean(-1).tolist(),
            "late_metrics": {k: np.asarray(v).mean(-1).tolist() for k, v in result.late.items()
                             if not k.startswith("reward/")}}


def final_report(config: ExpertConfig, run: RunDir, evaluate, eval_key, state) -> dict:
    """Evaluates the final expert, the snapshots' medium pick and a uniform policy; exports
    ``expert_params/``; returns ``metrics.json``'s content."""
    suite = registry.task_suite(config.suite)
    goals, test = suite.params, suite.split_array()
    key = jax.random.fold_in(eval_key, 10**6)
    rounds = config.final_eval_rounds
    expert_arrays = _state_arrays(state)
    expert = _evaluate_rounds(evaluate, expert_arrays, key, False, rounds)
    rand = _evaluate_rounds(evaluate, expert_arrays, key, True, rounds)
    report = {"suite": config.suite, "env_steps": int(state.env_steps),
              "episodes_per_task": rounds * config.eval_episodes,
              "expert": _policy_report(config.suite, expert, goals, test),
              "random": _policy_report(config.suite, rand, goals, test)}
    r_exp, r_rand = report["expert"]["mean_return"], report["random"]["mean_return"]

    def score(r: float) -> float:
        return 100.0 * (r - r_rand) / (r_exp - r_rand) if r_exp != r_rand else float("nan")

    snapshots = []
    for path in sorted((run.path / "snapshots").glob("chunk_*.npz")):
        meta = expert_policy.load_expert_file(path, suite=config.suite).meta
        snapshots.append({"file": path.name, "chunk": meta["chunk"],
                          "env_steps": meta["env_steps"], "mean_return": meta["mean_return"],
                          "score": score(meta["mean_return"])})
    report["snapshots"] = snapshots
    export = run.path / "expert_params"
    meta = {"suite": config.suite, "env_steps": report["env_steps"],
            "mean_return": r_exp, "random_mean_return": r_rand,
            "per_task_return": report["expert"]["per_task_return"],
            "episodes_per_task": report["episodes_per_task"], "config": json.loads(
                run.config.read_text())}
    expert_policy.save_expert(export / f"{config.suite}_expert.npz", expert_arrays,
                              {**meta, "quality": "expert"})
    earlier = [s for s in snapshots if s["chunk"] < config.num_chunks]
    if earlier:
        pick = min(earlier, key=lambda s: abs(s["score"] - config.medium_score))
        medium = expert_policy.load_expert_file(run.path / "snapshots" / pick["file"])
        # committed like the training state's arrays: the compiled evaluation is reused
        params = jax.device_put(medium.params, jax.local_devices()[0])
        result = _evaluate_rounds(evaluate, params, key, False, rounds)
        report["medium"] = {**_policy_report(config.suite, result, goals, test),
                            "chunk": pick["chunk"], "env_steps": pick["env_steps"]}
        report["medium"]["score"] = score(report["medium"]["mean_return"])
        expert_policy.save_expert(
            export / f"{config.suite}_medium.npz", medium.params,
            {**meta, "quality": "medium", "env_steps": pick["env_steps"],
             "mean_return": report["medium"]["mean_return"],
             "per_task_return": report["medium"]["per_task_return"],
             "score": report["medium"]["score"]})
    else:
        report["medium"] = None  # a run with a single evaluation has no earlier snapshot
    rows = read_curves(run.curves)
    rates = [r["env_steps_per_second"] for r in rows[1:]] or [rows[0]["env_steps_per_second"]]
    report["throughput"] = {"env_steps_per_second_median": float(np.median(rates)),
                            "first_chunk_seconds": rows[0]["seconds"],
                            "device": str(jax.devices()[0].device_kind)}
    return report


def summary_lines(run: RunDir) -> list[str]:
    """A few human lines about a finished run, for the CLI."""
    data = read_json(run.metrics)
    lines = [f"{data['suite']} expert after {data['env_steps']:,} env steps "
             f"({number(data['throughput']['env_steps_per_second_median'], ',.0f')} env "
             "steps/s)"]
    for name in ("expert", "medium", "random"):
        part = data.get(name)
        if part is None:
            lines.append(f"  {name}: none (no earlier snapshot)")
            continue
        extra = f", score {number(part['score'], '.1f')}" if "score" in part else ""
        lines.append(f"  {name}: return {number(part['mean_return'], '.1f')} (train "
                     f"{number(part['train_mean_return'], '.1f')} / test "
                     f"{number(part['test_mean_return'], '.1f')}), success "
                     f"{number(part['success_rate'], '.2f')}{extra}")
    lines.append(f"policies: {(Path(run.path) / 'expert_params').resolve()}")
    return lines
