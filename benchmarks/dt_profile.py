"""What bounds the decision-transformer training step: variants of one step, and its kernels.

    python benchmarks/dt_profile.py                       # GPU: Cheetah-Velocity's plain DT
    python benchmarks/dt_profile.py --method trajectory --compute-dtype bfloat16 --variants default
    python benchmarks/dt_profile.py --tiny --chunk 5      # CPU smoke run

Times ``--chunk`` scanned steps of plain DT, or ``--method`` with the suite's prompt sizes
(table B.9, the paper's batch: 16 x 35 = 560, K = 20, synthetic data on the device, as
``dt_train_step.py``) under each ``--variants``:

- ``default``: the training step as ``jaxthesis dt`` runs it (compiled with
  :data:`~jaxthesis.dt.train.CHUNK_COMPILER_OPTIONS`: cuBLAS's gemms);
- ``Triton gemm``: compiled with XLA's default options instead (on a GPU its Triton gemm
  fusions, which pad the operands of the weight-gradient products to their tiles);
- ``dropout 0``: no dropout (no masks drawn): what the dropout masks cost;
- ``matmul highest`` / ``matmul bfloat16``: every matrix product at full float32 or at one
  bfloat16 pass, instead of XLA's default (TF32 on an H100);
- ``bfloat16 activations``: ``compute_dtype="bfloat16"``, the model's mixed precision;
- ``sampling only``: the steps' batches alone (segment sampling and gather), no model;
- ``flat optimizer``: clipping, Adam and weight decay on one flat vector of the parameters
  (``optax.flatten``: the same update up to rounding) instead of leaf by leaf: what the
  optimizer's many small kernels cost;
- ``batch a multiple of 64``: the default step with the first tasks repeated until the batch
  is a multiple of 64 segments (Cheetah-Velocity: 36 tasks, 576), so that its 3K token rows are
  a multiple of 256 (560 x 60 = 33,600 is not, and XLA's Triton gemms pad such operands to
  their tiles): whether those pads cost more than the added rows (under Triton's gemms they did,
  13.5 % a segment; with ``default``'s cuBLAS gemms padding buys nothing: RESULTS.md);
- ``rbg PRNG``: jax's ``rbg`` random-bit generator instead of threefry for the batch sampling
  and the dropout masks (other random numbers, the same distribution): what threefry costs;
- ``cuBLASLt``: the default's options plus ``xla_gpu_enable_cublaslt`` (cuBLASLt's gemms, which
  can fuse a bias and a ReLU into the product's epilogue);
- ``command buffers``: the default's options plus every command-buffer kind, the while loop of
  the scanned steps included, from graphs of one kernel up (CUDA graphs: what launching each
  kernel from the host costs).

``--trace`` then records a profile of the default step with ``jax.profiler`` and prints the
kernels that take the most device time (from the Perfetto trace it writes), grouped by name,
each with its result shape and the model operation it came from, read from the step's
compiled HLO (a kernel that XLA added, such as a pad of a matrix product's operand, is named
by the operation that reads it: ``feeds ...``).
Each variant's row also gives XLA's cost analysis of one step as compiled for the device
(GFLOP and GB of memory traffic): with the card's peak rates, which of the two bounds it.
Prints Markdown tables; writes ``$OUT/dt_profile.json`` when ``OUT`` is set.
"""

from __future__ import annotations

import argparse
import collections
import contextlib
import dataclasses
import glob
import gzip
import json
import math
import os
import re
import tempfile
import time

import jax
import numpy as np
import optax
from dt_train_step import SUITE_SIZES, model_config, sizes_and_data

from jaxthesis.dt import model as M
from jaxthesis.dt import train
from jaxthesis.dt.config import DEFAULT_TRAJECTORY_PROMPT, LEARNED_TOKENS, TRAJECTORY_PROMPT
from jaxthesis.dt.train import Hyper, TrainData, TrainSettings, make_batch, make_chunk, make_init

VARIANTS = ("default", "Triton gemm", "dropout 0", "matmul highest", "matmul bfloat16",
            "bfloat16 activations", "sampling only", "flat optimizer", "batch a multiple of 64",
            "rbg PRNG", "cuBLASLt", "command buffers")
EXTRA_OPTIONS = {
    "cuBLASLt": {"xla_gpu_enable_cublaslt": True},
    "command buffers": {"xla_gpu_enable_command_buffer":
                        "FUSION,CUBLAS,CUBLASLT,CUSTOM_CALL,CUDNN,WHILE,CONDITIONAL",
                        "xla_gpu_graph_min_graph_size": 1},
}


def variant_data(variant: str, data: TrainData, per_task: int) -> TrainData:
    """The variant's training data: ``data``, or its tasks repeated until the batch is a
    multiple of 64 segments."""
    if variant != "batch a multiple of 64":
        return data
    n, step = data.task.shape[0], 64 // math.gcd(64, per_task)  # task counts with a 64k batch
    tasks = -(-n // step) * step
    return jax.tree.map(lambda x: x[np.arange(tasks) % n], data)


def variant_options(variant: str) -> dict:
    """The compiler options of the variant's chunk."""
    if variant == "Triton gemm":
        return {}
    return {**train.CHUNK_COMPILER_OPTIONS, **EXTRA_OPTIONS.get(variant, {})}


def variant_config(args, variant: str, dims) -> M.ModelConfig:
    args.compute_dtype = "bfloat16" if variant == "bfloat16 activations" else args.dtype
    config = model_config(args, args.method, *dims)
    return dataclasses.replace(config, dropout=0.0) if variant == "dropout 0" else config


def build(args, variant: str, data, dims):
    """``run() -> arrays``: ``--chunk`` steps of one variant, jitted."""
    config = variant_config(args, variant, dims)
    settings = TrainSettings(steps_per_chunk=args.chunk, num_chunks=1, per_task=args.per_task)
    if variant == "sampling only":  # the step's batch alone, summed so that none is dropped
        def sample(key):
            def one(total, k):
                segments, prompt = make_batch(config, settings, data, k)
                leaves = jax.tree.leaves((segments, prompt))
                return total + sum(leaf.astype(np.float32).sum() for leaf in leaves), None
            return jax.lax.scan(one, np.float32(0), jax.random.split(key, args.chunk))[0]
        sample = jax.jit(sample)
        return lambda: sample(jax.random.PRNGKey(1))
    hypers = Hyper(learning_rate=np.float32(1e-4), switch=M.switch_for(args.method, args.learned))
    state = [jax.jit(make_init(config, settings))(jax.random.PRNGKey(0), hypers)]
    chunk = jax.jit(make_chunk(config, settings), compiler_options=variant_options(variant))

    def run():
        state[0], metrics = chunk(state[0], data)
        return metrics
    return run


def compiled_chunk(args, variant: str, data, dims, steps: int):
    """The variant's jitted chunk of ``steps`` training steps as compiled for this device, and
    the train state it starts from."""
    config = variant_config(args, variant, dims)
    settings = TrainSettings(steps_per_chunk=steps, num_chunks=1, per_task=args.per_task)
    hypers = Hyper(learning_rate=np.float32(1e-4), switch=M.switch_for(args.method, args.learned))
    with variant_context(variant):
        state = jax.jit(make_init(config, settings))(jax.random.PRNGKey(0), hypers)
        chunk = jax.jit(make_chunk(config, settings), compiler_options=variant_options(variant))
        return chunk.lower(state, data).compile(), state


def step_cost(args, variant: str, data, dims) -> dict:
    """XLA's cost analysis of one training step of the variant, as compiled for this device:
    GFLOP and GB of memory traffic (its estimate; a scan of steps is counted once)."""
    if variant == "sampling only":
        return {}
    cost = compiled_chunk(args, variant, data, dims, steps=1)[0].cost_analysis()
    cost = cost[0] if isinstance(cost, list) else cost
    return {"gflop": cost.get("flops", float("nan")) / 1e9,
            "gb_accessed": cost.get("bytes accessed", float("nan")) / 1e9}


@contextlib.contextmanager
def variant_context(variant: str):
    """The matrix-product precision, or the flattened optimizer, of a variant."""
    if variant.startswith("matmul "):
        with jax.default_matmul_precision(variant.split()[1]):
            yield
    elif variant == "flat optimizer":
        leafwise = train.optimizer
        train.optimizer = lambda settings: optax.flatten(leafwise(settings))
        try:
            yield
        finally:
            train.optimizer = leafwise
    elif variant == "rbg PRNG":
        threefry = jax.config.jax_default_prng_impl
        jax.config.update("jax_default_prng_impl", "rbg")
        try:
            yield
        finally:
            jax.config.update("jax_default_prng_impl", threefry)
    else:
        yield


def time_variant(args, variant: str, data, dims) -> dict:
    with variant_context(variant):
        run = build(args, variant, data, dims)
        start = time.perf_counter()
        jax.block_until_ready(run())
        first = time.perf_counter() - start
        best = float("inf")
        for _ in range(args.repeats):
            start = time.perf_counter()
            jax.block_until_ready(run())
            best = min(best, time.perf_counter() - start)
    return {"variant": variant, "batch": data.task.shape[0] * args.per_task,
            "ms_per_step": 1e3 * best / args.chunk,
            "compile_and_first_s": first, **step_cost(args, variant, data, dims)}


def device_events(trace_dir: str) -> list[dict]:
    """The device (kernel and copy) events of the Perfetto trace under ``trace_dir``."""
    paths = glob.glob(os.path.join(trace_dir, "**", "perfetto_trace.json.gz"), recursive=True)
    if not paths:
        raise FileNotFoundError(f"no Perfetto trace under {trace_dir}")
    with gzip.open(paths[0]) as fh:
        events = json.load(fh)
    events = events["traceEvents"] if isinstance(events, dict) else events
    names = {e["pid"]: e["args"]["name"] for e in events
             if e.get("ph") == "M" and e.get("name") == "process_name"}
    device = {pid for pid, name in names.items() if "GPU" in name or "TPU" in name}
    return [e for e in events if e.get("ph") == "X" and e.get("pid") in device]


def top_kernels(events: list[dict], count: int) -> list[dict]:
    """The heaviest ``count`` device events, summed by name."""
    total = collections.Counter()
    calls = collections.Counter()
    for e in events:
        total[e["name"]] += float(e.get("dur", 0.0))
        calls[e["name"]] += 1
    whole = sum(total.values()) or 1.0
    return [{"kernel": name, "us": us, "calls": calls[name], "share": us / whole}
            for name, us in total.most_common(count)]


def busy_time(events: list[dict]) -> dict:
    """How much of the traced span the device computed: the union of its events' intervals
    (us), the span from the first start to the last end (us) and the number of events. The
    span less the busy time is the device idle between kernels (launch gaps)."""
    intervals = sorted((float(e["ts"]), float(e["ts"]) + float(e.get("dur", 0.0)))
                       for e in events)
    busy, end = 0.0, -math.inf
    for start, stop in intervals:
        busy += max(0.0, stop - max(start, end))
        end = max(end, stop)
    span = intervals[-1][1] - intervals[0][0] if intervals else 0.0
    return {"busy_us": busy, "span_us": span, "events": len(events)}


_INSTRUCTION = re.compile(r"^\s*(?:ROOT\s+)?%?([\w.\-]+)\s*=\s*(\(.*?\)|\S+)\s+[\w\-]+\(")
_COMPUTATION = re.compile(r"^\s*(?:ENTRY\s+)?%?([\w.\-]+)\s*\(.*\{\s*$")


def kernel_origins(hlo_text: str) -> dict[str, dict]:
    """Each instruction of a compiled HLO module, keyed as a profiler trace names its kernel
    (``.`` as ``_``): its result shape and the operation of the traced program it came from
    (``op_name`` metadata; a fusion's is its root's). An instruction that XLA added itself (a
    pad of a matrix product's operand, say) has none: it is named by the nearest instruction
    that reads it, directly or through others without one, as ``feeds <that one's origin>``."""
    rows, roots, readers, computation = {}, {}, collections.defaultdict(list), None
    for line in hlo_text.splitlines():
        header = _COMPUTATION.match(line)
        if header and " = " not in line:
            computation = header.group(1)
            continue
        match = _INSTRUCTION.match(line)
        if not match:
            continue
        name, shape = match.groups()
        op_name = re.search(r'op_name="([^"]*)"', line)
        calls = re.search(r"calls=%?([\w.\-]+)", line)
        rows[name] = {"shape": re.sub(r"\{[^}]*\}", "", shape),  # without layouts
                      "from": op_name and op_name.group(1),
                      "calls": calls and calls.group(1)}
        operands = line.split(" = ", 1)[1].split("metadata=")[0].split("calls=")[0]
        for operand in re.findall(r"%([\w.\-]+)", operands):
            readers[operand].append(name)
        if line.lstrip().startswith("ROOT") and computation is not None:
            roots[computation] = rows[name]["from"]

    def origin(name: str) -> str | None:
        row = rows[name]
        return row["from"] or roots.get(row["calls"])

    def read_by(name: str) -> str | None:  # the nearest reader with an origin, breadth first
        queue, seen = collections.deque(readers.get(name, ())), {name}
        while queue:
            reader = queue.popleft()
            if reader not in seen:
                seen.add(reader)
                if origin(reader):
                    return f"feeds {origin(reader)}"
                queue.extend(readers.get(reader, ()))
        return None
    return {name.replace(".", "_"): {"shape": row["shape"],
                                     "from": origin(name) or read_by(name)}
            for name, row in rows.items()}


def short_origin(origin: str | None, *, width: int = 80) -> str:
    """An origin for the kernel table: the step's own part of it (what follows the scan's
    ``/while/body/``), its last ``width`` characters, and ``feeds `` kept in front."""
    origin = re.sub(r"\S*/while/body/", "", origin or "")
    prefix = "feeds " if origin.startswith("feeds ") else ""
    return prefix + origin.removeprefix(prefix)[-width:]


def activation_floor_gb(config: M.ModelConfig, batch: int) -> float:
    """GB a step must move for the activations its backward pass keeps (plain DT, no prompt):
    each written once forward and read once backward. Kept are the inputs of the matrix products
    (a product's gradients read them) and the attention probabilities, per token row: LayerNorm
    outputs 2 w, q, k, v 3 w, attention output w, ReLU output ``inner``, probabilities
    heads x L; elementwise results and dropout masks are recomputed. The last block computes
    only the state rows (L / 3 of them), all rows still giving k and v. Parameters, gradients
    and Adam's moments (a few MB) are left out."""
    w, f, h, length = config.width, config.inner, config.heads, 3 * config.context
    per_row = 6 * w + f + h * length
    query_rows = 3 * w + f + h * length  # q, attention output, LayerNorm, ReLU, probabilities
    elements = batch * length * (per_row * (config.layers - 1) + 3 * w) + batch * (
        length // 3) * query_rows
    return 2 * elements * config.dtype.itemsize / 1e9


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--suite", default="cheetah-velocity", choices=sorted(SUITE_SIZES))
    parser.add_argument("--tiny", action="store_true", help="tiny sizes (CPU smoke run)")
    parser.add_argument("--chunk", type=int, default=300, help="jitted steps per call")
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--variants", nargs="*", default=list(VARIANTS), choices=VARIANTS)
    parser.add_argument("--trace", action=argparse.BooleanOptionalAction, default=True,
                        help="profile the default step and print its heaviest kernels")
    parser.add_argument("--top", type=int, default=25, help="kernels to print")
    parser.add_argument("--method", default="dt", choices=M.METHODS,
                        help="the method whose step is profiled, with the suite's prompt sizes")
    parser.add_argument("--compute-dtype", dest="dtype", default="float32",
                        choices=M.COMPUTE_DTYPES, help="every variant's activations but "
                        "'bfloat16 activations', and the traced step's")
    args = parser.parse_args()
    data, dims, batch = sizes_and_data(args)
    args.learned = LEARNED_TOKENS[args.suite] if "learned" in args.method else 0
    args.trajectory_steps = (math.prod(TRAJECTORY_PROMPT.get(args.suite,
                                                             DEFAULT_TRAJECTORY_PROMPT))
                             if args.method == "trajectory" else 0)
    if args.tiny:
        args.repeats = 1
    device = jax.devices()[0].device_kind
    results = {"device": device, "jax": jax.__version__, "suite": args.suite,
               "batch": batch, "chunk": args.chunk, "variants": [],
               "kernels": []}
    for variant in args.variants:
        try:
            row = time_variant(args, variant, variant_data(variant, data, args.per_task), dims)
        except Exception as error:  # an XLA option this build refuses: the row says so
            row = {"variant": variant, "error": str(error).splitlines()[0][:200]}
        print(row, flush=True)
        results["variants"].append(row)
    if args.trace:
        chunk, state = compiled_chunk(args, "default", data, dims, steps=args.chunk)
        origins = kernel_origins(chunk.as_text())  # of the very program the trace records
        state, _ = jax.block_until_ready(chunk(state, data))
        with tempfile.TemporaryDirectory() as trace_dir:
            with jax.profiler.trace(trace_dir, create_perfetto_trace=True):
                jax.block_until_ready(chunk(state, data))
            try:
                events = device_events(trace_dir)
            except FileNotFoundError as error:
                print(f"no kernel table: {error}", flush=True)
                events = []
            results["kernels"] = [{**k, **origins.get(k["kernel"], {})}
                                  for k in top_kernels(events, args.top)]
            results["busy"] = busy_time(events)
    out = os.environ.get("OUT")
    if out:
        with open(os.path.join(out, "dt_profile.json"), "w") as fh:
            json.dump(results, fh, indent=2)
    print(f"\n### {device}, jax {jax.__version__}: {args.method} ({args.dtype}) on {args.suite}, "
          f"batch {results['batch']} x K = {args.context}, {args.chunk} steps per call\n")
    args.compute_dtype = args.dtype
    floor = activation_floor_gb(model_config(args, "dt", *dims), results["batch"])
    results["activation_floor_gb"] = floor
    print(f"activations the backward pass keeps, written and read once: {floor:.2f} GB a step "
          "(plain DT's floor)\n")
    print("| variant | batch | ms/step | compile + first call s | GFLOP/step (XLA) | "
          "GB/step (XLA) |")
    print("| --- | --- | --- | --- | --- | --- |")
    for r in results["variants"]:
        if "error" in r:
            print(f"| {r['variant']} | failed: {r['error']} | | | | |")
            continue
        print(f"| {r['variant']} | {r['batch']} | {r['ms_per_step']:.3f} | "
              f"{r['compile_and_first_s']:.1f} | "
              f"{r.get('gflop', float('nan')):.1f} | {r.get('gb_accessed', float('nan')):.2f} |")
    if results.get("busy", {}).get("events"):
        b, steps = results["busy"], args.chunk
        print(f"\ndefault step on the device: {b['span_us'] / steps:.1f} us a step from the "
              f"first kernel to the last, {b['busy_us'] / steps:.1f} us of it busy "
              f"({100 * b['busy_us'] / b['span_us']:.1f} %), {b['events'] / steps:.1f} "
              "kernels a step")
    if results["kernels"]:
        steps = args.chunk
        print("\n| kernel (default step) | us/step | calls/step | share | shape | from |")
        print("| --- | --- | --- | --- | --- | --- |")
        for k in results["kernels"]:
            print(f"| {k['kernel'][:70]} | {k['us'] / steps:.1f} | {k['calls'] / steps:.1f} | "
                  f"{100 * k['share']:.1f} % | {k.get('shape', '')} | "
                  f"{short_origin(k.get('from'))} |")


if __name__ == "__main__":
    main()
