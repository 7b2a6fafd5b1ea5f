"""benchmarks/dt_profile.py's kernel table: which operation of ours a compiled kernel came from."""

import sys
from pathlib import Path

import jax
import jax.numpy as jnp

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
from dt_profile import busy_time, kernel_origins, short_origin, variant_data  # noqa: E402
from dt_train_step import synthetic_data  # noqa: E402

# The shape of XLA's text for a fusion: the instruction carries no metadata of its own, the
# root of the computation it calls does.
HLO = "\n".join([
    "%fused_computation.7 (param_0.1: f32[560,20,128]) -> f32[560,20,3,128] {",
    "  %param_0.1 = f32[560,20,128]{2,1,0} parameter(0)",
    "  %constant.5 = f32[] constant(0)",
    "  ROOT %pad.3 = f32[560,20,3,128]{3,2,1,0} pad(%param_0.1, %constant.5), "
    "padding=0_0x0_0x1_1x0_0, metadata={op_name=\"jit(chunk)/while/body/"
    "transpose(jvp(DecisionTransformer))/pad\" stack_frame_id=9}",
    "}",
    "",
    "ENTRY %main.2 (x.1: f32[560,20,128]) -> f32[560,20,3,128] {",
    "  %x.1 = f32[560,20,128]{2,1,0} parameter(0), metadata={op_name=\"x\"}",
    "  ROOT %loop_pad_fusion.2 = f32[560,20,3,128]{3,2,1,0} fusion(%x.1), kind=kLoop, "
    "calls=%fused_computation.7",
    "}",
])


def test_a_fusion_is_named_as_the_trace_names_it_and_traced_to_its_root():
    origins = kernel_origins(HLO)
    assert origins["loop_pad_fusion_2"] == {
        "shape": "f32[560,20,3,128]",
        "from": "jit(chunk)/while/body/transpose(jvp(DecisionTransformer))/pad"}
    assert origins["x_1"] == {"shape": "f32[560,20,128]", "from": "x"}


def test_a_compiled_pad_is_found_with_its_shape():
    step = jax.jit(lambda x: jnp.pad(jnp.sin(x) * 2.0, ((0, 0), (1, 1))))
    origins = kernel_origins(step.lower(jnp.ones((4, 8))).compile().as_text())
    pads = [o for o in origins.values() if (o["from"] or "").endswith("/pad")]
    assert pads and all(o["shape"] == "f32[4,10]" for o in pads)


def test_an_instruction_xla_added_is_named_by_what_reads_it():
    hlo = "\n".join([
        "ENTRY %main.3 (x.1: f32[33600,512], y.1: f32[33600,128]) -> f32[512,128] {",
        "  %x.1 = f32[33600,512]{1,0} parameter(0), metadata={op_name=\"x\"}",
        "  %y.1 = f32[33600,128]{1,0} parameter(1), metadata={op_name=\"y\"}",
        "  %loop_pad_fusion.29 = f32[33664,512]{1,0} fusion(%x.1), kind=kLoop, "
        "calls=%fused_pad",
        "  %loop_pad_fusion.30 = f32[33664,128]{1,0} fusion(%y.1), kind=kLoop, "
        "calls=%fused_pad.1",
        "  ROOT %gemm_fusion_dot.141 = f32[512,128]{1,0} fusion(%loop_pad_fusion.29, "
        "%loop_pad_fusion.30), kind=kCustom, calls=%gemm, metadata={op_name=\"jit(chunk)/"
        "while/body/transpose(jvp(DecisionTransformer))/h_2/c_proj/dot_general\"}",
        "}",
    ])
    origins = kernel_origins(hlo)
    feeds = "feeds jit(chunk)/while/body/transpose(jvp(DecisionTransformer))/h_2/c_proj/dot_general"
    assert origins["loop_pad_fusion_29"] == {"shape": "f32[33664,512]", "from": feeds}
    assert origins["loop_pad_fusion_30"]["from"] == feeds
    assert origins["x_1"]["from"] == "x"  # its own metadata comes first


def test_a_pad_is_named_through_readers_without_metadata_and_through_tuple_results():
    hlo = "\n".join([
        "ENTRY %main.4 (x.1: f32[33600,128]) -> (f32[128,128], s8[16]) {",
        "  %x.1 = f32[33600,128]{1,0} parameter(0)",
        "  %loop_pad_fusion.1 = f32[33792,128]{1,0} fusion(%x.1), kind=kLoop, calls=%fused_pad",
        "  %bitcast.3 = f32[33792,128]{1,0} bitcast(%loop_pad_fusion.1)",
        "  %custom-call.7 = (f32[128,128]{1,0}, s8[16]{0}) custom-call(%bitcast.3, %bitcast.3), "
        "custom_call_target=\"__cublas$gemm\", metadata={op_name=\"jit(chunk)/while/body/"
        "transpose(jvp(DecisionTransformer))/h_0/mlp/dot_general\"}",
        "  ROOT %tuple.2 = (f32[128,128]{1,0}, s8[16]{0}) tuple(%custom-call.7)",
        "}",
    ])
    origins = kernel_origins(hlo)
    assert origins["custom-call_7"]["shape"] == "(f32[128,128], s8[16])"
    assert origins["loop_pad_fusion_1"] == {
        "shape": "f32[33792,128]",
        "from": "feeds jit(chunk)/while/body/transpose(jvp(DecisionTransformer))/h_0/mlp/"
                "dot_general"}
    assert origins["x_1"]["from"] == origins["loop_pad_fusion_1"]["from"]  # no metadata either


def test_the_kernel_table_keeps_the_step_s_part_of_an_origin_and_its_feeds():
    feeds = "feeds jit(chunk)/while/body/transpose(jvp(DecisionTransformer))/h_2/c_proj/dot_general"
    assert short_origin(feeds) == "feeds transpose(jvp(DecisionTransformer))/h_2/c_proj/dot_general"
    assert short_origin(feeds, width=20) == "feeds 2/c_proj/dot_general"  # the last 20 kept
    assert short_origin(None) == ""


def test_the_padded_batch_variant_repeats_tasks_up_to_a_multiple_of_64_segments():
    data = synthetic_data(3, 2, 1, tasks=35, episodes=2, horizon=5)
    padded = variant_data("batch a multiple of 64", data, per_task=16)
    assert padded.task.shape[0] == 36 and padded.episodes.states.shape[:2] == (36, 2)
    assert jnp.array_equal(padded.task[35], data.task[0])  # the first task again
    assert jnp.array_equal(padded.episodes.actions[:35], data.episodes.actions)
    assert variant_data("batch a multiple of 64", data, per_task=6).task.shape[0] == 64  # 384
    assert variant_data("default", data, per_task=16) is data


def test_busy_time_is_the_union_of_the_kernels_intervals():
    """Kernels at [0, 10), [5, 12) (overlapping: another stream), [20, 25) and [30, 30): busy
    10 + 2 + 5 + 0 = 17 us of the span 0-30, four events."""
    events = [{"ts": 20, "dur": 5}, {"ts": 0, "dur": 10}, {"ts": 5, "dur": 7},
              {"ts": 30, "dur": 0}]
    assert busy_time(events) == {"busy_us": 17.0, "span_us": 30.0, "events": 4}
    assert busy_time([]) == {"busy_us": 0.0, "span_us": 0.0, "events": 0}


def test_the_activation_floor_counts_what_the_backward_pass_keeps_by_hand():
    from dt_profile import activation_floor_gb

    from jaxthesis.dt import model as M
    # Cheetah's plain DT, batch 560 x 60 rows: two full blocks of 6 x 128 + 512 + 60 = 1,340
    # elements a row; the last keeps ln_1, k, v (384) on every row and 384 + 512 + 60 on the
    # 20 state rows of a segment; float32, written and read once.
    config = M.ModelConfig(state_dim=17, act_dim=6, context=20, layers=3, width=128, inner=512)
    rows, state_rows = 560 * 60, 560 * 20
    elements = rows * (2 * 1340 + 384) + state_rows * 956
    assert abs(activation_floor_gb(config, 560) - 2 * 4 * elements / 1e9) < 1e-12
    assert abs(activation_floor_gb(config, 560) - 0.9093) < 1e-4
    bf16 = M.ModelConfig(state_dim=17, act_dim=6, compute_dtype="bfloat16")
    assert abs(activation_floor_gb(bf16, 560) - activation_floor_gb(config, 560) / 2) < 1e-12
