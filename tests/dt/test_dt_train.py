"""Data on the device, segment and prompt sampling, and Algorithm 1 overfitting a tiny dataset."""

import dataclasses

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxthesis.dt import data as D
from jaxthesis.dt import model as M
from jaxthesis.dt import train as T
from jaxthesis.dt.losses import squared_error_sum


def test_returns_to_go_by_hand():
    rewards = np.array([[1.0, 2.0, 3.0, 0.0]])  # the last step is padding
    np.testing.assert_array_equal(D.returns_to_go(rewards), [[6.0, 5.0, 3.0, 0.0]])


def toy_episodes(n_tasks=2, n_episodes=3, horizon=12, seed=0) -> D.Episodes:
    """Steps numbered in their data: state[..., 0] = task, [..., 1] = episode, [..., 2] = t."""
    rng = np.random.default_rng(seed)
    lengths = rng.integers(3, horizon + 1, (n_tasks, n_episodes)).astype(np.int32)
    lengths[0, 0] = horizon
    task, ep, t = np.meshgrid(np.arange(n_tasks), np.arange(n_episodes), np.arange(horizon),
                              indexing="ij")
    valid = t < lengths[..., None]
    states = np.stack([task, ep, t], -1).astype(np.float32) * valid[..., None]
    actions = np.stack([t / horizon, -t / horizon], -1).astype(np.float32) * valid[..., None]
    returns = (horizon - t).astype(np.float32) * valid
    return D.Episodes(states=states, actions=actions, returns=returns, lengths=lengths)


def test_segments_are_left_padded_windows_inside_one_episode():
    eps = toy_episodes()
    seg, task = jax.jit(D.sample_segments, static_argnums=(2, 3))(
        jax.tree.map(jnp.asarray, eps), jax.random.PRNGKey(0), 64, 5)
    seg, task = jax.tree.map(np.asarray, (seg, task))
    chex.assert_shape((seg.states, task), ((128, 5, 3), (128,)))
    np.testing.assert_array_equal(task, np.repeat([0, 1], 64))  # 64 from every task
    for i in range(128):
        on = seg.mask[i]
        k = on.sum()
        assert k >= 1 and np.all(on[5 - k:]) and not np.any(on[:5 - k])  # left padding
        s = seg.states[i, on]
        assert np.all(s[:, 0] == task[i]) and np.all(s[:, 1] == s[0, 1])  # one episode
        np.testing.assert_array_equal(s[:, 2], np.arange(s[0, 2], s[0, 2] + k))  # consecutive
        np.testing.assert_array_equal(seg.timesteps[i, on], s[:, 2])
        assert s[-1, 2] < eps.lengths[task[i], int(s[0, 1])]  # never past the episode's end
        assert np.all(seg.states[i, ~on] == 0) and np.all(seg.returns[i, ~on] == 0)
    assert seg.mask.sum(1).min() < 5 < seg.mask.sum(1).max() + 1  # some cut at the end


def test_trajectory_prompts_take_the_steps_before_the_end():
    eps = jax.tree.map(jnp.asarray, toy_episodes())
    task = jnp.array([0, 1, 1])
    seg = jax.jit(D.sample_prompts, static_argnames=("episodes", "steps", "crop"))(
        eps, jax.random.PRNGKey(1), task, episodes=2, steps=2)
    assert seg.states.shape == (3, 4, 3)
    s = np.asarray(seg.states).reshape(3, 2, 2, 3)
    for b in range(3):
        for j in range(2):
            length = int(eps.lengths[int(task[b]), int(s[b, j, 1, 1])])
            # Prompt-DT's last_few: steps len - H - 1 .. len - 2
            np.testing.assert_array_equal(s[b, j, :, 2], [length - 3, length - 2])
            assert np.all(s[b, j, :, 0] == task[b])


def test_state_normalisation_uses_training_tasks_only(tmp_path):
    from jaxthesis.datasets.dataset import Dataset, TaskData
    from jaxthesis.datasets.storage import Episodes

    def task(index, split, offset):
        obs = np.full((2, 4, 1), offset, np.float32)
        obs[:, :, 0] += np.arange(4)  # 0..3 + offset
        rew = np.ones((2, 4), np.float32)
        ep = Episodes(observations=obs, actions=np.zeros((2, 4, 1), np.float32), rewards=rew,
                      terminals=np.zeros((2, 4), bool), timeouts=np.zeros((2, 4), bool),
                      lengths=np.full(2, 4, np.int32), final_observations=obs[:, -1])
        return TaskData(index=index, split=split, param=np.array([offset], np.float32),
                        episodes=ep, prompt=np.array([False, True]), expert_return=4.0 + index,
                        random_return=0.0, record={})

    manifest = {"suite": "toy", "quality": "expert", "train": [0, 1], "test": [2],
                "episode_length": 4, "tasks": [{"param": [0.0]}, {"param": [0.0]},
                                               {"param": [1000.0]}]}
    ds = Dataset(path=tmp_path, manifest=manifest,
                 tasks=(task(0, "train", 0.0), task(1, "train", 0.0), task(2, "test", 1000.0)))
    data = D.suite_data(ds, return_scale=2.0)
    np.testing.assert_allclose(data.state_mean, [1.5])  # 0..3: the test task's 1000 is unseen
    np.testing.assert_allclose(data.state_std, [np.sqrt(1.25) + 1e-6], rtol=1e-6)
    np.testing.assert_allclose(data.train.returns[0, 0], [2.0, 1.5, 1.0, 0.5])  # (4..1) / 2
    np.testing.assert_allclose(data.targets, [4.0, 4.0, 4.0])  # the highest episode return
    delayed = D.suite_data(ds, return_scale=2.0, delayed=True)
    np.testing.assert_allclose(delayed.train.returns[0, 0], [2.0, 2.0, 2.0, 2.0])
    assert data.train.states.shape == (2, 1, 4, 1) and data.prompts.states.shape == (3, 1, 4, 1)
    assert data.dropped_tasks == ()
    # a task whose expert failed its keep rule is left out; with it every test task is gone
    manifest["tasks"][1].update(task=1, stats={"kept": 0.0})
    assert D.suite_data(ds, return_scale=2.0).train_tasks == (0,)
    manifest["tasks"][2].update(task=2, stats={"kept": 0.0})
    with pytest.raises(ValueError, match="expert failed on every test task"):
        D.suite_data(ds)


def fit_sign_task(method: str, context: int, compute_dtype: str = "float32"):
    """Trains ``method`` for 300 steps on actions tanh(s * c) with c = +1 on task 0 and -1 on
    task 1, both tasks visiting the same states; returns (state, first chunk's metrics,
    second chunk's metrics)."""
    rng = np.random.default_rng(0)
    n, n_ep, horizon = 2, 4, 16
    states = np.repeat(rng.normal(size=(1, n_ep, horizon, 3)), n, axis=0).astype(np.float32)
    c = np.array([[1.0], [-1.0]], np.float32)
    actions = np.tanh(states[..., :2] * c[:, None, None, :]).astype(np.float32)
    eps = D.Episodes(states=states, actions=actions,
                     returns=np.zeros((n, n_ep, horizon), np.float32),
                     lengths=np.full((n, n_ep), horizon, np.int32))
    data = jax.device_put(T.TrainData(episodes=eps, task=jnp.asarray(c), prompts=eps))
    config = M.config_for((method,), learned=0, trajectory_steps=0, state_dim=3, act_dim=2,
                          task_dim=1, max_timestep=horizon, context=context, layers=1, width=32,
                          inner=64, dropout=0.0, compute_dtype=compute_dtype)
    settings = T.TrainSettings(steps_per_chunk=150, num_chunks=2, per_task=8, warmup_steps=10)
    trainer = T.make_train(config, settings, data)
    hypers = T.Hyper(learning_rate=jnp.float32(3e-3), switch=M.switch_for(method, 0))
    state = jax.jit(trainer.init)(jax.random.PRNGKey(0), hypers)
    chunk = jax.jit(trainer.chunk, compiler_options=T.CHUNK_COMPILER_OPTIONS)  # as the study's
    state, first = chunk(state)
    state, second = chunk(state)
    return state, first, second


@pytest.mark.parametrize("compute_dtype", M.COMPUTE_DTYPES)
def test_training_overfits_a_tiny_dataset(compute_dtype):
    """Actions that are a fixed function of the state and the task parameter: Algorithm 1 must
    fit them (a broken loss, mask, optimiser or batch pipeline does not), in float32 and in
    bfloat16 mixed precision."""
    state, first, second = fit_sign_task("task", context=4, compute_dtype=compute_dtype)
    assert int(state.step) == 300
    start, end = float(first["loss"][0]), float(second["loss"][-20:].mean())
    assert end < 0.02 and end < start / 10, (start, end)
    np.testing.assert_allclose(first["learning_rate"][:2], [3e-4, 6e-4], rtol=1e-6)  # warmup


def test_only_the_task_token_tells_the_tasks_apart_at_context_1():
    """With one step of context nothing but c says which sign the action has: Task-DT fits it,
    plain DT can at best predict 0, a loss of E[tanh(s)^2] ~ 0.39."""
    (_, _, task), (_, _, dt) = (fit_sign_task(m, context=1) for m in ("task", "dt"))
    task_end, dt_end = float(task["loss"][-20:].mean()), float(dt["loss"][-20:].mean())
    assert task_end < 0.03 and dt_end > 0.3, (task_end, dt_end)


def test_microbatches_give_the_whole_batch_gradient_in_less_memory():
    """Gradient accumulation over 4 pieces of a padded batch equals the whole batch's eq. (2.4)
    loss and gradient (a mean of the pieces' means would not: their valid counts differ), and
    the compiled step holds fewer temporary bytes."""
    eps = jax.tree.map(jnp.asarray, toy_episodes(n_tasks=2, n_episodes=3, horizon=12))
    data = T.TrainData(episodes=eps, task=jnp.array([[1.0], [-1.0]]), prompts=eps)
    config = M.config_for(("task-learned", "trajectory"), learned=2, trajectory_steps=2,
                          state_dim=3, act_dim=2, task_dim=1, max_timestep=12, context=5,
                          layers=2, width=32, inner=128, dropout=0.0)
    whole = T.TrainSettings(steps_per_chunk=1, num_chunks=1, per_task=128, prompt_steps=2)
    pieces = dataclasses.replace(whole, microbatches=4)
    segments, prompt = T.make_batch(config, whole, data, jax.random.PRNGKey(0))
    counts = segments.mask.reshape(4, -1).sum(1)
    assert len(set(np.asarray(counts).tolist())) > 1  # the pieces hold unequal valid steps
    params = M.init_params(config, jax.random.PRNGKey(1))
    switch = M.switch_for("task-learned", 2)
    args = (params, segments, prompt, switch, jax.random.PRNGKey(2))
    programs = [jax.jit(T.make_loss_and_grad(config, s)) for s in (whole, pieces)]
    (loss, grads), (loss4, grads4) = (p(*args) for p in programs)
    np.testing.assert_allclose(loss4, loss, rtol=1e-5)
    chex.assert_trees_all_close(grads4, grads, rtol=1e-4, atol=1e-7)
    temp = [p.lower(*args).compile().memory_analysis().temp_size_in_bytes for p in programs]
    assert temp[1] < 0.5 * temp[0], temp


@pytest.mark.parametrize("method", M.METHODS)
def test_a_grouped_prompt_gives_the_loss_and_gradient_of_each_sequence_alone(method):
    """make_batch's prompt runs its task and learned tokens once per task (``group``). The
    reference is a loop: each sequence run alone with its own task row, the squared errors and
    their gradients summed and divided by the batch's valid count; same to float32 rounding."""
    eps = jax.tree.map(jnp.asarray, toy_episodes(n_tasks=3, n_episodes=3, horizon=12))
    data = T.TrainData(episodes=eps, task=jnp.array([[1.0], [-1.0], [0.5]]), prompts=eps)
    config = M.config_for(M.METHODS, learned=2, trajectory_steps=2, state_dim=3, act_dim=2,
                          task_dim=1, max_timestep=12, context=5, layers=2, width=32, inner=64,
                          dropout=0.0)
    settings = T.TrainSettings(steps_per_chunk=1, num_chunks=1, per_task=3, prompt_steps=2)
    segments, prompt = T.make_batch(config, settings, data, jax.random.PRNGKey(0))
    chex.assert_shape((prompt.task, prompt.group), ((3, 1), (9,)))
    params = M.init_params(config, jax.random.PRNGKey(1))
    switch, key = M.switch_for(method, 2), jax.random.PRNGKey(2)
    loss, grads = jax.jit(T.make_loss_and_grad(config, settings))(params, segments, prompt,
                                                                  switch, key)
    alone = jax.jit(jax.value_and_grad(T.make_loss(config, squared_error_sum)))
    def row(tree, b):
        return jax.tree.map(lambda x: x[b:b + 1], tree)

    parts = [alone(params, row(segments, b),
                   M.PromptInputs(task=data.task[prompt.group[b]][None],
                                  trajectory=row(prompt.trajectory, b)),
                   switch, key) for b in range(9)]
    count = float(segments.mask.sum()) * config.act_dim
    want, want_grads = jax.tree.map(lambda *x: sum(x) / count, *parts)
    np.testing.assert_allclose(loss, want, rtol=1e-5)
    for (path, g), w in zip(jax.tree_util.tree_flatten_with_path(grads)[0],
                            jax.tree.leaves(want_grads)):
        scale = float(jnp.abs(w).max()) or 1.0
        np.testing.assert_allclose(g / scale, w / scale, atol=1e-5, err_msg=str(path))


def test_the_study_compiles_its_chunks_with_the_chunk_compiler_options(tmp_path):
    """The study's training program reaches XLA with ``CHUNK_COMPILER_OPTIONS`` (cuBLAS's gemms
    on a GPU): the module options XLA dumps for it name them (a CPU compile carries them too)."""
    from jaxthesis.dt.study import training_programs

    eps = jax.tree.map(jnp.asarray, toy_episodes(n_tasks=2, n_episodes=2, horizon=8))
    data = T.TrainData(episodes=eps, task=jnp.array([[1.0], [-1.0]]), prompts=eps)
    config = M.config_for(("dt",), learned=0, trajectory_steps=0, state_dim=3, act_dim=2,
                          task_dim=1, max_timestep=8, context=2, layers=1, width=8, inner=16)
    settings = T.TrainSettings(steps_per_chunk=1, num_chunks=1, per_task=2)
    init, chunk = training_programs(config, settings)
    hypers = T.Hyper(learning_rate=jnp.float32([1e-4]), switch=jax.tree.map(
        lambda x: jnp.asarray(x)[None], M.switch_for("dt", 0)))
    state = init(jax.random.PRNGKey(0)[None], hypers)
    # XLA dumps only what it compiles, and the persistent cache's key ignores the dump folder:
    # keep this program out of the cache, so that a rerun compiles (and dumps) it again
    min_seconds = jax.config.jax_persistent_cache_min_compile_time_secs
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 1e9)
    try:
        chunk.lower(state, data).compile({"xla_dump_to": str(tmp_path)})
    finally:
        jax.config.update("jax_persistent_cache_min_compile_time_secs", min_seconds)
    options = [p.read_text() for p in tmp_path.glob("*.debug_options")]
    assert options, "XLA dumped no module options"
    for name, value in T.CHUNK_COMPILER_OPTIONS.items():
        assert all(f"{name}: {str(value).lower()}" in text for text in options), options


def test_new_hyperparameters_seeds_and_chunks_reuse_the_compiled_chunk():
    """A sweep is one program: the study's chunk, run for several chunks, then for members of
    other seeds, learning rates and methods (the union model's switches), traces once."""
    from jaxthesis.dt.study import member_programs

    eps = jax.tree.map(jnp.asarray, toy_episodes(n_tasks=2, n_episodes=2, horizon=8))
    data = T.TrainData(episodes=eps, task=jnp.array([[1.0], [-1.0]]), prompts=eps)
    config = M.config_for(("task", "dt"), learned=0, trajectory_steps=0, state_dim=3,
                          act_dim=2, task_dim=1, max_timestep=8, context=2, layers=1, width=8,
                          inner=24)  # a size no other test compiles: a fresh program
    settings = T.TrainSettings(steps_per_chunk=2, num_chunks=3, per_task=2)
    chex.clear_trace_counter()  # a second trace of the chunk (a new compile) raises
    init, chunk = member_programs(T.make_init(config, settings),
                                  chex.assert_max_traces(T.make_chunk(config, settings), n=1))

    def members(rates, methods):
        return T.Hyper(learning_rate=jnp.float32(rates), switch=jax.tree.map(
            lambda *x: jnp.stack(x), *[M.switch_for(m, 0) for m in methods]))

    state = init(jax.random.split(jax.random.PRNGKey(0), 2), members([1e-4, 1e-3], ["dt"] * 2))
    for _ in range(2):
        state, _ = chunk(state, data)
    other = init(jax.random.split(jax.random.PRNGKey(5), 2), members([3e-4, 1e-4],
                                                                     ["task", "dt"]))
    chunk(other, data)
    with pytest.raises(AssertionError, match="traced > 1 times"):  # so the guard guards
        chunk(jax.tree.map(lambda x: x[:1], other), data)  # one member: another shape
