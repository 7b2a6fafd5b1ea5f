"""The sweep sharded over 4 forced CPU devices: same results as on one, and checkpoints written
on 4 devices resume on 1 (issue 6). The 4-device runs are subprocesses, since the device count
is fixed when JAX starts."""

import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from jaxthesis.core.config import validate
from jaxthesis.reachability.config import ReachabilityConfig
from jaxthesis.reachability.study import run_study

# 3 members on 4 devices: the sweep does not divide the device count.
TINY = validate(ReachabilityConfig(
    layout="one_way", T=2000, C=(8,), negatives=("px",), temperature=(1.0, 0.5, 0.25),
    steps=400, steps_per_chunk=200, batch_size=128, hidden=32, references=2, plan_goals=2))

SCRIPT = textwrap.dedent("""
    import sys, jax
    assert len(jax.devices()) == 4, jax.devices()
    from jaxthesis.core.config import from_dict
    from jaxthesis.reachability.config import ReachabilityConfig
    from jaxthesis.reachability.study import run_study
    import json
    config = from_dict(ReachabilityConfig, json.loads(sys.argv[1]))
    class Killed(Exception):
        pass
    def kill(index, state):
        if sys.argv[3] == "kill" and index == 0:
            raise Killed
    try:
        run_study(config, out=sys.argv[2], make_figures=False, after_chunk=kill)
    except Killed:
        print("killed after the first chunk")
""")


def _on_four_devices(out, mode):
    import json

    import jax

    from jaxthesis.core.config import to_dict

    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=4",
               JAX_PLATFORMS="cpu", JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="1",
               JAX_COMPILATION_CACHE_DIR=jax.config.jax_compilation_cache_dir)
    done = subprocess.run([sys.executable, "-c", SCRIPT, json.dumps(to_dict(TINY)), str(out),
                           mode], env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]


@pytest.fixture(scope="module")
def one_device(tmp_path_factory):
    return run_study(TINY, out=str(tmp_path_factory.mktemp("one") / "run"), make_figures=False)


def _embeddings(run_path):
    data = np.load(run_path / "embeddings.npz")
    return data["phi"], data["psi"]


def test_four_devices_match_one(one_device, tmp_path):
    _on_four_devices(tmp_path / "four", "full")
    for a, b in zip(_embeddings(tmp_path / "four"), _embeddings(one_device.path)):
        assert a.shape == b.shape == (3, 62, 64)
        np.testing.assert_allclose(a, b, atol=2e-4)


def test_checkpoint_from_four_devices_resumes_on_one(one_device, tmp_path):
    out = tmp_path / "moved"
    _on_four_devices(out, "kill")
    resumed = run_study(TINY, out=str(out), resume=True, make_figures=False)
    for a, b in zip(_embeddings(resumed.path), _embeddings(one_device.path)):
        np.testing.assert_allclose(a, b, atol=2e-4)
