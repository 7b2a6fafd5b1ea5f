"""The decision transformer of section 2.4.1 and its five prompts (section 2.5.2), in one file.

The trajectory part is the original decision transformer (Chen et al. 2021, ``gym/decision_
transformer/models/decision_transformer.py``): returns-to-go, states and actions each get
their own linear embedding, a learned timestep embedding is added to all three tokens of a
step, the interleaved sequence ``(R_0, s_0, a_0, R_1, s_1, a_1, ...)`` passes one LayerNorm,
and a GPT-2 stack *without* position embeddings (table B.9: 3 layers, 1 head, width 128, ReLU,
dropout 0.1; the inner size 512 = 4 x 128 is GPT-2's and the reference Prompt-DT code's, [43] of
appendix B.3.1, since the table gives none) reads it causally; the action of step t is
``tanh(linear(.))`` of the output at the state token s_t, so it sees R_<=t, s_<=t and a_<t only.

A prompt is a block of tokens prepended to that sequence (Prompt-DT's layout; every trajectory
token attends to every valid prompt token). One :class:`Prompt` module holds the parts of all
five methods:

============== ================================================================================
method         prompt tokens
============== ================================================================================
dt             none
task           ``[c, c, c]``: the task parameter c, one token per token type (R, s, a)
pure-learned   ``[z_R, z_s, z_a]``: learned, n tokens per type (``z_i`` is [n, width])
task-learned   ``[c, z_R, c, z_s, c, z_a]``: both, 3 (1 + n) tokens
trajectory     Prompt-DT: J expert segments of H steps, ``(R, s, a)`` per step, 3 J H tokens
============== ================================================================================

Choices the dissertation leaves open, and what we do:

- **How c is embedded.** The author's code (``mengsong16/prompt_dt``) embeds c with a 3-layer
  ReLU MLP ``d -> 512 -> 512 -> width`` for Task-DT and with one linear layer for
  Task-Learned-DT; here both use the MLP (``task_embedding="mlp"``, the default), so that
  Task-DT stays exactly Task-Learned-DT with n = 0, as section 2.5.2 describes it. The linear
  layer is kept (``task_embedding="linear"``) for what it showed: every block reads the token
  through a LayerNorm, which is blind to scale, so ``LN(w c + b)`` stops moving once ``|w c|``
  outgrows ``|b|``. On Cheetah-Velocity (c the goal speed, 0.075-3 m/s, unnormalised) a
  trained linear Task-DT's token moved 300-600x less per m/s at 3 m/s than at 0.075, and both
  linear minimalist prompts fell 7-8 points behind Trajectory-DT at the fast goals; with the
  MLP, Task-DT scored 101.4 on the unseen goals after 6,000 iterations against the linear
  one's 97.1, level with Trajectory-DT's 101.2 at every goal (README, table 2.1's Cheetah row;
  benchmarks/RESULTS.md).
- **Token order** ``[c, z_R, c, z_s, c, z_a]``: the author's code. With no position embedding,
  order matters only through the causal mask among prompt tokens.
- **LayerNorm.** Prompt tokens do not pass the embedding LayerNorm (only the trajectory tokens
  do), and get no timestep embedding, except Prompt-DT's trajectory prompt, which has its own
  R/s/a/timestep embeddings: both as in the Prompt-DT code the dissertation builds on.
- **The learned prompt** z is initialised U(-0.5, 0.5) (the author's code), trained jointly with
  the weights (Algorithm 1) and, being a parameter, frozen at test time.
- **Initialisation**: GPT-2's (normal(0.02) weights, zero biases, output projections scaled by
  1/sqrt(2 layers)); the DT's own embeddings and head keep Flax's defaults.

Precision: ``compute_dtype="bfloat16"`` runs the activations (embeddings, blocks, the residual
stream) in bfloat16 while the parameters, the AdamW moments, the attention softmax, the
LayerNorm statistics and the action head stay float32 (mixed precision). The paper's model
is float32, the default; bfloat16 halves the bytes of every activation, and memory traffic,
not arithmetic, bounds the training step by XLA's cost analysis (``benchmarks/dt_profile.py``).

Padding: segments are left-padded (original DT); ``mask`` marks valid steps and padded keys
are never attended to. A query row with no valid key (a padded step before any prompt) gets a
uniform, finite attention and its output is never used.

Several methods can share one compiled program: a model built with the *union* of their prompt
parts, run with a per-member :class:`PromptSwitch` that masks the parts a method lacks, is
exactly that method (masked keys contribute nothing and there is no position embedding).
"""

from __future__ import annotations

import dataclasses

import flax.linen as nn
import jax
import jax.numpy as jnp
from flax import struct

METHODS = ("dt", "task", "pure-learned", "task-learned", "trajectory")
COMPUTE_DTYPES = ("float32", "bfloat16")
TASK_EMBEDDINGS = ("mlp", "linear")
_NEG = -1e30  # added to the logits of masked keys (finite: no NaN in fully masked rows)


@dataclasses.dataclass(frozen=True)
class ModelConfig:
    """Static sizes of one decision transformer (table B.9 defaults)."""

    state_dim: int  # observation size of the suite
    act_dim: int  # action size (actions live in [-1, 1]: the tanh head)
    task_dim: int = 0  # length of the task parameter c; 0 when no member uses it
    max_timestep: int = 1000  # rows of the timestep embedding: the suite's episode length
    context: int = 20  # K, steps per segment (table B.9)
    layers: int = 3  # GPT-2 blocks (table B.9)
    heads: int = 1  # attention heads (table B.9)
    width: int = 128  # embedding size (table B.9)
    inner: int = 512  # MLP hidden size: 4 x width (GPT-2's n_inner)
    dropout: float = 0.1  # embedding, attention and residual dropout (table B.9)
    task_tokens: bool = False  # build the task-parameter embedding (task, task-learned)
    learned_tokens: int = 0  # n, learned tokens per token type (pure-learned, task-learned)
    trajectory_steps: int = 0  # J x H prompt steps (trajectory); 0: no trajectory prompt
    task_embedding: str = "mlp"  # c -> token: "mlp" (d -> 512 -> 512 -> width) or "linear"
    compute_dtype: str = "float32"  # activations: "float32" or "bfloat16" (mixed precision)

    def __post_init__(self):
        if self.compute_dtype not in COMPUTE_DTYPES:
            raise ValueError(f"compute_dtype: {self.compute_dtype!r}; expected one of "
                             f"{COMPUTE_DTYPES}")
        if self.task_embedding not in TASK_EMBEDDINGS:
            raise ValueError(f"task_embedding: {self.task_embedding!r}; expected one of "
                             f"{TASK_EMBEDDINGS}")

    @property
    def dtype(self) -> jnp.dtype:
        """The activations' dtype (parameters are always float32)."""
        return jnp.dtype(self.compute_dtype)

    @property
    def prompt_tokens(self) -> int:
        """Tokens before the trajectory: 3 (task) + 3n (learned) + 3 J H (trajectory)."""
        return 3 * (int(self.task_tokens) + self.learned_tokens + self.trajectory_steps)


@struct.dataclass
class PromptSwitch:
    """Which prompt parts a member uses (arrays, so members of different methods vmap).

    Attributes:
        task: 1.0 to use the task-parameter tokens ``[c, c, c]``.
        learned: how many of the model's ``learned_tokens`` per type to use (0..n).
        trajectory: 1.0 to use the trajectory prompt.
    """

    task: jax.Array
    learned: jax.Array
    trajectory: jax.Array


def switch_for(method: str, learned: int) -> PromptSwitch:
    """The :class:`PromptSwitch` of ``method`` with ``learned`` tokens per type."""
    if method not in METHODS:
        raise ValueError(f"method: {method!r}; expected one of {METHODS}")
    uses_learned = method in ("pure-learned", "task-learned")
    return PromptSwitch(task=jnp.float32(method in ("task", "task-learned")),
                        learned=jnp.int32(learned if uses_learned else 0),
                        trajectory=jnp.float32(method == "trajectory"))


def config_for(methods: tuple[str, ...], *, learned: int, trajectory_steps: int,
               **sizes) -> ModelConfig:
    """A :class:`ModelConfig` holding the union of the prompt parts ``methods`` need."""
    return ModelConfig(
        task_tokens=any(m in ("task", "task-learned") for m in methods),
        learned_tokens=learned if any(m in ("pure-learned", "task-learned")
                                      for m in methods) else 0,
        trajectory_steps=trajectory_steps if "trajectory" in methods else 0, **sizes)


@struct.dataclass
class Segment:
    """Left-padded K-step segments (or a trajectory prompt of P steps), batched.

    Attributes:
        states: [B, K, state_dim] normalised observations.
        actions: [B, K, act_dim].
        returns: [B, K] returns-to-go, divided by the suite's return scale.
        timesteps: [B, K] int32 step of each entry within its episode.
        mask: [B, K] bool, True on valid (non-padding) steps.
    """

    states: jax.Array
    actions: jax.Array
    returns: jax.Array
    timesteps: jax.Array
    mask: jax.Array


@struct.dataclass
class PromptInputs:
    """What a prompt is built from, per sequence.

    Attributes:
        task: [B, task_dim] task parameters c (zeros of width 0 when unused).
        trajectory: a :class:`Segment` of [B, J H] prompt steps, or None.
    """

    task: jax.Array
    trajectory: Segment | None = None


def _uniform_half(key: jax.Array, shape: tuple[int, ...]) -> jax.Array:
    """U(-0.5, 0.5): the author's initialisation of the learned prompt."""
    return jax.random.uniform(key, shape, minval=-0.5, maxval=0.5)


def _gpt2_dense(config: ModelConfig, features: int, name: str, scale: float = 1.0) -> nn.Dense:
    return nn.Dense(features, name=name, dtype=config.dtype,
                    kernel_init=nn.initializers.normal(0.02 * scale),
                    bias_init=nn.initializers.zeros)


def _dense(config: ModelConfig, features: int, name: str) -> nn.Dense:
    """A Dense with Flax's default initialisation, computing in the config's dtype."""
    return nn.Dense(features, name=name, dtype=config.dtype)


def _layer_norm(config: ModelConfig, name: str) -> nn.LayerNorm:
    """GPT-2's LayerNorm (eps 1e-5); statistics in float32, output in the config's dtype."""
    return nn.LayerNorm(1e-5, name=name, dtype=config.dtype)


class CausalSelfAttention(nn.Module):
    """GPT-2 attention with a key mask on top of the causal mask."""

    config: ModelConfig

    @nn.compact
    def __call__(self, x: jax.Array, key_mask: jax.Array, *, deterministic: bool) -> jax.Array:
        cfg = self.config
        b, length, width = x.shape
        nh, hs = cfg.heads, width // cfg.heads
        qkv = _gpt2_dense(cfg, 3 * width, "c_attn")(x)  # (B, L, 3 width)
        q, k, v = jnp.split(qkv.reshape(b, length, 3, nh, hs), 3, axis=2)  # (B, L, 1, nh, hs)
        q, k, v = (t[:, :, 0].transpose(0, 2, 1, 3) for t in (q, k, v))  # (B, nh, L, hs)
        logits = (q @ k.transpose(0, 1, 3, 2)).astype(jnp.float32) / jnp.sqrt(hs)  # (B,nh,L,L)
        causal = jnp.tril(jnp.ones((length, length), bool))
        allowed = causal[None, None] & key_mask[:, None, None, :]
        weights = jax.nn.softmax(jnp.where(allowed, logits, _NEG), axis=-1).astype(cfg.dtype)
        weights = nn.Dropout(cfg.dropout)(weights, deterministic=deterministic)
        y = (weights @ v).transpose(0, 2, 1, 3).reshape(b, length, width)  # (B, L, width)
        y = _gpt2_dense(cfg, width, "c_proj", 1.0 / jnp.sqrt(2.0 * cfg.layers))(y)
        return nn.Dropout(cfg.dropout)(y, deterministic=deterministic)


class Block(nn.Module):
    """A pre-LayerNorm GPT-2 block: attention, then a ReLU MLP, each residual."""

    config: ModelConfig

    @nn.compact
    def __call__(self, x: jax.Array, key_mask: jax.Array, *, deterministic: bool) -> jax.Array:
        cfg = self.config
        x = x + CausalSelfAttention(cfg, name="attn")(_layer_norm(cfg, "ln_1")(x),
                                                       key_mask, deterministic=deterministic)
        h = _gpt2_dense(cfg, cfg.inner, "c_fc")(_layer_norm(cfg, "ln_2")(x))
        h = _gpt2_dense(cfg, cfg.width, "c_proj", 1.0 / jnp.sqrt(2.0 * cfg.layers))(nn.relu(h))
        return x + nn.Dropout(cfg.dropout)(h, deterministic=deterministic)


def interleave(r: jax.Array, s: jax.Array, a: jax.Array) -> jax.Array:
    """[B, K, W] x 3 -> [B, 3K, W] in the order (R_0, s_0, a_0, R_1, ...)."""
    b, k, w = s.shape
    return jnp.stack([r, s, a], axis=2).reshape(b, 3 * k, w)


class Prompt(nn.Module):
    """The prompt tokens of every method the model was built for, and their key mask."""

    config: ModelConfig

    @nn.compact
    def __call__(self, inputs: PromptInputs, switch: PromptSwitch,
                 batch: int) -> tuple[jax.Array, jax.Array]:
        """Returns (tokens [B, P, width], mask [B, P] bool) with P = ``prompt_tokens``."""
        cfg = self.config
        per_type: list[list[tuple[jax.Array, jax.Array]]] = [[], [], []]  # R, s, a
        if cfg.task_tokens:
            if cfg.task_embedding == "mlp":
                h = nn.relu(_dense(cfg, 512, "task_mlp_0")(inputs.task))
                h = nn.relu(_dense(cfg, 512, "task_mlp_1")(h))
                c = _dense(cfg, cfg.width, "task_mlp_2")(h)
            else:
                c = _dense(cfg, cfg.width, "embed_task")(inputs.task)  # (B, width)
            on = jnp.broadcast_to(switch.task > 0, (batch, 1))
            for part in per_type:
                part.append((c[:, None], on))
        if cfg.learned_tokens:
            n = cfg.learned_tokens
            z = self.param("learned_prompt", _uniform_half, (3, n, cfg.width))  # [z_R, z_s, z_a]
            on = jnp.broadcast_to(jnp.arange(n) < switch.learned, (batch, n))
            for i, part in enumerate(per_type):
                part.append((jnp.broadcast_to(z[i].astype(cfg.dtype), (batch, n, cfg.width)), on))
        tokens = [t for part in per_type for t, _ in part]
        masks = [m for part in per_type for _, m in part]
        if cfg.trajectory_steps:
            seg = inputs.trajectory
            t_emb = nn.Embed(cfg.max_timestep, cfg.width, dtype=cfg.dtype,
                             name="prompt_embed_timestep")(
                jnp.clip(seg.timesteps, 0, cfg.max_timestep - 1))
            r = _dense(cfg, cfg.width, "prompt_embed_return")(seg.returns[..., None])
            s = _dense(cfg, cfg.width, "prompt_embed_state")(seg.states)
            a = _dense(cfg, cfg.width, "prompt_embed_action")(seg.actions)
            tokens.append(interleave(r + t_emb, s + t_emb, a + t_emb))
            on = seg.mask & (switch.trajectory > 0)
            masks.append(jnp.repeat(on, 3, axis=1))
        if not tokens:
            return jnp.zeros((batch, 0, cfg.width), cfg.dtype), jnp.zeros((batch, 0), bool)
        return jnp.concatenate(tokens, axis=1), jnp.concatenate(masks, axis=1)


class DecisionTransformer(nn.Module):
    """Predicts a_t for every step of a left-padded segment, given a prompt."""

    config: ModelConfig

    @nn.compact
    def __call__(self, segment: Segment, prompt: PromptInputs, switch: PromptSwitch, *,
                 deterministic: bool = True) -> jax.Array:
        """Returns actions [B, K, act_dim] in [-1, 1]; the prediction at step t reads only the
        prompt and the segment's R_<=t, s_<=t, a_<t."""
        cfg = self.config
        b, k = segment.mask.shape
        t_emb = nn.Embed(cfg.max_timestep, cfg.width, dtype=cfg.dtype, name="embed_timestep")(
            jnp.clip(segment.timesteps, 0, cfg.max_timestep - 1))  # (B, K, width)
        r = _dense(cfg, cfg.width, "embed_return")(segment.returns[..., None])
        s = _dense(cfg, cfg.width, "embed_state")(segment.states)
        a = _dense(cfg, cfg.width, "embed_action")(segment.actions)
        x = _layer_norm(cfg, "embed_ln")(interleave(r + t_emb, s + t_emb, a + t_emb))
        mask = jnp.repeat(segment.mask, 3, axis=1)  # (B, 3K)
        p_tokens, p_mask = Prompt(cfg, name="prompt")(prompt, switch, b)
        x = jnp.concatenate([p_tokens, x], axis=1)  # (B, P + 3K, width)
        mask = jnp.concatenate([p_mask, mask], axis=1)
        x = nn.Dropout(cfg.dropout)(x, deterministic=deterministic)  # GPT-2's embedding drop
        for i in range(cfg.layers):
            x = Block(cfg, name=f"h_{i}")(x, mask, deterministic=deterministic)
        x = nn.LayerNorm(1e-5, name="ln_f")(x)  # float32 from here: the head and the loss
        states_out = x[:, p_tokens.shape[1]:].reshape(b, k, 3, cfg.width)[:, :, 1]  # at s_t
        return jnp.tanh(nn.Dense(cfg.act_dim, name="predict_action")(states_out))


def dummy_inputs(config: ModelConfig, batch: int = 1) -> tuple[Segment, PromptInputs]:
    """Zero inputs of the right shapes, for ``init``."""
    k, p = config.context, config.trajectory_steps

    def seg(n):
        return Segment(states=jnp.zeros((batch, n, config.state_dim)),
                       actions=jnp.zeros((batch, n, config.act_dim)),
                       returns=jnp.zeros((batch, n)), timesteps=jnp.zeros((batch, n), jnp.int32),
                       mask=jnp.ones((batch, n), bool))

    return seg(k), PromptInputs(task=jnp.zeros((batch, config.task_dim)),
                                trajectory=seg(p) if p else None)


def init_params(config: ModelConfig, key: jax.Array) -> dict:
    """Fresh parameters of :class:`DecisionTransformer` for ``config``."""
    segment, prompt = dummy_inputs(config)
    switch = PromptSwitch(task=jnp.float32(1), learned=jnp.int32(config.learned_tokens),
                          trajectory=jnp.float32(1))
    return DecisionTransformer(config).init(key, segment, prompt, switch)["params"]
