"""A training run's checkpoint, one format for every trainer: an interrupted run resumes where it stopped.

A checkpoint directory holds ``checkpoint.eqx`` (the trainer's state, a pytree of arrays serialised
by Equinox) and ``checkpoint.json`` (its record: the run's ``fingerprint`` and whatever else the
trainer resumes from, such as its history). Both are written atomically (:func:`deepirl.storage.atomic_write`),
the record last. A checkpoint resumes only the run that wrote it: another run's is an error, never
silently overwritten. What identifies a run is each trainer's own: DeepIRL's
(:mod:`deepirl.train.run_checkpoints`) and the own-data fit's (:mod:`deepirl.navigation.fit_checkpoints`).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import equinox as eqx

from .errors import InputError
from .storage import atomic_write, write_json

__all__ = ["CHECKPOINT_STATE", "CHECKPOINT_RECORD", "write_checkpoint", "read_checkpoint"]

CHECKPOINT_STATE = "checkpoint.eqx"
CHECKPOINT_RECORD = "checkpoint.json"


def write_checkpoint(directory: Path, state: Any, record: dict[str, Any]) -> None:
    """``state`` and then ``record`` (JSON, with the run's ``fingerprint``) into ``directory``,
    replacing the last checkpoint there."""
    if "fingerprint" not in record:
        raise ValueError("a checkpoint record needs the run's fingerprint")
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    atomic_write(directory / CHECKPOINT_STATE, lambda file: eqx.tree_serialise_leaves(file, state))
    write_json(directory / CHECKPOINT_RECORD, record)


def read_checkpoint(directory: Path, like: Any, fingerprint: str, *, record_format: str | None = None) -> tuple[Any, dict[str, Any]] | None:
    """The checkpoint's (state shaped ``like``, record), or None when ``directory`` holds none.

    An :class:`~deepirl.InputError` when the record is not readable JSON, is not of ``record_format``
    (its ``"format"`` field, for a trainer that writes one), is another run's (its fingerprint differs
    from ``fingerprint``), or when the state is missing or cannot be read.
    """
    directory = Path(directory)
    record_path, state_path = directory / CHECKPOINT_RECORD, directory / CHECKPOINT_STATE
    if not record_path.exists():
        return None
    afresh = f"delete {directory} to start afresh"
    try:
        record = json.loads(record_path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        raise InputError(f"checkpoint record {record_path} is not valid JSON ({error}); {afresh}") from None
    if not isinstance(record, dict) or (record_format is not None and record.get("format") != record_format):
        raise InputError(f"{record_path} is not a {record_format or 'deepirl'} checkpoint record; {afresh}")
    if record.get("fingerprint") != fingerprint:
        raise InputError(f"{directory} holds the checkpoint of another run (other settings or data); "
                         "delete it or choose another checkpoint directory")
    try:
        with open(state_path, "rb") as file:
            state = eqx.tree_deserialise_leaves(file, like)
    except Exception as error:  # missing, truncated or foreign: never resume from half a state
        raise InputError(f"checkpoint state {state_path} cannot be read ({type(error).__name__}: {error}); {afresh}") from None
    return state, record
