"""Decision-transformer training step and evaluation round: jaxthesis vs Hugging Face's
``DecisionTransformerModel`` (PyTorch, eager and under ``torch.compile``) at the paper's
configuration, in one run.

    python benchmarks/dt_train_step.py                  # GPU: the paper's sizes
    python benchmarks/dt_train_step.py --tiny           # CPU smoke run, tiny sizes
    python benchmarks/dt_train_step.py --no-train       # only the evaluation rounds

Training: table B.9's model (3 layers, 1 head, width 128, ReLU, dropout 0.1, K = 20), inner 512
(Prompt-DT's code), at the paper's batch, 16 segments x the suite's training tasks
(cheetah-velocity: 35 -> 560), on synthetic data already on the device. Ours samples each batch
inside the jitted step (the real pipeline: segment gather, masks, prompts) and runs ``--chunk``
steps per call as a ``lax.scan``; rows: plain DT (60 tokens, the peer's layout) and
Task-Learned-DT (Cheetah: n = 15, 48 prompt tokens more), one member and three seeds vmapped
(the paper's 3 seeds in one program). Prompt sizes are the suite's (tables B.10, B.11).
``--methods-row`` adds the other three methods alone and all five as one vmapped program in
their union layout (every member pays for the longest prompt; what ``jaxthesis dt --methods
...`` runs), to weigh that against one program per method (what ``jaxthesis table`` runs), each
method as ``--methods-seeds`` vmapped seeds (a table's run: 3); ``--microbatches M`` times every
row with each step's gradient in M pieces (what ``jaxthesis table`` runs for ML10). The peer
runs the same model size and batch, fixed tensors on the GPU, AdamW with warmup, clip 0.25 and
the masked MSE; steps/s over ``--torch-steps`` steps after 10 warmup steps (whose time, the
compilation's, is reported), eagerly and under each ``--torch-modes`` mode of
``torch.compile`` (see :func:`time_torch`).

Evaluation: one round of Algorithm 2 (5 test tasks x 20 episodes, the suite's horizon) of an
untrained Task-Learned-DT through :func:`jaxthesis.dt.evaluate.make_evaluate`, first call
(with compilation) and a second call, on each MJX suite registered; on a Meta-World suite
(``--eval-suites ml1-pick-place``) through :func:`~jaxthesis.dt.evaluate.evaluate_vector`
over a VectorEnv of CPU workers, beside one env stepped alone as the reference does. ``--full``
also times a whole Cheetah-Velocity training (60,000 steps, 3 seeds vmapped) in chunks of
``--chunk``.

Our training chunks compile with :data:`jaxthesis.dt.train.CHUNK_COMPILER_OPTIONS` (cuBLAS's
gemms, not XLA's Triton fusions), as ``jaxthesis dt`` runs them; ``--triton-gemm`` compiles
them with XLA's defaults instead, for the comparison.

Prints a Markdown table; writes ``$OUT/dt_train_step.json`` when ``OUT`` is set.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time

import jax
import jax.numpy as jnp
import numpy as np

from jaxthesis.dt import model as M
from jaxthesis.dt.config import DEFAULT_TRAJECTORY_PROMPT, LEARNED_TOKENS, TRAJECTORY_PROMPT
from jaxthesis.dt.data import Episodes
from jaxthesis.dt.evaluate import (
    EvalSettings,
    EvalTasks,
    episode_key,
    evaluate_vector,
    make_evaluate,
    make_policy,
)
from jaxthesis.dt.train import (
    CHUNK_COMPILER_OPTIONS,
    Hyper,
    TrainData,
    TrainSettings,
    make_chunk,
    make_init,
)


def chunk_options(args) -> dict:
    """The training chunk's compiler options: jaxthesis's, or XLA's defaults (--triton-gemm)."""
    return {} if args.triton_gemm else CHUNK_COMPILER_OPTIONS


SUITE_SIZES = {  # state, action, task dims; training tasks; horizon
    "cheetah-velocity": (20, 6, 1, 35, 200),
    "ant-direction": (27, 8, 1, 45, 200),
    "maze2d": (4, 2, 2, 21, 600),
}


def synthetic_data(state_dim, act_dim, task_dim, tasks, episodes, horizon, seed=0):
    rng = np.random.default_rng(seed)
    eps = Episodes(
        states=rng.normal(size=(tasks, episodes, horizon, state_dim)).astype(np.float32),
        actions=rng.uniform(-1, 1, (tasks, episodes, horizon, act_dim)).astype(np.float32),
        returns=rng.normal(size=(tasks, episodes, horizon)).astype(np.float32),
        lengths=np.full((tasks, episodes), horizon, np.int32))
    return jax.device_put(TrainData(episodes=eps, task=jnp.asarray(
        rng.normal(size=(tasks, task_dim)), jnp.float32), prompts=eps))


def sizes_and_data(args):
    """Sets table B.9's model and batch sizes on ``args`` (tiny ones with ``args.tiny``) and
    returns (synthetic data of the suite on the device, model dims, batch)."""
    state_dim, act_dim, task_dim, n_tasks, horizon = SUITE_SIZES[args.suite]
    args.per_task, args.context, args.layers, args.width = 16, 20, 3, 128
    episodes = 50
    if args.tiny:
        args.per_task, args.context, args.layers, args.width = 2, 4, 1, 16
        n_tasks, episodes = 3, 4
    data = synthetic_data(state_dim, act_dim, task_dim, n_tasks, episodes, horizon)
    return data, (state_dim, act_dim, task_dim, horizon), args.per_task * n_tasks


def model_config(args, methods, state_dim, act_dim, task_dim, horizon):
    methods = (methods,) if isinstance(methods, str) else methods
    return M.config_for(methods, learned=args.learned, trajectory_steps=args.trajectory_steps,
                        state_dim=state_dim, act_dim=act_dim, task_dim=task_dim,
                        max_timestep=horizon, context=args.context, layers=args.layers,
                        width=args.width, inner=4 * args.width, dropout=0.1,
                        compute_dtype=args.compute_dtype)


def time_jax(args, method, seeds, data, dims) -> dict:
    """``method``: one method, or a tuple of methods in their union layout (what ``jaxthesis dt
    --methods ...`` runs), each trained as ``seeds`` vmapped members."""
    methods = tuple(m for m in ((method,) if isinstance(method, str) else method)
                    for _ in range(seeds))
    members = len(methods)
    config = model_config(args, tuple(dict.fromkeys(methods)), *dims)
    settings = TrainSettings(steps_per_chunk=args.chunk, num_chunks=1, per_task=args.per_task,
                             microbatches=args.microbatches)
    hypers = [Hyper(learning_rate=jnp.float32(1e-4), switch=M.switch_for(m, args.learned))
              for m in methods]
    hypers = jax.tree.map(lambda *x: jnp.stack(x), *hypers)
    keys = jax.random.split(jax.random.PRNGKey(0), members)
    state = jax.jit(jax.vmap(make_init(config, settings)))(keys, hypers)
    chunk = jax.jit(jax.vmap(make_chunk(config, settings), (0, None)),
                    compiler_options=chunk_options(args))
    start = time.perf_counter()
    state, metrics = chunk(state, data)
    jax.block_until_ready(metrics)
    first = time.perf_counter() - start
    runs = []
    for _ in range(args.repeats):
        start = time.perf_counter()
        state, metrics = chunk(state, data)
        jax.block_until_ready(metrics)
        runs.append(time.perf_counter() - start)
    best = min(runs)
    return {"impl": "jaxthesis", "method": method if isinstance(method, str) else
            " + ".join(method), "members": members,
            "tokens": config.prompt_tokens + 3 * args.context, "compile_and_first_s": first,
            "steps_per_s": args.chunk / best, "member_steps_per_s": members * args.chunk / best,
            "ms_per_step": 1e3 * best / args.chunk,
            "loss_finite": bool(np.isfinite(np.asarray(metrics["loss"])).all())}


TORCH_MODES = ("eager", "default", "reduce-overhead")  # eager, then torch.compile's modes


def time_torch(args, batch, state_dim, act_dim, horizon, mode: str = "eager",
               optimizer: str = "outside") -> dict | None:
    """Hugging Face's model, one training step at a time: ``mode`` "eager" (the historical
    peer: boolean-indexed loss, foreach AdamW, LambdaLR) or a ``torch.compile`` mode of the
    model and its masked loss (multiplied by the mask: no data-dependent shapes; fused AdamW,
    its learning rate a tensor), with clipping and the AdamW update compiled with them
    (``optimizer="inside"``) or run eagerly (``"outside"``)."""
    try:
        import torch
        from transformers import DecisionTransformerConfig, DecisionTransformerModel
    except ImportError as err:
        print(f"PyTorch peer skipped: {err}")
        return None
    device = "cuda" if torch.cuda.is_available() else "cpu"
    torch.manual_seed(0)
    cfg = DecisionTransformerConfig(
        state_dim=state_dim, act_dim=act_dim, hidden_size=args.width, max_ep_len=horizon,
        action_tanh=True, n_layer=args.layers, n_head=1, n_inner=4 * args.width,
        activation_function="relu", resid_pdrop=0.1, embd_pdrop=0.1, attn_pdrop=0.1,
        n_positions=1024)
    model = DecisionTransformerModel(cfg).to(device).train()
    k = args.context
    g = torch.Generator(device="cpu").manual_seed(0)
    states = torch.randn(batch, k, state_dim, generator=g).to(device)
    actions = (torch.rand(batch, k, act_dim, generator=g) * 2 - 1).to(device)
    rtg = torch.randn(batch, k, 1, generator=g).to(device)
    timesteps = torch.randint(0, horizon, (batch, k), generator=g).to(device)
    mask = torch.ones(batch, k, dtype=torch.long, device=device)
    mixed = args.compute_dtype == "bfloat16"  # the same mixed precision: autocast's bfloat16

    def forward():
        with torch.autocast(device_type=device, dtype=torch.bfloat16, enabled=mixed):
            return model(states=states, actions=actions, rewards=None, returns_to_go=rtg,
                         timesteps=timesteps, attention_mask=mask,
                         return_dict=True).action_preds.float()

    if mode == "eager":
        opt = torch.optim.AdamW(model.parameters(), lr=1e-4, weight_decay=1e-4)
        sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda s: min((s + 1) / 10_000, 1))

        def step(_):
            pred = forward().reshape(-1, act_dim)[mask.reshape(-1) > 0]
            target = actions.reshape(-1, act_dim)[mask.reshape(-1) > 0]
            loss = torch.mean((pred - target) ** 2)
            opt.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), 0.25)
            opt.step()
            sched.step()
    else:
        lr = torch.tensor(1e-4, device=device)  # a tensor: changing it recompiles nothing
        opt = torch.optim.AdamW(model.parameters(), lr=lr, weight_decay=1e-4,
                                fused=device == "cuda")
        valid = mask[..., None].float()

        def loss_fn():
            return ((forward() - actions) ** 2 * valid).sum() / (valid.sum() * act_dim)

        def update():
            torch.nn.utils.clip_grad_norm_(model.parameters(), 0.25)
            opt.step()

        loss_fn = torch.compile(loss_fn, mode=mode)
        if optimizer == "inside":
            update = torch.compile(update, mode=mode)

        def step(i):
            if mode == "reduce-overhead":
                torch.compiler.cudagraph_mark_step_begin()
            lr.fill_(1e-4 * min((i + 1) / 10_000, 1))
            opt.zero_grad(set_to_none=False)
            loss_fn().backward()
            update()

    def run(steps, offset=0):
        for i in range(steps):
            step(offset + i)
        if device == "cuda":
            torch.cuda.synchronize()

    start = time.perf_counter()
    run(10)  # the first steps compile
    warmup = time.perf_counter() - start
    start = time.perf_counter()
    run(args.torch_steps, offset=10)
    wall = time.perf_counter() - start
    autocast = ", autocast bfloat16" if mixed else ""
    how = "eager" if mode == "eager" else f"torch.compile {mode}, optimizer {optimizer}"
    return {"impl": f"transformers {__import__('transformers').__version__} (torch "
                    f"{torch.__version__}, {how}, {device}{autocast})",
            "method": "dt", "members": 1, "tokens": 3 * k, "compile_and_first_s": warmup,
            "steps_per_s": args.torch_steps / wall,
            "member_steps_per_s": args.torch_steps / wall,
            "ms_per_step": 1e3 * wall / args.torch_steps}


def time_eval(args, suite) -> dict | None:
    from jaxthesis.control import registry

    if suite not in registry.SUITE_NAMES:
        return None
    env = registry.make_env(suite)
    tsuite = registry.task_suite(suite)
    test = np.asarray(tsuite.test)
    horizon = args.eval_horizon or SUITE_SIZES.get(suite, (0, 0, 0, 0, 200))[4]
    state_dim, act_dim, task_dim = env.observation_size, env.action_size, tsuite.params.shape[1]
    config = model_config(args, "task-learned", state_dim, act_dim, task_dim, horizon)
    params = M.init_params(config, jax.random.PRNGKey(0))
    switch = M.switch_for("task-learned", args.learned)
    prompts = synthetic_data(state_dim, act_dim, task_dim, len(test), 2, 8).prompts
    goals = jnp.asarray(tsuite.params[test])
    tasks = EvalTasks(task=goals, env_params=goals, targets=jnp.ones(len(test)),
                      prompts=prompts, state_mean=jnp.zeros(state_dim),
                      state_std=jnp.ones(state_dim))
    settings = EvalSettings(episodes=args.eval_episodes, horizon=horizon, return_scale=500.0)
    evaluate = jax.jit(make_evaluate(env, config, settings))
    out = {}
    for name in ("first_call_s", "second_call_s"):
        start = time.perf_counter()
        result = evaluate(params, switch, tasks, jax.random.PRNGKey(1))
        jax.block_until_ready(result.returns)
        out[name] = time.perf_counter() - start
    episodes = len(test) * args.eval_episodes
    return {"suite": suite, "tasks": len(test), "episodes": episodes, "horizon": horizon,
            **out, "env_steps_per_s": episodes * horizon / out["second_call_s"],
            "returns_finite": bool(np.isfinite(np.asarray(result.returns)).all())}


def time_eval_metaworld(args, suite) -> dict | None:
    """One round of Algorithm 2 on a Meta-World suite: the untrained Task-Learned-DT batched over
    a VectorEnv of 5 test tasks x ``--eval-episodes`` CPU envs, then one env stepped alone (the
    reference evaluation's way) for ``--eval-horizon`` steps, for its ms per step."""
    try:
        from jaxthesis.metaworld import tasks as mw
        from jaxthesis.metaworld.vector_env import VectorEnv
    except ImportError as err:
        print(f"Meta-World evaluation skipped: {err}")
        return None
    if suite not in mw.SUITES:
        return None
    tsuite = mw.task_suite(suite)
    test = np.asarray(tsuite.test)[:5]
    horizon = args.eval_horizon or mw.EPISODE_LENGTH
    state_dim, act_dim, task_dim = mw.OBSERVATION_SIZE, mw.ACTION_SIZE, tsuite.params.shape[1]
    config = model_config(args, "task-learned", state_dim, act_dim, task_dim, horizon)
    params = M.init_params(config, jax.random.PRNGKey(0))
    switch = M.switch_for("task-learned", args.learned)
    goals = jnp.asarray(tsuite.params[test])
    tasks = EvalTasks(task=goals, env_params=goals, targets=jnp.ones(len(test)),
                      prompts=synthetic_data(state_dim, act_dim, task_dim, len(test), 2, 8).prompts,
                      state_mean=jnp.zeros(state_dim), state_std=jnp.ones(state_dim))
    settings = EvalSettings(episodes=args.eval_episodes, horizon=horizon, return_scale=500.0)
    act = jax.jit(make_policy(config))
    out = {}
    for rows, name in ((np.repeat(np.arange(len(test)), args.eval_episodes), "round"),
                       (np.zeros(1, int), "one_env")):
        keys = jax.vmap(episode_key, (None, 0, 0))(jax.random.PRNGKey(1), jnp.asarray(rows),
                                                    jnp.zeros(len(rows), jnp.int32))
        env = VectorEnv([(suite, int(test[r])) for r in rows], episode_length=horizon)
        try:
            start = time.perf_counter()  # the first call compiles the policy and the update
            evaluate_vector(env, config, settings, params, switch, tasks, rows, keys, act=act)
            out[f"{name}_first"] = time.perf_counter() - start
            start = time.perf_counter()
            result = evaluate_vector(env, config, settings, params, switch, tasks, rows, keys,
                                     act=act)
            out[name] = time.perf_counter() - start
            out[f"{name}_workers"] = env.num_workers
        finally:
            env.close()
    episodes = len(test) * args.eval_episodes
    return {"suite": suite, "tasks": len(test), "episodes": episodes, "horizon": horizon,
            "workers": out["round_workers"], "first_call_s": out["round_first"],
            "second_call_s": out["round"],
            "env_steps_per_s": episodes * horizon / out["round"],
            "one_env_ms_per_step": 1e3 * out["one_env"] / horizon,
            "one_env_round_s": episodes * out["one_env"],
            "returns_finite": bool(np.isfinite(np.asarray(result.returns)).all())}


def time_full_training(args, data, dims) -> dict:
    """The whole Cheetah-Velocity training: 60,000 steps, 3 seeds vmapped, Task-Learned-DT."""
    config = model_config(args, "task-learned", *dims)
    steps = args.full_steps
    settings = TrainSettings(steps_per_chunk=args.chunk, num_chunks=steps // args.chunk,
                             per_task=args.per_task)
    hypers = Hyper(learning_rate=jnp.float32(1e-4), switch=M.switch_for("task-learned",
                                                                          args.learned))
    hypers = jax.tree.map(lambda x: jnp.broadcast_to(x, (3, *x.shape)), hypers)
    start = time.perf_counter()
    state = jax.jit(jax.vmap(make_init(config, settings)))(
        jax.random.split(jax.random.PRNGKey(0), 3), hypers)
    chunk = jax.jit(jax.vmap(make_chunk(config, settings), (0, None)),
                    compiler_options=chunk_options(args))
    for _ in range(settings.num_chunks):
        state, metrics = chunk(state, data)
    jax.block_until_ready(metrics)
    wall = time.perf_counter() - start
    return {"steps": settings.num_chunks * args.chunk, "members": 3, "wall_s": wall,
            "loss_last": float(np.asarray(metrics["loss"])[:, -1].mean())}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--suite", default="cheetah-velocity", choices=sorted(SUITE_SIZES))
    parser.add_argument("--tiny", action="store_true", help="tiny sizes (CPU smoke run)")
    parser.add_argument("--chunk", type=int, default=1000, help="jitted steps per call")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--torch-steps", type=int, default=200)
    parser.add_argument("--full", action="store_true", help="time a whole 60,000-step run")
    parser.add_argument("--full-steps", type=int, default=60_000)
    parser.add_argument("--eval-suites", nargs="*", default=["maze2d", "cheetah-velocity"])
    parser.add_argument("--eval-episodes", type=int, default=20)
    parser.add_argument("--eval-horizon", type=int, default=None)
    parser.add_argument("--train", action=argparse.BooleanOptionalAction, default=True,
                        help="time the training steps (--no-train: only the evaluation rounds)")
    parser.add_argument("--peer", action=argparse.BooleanOptionalAction, default=True,
                        help="also time the PyTorch peer")
    parser.add_argument("--torch-modes", nargs="*",
                        default=["eager", "default:inside", "reduce-overhead:inside",
                                 "reduce-overhead:outside"],
                        help="peers, MODE[:inside|outside]: eager, or a torch.compile mode "
                             "with the optimizer step compiled (inside) or eager (outside)")
    parser.add_argument("--microbatches", type=int, default=1,
                        help="gradient pieces per step of every row (DTConfig.microbatches)")
    parser.add_argument("--methods-row", action="store_true",
                        help="also time every other method alone (a table's run), and all five "
                             "methods as one vmapped program in their union layout")
    parser.add_argument("--methods-seeds", type=int, default=1,
                        help="seeds per method in --methods-row's rows (a table's run: 3)")
    parser.add_argument("--compute-dtype", default="float32", choices=M.COMPUTE_DTYPES,
                        help="activations' dtype of every row, ours and the peer's (bfloat16: "
                             "mixed precision, the peer under torch.autocast)")
    parser.add_argument("--triton-gemm", action="store_true",
                        help="compile our training chunks with XLA's default gemms (Triton "
                             "fusions on a GPU) instead of jaxthesis's CHUNK_COMPILER_OPTIONS")
    parser.add_argument("--prng", default="threefry2x32", choices=("threefry2x32", "rbg"),
                        help="jax's PRNG (dropout masks, batch sampling); rbg is cheaper on GPU")
    args = parser.parse_args()
    jax.config.update("jax_default_prng_impl", args.prng)
    data, dims, batch = sizes_and_data(args)
    state_dim, act_dim, _, horizon = dims
    # the suite's prompt sizes (tables B.10, B.11)
    args.learned = LEARNED_TOKENS[args.suite]
    args.trajectory_steps = math.prod(TRAJECTORY_PROMPT.get(args.suite, DEFAULT_TRAJECTORY_PROMPT))
    if args.tiny:
        args.learned, args.chunk, args.repeats, args.torch_steps = 2, 20, 1, 5
        args.eval_episodes, args.eval_horizon, args.full_steps = 2, 20, 40
    device = jax.devices()[0].device_kind
    results = {"device": device, "jax": jax.__version__, "prng": args.prng,
               "compute_dtype": args.compute_dtype, "triton_gemm": args.triton_gemm,
               "microbatches": args.microbatches,
               "suite": args.suite, "batch": batch,
               "context": args.context, "train": [], "eval": [], "full": None}
    out = os.environ.get("OUT")

    def save() -> None:  # after every section, so a run cut short still reports
        if out:
            with open(os.path.join(out, "dt_train_step.json"), "w") as fh:
                json.dump(results, fh, indent=2)

    rows = (("dt", 1), ("task-learned", 1), ("task-learned", 3)) if args.train else ()
    if args.train and args.methods_row:
        seeds = args.methods_seeds
        rows += tuple((m, seeds) for m in M.METHODS if (m, seeds) not in rows)
        rows += ((M.METHODS, seeds),)
    for method, seeds in rows:
        row = time_jax(args, method, seeds, data, dims)
        row["batch"] = batch
        print(row, flush=True)
        results["train"].append(row)
        save()
    peers = []
    for how in (args.torch_modes if args.peer and args.train else ()):
        mode, _, optimizer = how.partition(":")
        peer = time_torch(args, batch, state_dim, act_dim, horizon, mode,
                          optimizer or "outside")
        if peer is None:
            break
        peer["batch"] = batch
        print(peer, flush=True)
        peers.append(peer)
        results["train"].append(peer)
        save()
    for suite in args.eval_suites:
        row = time_eval(args, suite) or time_eval_metaworld(args, suite)
        if row is not None:
            print(row, flush=True)
            results["eval"].append(row)
            save()
    if args.full:
        results["full"] = time_full_training(args, data, dims)
        print(results["full"], flush=True)
        save()
    gemms = "XLA's default gemms" if args.triton_gemm else "cuBLAS gemms on a GPU"
    print(f"\n### {device}, jax {jax.__version__}, PRNG {args.prng}, {args.compute_dtype} "
          f"activations, {gemms}: {args.suite}, batch {batch} x K = {args.context}\n")
    print("| implementation | method | members | tokens | steps/s | member-steps/s | ms/step |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for r in results["train"]:
        print(f"| {r['impl']} | {r['method']} | {r['members']} | {r['tokens']} | "
              f"{r['steps_per_s']:,.0f} | {r['member_steps_per_s']:,.0f} | "
              f"{r['ms_per_step']:.2f} |")
    union = [r for r in results["train"] if " + " in r["method"]]
    if union:
        seeds = union[0]["members"] // len(M.METHODS)
        alone = {r["method"]: r["ms_per_step"] for r in results["train"]
                 if r["impl"] == "jaxthesis" and r["members"] == seeds}
        print(f"\nfive methods x {seeds} seed(s): {union[0]['ms_per_step']:.2f} ms/step as one "
              f"union program, {sum(alone[m] for m in M.METHODS):.2f} ms/step as one program "
              "per method")
    if peers:
        ours = results["train"][0]["steps_per_s"]
        for peer in peers:
            print(f"\nplain DT vs {peer['impl']}: {ours / peer['steps_per_s']:.1f}x "
                  f"(its first 10 steps: {peer['compile_and_first_s']:.1f} s)")
    if results["eval"]:
        print("\n| eval round | episodes x horizon | first call (s) | second call (s) | "
              "env steps/s |")
        print("| --- | --- | --- | --- | --- |")
        for r in results["eval"]:
            print(f"| {r['suite']} | {r['episodes']} x {r['horizon']} | "
                  f"{r['first_call_s']:.2f} | {r['second_call_s']:.2f} | "
                  f"{r['env_steps_per_s']:,.0f} |")
        for r in results["eval"]:
            if "one_env_ms_per_step" in r:
                print(f"\n{r['suite']}: {r['workers']} workers; one env stepped alone "
                      f"{r['one_env_ms_per_step']:.2f} ms/step, so the round one env at a time "
                      f"would take {r['one_env_round_s']:.0f} s")
    if results["full"]:
        f = results["full"]
        print(f"\nwhole training: {f['steps']:,} steps x {f['members']} seeds in "
              f"{f['wall_s']:.1f} s (compile included)")


if __name__ == "__main__":
    main()
