"""One cell of a sweep: the protocol run of ``deepirl train`` (:func:`deepirl.paper.protocol.run_protocol`), without files.

:func:`run_cell` is a pure function of the cell: the method's default configs seeded with the
cell's seed (as ``deepirl train --seed``) with the cell's options applied, then the protocol run on
the world of seed ``run − 1`` — its N expert demonstrations, the fit, every score of
:func:`deepirl.metrics.score_reward` on the training world and the run's transfer worlds — stored as
one record. Only the ``seconds`` fields depend on the machine.
"""

from __future__ import annotations

import dataclasses
import time
import traceback
from typing import Any

import numpy as np

from ...errors import InputError
from ..benchmarks import feature_depth
from ..protocol import TRANSFER_WORLDS, run_protocol, world_of_seed
from ..recommended import study_configs
from ...storage import json_ready
from ..records import config_record
from ...sampling import DEFAULT_LENGTH
from .presets import Cell, digest

__all__ = ["cell_configs", "cell_fingerprint", "run_cell", "run_cell_safely", "SCORE_NAMES"]

#: The per-world scores of :func:`deepirl.metrics.score_reward`, in table order.
SCORE_NAMES = ("evd", "evd_soft", "misprediction", "misprediction_soft", "correlation")
#: The demonstrator of every cell (SPEC §2.5: the soft-optimal expert).
EXPERT = "soft"


def cell_configs(cell: Cell) -> dict[str, Any]:
    """The method's study configs for the cell's setting (:func:`deepirl.paper.recommended.study_configs`;
    its world's feature depth included) with the cell's options applied."""
    depth = feature_depth(cell.world_config(), cell.features)
    configs = study_configs(cell.method, cell.features, cell.demos, seed=cell.seed, num_features=depth)
    for name, field, value in cell.options:
        if name not in configs:
            raise InputError(f"cell {cell.id}: {cell.method} has no config {name!r}; configs: {', '.join(configs)}")
        fields = {f.name for f in dataclasses.fields(configs[name])}
        if field not in fields:
            raise InputError(f"cell {cell.id}: config {name!r} has no field {field!r}; fields: {', '.join(sorted(fields))}")
        configs[name] = dataclasses.replace(configs[name], **{field: value})
    return configs


def _jsonable(value: Any) -> Any:
    return json_ready(config_record(value)) if dataclasses.is_dataclass(value) else json_ready(value)


def cell_fingerprint(cell: Cell) -> str:
    """A digest of everything the cell's result depends on: the cell, its world config, the method's
    resolved configs and the demonstration protocol. A stored result with another fingerprint was
    computed under other settings (other defaults, another version) and is not reused."""
    return digest({
        "cell": cell.as_dict(),
        "world": _jsonable(cell.world_config()),
        "configs": {name: _jsonable(config) for name, config in cell_configs(cell).items()},
        "expert": EXPERT,
        "length": DEFAULT_LENGTH,
        "transfer_worlds": TRANSFER_WORLDS,
    })


def _scores_row(split: str, index: int, seed: int, scores: dict[str, float]) -> dict[str, Any]:
    return {"split": split, "transfer": index, "world_seed": seed, **{name: scores[name] for name in SCORE_NAMES}}


def run_cell(cell: Cell) -> dict[str, Any]:
    """Compute one cell: ``{"record": JSON-ready result, "arrays": {"learned", "truth"} reward maps}``.

    The record holds the cell, its fingerprint and configs, the fit summary, the training
    log-likelihood per pair, ``fit_seconds`` / ``seconds`` and one score row per world: the training
    world (``transfer`` 0) and the transfer worlds 1–4 (SPEC §2.6).
    """
    started = time.perf_counter()
    world = world_of_seed(cell.world_config(), cell.seed)
    configs = cell_configs(cell)
    result = run_protocol(cell.method, world, cell.seed, cell.features, cell.demos, configs, expert=EXPERT, progress=False)
    rows = [_scores_row("training", 0, cell.seed, result.train_scores)]
    rows += [_scores_row("transfer", t, seed, s)
             for t, (seed, s) in enumerate(zip(result.transfer_seeds, result.transfer_scores), start=1)]
    record = {
        "id": cell.id,
        "status": "done",
        "cell": cell.as_dict(),
        "fingerprint": cell_fingerprint(cell),
        "configs": {name: _jsonable(c) for name, c in configs.items()},
        "fit": json_ready(result.fit_summary.as_dict()),
        "log_likelihood": result.log_likelihood_mean,
        "fit_seconds": result.fit_seconds,
        "seconds": time.perf_counter() - started,
        "scores": json_ready(rows),
    }
    arrays = {"learned": np.asarray(result.learned, np.float64).reshape(world.height, world.width),
              "truth": np.asarray(world.reward_map, np.float64)}
    return {"record": record, "arrays": arrays}


def run_cell_safely(cell: Cell) -> dict[str, Any]:
    """:func:`run_cell`, or a ``"failed"`` record with the error and traceback: one cell's failure
    (a diverging fit, a bug in one method) must not stop a sweep's other cells."""
    started = time.perf_counter()
    try:
        return run_cell(cell)
    except Exception as error:  # noqa: BLE001 - every failure is recorded and retried on the next run
        record = {
            "id": cell.id,
            "status": "failed",
            "cell": cell.as_dict(),
            "error": f"{type(error).__name__}: {error}",
            "traceback": traceback.format_exc(),
            "seconds": time.perf_counter() - started,
        }
        return {"record": record, "arrays": {}}
