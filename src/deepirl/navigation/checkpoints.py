"""Checkpoints of :func:`deepirl.navigation.train.fit_navigation`: an interrupted fit resumes where it stopped.

After every epoch the fit writes ``checkpoint.eqx`` (the parameters, the optimiser state and the best
epoch's parameters, serialised by Equinox) and then ``checkpoint.json`` (the fingerprint, the epoch,
the history, the best epoch and score, the batch order's generator state). Both are written
atomically, the JSON last, so a checkpoint is whole or absent. A checkpoint resumes only the fit that
wrote it: the fingerprint digests the config and every map and path of the training and validation
data (:func:`dataset_digest`, which ``deepirl train --data`` also records in ``run.json``); another
fit's checkpoint is an error, never silently overwritten.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict
from pathlib import Path
from typing import Any

import equinox as eqx
import numpy as np

from ..errors import InputError
from ..storage import atomic_write, json_ready, write_json

__all__ = ["fit_fingerprint", "dataset_digest", "write_fit_checkpoint", "read_fit_checkpoint", "CHECKPOINT_STATE",
           "CHECKPOINT_RECORD"]

CHECKPOINT_STATE = "checkpoint.eqx"
CHECKPOINT_RECORD = "checkpoint.json"
_FORMAT = "deepirl-navigation-checkpoint"


#: What :func:`dataset_digest` digests: the maps, the paths, or both.
DIGEST_PARTS = ("maps", "paths", "data")


def dataset_digest(dataset: Any, part: str = "data") -> str:
    """The sha256 (hex) of a dataset's ``"maps"`` (each map's name, dtype, shape and bytes, in name
    order, and the channel names), its ``"paths"`` (each path's name, map and cells, in order, and the
    connectivity they were checked under) or both (``"data"``, the default)."""
    if part not in DIGEST_PARTS:
        raise InputError(f"part must be one of {', '.join(DIGEST_PARTS)}, got {part!r}")
    digest = hashlib.sha256()
    if part in ("maps", "data"):
        for name in sorted(dataset.maps):
            features = np.ascontiguousarray(dataset.maps[name])
            digest.update(f"map {name} {features.dtype} {features.shape}".encode())
            digest.update(features.tobytes())
        digest.update(f"channels {list(dataset.channels)}".encode())
    if part in ("paths", "data"):
        for path in dataset.paths:
            cells = np.ascontiguousarray(path.cells, np.int64)
            digest.update(f"path {path.name} {path.map} {cells.shape}".encode())
            digest.update(cells.tobytes())
        digest.update(f"connectivity {dataset.connectivity}".encode())
    return digest.hexdigest()


def fit_fingerprint(train: Any, validation: Any, config: Any) -> str:
    """What identifies a fit: its config (less ``epochs``, which a resumed fit may raise) and its data."""
    digest = hashlib.sha256()
    settings = {k: v for k, v in asdict(config).items() if k != "epochs"}
    digest.update(json.dumps(json_ready(settings), sort_keys=True).encode())
    digest.update(f"train {dataset_digest(train)}".encode())
    if validation is not None:
        digest.update(f"validation {dataset_digest(validation)}".encode())
    return digest.hexdigest()


def write_fit_checkpoint(directory: Path, state: Any, record: dict[str, Any]) -> None:
    """``state`` (a pytree of arrays) and ``record`` (JSON-ready, with the fingerprint) after an epoch."""
    directory.mkdir(parents=True, exist_ok=True)
    atomic_write(directory / CHECKPOINT_STATE, lambda file: eqx.tree_serialise_leaves(file, state))
    write_json(directory / CHECKPOINT_RECORD, json_ready({"format": _FORMAT, **record}))


def read_fit_checkpoint(directory: Path, like: Any, fingerprint: str) -> tuple[Any, dict[str, Any]] | None:
    """The state and record of the checkpoint in ``directory``, or None when there is none; an
    :class:`~deepirl.InputError` when it is another fit's or damaged."""
    record_path, state_path = directory / CHECKPOINT_RECORD, directory / CHECKPOINT_STATE
    if not record_path.exists():
        return None
    try:
        record = json.loads(record_path.read_text())
    except (OSError, ValueError) as error:
        raise InputError(f"{record_path} is not a readable checkpoint record ({error}); delete {directory} to start afresh") from None
    if not isinstance(record, dict) or record.get("format") != _FORMAT:
        raise InputError(f"{record_path} is not a deepirl navigation checkpoint; delete {directory} to start afresh")
    if record.get("fingerprint") != fingerprint:
        raise InputError(f"{directory} holds the checkpoint of another fit (other settings or data); "
                         "delete it or choose another checkpoint directory")
    try:
        with open(state_path, "rb") as file:
            state = eqx.tree_deserialise_leaves(file, like)
    except (OSError, ValueError, RuntimeError) as error:
        raise InputError(f"{state_path} is damaged ({error}); delete {directory} to start afresh") from None
    return state, record
