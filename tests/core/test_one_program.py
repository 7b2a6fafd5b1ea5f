"""A sweep is one program: once a study's first chunk has run, its later chunks trace nothing
(no new hyperparameter value, seed or chunk index recompiles)."""

import jax

from jaxthesis import cli
from jaxthesis.core.config import validate

TRACE_EVENT = "/jax/core/compile/jaxpr_trace_duration"  # jax records it at every trace


class TraceCounter:
    """Counts jax's traces while registered (``traces`` goes up by one per traced function)."""

    def __init__(self):
        self.traces = 0

    def __call__(self, event: str, duration_secs: float, **_) -> None:
        if event == TRACE_EVENT:
            self.traces += 1

    def __enter__(self):
        jax.monitoring.register_event_duration_secs_listener(self)
        return self

    def __exit__(self, *_):
        jax.monitoring.unregister_event_duration_listener(self)


def traces_after_each_chunk(run) -> list[int]:
    """Runs ``run(after_chunk)`` and returns the trace count seen after each chunk."""
    seen = []
    with TraceCounter() as counter:
        run(lambda index, state: seen.append(counter.traces))
    return seen


def test_the_counter_counts():
    with TraceCounter() as counter:
        jax.jit(lambda x: x + 1)(1.0)
        jax.jit(lambda x: x * 2)(1.0)
    assert counter.traces >= 2


def test_reachability_chunks_trace_once(tmp_path):
    from jaxthesis.reachability.config import ReachabilityConfig
    from jaxthesis.reachability.study import run_study

    # tests/reachability/test_study.py's TINY (its compiled programs come from the cache)
    config = validate(ReachabilityConfig(
        layout="one_way", T=4000, C=(8, 2), negatives=("px",), steps=900, steps_per_chunk=300,
        temperature=(0.1,), batch_size=256, hidden=64, references=2, plan_goals=3))
    seen = traces_after_each_chunk(lambda after: run_study(
        config, out=str(tmp_path / "run"), make_figures=False, after_chunk=after))
    assert len(seen) == 3 and seen[2] == seen[0], seen


def test_pushing_chunks_trace_once(tmp_path, fresh_lowering):
    from jaxthesis.core import config as config_lib
    from jaxthesis.pushing.study import run_study
    from jaxthesis.pushing.train import PushingConfig

    # tests/pushing/test_pushing_train.py's TINY: two agents, two chunks (its compiled programs
    # come from the cache)
    argv = ["pushing", "--task", "friction", "--reward", "basic", "physics", "--seeds", "1",
            "--num-envs", "2", "--unroll-length", "8", "--minibatch-size", "8", "--num-epochs",
            "2", "--num-iterations", "2", "--iterations-per-chunk", "1", "--episode-length",
            "6", "--hidden-size", "16", "--eval-episodes", "2", "--checkpoint-every", "1"]
    config = config_lib.from_args(PushingConfig, cli.build_parser(argv).parse_args(argv))
    fresh_lowering()  # lowered as there, so that they are its programs
    seen = traces_after_each_chunk(lambda after: run_study(
        config, out=str(tmp_path / "run"), make_figures=False, after_chunk=after))
    assert len(seen) == 2 and seen[1] == seen[0], seen
