"""A DeepIRL run's checkpoints: what identifies a run, and its state and history written and read back.

A checkpoint directory holds ``checkpoint.eqx`` (the :class:`~deepirl.train.step.TrainState`,
serialised by Equinox) and ``checkpoint.json`` (the run's fingerprint and per-iteration history).
A checkpoint resumes only the run that wrote it: :func:`run_fingerprint` digests the model, the
optimiser, the training settings (less ``iterations`` and ``checkpoint_every``), the features and
the demonstrations.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
from collections.abc import Callable
from pathlib import Path

import equinox as eqx
import jax
import numpy as np

from ..errors import InputError
from ..problem import Problem
from ..rewards import RewardModel
from .configs import ModelConfig, OptimiserConfig, TrainConfig
from .step import RECORDED, TrainState

__all__ = ["model_fingerprint", "run_fingerprint", "write_checkpoint", "read_checkpoint"]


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


def write_checkpoint(directory: Path, state: TrainState, history: dict, fingerprint: str) -> None:
    """Write ``state`` and ``history`` under ``fingerprint``, replacing the last checkpoint whole."""
    directory.mkdir(parents=True, exist_ok=True)
    tmp_state = directory / "checkpoint.eqx.tmp"
    eqx.tree_serialise_leaves(tmp_state, state)
    tmp_meta = directory / "checkpoint.json.tmp"
    tmp_meta.write_text(json.dumps({"fingerprint": fingerprint, "history": history}))
    # State first, then the metadata that vouches for it: a crash in between leaves an old pair.
    os.replace(tmp_state, directory / "checkpoint.eqx")
    os.replace(tmp_meta, directory / "checkpoint.json")


def read_checkpoint(directory: Path, like: TrainState, fingerprint: str) -> tuple[TrainState, dict] | None:
    """The checkpoint's (state shaped ``like``, history); None when there is none; InputError when it is
    another run's, damaged or incomplete."""
    meta_path, state_path = directory / "checkpoint.json", directory / "checkpoint.eqx"
    if not (meta_path.exists() and state_path.exists()):
        return None
    try:
        meta = json.loads(meta_path.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as error:
        raise InputError(f"checkpoint metadata {meta_path} is not valid JSON ({error}); remove the checkpoint") from None
    if not isinstance(meta, dict) or meta.get("fingerprint") != fingerprint:
        raise InputError(
            f"checkpoint in {directory} belongs to a different run (other data or configuration); "
            "remove it or choose another directory"
        )
    history = meta.get("history")
    if not isinstance(history, dict) or any(not isinstance(history.get(name), list) for name in RECORDED):
        raise InputError(f"checkpoint in {directory} has no complete history (written by another version?); remove it")
    try:
        state = eqx.tree_deserialise_leaves(state_path, like)
    except Exception as error:  # truncated or foreign file: never resume from half a state
        raise InputError(f"checkpoint state {state_path} cannot be read ({type(error).__name__}: {error}); remove it") from None
    return state, history
