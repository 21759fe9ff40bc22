"""A DeepIRL run's checkpoints: what identifies a run, and its state and history written and read back.

A checkpoint (:mod:`deepirl.checkpoints`) holds the :class:`~deepirl.train.step.TrainState` and a
record of the run's fingerprint and per-iteration history.
A checkpoint resumes only the run that wrote it: :func:`run_fingerprint` digests the model, the
optimiser, the training settings (less ``iterations`` and ``checkpoint_every``), the features and
the demonstrations.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from collections.abc import Callable
from pathlib import Path

import jax
import numpy as np

from ..checkpoints import read_checkpoint, write_checkpoint
from ..errors import InputError
from ..problem import Problem
from ..rewards import RewardModel
from .configs import ModelConfig, OptimiserConfig, TrainConfig
from .step import RECORDED, TrainState

__all__ = ["model_fingerprint", "run_fingerprint", "write_run_checkpoint", "read_run_checkpoint"]


def model_fingerprint(model: ModelConfig | Callable[..., RewardModel], template: RewardModel) -> str:
    """What identifies the model of a run, the same in every process.

    A :class:`ModelConfig` is its ``repr``. A custom builder's ``repr`` holds a memory address, so it
    is identified by what it built from the run's seed instead: the module's structure (class and
    field names, static values) and its initial parameters' bytes.
    """
    if isinstance(model, ModelConfig):
        return repr(model)
    digest = hashlib.sha256()
    for path, leaf in jax.tree_util.tree_flatten_with_path(template)[0]:
        digest.update(jax.tree_util.keystr(path).encode())
        if isinstance(leaf, (jax.Array, np.ndarray)):
            array = np.asarray(leaf)
            digest.update(f"{array.dtype}{array.shape}".encode())
            digest.update(array.tobytes())
        elif isinstance(leaf, (bool, int, float, str, type(None))):
            digest.update(repr(leaf).encode())
        else:  # a function or object: its name, never its address
            digest.update(f"{type(leaf).__module__}.{getattr(leaf, '__qualname__', type(leaf).__qualname__)}".encode())
    structure = jax.tree_util.tree_structure(template, is_leaf=lambda x: False)
    digest.update(type(template).__qualname__.encode())
    digest.update(str(structure.num_leaves).encode())
    return f"builder:{digest.hexdigest()}"


def run_fingerprint(problem: Problem, model: str, opt: OptimiserConfig, cfg: TrainConfig) -> str:
    """Identifies a run: a checkpoint resumes only the run that wrote it (``model``: see above)."""
    parts = {
        "model": model,
        "optimiser": repr(opt),
        # Extending a run (more iterations) or checkpointing more often still resumes it.
        "train": {k: v for k, v in dataclasses.asdict(cfg).items() if k not in ("iterations", "checkpoint_every")},
        "features": hashlib.sha256(np.asarray(problem.features).tobytes()).hexdigest(),
        "states": hashlib.sha256(np.asarray(problem.demos.states).tobytes()).hexdigest(),
        "actions": hashlib.sha256(np.asarray(problem.demos.actions).tobytes()).hexdigest(),
        "mask": hashlib.sha256(np.asarray(problem.demos.mask).tobytes()).hexdigest(),
    }
    return hashlib.sha256(json.dumps(parts, sort_keys=True).encode()).hexdigest()


def write_run_checkpoint(directory: Path, state: TrainState, history: dict, fingerprint: str) -> None:
    """Write ``state`` and ``history`` under ``fingerprint`` (:func:`deepirl.checkpoints.write_checkpoint`)."""
    write_checkpoint(directory, state, {"fingerprint": fingerprint, "history": history})


def read_run_checkpoint(directory: Path, like: TrainState, fingerprint: str) -> tuple[TrainState, dict] | None:
    """The checkpoint's (state shaped ``like``, history); None when there is none; InputError when it is
    another run's, damaged or incomplete (:func:`deepirl.checkpoints.read_checkpoint`)."""
    restored = read_checkpoint(directory, like, fingerprint)
    if restored is None:
        return None
    state, record = restored
    history = record.get("history")
    if not isinstance(history, dict) or any(not isinstance(history.get(name), list) for name in RECORDED):
        raise InputError(f"checkpoint in {directory} has no complete history (written by another version?); remove it")
    return state, history
