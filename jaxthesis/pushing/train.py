"""``jaxthesis pushing``'s config and trainer: PPO on the pushing tasks, every member of a
figure in one program.

A run trains the product of its sweep axes -- reward variants x mass-task configurations x
(KL coefficient, clip) x seeds -- as one ``jax.vmap`` of :func:`jaxthesis.rl.ppo.make_train`'s
trainer over stacked PRNG keys, :class:`~jaxthesis.rl.ppo.Hyper` and
:class:`~jaxthesis.pushing.training_env.EnvParams`: the reward variant and the configuration
are arrays in each member's env state, so the four curves of figure 1.3, or 4 variants x 10
configurations of figure 1.5, compile once. Inside a member, the ``num_envs`` envs step under
``jax.vmap(..., axis_name="envs")``, and the running physical-cost bounds (eq. 1.11, 1.14)
are reduced over them at every step and carried through the whole run in the train state
(``state.env_state.info["bounds"]``, and ``["energy_bounds"]`` for the robot-energy variant).

KL coefficient and clip default to the dissertation's tuned values (tables A.6 and A.7: per
seed and reward for the friction task, 0.3 / 0.3 for the mass task); ``--kl-coeff`` and
``--clip-param`` lists sweep them instead.
"""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np

from jaxthesis.core import physics
from jaxthesis.core.config import ConfigError, param, validate
from jaxthesis.core.trainer import SweepMember, Trainer, seed_keys, stack
from jaxthesis.pushing import mass as mass_lib
from jaxthesis.pushing import registry
from jaxthesis.pushing import scene as scene_lib
from jaxthesis.pushing.rewards import REWARD_VARIANTS
from jaxthesis.pushing.training_env import TrainingEnv
from jaxthesis.rl import ppo

BATCH_AXIS = "envs"
_PPO = ppo.PPOConfig()
# Section 1.6.2 trains on "10 configurations randomly picked from the total 16" without naming
# them; ours are sorted(np.random.default_rng(0).choice(16, 10, replace=False)).
PAPER_CONFIGURATIONS = (0, 2, 3, 4, 5, 7, 12, 13, 14, 15)
# Table A.7 (friction task): seed -> (KL coefficient, clip), "w/o" energy is the basic reward,
# "w" every cost-aware variant. Table A.6 for other seeds and for the mass task.
_FRICTION_TABLE = {
    "basic": {1: (0.3, 0.34), 4: (0.3, 0.35), 8: (0.3, 0.35)},
    "cost": {1: (0.3, 0.34), 4: (0.3, 0.35), 8: (0.2, 0.35)},
}
_FRICTION_DEFAULT = (0.3, 0.35)
_MASS_DEFAULT = (0.3, 0.3)
# PushingConfig fields that are fields of the task configs, passed to registry.make_env.
_TASK_FIELDS = {
    "friction": ("box_mass", "mu_low", "mu_high", "init_noise"),
    "mass": ("light_mass", "heavy_mass"),
}
_SHARED_TASK_FIELDS = ("action_space", "physics_dt", "action_dt", "solver_iterations",
                       "ls_iterations", "matmul_precision", "box_wall_collides")


@dataclasses.dataclass(frozen=True)
class PushingConfig:
    """A pushing run. List fields are sweep axes trained together as one vmapped program;
    the first value of each is the headline member's."""

    task: str = param("friction", "which task (section 1.5)", choices=registry.ENV_NAMES)
    reward: tuple[str, ...] = param(REWARD_VARIANTS, "reward variants (figures 1.3, 1.5)",
                                    choices=REWARD_VARIANTS, unique=True)
    seeds: tuple[int, ...] | None = param(
        None, "random seeds (default: 1 4 8 for friction, figure 1.3; 1 for mass, whose figure "
        "1.5 averages over configurations)", low=0, unique=True)
    configurations: tuple[int, ...] | None = param(
        None, "mass task: configurations 0-15 (default: a fixed 10 of 16, section 1.6.2)",
        low=0, high=mass_lib.NUM_CONFIGURATIONS - 1, unique=True)
    kl_coeff: tuple[float, ...] | None = param(
        None, "initial KL coefficients beta (default: tables A.6/A.7 per seed and reward)",
        low=0)
    clip_param: tuple[float, ...] | None = param(
        None, "surrogate clips eps (default: tables A.6/A.7)", low=0, low_inclusive=False)
    # --- the task ---
    episode_length: int = param(400, "actions per episode before truncation (table A.1)",
                                low=1)
    action_space: str = param("discrete", "discrete: the 4 actions of section 1.5.2; "
                              "continuous: 2 wheel velocities", choices=("discrete", "continuous"))
    physics_dt: float = param(scene_lib.PHYSICS_DT, "physics step in s (table A.1); 1/120 needs "
                              "--solver-iterations 16 to keep the pushing physics "
                              "(benchmarks/pushing_solver_check.py)", low=0, low_inclusive=False)
    solver_iterations: int = param(scene_lib.SOLVER_ITERATIONS, "Newton solver iterations "
                                   "per physics step (8 or fewer tip and throw boxes: "
                                   "benchmarks/pushing_solver_check.py)", low=1)
    ls_iterations: int = param(scene_lib.SOLVER_LS_ITERATIONS, "line-search iterations per "
                               "Newton iteration (4 tips boxes on a GPU: benchmarks/RESULTS.md)",
                               low=1)
    action_dt: float = param(0.1, "time between actions in s (table A.1)", low=0,
                             low_inclusive=False)
    matmul_precision: str = param(physics.PHYSICS_MATMUL_PRECISION, "precision of the MJX "
                                  "step's matrix products: highest (full float32) or default "
                                  "(TF32 on recent NVIDIA GPUs)", choices=physics.PRECISIONS)
    box_wall_collides: bool = param(False, "count a box touching a wall as a collision (r_n) "
                                    "too: closes eq. (1.16)'s free push of a box pinned "
                                    "against a wall (a departure; off is the dissertation)")
    box_mass: float = param(10.0, "friction task: box mass in kg (table A.4)", low=0,
                            low_inclusive=False)
    mu_low: float = param(0.2, "friction task: band y < 0 friction (table A.4)", low=0)
    mu_high: float = param(0.8, "friction task: band y > 0 friction (table A.4)", low=0)
    init_noise: float = param(0.0, "friction task: uniform jitter of the start poses (m, rad)",
                              low=0, high=0.1)
    light_mass: float = param(10.0, "mass task: light box in kg (table A.2)", low=0,
                              low_inclusive=False)
    heavy_mass: float = param(50.0, "mass task: heavy box in kg (table A.2)", low=0,
                              low_inclusive=False)
    # --- PPO (table A.5; RLlib's defaults where it is silent) ---
    num_envs: int = param(_PPO.num_envs, "parallel envs per member", low=1)
    unroll_length: int = param(_PPO.unroll_length, "steps per env per PPO iteration; train "
                               "batch = num_envs x unroll_length (table A.5: 4000)", low=1)
    minibatch_size: int = param(_PPO.minibatch_size, "SGD minibatch (table A.5)", low=1)
    num_epochs: int = param(_PPO.num_epochs, "passes over each train batch (RLlib's 30)", low=1)
    learning_rate: float = param(_PPO.learning_rate, "Adam learning rate (table A.5)", low=0,
                                 low_inclusive=False)
    gamma: float = param(_PPO.gamma, "discount factor (table A.5)", low=0, high=1)
    gae_lambda: float = param(_PPO.gae_lambda, "GAE lambda (table A.5)", low=0, high=1)
    kl_target: float = param(_PPO.kl_target, "target of the adaptive KL rule (table A.5)",
                             low=0, low_inclusive=False)
    vf_clip_param: float = param(_PPO.vf_clip_param, "RLlib's vf_clip_param (table A.5); "
                                 "value_clip says what it clips", low=0, low_inclusive=False)
    entropy_coeff: float = param(_PPO.entropy_coeff, "entropy bonus weight (table A.5)", low=0)
    value_clip: str = param("around-old", "what vf_clip_param clips: the value's move from "
                            "the rollout's (RLlib before 1.11) or the squared value error (since; "
                            "with table A.5's clip of 10 the mass task's critic fits nothing: "
                            "benchmarks/RESULTS.md; jaxthesis.rl.losses)",
                            choices=ppo.VALUE_CLIPS)
    kl_from: str = param(_PPO.kl_from, "the KL that adapts beta: every epoch's (RLlib since late "
                         "2021) or the last epoch's (before)", choices=ppo.KL_FROM)
    hidden_size: int = param(_PPO.hidden_size, "hidden width of both networks (A.2.2)", low=1)
    hidden_layers: int = param(_PPO.hidden_layers, "tanh hidden layers per network", low=1)
    num_iterations: int = param(500, "PPO iterations (x train batch = env steps per member)",
                                low=1)
    iterations_per_chunk: int = param(5, "iterations per jitted chunk (progress, checkpoints)",
                                      low=1)
    checkpoint_every: int = param(10, "save the train state every this many chunks, and after "
                                  "the last (it holds every env's mjx.Data)", low=1)
    # --- evaluation (section 1.6) ---
    eval_episodes: int = param(30, "evaluation episodes per member (section 1.6: 30); the "
                               "mass task cycles them through the four directions", low=1)
    eval_deterministic: bool = param(False, "evaluate the policy's mode instead of sampling "
                                     "(RLlib samples; figure 1.4 shows a spread)")

    def check(self) -> None:
        if self.task != "mass" and self.configurations is not None:
            raise ConfigError("configurations: only the mass task has configurations")
        defaults = {f.name: f.default for f in dataclasses.fields(self)}
        for task, names in _TASK_FIELDS.items():
            changed = [n for n in names if task != self.task and getattr(self, n) != defaults[n]]
            if changed:
                raise ConfigError(f"{changed[0]}: only the {task} task has it (this run's task "
                                  f"is {self.task})")
        validate(self.ppo_config())
        validate(dataclasses.replace(registry.get_default_config(self.task),
                                     **self.task_overrides()))

    @property
    def seed_list(self) -> tuple[int, ...]:
        if self.seeds is not None:
            return self.seeds
        return (1,) if self.task == "mass" else (1, 4, 8)

    @property
    def configuration_list(self) -> tuple[int, ...]:
        if self.task != "mass":
            return (0,)
        return PAPER_CONFIGURATIONS if self.configurations is None else self.configurations

    def task_overrides(self) -> dict:
        """The task config's fields set by this config (``registry.make_env`` overrides)."""
        names = _TASK_FIELDS[self.task] + _SHARED_TASK_FIELDS
        return {"reward": "physics", "max_steps": self.episode_length,
                **{name: getattr(self, name) for name in names}}

    def ppo_config(self, **overrides) -> ppo.PPOConfig:
        """The PPO settings; kl_coeff and clip_param are per member (:class:`Member`)."""
        names = {f.name for f in dataclasses.fields(ppo.PPOConfig)} - {"kl_coeff", "clip_param"}
        values = {n: getattr(self, n) for n in names if hasattr(self, n)}
        return ppo.PPOConfig(**{**values, **overrides})


@dataclasses.dataclass(frozen=True)
class Member(SweepMember):
    """One trained agent of a run."""

    reward: str
    configuration: int
    kl_coeff: float
    clip_param: float
    seed: int
    task: str
    swept: tuple[str, ...] = ()  # of "kl_coeff", "clip_param": set by the config's lists

    @property
    def group(self) -> str:
        """The setting that figures average over seeds and configurations: the reward variant
        (whose tuned KL and clip may differ per seed, table A.7) and the swept values."""
        names = {"kl_coeff": "kl", "clip_param": "clip"}
        return ",".join([self.reward] + [f"{names[n]}={getattr(self, n):g}" for n in self.swept])

    @property
    def setting(self) -> str:
        config = f",config={self.configuration}" if self.task == "mass" else ""
        return f"{self.reward},kl={self.kl_coeff:g},clip={self.clip_param:g}{config}"


def tuned_hyper(task: str, reward: str, seed: int) -> tuple[float, float]:
    """(KL coefficient, clip) of tables A.6 and A.7 for this member."""
    if task == "mass":
        return _MASS_DEFAULT
    table = _FRICTION_TABLE["basic" if reward == "basic" else "cost"]
    return table.get(seed, _FRICTION_DEFAULT)


def sweep_members(config: PushingConfig) -> list[Member]:
    """Every member, reward-major (the first is the headline member)."""
    members = []
    for reward, configuration in itertools.product(config.reward, config.configuration_list):
        if config.kl_coeff is None and config.clip_param is None:
            hypers = [None]
        else:
            hypers = list(itertools.product(config.kl_coeff or (None,),
                                            config.clip_param or (None,)))
        swept = tuple(n for n in ("kl_coeff", "clip_param") if getattr(config, n) is not None)
        for hyper, seed in itertools.product(hypers, config.seed_list):
            kl, clip = tuned_hyper(config.task, reward, seed)
            if hyper is not None:
                kl = kl if hyper[0] is None else hyper[0]
                clip = clip if hyper[1] is None else hyper[1]
            members.append(Member(reward, configuration, kl, clip, seed, config.task,
                                  swept=swept))
    return members


def make_env(config: PushingConfig) -> TrainingEnv:
    """The task as PPO trains it, batched under ``BATCH_AXIS``."""
    return TrainingEnv(registry.make_env(config.task, batch_axis=BATCH_AXIS,
                                         **config.task_overrides()))


def stack_members(config: PushingConfig, env: TrainingEnv, members: list[Member]):
    """Stacked PRNG keys [M, 2], :class:`~jaxthesis.rl.ppo.Hyper` [M] and
    :class:`EnvParams` [M] for ``jax.vmap(trainer.init)``."""
    ppo_config = config.ppo_config()
    keys = seed_keys(members)
    hypers = stack([ppo.Hyper.from_config(ppo_config, kl_coeff=m.kl_coeff,
                                          clip_param=m.clip_param) for m in members])
    env_params = stack([env.params(m.reward, configuration=m.configuration) for m in members])
    return keys, hypers, env_params


def make_train(config: PushingConfig, env: TrainingEnv | None = None) -> Trainer:
    """PPO on the task: ``trainer.init(key, hyper, env_params)``, ``trainer.chunk(state)``.

    vmap both over :func:`stack_members`' arrays to train a run's members together.
    """
    validate(config)
    env = make_env(config) if env is None else env
    return ppo.make_train(config.ppo_config(), env)


def summarize_chunk(metrics: dict, train_batch_size: int) -> dict:
    """A chunk's curves per member from its metrics ([M, I] each, I iterations), as numpy.

    Rates are over the chunk's finished episodes: success rate = successes / episodes; the
    successful-episode cost is the mean raw E(tau) of the successes (eq. 1.13; the env's
    ``episode_cost`` metric is nonzero only on success steps), as figures 1.3 and 1.5 plot.
    """
    m = {k: np.asarray(v, np.float64) for k, v in metrics.items()}
    steps = train_batch_size  # env steps per iteration and member: metrics are means over it
    episodes = m["episodes"].sum(-1)
    successes = (m["env/success"] * steps).sum(-1)

    def per(total, count):
        return np.where(count > 0, total / np.maximum(count, 1), np.nan)

    row = {
        "env_steps": m["env_steps"][..., -1],
        "episodes": episodes,
        "success_rate": per(successes, episodes),
        "episode_cost": per((m["env/episode_cost"] * steps).sum(-1), successes),
        # the trainer's per-iteration mean over finished episodes, weighted by their number
        "episode_return": per(np.nan_to_num(m["episode_return"] * m["episodes"]).sum(-1),
                              episodes),
        "kl": m["kl"].mean(-1),
        "kl_coeff": m["kl_coeff"][..., -1],
        "vf_explained_var": m["vf_explained_var"].mean(-1),
    }
    row["box_tipped"] = m["env/box_tipped"].mean(-1)  # share of steps with a box on its side
    row["box_at_wall"] = m["env/box_at_wall"].mean(-1)  # ... with a box touching a wall
    for name in ("cost", "robot_energy"):  # the range the running step bounds must span
        row[f"{name}_min"] = m[f"env_min/{name}"].min(-1)
        row[f"{name}_max"] = m[f"env_max/{name}"].max(-1)
    if "env/alpha" in m:  # over every finished episode, failures too (figure 1.6: successes)
        row["alpha"] = per((m["env/alpha"] * steps).sum(-1), episodes)
    if "env/heavy_pushed" in m:
        row["heavy_share"] = per((m["env/heavy_pushed"] * steps).sum(-1), successes)
    return row
