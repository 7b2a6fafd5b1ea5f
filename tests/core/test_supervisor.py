"""The supervisor's one line for a worker that JAX aborted or a signal killed (issue 55), from
the fatal messages jaxlib 0.10.2 printed here when a peer died; and the fault timeout's checks.
The processes themselves: tests/reachability/test_multi_process.py."""

import pytest

from jaxthesis.core import distributed as D
from jaxthesis.core import supervisor as S

# What process 0 printed when process 1 was killed (heartbeat timeout), and process 1 when
# process 0, the coordinator, was.
PEER_GONE = """\
E1225 10:43:23.582652   11648 coordination_service_agent.cc:289] Polled an error from \
coordination service (this can be an error from this or another task).
F1225 10:43:23.582850   11648 client.h:80] Terminating process because the JAX distributed \
service detected fatal errors. This most likely indicates that another task died; see the \
other task logs for more details. absl::Status: UNAVAILABLE: The following tasks are unhealthy \
(stopped sending heartbeats):
1
The tasks have crashed. Check the task logs for an earlier error.
*** Check failure stack trace: ***
    @     0x7fcf96c40634  absl::lts_20260107::log_internal::LogMessage::SendToLog()
"""
LEADER_GONE = """\
F1225 10:44:37.550921   12028 client.h:80] Terminating process because the JAX distributed \
service detected fatal errors. This most likely indicates that another task died; see the \
other task logs for more details. absl::Status: UNAVAILABLE: Failed to send RPC to \
coordination service. Either the leader task was preempted/died/restarted unexpectedly or this \
task is experiencing network issues.
"""


def test_the_line_names_the_process_that_jax_says_stopped():
    assert S.who_stopped(PEER_GONE) == "process 1"
    assert S.who_stopped(PEER_GONE.replace("\n1\n", "\n1,3\n")) == "processes 1, 3"
    assert S.who_stopped(LEADER_GONE) == "process 0 (the coordinator)"
    assert S.who_stopped("E1225 10:43:23.582652 1 x.cc:1] something else\n") is None
    assert S.stop_line("jaxthesis dt", LEADER_GONE, -6, "process 1 of 2", "runs/a") == (
        "jaxthesis dt: error: process 0 (the coordinator) of the run stopped answering (it "
        "failed, died or was killed: see its own output), so process 1 of 2 stopped too; the "
        "checkpoints already written are kept: continue with the same command and --resume "
        "--out runs/a")
    assert S.stop_line("jaxthesis dt", "", -9, "process 1 of 2", "runs/a") == (
        "jaxthesis dt: error: process 1 of 2 was killed by SIGKILL; the checkpoints already "
        "written are kept: continue with the same command and --resume --out runs/a")


def test_the_fault_timeout_comes_from_the_flag_or_the_environment():
    assert D.fault_timeout_from_args(None, environ={}) == D.FAULT_TIMEOUT_S
    assert D.fault_timeout_from_args("7", environ={D.ENV_FAULT_TIMEOUT: "9"}) == 7
    assert D.fault_timeout_from_args(None, environ={D.ENV_FAULT_TIMEOUT: "9"}) == 9
    for value, name in (("1", "--fault-timeout"), ("2.5", "--fault-timeout")):
        with pytest.raises(D.ClusterError, match=f"{name}: '{value}'; expected whole seconds"):
            D.fault_timeout_from_args(value, environ={})
    with pytest.raises(D.ClusterError, match="JAXTHESIS_FAULT_TIMEOUT: 'x'"):
        D.fault_timeout_from_args(None, environ={D.ENV_FAULT_TIMEOUT: "x"})
