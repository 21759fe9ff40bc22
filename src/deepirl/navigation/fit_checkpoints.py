"""Checkpoints of :func:`deepirl.navigation.fit.fit_navigation`: an interrupted fit resumes where it stopped.

After every epoch the fit writes a checkpoint (:mod:`deepirl.checkpoints`): its state is the
parameters, the optimiser state and the best epoch's parameters; its record the fingerprint, the
epoch, the history, the best epoch and score, the batch order's generator state. A checkpoint resumes only the fit that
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

import numpy as np

from ..errors import InputError
from ..checkpoints import read_checkpoint, write_checkpoint
from ..storage import json_ready

__all__ = ["fit_fingerprint", "dataset_digest", "write_fit_checkpoint", "read_fit_checkpoint", "CHECKPOINT_FORMAT"]

#: The ``"format"`` of an own-data fit's checkpoint record.
CHECKPOINT_FORMAT = "deepirl-navigation-checkpoint"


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
    write_checkpoint(directory, state, json_ready({"format": CHECKPOINT_FORMAT, **record}))


def read_fit_checkpoint(directory: Path, like: Any, fingerprint: str) -> tuple[Any, dict[str, Any]] | None:
    """The state and record of the checkpoint in ``directory``, or None when there is none; an
    :class:`~deepirl.InputError` when it is another fit's or damaged (:func:`deepirl.checkpoints.read_checkpoint`)."""
    return read_checkpoint(directory, like, fingerprint, record_format=CHECKPOINT_FORMAT)
