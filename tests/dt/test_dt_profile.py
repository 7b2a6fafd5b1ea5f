"""benchmarks/dt_profile.py's kernel table: which operation of ours a compiled kernel came from."""

import sys
from pathlib import Path

import jax
import jax.numpy as jnp

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
from dt_profile import kernel_origins  # noqa: E402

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
