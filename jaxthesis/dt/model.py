"""The decision transformer of section 2.4.1 and its five prompts (section 2.5.2).

Chen et al. (2021): R, s, a each get a linear embedding plus a timestep embedding; the interleaved
``(R_0, s_0, a_0, R_1, ...)`` passes a LayerNorm and a GPT-2 stack (table B.9); a_t is
``tanh(linear(.))`` at s_t. Prompts (tokens before the sequence): dt none; task ``[c, c, c]``;
pure-learned ``[z_R, z_s, z_a]`` (n per type); task-learned ``[c, z_R, c, z_s, c, z_a]``;
trajectory (Prompt-DT) J expert segments of H steps, 3 J H tokens. Task and learned tokens read
only each other, so they run once per group (``PromptInputs.group``). Departures from the text:
docs/chapter2.md.
"""

from __future__ import annotations

import dataclasses

import flax.linen as nn
import jax
import jax.numpy as jnp
from flax import struct

from jaxthesis.core.config import param, validate

METHODS = ("dt", "task", "pure-learned", "task-learned", "trajectory")
COMPUTE_DTYPES = ("float32", "bfloat16")
TASK_EMBEDDINGS = ("mlp", "linear")
_NEG = -1e30  # added to the logits of masked keys (finite: no NaN in fully masked rows)


@dataclasses.dataclass(frozen=True)
class ModelConfig:
    """Static sizes of one decision transformer (table B.9 defaults)."""

    state_dim: int = param(dataclasses.MISSING, "observation size of the suite", low=1)
    act_dim: int = param(dataclasses.MISSING, "action size (actions live in [-1, 1]: the tanh "
                         "head)", low=1)
    task_dim: int = param(0, "length of the task parameter c; 0 when no member uses it", low=0)
    max_timestep: int = param(1000, "rows of the timestep embedding: the suite's episode length",
                              low=1)
    context: int = param(20, "K, steps per segment (table B.9)", low=1)
    layers: int = param(3, "GPT-2 blocks (table B.9)", low=1)
    heads: int = param(1, "attention heads (table B.9)", low=1)
    width: int = param(128, "embedding size (table B.9)", low=1)
    inner: int = param(512, "MLP hidden size: 4 x width (GPT-2's n_inner)", low=1)
    dropout: float = param(0.1, "embedding, attention and residual dropout (table B.9)", low=0,
                           high=1, high_inclusive=False)
    task_tokens: bool = param(False, "build the task-parameter embedding (task, task-learned)")
    learned_tokens: int = param(0, "n, learned tokens per token type (pure-learned, "
                                "task-learned)", low=0)
    trajectory_steps: int = param(0, "J x H prompt steps (trajectory); 0: no trajectory prompt",
                                  low=0)
    task_embedding: str = param("mlp", "c -> token: mlp (d -> 512 -> 512 -> width) or linear",
                                choices=TASK_EMBEDDINGS)
    compute_dtype: str = param("float32", "activations: float32 or bfloat16 (mixed precision)",
                               choices=COMPUTE_DTYPES)

    def __post_init__(self):
        validate(self)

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
    """What a prompt is built from.

    Attributes:
        task: [G, task_dim] task parameters c, one row per prompt group.
        trajectory: a :class:`Segment` of [B, J H] prompt steps, or None.
        group: [B] int32, each sequence's row of ``task``; None: row b for sequence b. Shared
            tokens come first under the causal mask, so they run once per group.
        per_group: static; n > 0: ``group`` is ``repeat(arange(G), n)`` and rows are read in
            place; 0: gathered by ``group``.
    """

    task: jax.Array
    trajectory: Segment | None = None
    group: jax.Array | None = None
    per_group: int = struct.field(pytree_node=False, default=0)


@struct.dataclass
class PromptTokens:
    """A prompt as the blocks read it.

    Attributes:
        shared: [G, Ps, width] the task and learned tokens, one set per group.
        shared_mask: [G, Ps] bool.
        own: [B, Pt, width] the trajectory prompt's tokens, one set per sequence.
        own_mask: [B, Pt] bool.
    """

    shared: jax.Array
    shared_mask: jax.Array
    own: jax.Array
    own_mask: jax.Array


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


@jax.custom_jvp
def relu(x: jax.Array) -> jax.Array:
    """``max(x, 0)`` whose derivative reads its output, so a GPU fuses bias and ReLU in the
    product's epilogue.
    """
    return jnp.maximum(x, 0)


@relu.defjvp
def _relu_jvp(primals, tangents):
    y = relu(primals[0])
    return y, jnp.where(y > 0, tangents[0], 0)


class QKV(nn.Module):
    """GPT-2's ``c_attn`` as three products, so q, k, v come out contiguous (no split copy)."""

    config: ModelConfig

    @nn.compact
    def __call__(self, x: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
        width = x.shape[-1]
        kernel = self.param("kernel", nn.initializers.normal(0.02), (width, 3 * width))
        bias = self.param("bias", nn.initializers.zeros, (3 * width,))
        dtype = self.config.dtype
        x, kernel, bias = x.astype(dtype), kernel.astype(dtype), bias.astype(dtype)
        return tuple(x @ kernel[:, i * width:(i + 1) * width] + bias[i * width:(i + 1) * width]
                     for i in range(3))


def with_group_rows(spec: str, a: jax.Array, rows: jax.Array, group: jax.Array | None,
                    per_group: int) -> jax.Array:
    """``einsum(spec, a, rows[group])``: ``a`` [B, ...] with its group's row of ``rows``
    [G, ...]; with ``per_group`` the rows are read in place, not gathered.
    """
    if not per_group:
        return jnp.einsum(spec, a, rows[group])
    lhs, rest = spec.split(",")
    rhs, out = rest.split("->")
    grouped = jnp.einsum(f"gn{lhs[1:]},g{rhs[1:]}->gn{out[1:]}",
                         a.reshape(rows.shape[0], per_group, *a.shape[1:]), rows)
    return grouped.reshape(a.shape[0], *grouped.shape[2:])


class CausalSelfAttention(nn.Module):
    """GPT-2 attention with a key mask, reading a shared prefix [G, Ps] before
    the causal keys (``shared`` None: plain masked causal attention).
    """

    config: ModelConfig

    @nn.compact
    def __call__(self, shared: jax.Array | None, shared_mask: jax.Array | None, x: jax.Array,
                 key_mask: jax.Array, group: jax.Array | None, per_group: int, *,
                 deterministic: bool,
                 queries: slice | None = None) -> tuple[jax.Array | None, jax.Array]:
        cfg = self.config
        width = x.shape[-1]
        nh, hs = cfg.heads, width // cfg.heads
        c_attn = QKV(cfg, name="c_attn")
        c_proj = _gpt2_dense(cfg, width, "c_proj", 1.0 / jnp.sqrt(2.0 * cfg.layers))
        drop = nn.Dropout(cfg.dropout)

        def heads(t):  # (N, L, width) -> q, k, v, each (N, nh, L, hs)
            n, length, _ = t.shape
            return (y.reshape(n, length, nh, hs).transpose(0, 2, 1, 3) for y in c_attn(t))

        def attend(q, k, v, allowed, prefix=None):
            """allowed: (N, 1, Lq, Lk); prefix: (k, v) of the group rows
            (G, nh, Ps, hs) and their (N, 1, Lq, Ps) mask.
            """
            logits = q @ k.transpose(0, 1, 3, 2)
            if prefix is not None:
                k_p, v_p, prefix_allowed = prefix
                logits = jnp.concatenate(
                    [with_group_rows("bhqd,bhkd->bhqk", q, k_p, group, per_group), logits], -1)
                allowed = jnp.concatenate([prefix_allowed, allowed], axis=-1)
            logits = logits.astype(jnp.float32) / jnp.sqrt(hs)
            weights = jax.nn.softmax(jnp.where(allowed, logits, _NEG), axis=-1).astype(cfg.dtype)
            weights = drop(weights, deterministic=deterministic)
            ps = 0 if prefix is None else prefix[0].shape[2]
            y = weights[..., ps:] @ v
            if prefix is not None:
                y = y + with_group_rows("bhqk,bhkd->bhqd", weights[..., :ps], v_p, group,
                                        per_group)
            n, _, length, _ = q.shape
            y = y.transpose(0, 2, 1, 3).reshape(n, length, width)  # (N, Lq, width)
            return drop(c_proj(y), deterministic=deterministic)

        def causal(length):
            return jnp.tril(jnp.ones((length, length), bool))[None, None]

        q, k, v = heads(x)  # (B, nh, L, hs)
        allowed = causal(x.shape[1]) & key_mask[:, None, None, :]  # (B, 1, L, L)
        if queries is not None:  # only these rows' outputs are read
            q, allowed = q[:, :, queries], allowed[:, :, queries]
        if shared is None:
            return None, attend(q, k, v, allowed)
        q_p, k_p, v_p = heads(shared)  # (G, nh, Ps, hs)
        out_shared = attend(q_p, k_p, v_p, causal(shared.shape[1]) & shared_mask[:, None, None])
        rows_mask = (jnp.repeat(shared_mask, per_group, axis=0) if per_group
                     else shared_mask[group])  # (B, Ps)
        prefix_allowed = jnp.broadcast_to(rows_mask[:, None, None, :],
                                          (*allowed.shape[:3], shared.shape[1]))
        return out_shared, attend(q, k, v, allowed, (k_p, v_p, prefix_allowed))


class Block(nn.Module):
    """A pre-LayerNorm GPT-2 block (attention, ReLU MLP) on the prefix and the sequences;
    ``queries`` computes only those rows.
    """

    config: ModelConfig

    @nn.compact
    def __call__(self, shared: jax.Array | None, shared_mask: jax.Array | None, x: jax.Array,
                 key_mask: jax.Array, group: jax.Array | None, per_group: int, *,
                 deterministic: bool,
                 queries: slice | None = None) -> tuple[jax.Array | None, jax.Array]:
        cfg = self.config
        ln_1, ln_2 = _layer_norm(cfg, "ln_1"), _layer_norm(cfg, "ln_2")
        c_fc = _gpt2_dense(cfg, cfg.inner, "c_fc")
        c_proj = _gpt2_dense(cfg, cfg.width, "c_proj", 1.0 / jnp.sqrt(2.0 * cfg.layers))
        drop = nn.Dropout(cfg.dropout)
        a_shared, a = CausalSelfAttention(cfg, name="attn")(
            None if shared is None else ln_1(shared), shared_mask, ln_1(x), key_mask, group,
            per_group, deterministic=deterministic, queries=queries)
        if queries is not None:
            x = x[:, queries]

        def residual_mlp(t):
            return t + drop(c_proj(relu(c_fc(ln_2(t)))), deterministic=deterministic)

        x = residual_mlp(x + a)
        return (None if shared is None else residual_mlp(shared + a_shared)), x


def interleave(r: jax.Array, s: jax.Array, a: jax.Array) -> jax.Array:
    """[B, K, W] x 3 -> [B, 3K, W] in the order (R_0, s_0, a_0, R_1, ...)."""
    b, k, w = s.shape
    return jnp.stack([r, s, a], axis=2).reshape(b, 3 * k, w)


class Prompt(nn.Module):
    """The prompt tokens of every method the model was built for, and their key masks."""

    config: ModelConfig

    @nn.compact
    def __call__(self, inputs: PromptInputs, switch: PromptSwitch, batch: int) -> PromptTokens:
        """Shared tokens [G, Ps] and trajectory tokens [B, Pt]; Ps + Pt = ``prompt_tokens``."""
        cfg = self.config
        groups = inputs.task.shape[0]
        per_type: list[list[tuple[jax.Array, jax.Array]]] = [[], [], []]  # R, s, a
        if cfg.task_tokens:
            if cfg.task_embedding == "mlp":
                h = nn.relu(_dense(cfg, 512, "task_mlp_0")(inputs.task))
                h = nn.relu(_dense(cfg, 512, "task_mlp_1")(h))
                c = _dense(cfg, cfg.width, "task_mlp_2")(h)
            else:
                c = _dense(cfg, cfg.width, "embed_task")(inputs.task)  # (G, width)
            on = jnp.broadcast_to(switch.task > 0, (groups, 1))
            for part in per_type:
                part.append((c[:, None], on))
        if cfg.learned_tokens:
            n = cfg.learned_tokens
            z = self.param("learned_prompt", _uniform_half, (3, n, cfg.width))  # [z_R, z_s, z_a]
            on = jnp.broadcast_to(jnp.arange(n) < switch.learned, (groups, n))
            for i, part in enumerate(per_type):
                part.append((jnp.broadcast_to(z[i].astype(cfg.dtype), (groups, n, cfg.width)),
                             on))
        shared = [t for part in per_type for t, _ in part]
        shared_mask = [m for part in per_type for _, m in part]
        own = jnp.zeros((batch, 0, cfg.width), cfg.dtype)
        own_mask = jnp.zeros((batch, 0), bool)
        if cfg.trajectory_steps:
            seg = inputs.trajectory
            t_emb = nn.Embed(cfg.max_timestep, cfg.width, dtype=cfg.dtype,
                             name="prompt_embed_timestep")(
                jnp.clip(seg.timesteps, 0, cfg.max_timestep - 1))
            r = _dense(cfg, cfg.width, "prompt_embed_return")(seg.returns[..., None])
            s = _dense(cfg, cfg.width, "prompt_embed_state")(seg.states)
            a = _dense(cfg, cfg.width, "prompt_embed_action")(seg.actions)
            own = interleave(r + t_emb, s + t_emb, a + t_emb)
            own_mask = jnp.repeat(seg.mask & (switch.trajectory > 0), 3, axis=1)
        if not shared:
            return PromptTokens(shared=jnp.zeros((groups, 0, cfg.width), cfg.dtype),
                                shared_mask=jnp.zeros((groups, 0), bool), own=own,
                                own_mask=own_mask)
        return PromptTokens(shared=jnp.concatenate(shared, axis=1),
                            shared_mask=jnp.concatenate(shared_mask, axis=1), own=own,
                            own_mask=own_mask)


class DecisionTransformer(nn.Module):
    """Predicts a_t for every step of a left-padded segment, given a prompt."""

    config: ModelConfig

    @nn.compact
    def __call__(self, segment: Segment, prompt: PromptInputs, switch: PromptSwitch, *,
                 deterministic: bool = True) -> jax.Array:
        """Actions [B, K, act_dim] in [-1, 1]; step t reads the prompt,
        R_<=t, s_<=t, a_<t.

        Two streams: the shared tokens once per group, and each sequence's own tokens reading them
        as a prefix (Prompt-DT's ``[prompt, segment]`` without copying the prefix).
        """
        cfg = self.config
        b, k = segment.mask.shape
        t_emb = nn.Embed(cfg.max_timestep, cfg.width, dtype=cfg.dtype, name="embed_timestep")(
            jnp.clip(segment.timesteps, 0, cfg.max_timestep - 1))  # (B, K, width)
        r = _dense(cfg, cfg.width, "embed_return")(segment.returns[..., None])
        s = _dense(cfg, cfg.width, "embed_state")(segment.states)
        a = _dense(cfg, cfg.width, "embed_action")(segment.actions)
        x = _layer_norm(cfg, "embed_ln")(interleave(r + t_emb, s + t_emb, a + t_emb))
        tokens = Prompt(cfg, name="prompt")(prompt, switch, b)
        x = jnp.concatenate([tokens.own, x], axis=1)  # (B, Pt + 3K, width)
        mask = jnp.concatenate([tokens.own_mask, jnp.repeat(segment.mask, 3, axis=1)], axis=1)
        group, per_group = (None, 1) if prompt.group is None else (prompt.group,
                                                                   prompt.per_group)
        if per_group and prompt.task.shape[0] * per_group != b:
            raise ValueError(f"PromptInputs: {prompt.task.shape[0]} task rows x per_group "
                             f"{per_group} is not the batch of {b} sequences")
        drop = nn.Dropout(cfg.dropout)  # GPT-2's embedding dropout
        x = drop(x, deterministic=deterministic)
        shared, shared_mask = None, None
        if tokens.shared.shape[1]:
            shared = drop(tokens.shared, deterministic=deterministic)
            shared_mask = tokens.shared_mask
        at_states = slice(tokens.own.shape[1] + 1, None, 3)  # the rows of s_0, s_1, ...
        for i in range(cfg.layers):  # the last block computes only the rows the head reads
            shared, x = Block(cfg, name=f"h_{i}")(
                shared, shared_mask, x, mask, group, per_group, deterministic=deterministic,
                queries=at_states if i == cfg.layers - 1 else None)
        x = nn.LayerNorm(1e-5, name="ln_f")(x)  # (B, K, width), float32 from here
        return jnp.tanh(nn.Dense(cfg.act_dim, name="predict_action")(x))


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
