"""The checkpoint format both trainers write (deepirl.checkpoints): a state and its record, read back
only by the run whose fingerprint the record holds, every damage named."""

from __future__ import annotations

import json

import jax.numpy as jnp
import numpy as np
import pytest

from deepirl.checkpoints import CHECKPOINT_RECORD, CHECKPOINT_STATE, read_checkpoint, write_checkpoint
from deepirl.errors import InputError


def _state(scale: float = 1.0):
    return {"weights": jnp.arange(6.0).reshape(2, 3) * scale, "step": jnp.asarray(7)}


def test_a_checkpoint_reads_back_its_state_and_record(tmp_path):
    assert read_checkpoint(tmp_path / "none", _state(), "abc") is None  # nothing written yet
    write_checkpoint(tmp_path, _state(2.0), {"fingerprint": "abc", "history": [1.5, 2.5], "format": "mine"})
    state, record = read_checkpoint(tmp_path, _state(), "abc", record_format="mine")
    np.testing.assert_array_equal(state["weights"], _state(2.0)["weights"])
    assert int(state["step"]) == 7 and record["history"] == [1.5, 2.5]
    write_checkpoint(tmp_path, _state(3.0), {"fingerprint": "abc"})  # the next one replaces it whole
    assert float(read_checkpoint(tmp_path, _state(), "abc")[0]["weights"][1, 2]) == 15.0
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([CHECKPOINT_RECORD, CHECKPOINT_STATE])  # no temporary left


def test_another_runs_or_a_damaged_checkpoint_is_refused_with_the_file_named(tmp_path):
    with pytest.raises(ValueError, match="needs the run's fingerprint"):
        write_checkpoint(tmp_path, _state(), {"history": []})
    write_checkpoint(tmp_path, _state(), {"fingerprint": "abc", "format": "mine"})
    with pytest.raises(InputError, match="checkpoint of another run"):
        read_checkpoint(tmp_path, _state(), "xyz")
    with pytest.raises(InputError, match="is not a theirs checkpoint record"):
        read_checkpoint(tmp_path, _state(), "abc", record_format="theirs")
    (tmp_path / CHECKPOINT_STATE).write_bytes(b"truncated")
    with pytest.raises(InputError, match=r"checkpoint state .*checkpoint.eqx cannot be read"):
        read_checkpoint(tmp_path, _state(), "abc")
    (tmp_path / CHECKPOINT_STATE).unlink()
    with pytest.raises(InputError, match=r"checkpoint state .*checkpoint.eqx cannot be read"):
        read_checkpoint(tmp_path, _state(), "abc")
    (tmp_path / CHECKPOINT_RECORD).write_text("{not json")
    with pytest.raises(InputError, match=r"checkpoint.json is not valid JSON"):
        read_checkpoint(tmp_path, _state(), "abc")
    (tmp_path / CHECKPOINT_RECORD).write_text(json.dumps([1, 2]))
    with pytest.raises(InputError, match="is not a deepirl checkpoint record"):
        read_checkpoint(tmp_path, _state(), "abc")
