import dataclasses
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxthesis.core.config import param
from jaxthesis.core.run import RunDirError, already_finished, prepare_run_dir, run_chunks


@dataclasses.dataclass(frozen=True)
class Cfg:
    steps: int = param(3, "steps", low=1)


def test_existing_run_needs_resume_and_the_same_config(tmp_path):
    out = tmp_path / "run"
    run = prepare_run_dir(str(out), "toy", Cfg(), resume=False)
    assert json.loads(run.config.read_text()) == {"steps": 3}
    with pytest.raises(RunDirError, match="already holds a run"):
        prepare_run_dir(str(out), "toy", Cfg(), resume=False)
    with pytest.raises(RunDirError, match="^--resume: steps is 4"):
        prepare_run_dir(str(out), "toy", Cfg(steps=4), resume=True)
    with pytest.raises(RunDirError, match="holds no run"):
        prepare_run_dir(str(tmp_path / "nothing"), "toy", Cfg(), resume=True)
    # a field added since the run was written reads as its default
    run.config.write_text("{}")
    prepare_run_dir(str(out), "toy", Cfg(), resume=True)
    run.config.write_text("{}")
    with pytest.raises(RunDirError, match="^--resume: steps is 4 but the run .* used 3"):
        prepare_run_dir(str(out), "toy", Cfg(steps=4), resume=True)


@dataclasses.dataclass(frozen=True)
class SavingCfg:
    steps: int = param(3, "steps", low=1)
    checkpoint_every: int = param(10, "save every this many chunks", low=1)


def test_resume_may_change_how_often_the_run_saves_and_nothing_else(tmp_path):
    out = str(tmp_path / "run")
    prepare_run_dir(out, "toy", SavingCfg(), resume=False)
    run = prepare_run_dir(out, "toy", SavingCfg(checkpoint_every=1), resume=True)
    assert json.loads(run.config.read_text()) == {"steps": 3, "checkpoint_every": 1}
    with pytest.raises(RunDirError, match="^--resume: steps is 4"):
        prepare_run_dir(out, "toy", SavingCfg(steps=4, checkpoint_every=1), resume=True)


@jax.jit
def _chunk(state):
    key, sub = jax.random.split(state["key"])
    x = state["x"] + jax.random.normal(sub, (2,))
    return {"key": key, "x": x}, {"norm": jnp.linalg.norm(x)}


def test_interrupted_run_resumes_to_the_same_end(tmp_path):
    init = {"key": jax.random.PRNGKey(0), "x": jnp.zeros(2)}
    full = run_chunks(state=init, chunk=_chunk, num_chunks=5,
                      run=prepare_run_dir(str(tmp_path / "a"), "toy", Cfg(), resume=False),
                      summarize=lambda m: m)

    class Killed(Exception):
        pass

    def kill_after_third(index, state):
        if index == 2:
            raise Killed

    run = prepare_run_dir(str(tmp_path / "b"), "toy", Cfg(), resume=False)
    with pytest.raises(Killed):
        run_chunks(state=init, chunk=_chunk, num_chunks=5, run=run, summarize=lambda m: m,
                   checkpoint_every=2, after_chunk=kill_after_third)
    resumed = run_chunks(state=init, chunk=_chunk, num_chunks=5,
                         run=prepare_run_dir(str(run.path), "toy", Cfg(), resume=True),
                         summarize=lambda m: m, checkpoint_every=2, resume=True)
    np.testing.assert_array_equal(resumed["x"], full["x"])
    chunks = [json.loads(line)["chunk"] for line in run.curves.read_text().splitlines()]
    assert chunks == [1, 2, 3, 4, 5]


def test_only_a_resumed_run_with_metrics_counts_as_finished(tmp_path, capsys):
    run = prepare_run_dir(str(tmp_path / "a"), "toy", Cfg(), resume=False)
    assert not already_finished(run, resume=True)  # killed before its results: resume trains on
    run.metrics.write_text("{}")
    assert not already_finished(run, resume=False)
    assert already_finished(run, resume=True)
    assert "has finished; nothing to do" in capsys.readouterr().err
