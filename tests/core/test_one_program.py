"""A sweep is one program: once a study's first chunk has run, its later chunks trace nothing
(no new hyperparameter value, seed or chunk index recompiles)."""

import dataclasses
import functools

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxthesis import cli
from jaxthesis.core import config as config_lib
from jaxthesis.core.config import validate
from jaxthesis.core.trainer import Trainer, stack

TRACE_EVENT = "/jax/core/compile/jaxpr_trace_duration"  # jax records it at every trace


class TraceCounter:
    """Counts jax's traces while registered (``traces`` goes up by one per traced function)."""

    def __init__(self):
        self.traces = 0

    def __call__(self, event: str, duration_secs: float, **_) -> None:
        if event == TRACE_EVENT:
            self.traces += 1

    def __enter__(self):
        jax.monitoring.register_event_duration_secs_listener(self)
        return self

    def __exit__(self, *_):
        jax.monitoring.unregister_event_duration_listener(self)


def traces_after_each_chunk(run) -> list[int]:
    """Runs ``run(after_chunk)`` and returns the trace count seen after each chunk."""
    seen = []
    with TraceCounter() as counter:
        run(lambda index, state: seen.append(counter.traces))
    return seen


def test_the_counter_counts():
    with TraceCounter() as counter:
        jax.jit(lambda x: x + 1)(1.0)
        jax.jit(lambda x: x * 2)(1.0)
    assert counter.traces >= 2


def test_reachability_chunks_trace_once(tmp_path):
    from jaxthesis.reachability.config import ReachabilityConfig
    from jaxthesis.reachability.study import run_study

    # tests/reachability/test_study.py's TINY (its compiled programs come from the cache)
    config = validate(ReachabilityConfig(
        layout="one_way", T=4000, C=(8, 2), negatives=("px",), steps=900, steps_per_chunk=300,
        temperature=(0.1,), batch_size=256, hidden=64, references=2, plan_goals=3))
    seen = traces_after_each_chunk(lambda after: run_study(
        config, out=str(tmp_path / "run"), make_figures=False, after_chunk=after))
    assert len(seen) == 3 and seen[2] == seen[0], seen


def test_pushing_chunks_trace_once(tmp_path, fresh_lowering):
    from jaxthesis.core import config as config_lib
    from jaxthesis.pushing.study import run_study
    from jaxthesis.pushing.train import PushingConfig

    # tests/pushing/test_pushing_train.py's TINY: two agents, two chunks (its compiled programs
    # come from the cache)
    argv = ["pushing", "--task", "friction", "--reward", "basic", "physics", "--seeds", "1",
            "--num-envs", "2", "--unroll-length", "8", "--minibatch-size", "8", "--num-epochs",
            "2", "--num-iterations", "2", "--iterations-per-chunk", "1", "--episode-length",
            "6", "--hidden-size", "16", "--eval-episodes", "2", "--checkpoint-every", "1"]
    config = config_lib.from_args(PushingConfig, cli.build_parser(argv).parse_args(argv))
    fresh_lowering()  # lowered as there, so that they are its programs
    seen = traces_after_each_chunk(lambda after: run_study(
        config, out=str(tmp_path / "run"), make_figures=False, after_chunk=after))
    assert len(seen) == 2 and seen[1] == seen[0], seen


# --- each jitted chunk and evaluation program, guarded by chex ---------------------------------
# A program built from ``traced_once(fn)`` raises AssertionError when jax traces ``fn`` a second
# time, that is when a new seed, hyperparameter value or chunk would compile it again.
def traced_once(fn):
    chex.clear_trace_counter()  # a rerun of the same test starts from zero
    return chex.assert_max_traces(fn, n=1)


def guarded(trainer: Trainer) -> Trainer:
    return dataclasses.replace(trainer, chunk=traced_once(trainer.chunk))


def test_the_guard_catches_a_retrace():
    f = jax.jit(traced_once(lambda x: x + 1))
    f(jnp.float32(1))
    f(jnp.float32(2))  # a new value: no trace
    with pytest.raises(AssertionError, match="traced > 1 times"):
        f(jnp.ones(2))  # a new shape: a second trace


def test_reachability_chunk_serves_new_seeds_and_hyperparameters():
    from jaxthesis.core.sharding import member_mesh, member_sharding, shard_members
    from jaxthesis.reachability import study
    from jaxthesis.reachability.config import ReachabilityConfig
    from jaxthesis.reachability.train import config_task, stack_members, sweep_members

    # tests/reachability/test_study.py's TINY: two members (C = 8, 2)
    config = validate(ReachabilityConfig(
        layout="one_way", T=4000, C=(8, 2), negatives=("px",), steps=900, steps_per_chunk=300,
        temperature=(0.1,), batch_size=256, hidden=64, references=2, plan_goals=3))
    other = dataclasses.replace(config, C=(4, 1), temperature=(0.5,), seeds=(3,))
    trainer = study.make_train(config)
    mesh = member_mesh()
    init = jax.jit(jax.vmap(trainer.init), out_shardings=member_sharding(mesh))
    task = config_task(config, study.layout_of(config))

    def members(cfg):
        keys, hyper = stack_members(sweep_members(cfg))
        tasks = jax.tree.map(lambda x: jnp.broadcast_to(x, (2, *x.shape)), task)
        return init(*shard_members((keys, tasks, hyper), mesh))

    chunk = study.chunk_program(guarded(trainer))
    chunk(chunk(members(config))[0])
    jax.block_until_ready(chunk(members(other)))


PUSHING_TINY = [  # tests/pushing/test_pushing_train.py's TINY: two agents
    "--task", "friction", "--reward", "basic", "physics", "--seeds", "1", "--num-envs", "2",
    "--unroll-length", "8", "--minibatch-size", "8", "--num-epochs", "2", "--num-iterations",
    "2", "--iterations-per-chunk", "1", "--episode-length", "6", "--hidden-size", "16",
    "--eval-episodes", "2", "--checkpoint-every", "1"]


def test_pushing_chunk_serves_new_seeds_and_hyperparameters(fresh_lowering):
    from jaxthesis.core.sharding import member_mesh, member_sharding, shard_members
    from jaxthesis.pushing import study
    from jaxthesis.pushing.train import PushingConfig, make_env, stack_members, sweep_members

    argv = ["pushing", *PUSHING_TINY]
    config = config_lib.from_args(PushingConfig, cli.build_parser(argv).parse_args(argv))
    # other seeds: other tuned KL and clip (tables A.6-A.7); the rewards swapped
    other = dataclasses.replace(config, reward=("physics", "basic"), seeds=(4,))
    fresh_lowering()  # lowered as test_pushing_train's run is: its compiled programs
    env = make_env(config)
    trainer = study.make_train(config, env)
    mesh = member_mesh()
    init = jax.jit(jax.vmap(trainer.init), out_shardings=member_sharding(mesh))

    def members(cfg):
        return init(*shard_members(stack_members(cfg, env, sweep_members(cfg)), mesh))

    chunk = study.chunk_program(guarded(trainer))
    chunk(chunk(members(config))[0])
    jax.block_until_ready(chunk(members(other)))


def test_expert_chunk_serves_a_new_seed(fresh_lowering):
    from jaxthesis.control import experts
    from jaxthesis.rl import ppo

    # tests/control/test_experts.py's TINY
    config = experts.ExpertConfig(
        suite="cheetah-velocity", num_envs=8, unroll_length=8, minibatch_size=32, num_epochs=1,
        hidden_size=16, num_iterations=4, iterations_per_chunk=2, checkpoint_every=1,
        eval_every=1, eval_episodes=1, final_eval_rounds=1)
    fresh_lowering()
    env = experts.GoalConditioned(experts.make_env(config), experts.training_tasks(config))
    trainer = ppo.make_train(config.ppo_config(), env)
    init = jax.jit(trainer.init)
    place = experts._placement(config)
    chunk = experts.chunk_program(guarded(trainer))
    chunk(chunk(place(init(jax.random.PRNGKey(config.seed))))[0])
    jax.block_until_ready(chunk(place(init(jax.random.PRNGKey(config.seed + 1)))))


def test_dt_evaluation_serves_new_parameters_and_methods():
    from jaxthesis.control.registry import make_env
    from jaxthesis.dt import evaluate as E
    from jaxthesis.dt import model as M
    from jaxthesis.dt.data import Episodes
    from jaxthesis.dt.study import evaluation_program

    # tests/dt/test_dt_evaluate.py's sizes: two Maze2D goals, 2 episodes of 10 steps
    config = M.config_for(("task-learned", "trajectory"), learned=2, trajectory_steps=2,
                          state_dim=4, act_dim=2, task_dim=2, max_timestep=600, context=4,
                          layers=1, width=16, inner=32)
    settings = E.EvalSettings(episodes=2, horizon=10, return_scale=10.0, prompt_episodes=1,
                              prompt_steps=2)
    goals = jnp.array([[1.0, 2.0], [6.0, 6.0]])
    rng = np.random.default_rng(0)
    prompts = Episodes(states=rng.normal(size=(2, 3, 8, 4)).astype(np.float32),
                       actions=rng.uniform(-1, 1, (2, 3, 8, 2)).astype(np.float32),
                       returns=rng.normal(size=(2, 3, 8)).astype(np.float32),
                       lengths=np.array([[8, 5, 6], [7, 8, 4]], np.int32))
    tasks = E.EvalTasks(task=goals, env_params=goals, targets=jnp.array([0.8, 0.5]),
                        prompts=jax.tree.map(jnp.asarray, prompts),
                        state_mean=jnp.array([3.0, 3.0, 0.0, 0.0]),
                        state_std=jnp.array([2.0, 2.0, 1.0, 1.0]))
    init = jax.jit(jax.vmap(functools.partial(M.init_params, config)))

    def members(seeds, methods):  # [2] parameters and switches
        params = init(jnp.stack([jax.random.PRNGKey(s) for s in seeds]))
        return params, stack([M.switch_for(m, 2) for m in methods])

    evaluate = evaluation_program(traced_once(E.make_evaluate(make_env("maze2d"), config,
                                                              settings)))
    key = jax.random.PRNGKey(3)
    for seeds, methods in (((1, 2), ("task-learned", "trajectory")),  # two evaluations
                           ((1, 2), ("task-learned", "trajectory")),
                           ((5, 6), ("trajectory", "task-learned"))):  # other members
        jax.block_until_ready(evaluate(*members(seeds, methods), tasks, key))
