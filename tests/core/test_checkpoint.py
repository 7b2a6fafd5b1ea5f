import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxthesis.core.checkpoint import Checkpointer, CheckpointError


def _state(scale=1.0):
    return {"params": {"w": jnp.arange(6.0).reshape(2, 3) * scale}, "step": jnp.int32(3),
            "key": jax.random.PRNGKey(7)}


def test_round_trip_keeps_the_newest(tmp_path):
    ckpt = Checkpointer(tmp_path, max_to_keep=2)
    for step in (1, 2, 3):
        ckpt.save(step, _state(step))
    assert ckpt.latest_step() == 3
    assert sorted(p.name for p in tmp_path.glob("*.sha256")) == ["2.sha256", "3.sha256"]
    restored = ckpt.restore(3, _state())
    np.testing.assert_array_equal(restored["params"]["w"], _state(3)["params"]["w"])
    np.testing.assert_array_equal(restored["key"], _state()["key"])
    ckpt.close()


def test_corrupt_checkpoint_is_refused(tmp_path):
    ckpt = Checkpointer(tmp_path)
    ckpt.save(1, _state())
    victim = max((p for p in (tmp_path / "1").rglob("*") if p.is_file()),
                 key=lambda p: p.stat().st_size)
    data = bytearray(victim.read_bytes())
    data[len(data) // 2] ^= 0xFF
    victim.write_bytes(bytes(data))
    with pytest.raises(CheckpointError, match="do not match the checksum"):
        ckpt.restore(1, _state())
    ckpt.close()


def test_unfinished_save_is_ignored_and_shape_mismatch_refused(tmp_path):
    ckpt = Checkpointer(tmp_path)
    ckpt.save(1, _state())
    ckpt.save(2, _state())
    (tmp_path / "2.sha256").unlink()  # as if killed before the manifest was written
    assert ckpt.latest_step() == 1
    wrong = {"params": {"w": jnp.zeros((3, 3))}, "step": jnp.int32(0),
             "key": jax.random.PRNGKey(0)}
    with pytest.raises(CheckpointError):
        ckpt.restore(1, wrong)
    ckpt.close()


def test_a_step_cut_short_is_saved_again_on_resume(tmp_path):
    ckpt = Checkpointer(tmp_path)
    ckpt.save(1, _state(1))
    ckpt.save(2, _state(2))
    ckpt.close()
    (tmp_path / "2.sha256").unlink()  # killed after orbax finished, before the manifest
    resumed = Checkpointer(tmp_path)  # the resumed run: back at step 1, it trains step 2 again
    assert resumed.latest_step() == 1
    resumed.save(2, _state(5))
    assert resumed.latest_step() == 2
    np.testing.assert_array_equal(resumed.restore(2, _state())["params"]["w"],
                                  _state(5)["params"]["w"])
    resumed.close()
