"""Several processes, one mesh: joining a cluster, and the sharding helpers across processes."""

import json
import os
import socket
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from jaxthesis.core import distributed as D

ROOT = Path(__file__).resolve().parents[2]

# One process of a cluster: 3 members over the 2 x 2 CPU devices (padded to 4), a vmapped
# program, the members gathered back on every process.
WORKER = textwrap.dedent("""
    import json, os
    from jaxthesis.core import distributed
    line = distributed.initialize(timeout_s=60)
    import jax, numpy as np
    from jaxthesis.core.sharding import member_mesh, replicate, shard_members, unshard_members
    mesh = member_mesh()
    tree = {"w": np.arange(6.0).reshape(3, 2), "k": np.array([1, 2, 3], np.int32)}
    offset = replicate(np.float32(0.5), mesh)
    out = jax.jit(jax.vmap(lambda t, b: {"w": t["w"] * 2 + t["k"] + b, "k": t["k"] + 1},
                           (0, None)))(shard_members(tree, mesh), offset)
    res = unshard_members(out, 3)
    print(json.dumps({"line": line, "devices": jax.device_count(),
                      "w": res["w"].tolist(), "k": res["k"].tolist()}))
""")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("localhost", 0))
        return s.getsockname()[1]


def test_the_cluster_comes_from_the_environment():
    env = {D.ENV_COORDINATOR: "node0:1234", D.ENV_NUM_PROCESSES: "4", D.ENV_PROCESS_ID: "3"}
    assert D.cluster_from_env(env) == D.Cluster("node0:1234", 4, 3)
    assert D.cluster_from_env({}) == D.Cluster()
    bad = [({**env, D.ENV_PROCESS_ID: "4"}, "JAXTHESIS_PROCESS_ID: '4'; expected an integer "
                                            ">= 0 and < 4"),
           ({**env, D.ENV_NUM_PROCESSES: "two"}, "JAXTHESIS_NUM_PROCESSES: 'two'"),
           ({D.ENV_COORDINATOR: "node0:1234"}, "JAXTHESIS_NUM_PROCESSES: not set"),
           ({**env, D.ENV_COORDINATOR: "node0"}, "expected HOST:PORT")]
    for environ, message in bad:
        with pytest.raises(D.ClusterError, match=message):
            D.cluster_from_env(environ)


def test_alone_nothing_is_joined():
    assert D.initialize(D.Cluster(), environ={}) is None
    assert D.initialize(D.Cluster(), environ={"SLURM_NTASKS": "1"}) is None


def test_an_unreachable_coordinator_is_one_line_naming_its_address():
    port = free_port()  # nothing listens there
    with pytest.raises(D.ClusterError, match=f"cannot reach the coordinator at "
                                             f"localhost:{port} within 0.5 s"):
        D._wait_for_coordinator(f"localhost:{port}", 0.5)


def test_two_processes_of_two_devices_form_one_mesh(tmp_path):
    """Both processes see 4 devices and gather the same members: w * 2 + k + 0.5 by hand."""
    script = tmp_path / "worker.py"
    script.write_text(WORKER)
    port = free_port()
    procs = []
    for i in range(2):
        env = {**os.environ, "JAX_PLATFORMS": "cpu", "PYTHONPATH": str(ROOT),
               "XLA_FLAGS": "--xla_force_host_platform_device_count=2",
               D.ENV_COORDINATOR: f"localhost:{port}", D.ENV_NUM_PROCESSES: "2",
               D.ENV_PROCESS_ID: str(i)}
        procs.append(subprocess.Popen([sys.executable, str(script)], env=env, text=True,
                                      stdout=subprocess.PIPE, stderr=subprocess.PIPE))
    outs = []
    for p in procs:
        stdout, stderr = p.communicate(timeout=240)
        assert p.returncode == 0, stderr[-2000:]
        outs.append(json.loads(stdout.strip().splitlines()[-1]))
    for i, out in enumerate(outs):
        assert out["devices"] == 4
        assert out["line"] == (f"process {i} of 2: 2 local of 4 devices (cpu), coordinator "
                               f"localhost:{port}")
        np.testing.assert_array_equal(out["w"], [[1.5, 3.5], [6.5, 8.5], [11.5, 13.5]])
        assert out["k"] == [2, 3, 4]


CLUSTER = ["--coordinator", "localhost:1234", "--num-processes", "2"]


@pytest.mark.parametrize("argv, message", [
    (["reachability", "--coordinator", "localhost:1234", "--num-processes", "two",
      "--process-id", "0"], "--num-processes: 'two'; expected an integer >= 1"),
    (["reachability", *CLUSTER, "--process-id", "2"],
     "--process-id: '2'; expected an integer >= 0 and < 2"),
    (["reachability", "--coordinator", "node0", "--num-processes", "2", "--process-id", "0"],
     "--coordinator: 'node0'; expected HOST:PORT, a port from 1 to 65535"),
    (["reachability", "--num-processes", "2"], "--num-processes: given without --coordinator"),
    (["reachability", "--coordinator", "localhost:1234", "--process-id", "1"],
     "--num-processes: not set; --coordinator needs it"),
    (["expert", *CLUSTER, "--process-id", "1"],  # one member: only its envs span processes
     "--data-parallel: needed by `jaxthesis expert` over several processes"),
])
def test_bad_cluster_flags_are_one_line_and_exit_2(argv, message, tmp_path, capsys):
    from jax._src import xla_bridge

    from jaxthesis import cli

    before = xla_bridge.backends_are_initialized()
    out = tmp_path / "never"
    assert cli.main([*argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"jaxthesis {argv[0]}: error: {message}")
    assert not out.exists()
    assert xla_bridge.backends_are_initialized() == before  # nothing was joined or started


def test_flags_come_before_the_environment_and_name_themselves():
    env = {D.ENV_COORDINATOR: "node0:1234", D.ENV_NUM_PROCESSES: "4", D.ENV_PROCESS_ID: "3"}
    assert D.cluster_from_args("node1:99", None, "1", environ=env) == D.Cluster("node1:99", 4, 1)
    with pytest.raises(D.ClusterError, match="--process-id: '9'; expected an integer >= 0 "
                                             "and < 4"):
        D.cluster_from_args(None, None, "9", environ=env)
