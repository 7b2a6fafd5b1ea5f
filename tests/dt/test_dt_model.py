"""The decision transformer and its prompts: causality, token layouts, masking, the loss."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxthesis.dt import model as M
from jaxthesis.dt.losses import action_loss

SIZES = dict(state_dim=3, act_dim=2, task_dim=2, max_timestep=30, context=5, layers=1,
             width=16, inner=32, dropout=0.0)
N_LEARNED, TRAJ_STEPS = 2, 3


def per_sequence(tokens):
    """[B, P, width] tokens and [B, P] mask, the prompt each sequence reads (ungrouped: G = B)."""
    return (jnp.concatenate([tokens.shared, tokens.own], axis=-2),
            jnp.concatenate([tokens.shared_mask, tokens.own_mask], axis=-1))


def init(config, seed=0):
    return jax.jit(functools.partial(M.init_params, config))(jax.random.PRNGKey(seed))


def apply(config):
    """The model's jitted apply (``deterministic`` and ``rngs`` static / keyword)."""
    return jax.jit(M.DecisionTransformer(config).apply, static_argnames="deterministic")


def inputs(config, key, batch=2):
    k = jax.random.split(key, 8)
    seg = M.Segment(states=jax.random.normal(k[0], (batch, config.context, 3)),
                    actions=jax.random.uniform(k[1], (batch, config.context, 2), minval=-1),
                    returns=jax.random.normal(k[2], (batch, config.context)),
                    timesteps=jnp.broadcast_to(jnp.arange(config.context) + 4,
                                               (batch, config.context)),
                    mask=jnp.ones((batch, config.context), bool))
    traj = None
    if config.trajectory_steps:
        traj = M.Segment(states=jax.random.normal(k[3], (batch, TRAJ_STEPS, 3)),
                         actions=jax.random.normal(k[4], (batch, TRAJ_STEPS, 2)),
                         returns=jax.random.normal(k[5], (batch, TRAJ_STEPS)),
                         timesteps=jnp.broadcast_to(jnp.arange(TRAJ_STEPS), (batch, TRAJ_STEPS)),
                         mask=jnp.ones((batch, TRAJ_STEPS), bool))
    return seg, M.PromptInputs(task=jax.random.normal(k[6], (batch, 2)), trajectory=traj)


@pytest.fixture(scope="module")
def union():
    """A model with every prompt part (all five methods) and its parameters."""
    config = M.config_for(M.METHODS, learned=N_LEARNED, trajectory_steps=TRAJ_STEPS, **SIZES)
    return config, init(config)


def test_no_output_depends_on_a_later_input(union):
    """For every method at once (switches vmapped): d a_t / d x_u is 0 for every later input u
    (R_u, s_u for u > t; a_u for u >= t) and nonzero for every earlier one."""
    config, params = union
    seg, prompt = inputs(config, jax.random.PRNGKey(1), batch=1)
    switches = jax.tree.map(lambda *x: jnp.stack(x),
                            *[M.switch_for(m, N_LEARNED) for m in M.METHODS])

    def out(states, actions, returns, switch):
        s = seg.replace(states=states, actions=actions, returns=returns)
        return M.DecisionTransformer(config).apply({"params": params}, s, prompt, switch)[0]

    jac = jax.jit(jax.vmap(jax.jacobian(out, argnums=(0, 1, 2)), (None, None, None, 0)))(
        seg.states, seg.actions, seg.returns, switches)
    # |d a_t / d x_u| summed over every dimension but (method, t, u): [methods, K out, K in]
    dep = [np.abs(np.asarray(j)).reshape(len(M.METHODS), 5, 2, 1, 5, -1).sum(axis=(2, 3, 5))
           for j in jac]
    t, u = np.meshgrid(np.arange(5), np.arange(5), indexing="ij")
    for name, d, later in zip(("states", "actions", "returns"), dep, (u > t, u >= t, u > t)):
        for i, method in enumerate(M.METHODS):
            assert np.all(d[i][later] == 0), f"{method}: a_t depends on a later {name}"
            assert np.all(d[i][~later] > 0), f"{method}: a_t ignores an earlier {name}"


@pytest.mark.parametrize("method, tokens", [
    ("dt", 0), ("task", 3), ("pure-learned", 3 * N_LEARNED),
    ("task-learned", 3 * (1 + N_LEARNED)), ("trajectory", 3 * TRAJ_STEPS)])
def test_each_method_alone_has_its_prompt_size(method, tokens):
    config = M.config_for((method,), learned=N_LEARNED, trajectory_steps=TRAJ_STEPS, **SIZES)
    assert config.prompt_tokens == tokens
    shapes = jax.eval_shape(functools.partial(M.init_params, config), jax.random.PRNGKey(0))
    prompt = shapes.get("prompt", {})
    assert ("task_mlp_0" in prompt) == (method in ("task", "task-learned"))
    assert ("learned_prompt" in prompt) == (method in ("pure-learned", "task-learned"))
    if "learned_prompt" in prompt:
        assert prompt["learned_prompt"].shape == (3, N_LEARNED, 16)  # [z_R, z_s, z_a]
    assert ("prompt_embed_state" in prompt) == (method == "trajectory")


def test_token_layout_of_every_method(union):
    """The union's prompt: [c, z_R (n), c, z_s (n), c, z_a (n), (R, s, a) x J H]; each method's
    switch turns on exactly its tokens."""
    config, params = union
    _, prompt = inputs(config, jax.random.PRNGKey(2))
    switches = jax.tree.map(lambda *x: jnp.stack(x),
                            *[M.switch_for(m, N_LEARNED) for m in M.METHODS])
    run = jax.jit(jax.vmap(lambda sw: per_sequence(M.Prompt(config).apply(
        {"params": params["prompt"]}, prompt, sw, 2))))
    toks, mask = run(switches)  # [methods, B, P, width], [methods, B, P]
    n, p = 1 + N_LEARNED, 3 * (1 + N_LEARNED) + 3 * TRAJ_STEPS
    assert toks.shape == (5, 2, p, 16) and mask.shape == (5, 2, p)
    task = np.zeros(p, bool)
    task[[0, n, 2 * n]] = True
    learned = np.zeros(p, bool)
    learned[:3 * n] = True
    learned &= ~task
    traj = np.arange(p) >= 3 * n
    want = {"dt": 0 * task, "task": task, "pure-learned": learned, "task-learned": task | learned,
            "trajectory": traj}
    for i, method in enumerate(M.METHODS):
        np.testing.assert_array_equal(mask[i], np.broadcast_to(want[method], (2, p)), method)
    z = params["prompt"]["learned_prompt"]
    assert float(jnp.abs(z).max()) <= 0.5  # U(-0.5, 0.5)
    c = toks[1, :, 0]  # Task-DT's token of c, the same in every copy and in Task-Learned-DT's
    for i in range(3):
        np.testing.assert_array_equal(toks[1, :, i * n], c)
        np.testing.assert_array_equal(toks[3, :, i * n], c)
        np.testing.assert_array_equal(toks[3, 0, i * n + 1:(i + 1) * n], z[i])


@pytest.mark.parametrize("embedding", M.TASK_EMBEDDINGS)
def test_the_task_token_is_its_embedding_of_c(embedding):
    """c's token, by hand in NumPy from the parameters: the author's Task-DT MLP
    relu(relu(c W0 + b0) W1 + b1) W2 + b2 (512 hidden units), or one linear layer c W + b."""
    config = M.config_for(("task",), learned=0, trajectory_steps=0, task_embedding=embedding,
                          **SIZES)
    initial = init(config, seed=4)["prompt"]  # redrawn, so that the zero-initialised biases count
    leaves, tree = jax.tree.flatten(initial)
    keys = jax.random.split(jax.random.PRNGKey(7), len(leaves))
    params = jax.tree.unflatten(tree, [0.3 * jax.random.normal(k, x.shape)
                                       for k, x in zip(keys, leaves)])
    _, prompt = inputs(config, jax.random.PRNGKey(6))
    toks, _ = per_sequence(M.Prompt(config).apply({"params": params}, prompt,
                                                  M.switch_for("task", 0), 2))

    def dense(x, name):
        return x @ np.asarray(params[name]["kernel"]) + np.asarray(params[name]["bias"])

    c = np.asarray(prompt.task)
    if embedding == "mlp":
        assert params["task_mlp_0"]["kernel"].shape == (2, 512)
        h = np.maximum(dense(np.maximum(dense(c, "task_mlp_0"), 0), "task_mlp_1"), 0)
        want = dense(h, "task_mlp_2")
    else:
        assert set(params) == {"embed_task"}
        want = dense(c, "embed_task")
    atol = 1e-6 * np.abs(want).max()  # float32 rounding of sums of 512 products
    for i in range(3):
        np.testing.assert_allclose(toks[:, i], want, rtol=1e-5, atol=atol)


def test_an_unknown_task_embedding_is_refused():
    with pytest.raises(ValueError, match="task_embedding: 'cubic'"):
        M.config_for(("task",), learned=0, trajectory_steps=0, task_embedding="cubic", **SIZES)


@pytest.mark.parametrize("method", M.METHODS)
def test_a_switched_union_model_is_exactly_the_method(union, method):
    """Members of different methods share one program: masking the union's extra parts gives
    the same actions as a model built for the method alone (with the shared parameters)."""
    config, params = union
    alone = M.config_for((method,), learned=N_LEARNED, trajectory_steps=TRAJ_STEPS, **SIZES)
    own = jax.eval_shape(functools.partial(M.init_params, alone), jax.random.PRNGKey(5))
    shared = jax.tree_util.tree_map_with_path(
        lambda path, _: _get(params, path), own)  # the union's values, the method's structure
    seg, prompt = inputs(config, jax.random.PRNGKey(3))
    switch = M.switch_for(method, N_LEARNED)
    full = apply(config)({"params": params}, seg, prompt, switch)
    prompt_alone = prompt if alone.trajectory_steps else prompt.replace(trajectory=None)
    mine = apply(alone)({"params": shared}, seg, prompt_alone, switch)
    np.testing.assert_allclose(full, mine, rtol=2e-5, atol=2e-6)


def _get(tree, path):
    for p in path:
        tree = tree[p.key]
    return tree


def test_left_padding_is_invisible(union):
    """A segment left-padded to K predicts the same actions as its valid part alone."""
    config, params = union
    seg, prompt = inputs(config, jax.random.PRNGKey(4))
    switch = M.switch_for("task-learned", N_LEARNED)
    padded = seg.replace(mask=seg.mask.at[:, :2].set(False),
                         states=seg.states.at[:, :2].set(7.0))  # garbage in the padding
    short = jax.tree.map(lambda x: x[:, 2:], seg)
    a = apply(config)({"params": params}, padded, prompt, switch)[:, 2:]
    b = apply(config)({"params": params}, short, prompt, switch)
    np.testing.assert_allclose(a, b, rtol=2e-5, atol=2e-6)


def test_dropout_only_in_training(union):
    config, params = union
    config = M.ModelConfig(**{**config.__dict__, "dropout": 0.5})
    seg, prompt = inputs(config, jax.random.PRNGKey(4))
    switch = M.switch_for("task", N_LEARNED)
    run = apply(config)
    det = [run({"params": params}, seg, prompt, switch) for _ in range(2)]
    np.testing.assert_array_equal(det[0], det[1])
    drop = run({"params": params}, seg, prompt, switch, deterministic=False,
               rngs={"dropout": jax.random.PRNGKey(0)})
    assert float(jnp.abs(drop - det[0]).max()) > 1e-3
    assert float(jnp.abs(det[0]).max()) <= 1.0  # the tanh head


def test_action_loss_masks_padding():
    pred = jnp.array([[[1.0, 2.0], [0.0, 0.0], [5.0, 5.0]]])  # [B=1, K=3, A=2]
    target = jnp.array([[[0.0, 0.0], [1.0, -1.0], [0.0, 0.0]]])
    mask = jnp.array([[True, True, False]])
    # valid squared errors: (1 + 4) + (1 + 1) = 7 over 2 steps x 2 dims = 1.75; step 3 ignored
    np.testing.assert_allclose(jax.jit(action_loss)(pred, target, mask), 1.75)
    np.testing.assert_allclose(action_loss(pred, target, jnp.zeros((1, 3), bool)), 0.0)
    grad = jax.grad(action_loss)(pred, target, mask)
    np.testing.assert_array_equal(grad[0, 2], 0.0)  # padding gets no gradient


def test_bfloat16_activations_match_float32_and_keep_float32_parameters(union):
    """Mixed precision: the same float32 parameters, the same predictions to bfloat16's ~3
    significant digits (every method at once), float32 outputs, and a bad dtype refused."""
    config, params = union
    mixed = M.ModelConfig(**{**config.__dict__, "compute_dtype": "bfloat16"})
    assert jax.tree.structure(init(mixed)) == jax.tree.structure(params)
    assert {leaf.dtype for leaf in jax.tree.leaves(init(mixed))} == {jnp.dtype("float32")}
    seg, prompt = inputs(config, jax.random.PRNGKey(3), batch=4)
    for method in M.METHODS:
        switch = M.switch_for(method, N_LEARNED)
        full = apply(config)({"params": params}, seg, prompt, switch)
        half = apply(mixed)({"params": params}, seg, prompt, switch)
        assert half.dtype == jnp.float32
        np.testing.assert_allclose(half, full, atol=3e-2, err_msg=method)
        assert np.abs(np.asarray(half) - np.asarray(full)).max() > 0, "bfloat16 not applied"
    with pytest.raises(ValueError, match="compute_dtype"):
        M.ModelConfig(**{**config.__dict__, "compute_dtype": "float16"})


class EveryRow(M.DecisionTransformer):
    """The reference: the same model with every block computing every row, the head then
    reading the rows of s_t (what the model did before its last block skipped the rest)."""

    @M.nn.compact
    def __call__(self, segment, prompt, switch, *, deterministic=True):
        cfg = self.config
        b, k = segment.mask.shape
        t_emb = M.nn.Embed(cfg.max_timestep, cfg.width, name="embed_timestep")(segment.timesteps)
        r = M._dense(cfg, cfg.width, "embed_return")(segment.returns[..., None])
        s = M._dense(cfg, cfg.width, "embed_state")(segment.states)
        a = M._dense(cfg, cfg.width, "embed_action")(segment.actions)
        x = M._layer_norm(cfg, "embed_ln")(M.interleave(r + t_emb, s + t_emb, a + t_emb))
        tokens = M.Prompt(cfg, name="prompt")(prompt, switch, b)
        x = jnp.concatenate([tokens.own, x], axis=1)
        mask = jnp.concatenate([tokens.own_mask, jnp.repeat(segment.mask, 3, axis=1)], axis=1)
        shared = tokens.shared if tokens.shared.shape[1] else None
        for i in range(cfg.layers):
            shared, x = M.Block(cfg, name=f"h_{i}")(shared, tokens.shared_mask, x, mask,
                                                    jnp.arange(b), 0, deterministic=True)
        x = M.nn.LayerNorm(1e-5, name="ln_f")(x)
        at_states = x[:, tokens.own.shape[1]:].reshape(b, k, 3, cfg.width)[:, :, 1]
        return jnp.tanh(M.nn.Dense(cfg.act_dim, name="predict_action")(at_states))


def test_the_last_block_computes_only_the_rows_the_head_reads():
    """The actions of every method equal the reference's, whose blocks compute every row."""
    config = M.config_for(M.METHODS, learned=N_LEARNED, trajectory_steps=TRAJ_STEPS,
                          **{**SIZES, "layers": 2})
    params = init(config)
    seg, prompt = inputs(config, jax.random.PRNGKey(6), batch=3)
    for method in M.METHODS:
        switch = M.switch_for(method, N_LEARNED)
        got = apply(config)({"params": params}, seg, prompt, switch)
        want = jax.jit(EveryRow(config).apply)({"params": params}, seg, prompt, switch)
        assert got.shape == (3, config.context, config.act_dim)
        np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-6, err_msg=method)
    with pytest.raises(ValueError, match="layers: 0"):
        M.ModelConfig(**{**config.__dict__, "layers": 0})


def test_a_block_is_gpt2_by_hand():
    """One block (2 heads, a padded key) against NumPy: pre-LayerNorm, masked causal attention
    over q, k, v = x W + b split in three, the ReLU MLP, both residuals; and the same rows when
    the block computes only some of them (``queries``)."""
    cfg = M.ModelConfig(state_dim=3, act_dim=2, context=4, layers=1, heads=2, width=8, inner=16,
                        dropout=0.0)
    x = jax.random.normal(jax.random.PRNGKey(0), (2, 5, 8))
    key_mask = jnp.ones((2, 5), bool).at[0, :2].set(False)
    group = jnp.arange(2)
    block = M.Block(cfg)
    params = block.init(jax.random.PRNGKey(1), None, None, x, key_mask, group, 0,
                        deterministic=True)["params"]
    params = jax.tree.map(lambda p: p + 0.1 * jax.random.normal(jax.random.PRNGKey(2), p.shape),
                          params)  # nonzero biases and LayerNorm offsets
    got = block.apply({"params": params}, None, None, x, key_mask, group, 0,
                      deterministic=True)[1]
    p = jax.tree.map(lambda a: np.asarray(a, np.float64), params)

    def ln(v, q):
        mu = v.mean(-1, keepdims=True)
        return (v - mu) / np.sqrt(((v - mu) ** 2).mean(-1, keepdims=True) + 1e-5) * q["scale"] \
            + q["bias"]

    def dense(v, q):
        return v @ q["kernel"] + q["bias"]

    v = np.asarray(x, np.float64)
    want = np.zeros_like(v)
    for b in range(2):
        h = dense(ln(v[b], p["ln_1"]), p["attn"]["c_attn"])  # [L, 3 width]
        heads = []
        for i in range(2):
            q, k, val = (h[:, j * 8 + i * 4: j * 8 + (i + 1) * 4] for j in range(3))
            logits = q @ k.T / 2.0  # sqrt(head size 4)
            allowed = np.tril(np.ones((5, 5), bool)) & np.asarray(key_mask[b])[None]
            logits = np.where(allowed, logits, -1e30)
            w = np.exp(logits - logits.max(-1, keepdims=True))
            heads.append((w / w.sum(-1, keepdims=True)) @ val)
        x1 = v[b] + dense(np.concatenate(heads, -1), p["attn"]["c_proj"])
        mlp = dense(np.maximum(dense(ln(x1, p["ln_2"]), p["c_fc"]), 0), p["c_proj"])
        want[b] = x1 + mlp
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-5)
    rows = block.apply({"params": params}, None, None, x, key_mask, group, 0,
                       deterministic=True, queries=slice(1, None, 2))[1]
    np.testing.assert_allclose(rows, want[:, 1::2], rtol=1e-5, atol=1e-5)


def test_relu_and_its_gradient_are_jax_nn_relus():
    x = jnp.array([-2.0, -0.0, 0.0, 1e-30, 3.0, jnp.nan])
    np.testing.assert_array_equal(M.relu(x), jax.nn.relu(x))
    grad = jax.grad(lambda v: jnp.sum(M.relu(v) * jnp.arange(1.0, 7.0)))(x)
    np.testing.assert_array_equal(grad, [0, 0, 0, 4, 5, 0])
    np.testing.assert_array_equal(grad, jax.grad(lambda v: jnp.sum(jax.nn.relu(v)
                                                                   * jnp.arange(1.0, 7.0)))(x))


def test_sequences_laid_out_group_by_group_read_their_rows_in_place(union):
    """``per_group``: the prefix read in place gives the gathered prefix's actions, for every
    method; a ``per_group`` that does not tile the batch is refused."""
    config, params = union
    seg, prompt = inputs(config, jax.random.PRNGKey(7), batch=4)
    laid_out = prompt.replace(task=prompt.task[:2], group=jnp.array([0, 0, 1, 1]))
    for method in M.METHODS:
        switch = M.switch_for(method, N_LEARNED)
        gathered = apply(config)({"params": params}, seg, laid_out, switch)
        in_place = apply(config)({"params": params}, seg, laid_out.replace(per_group=2), switch)
        np.testing.assert_allclose(in_place, gathered, rtol=1e-5, atol=1e-6, err_msg=method)
    with pytest.raises(ValueError, match="2 task rows x per_group 3 is not the batch of 4"):
        apply(config)({"params": params}, seg, laid_out.replace(per_group=3),
                      M.switch_for("task", N_LEARNED))
