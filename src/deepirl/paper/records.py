"""How a config is written into the study's records: :func:`config_record`.

A sweep cell's fingerprint (:func:`deepirl.paper.reproduce.cells.cell_fingerprint`) and the run
records of ``deepirl train --env`` hold each config as its fields. Options added to the configs after
the sweep's results were stored are left out while at their defaults, so those results keep their
fingerprints: which ones is this module's table, not a mark on the config fields.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from ..train.configs import ModelConfig, OptimiserConfig, TrainConfig

__all__ = ["ADDED_AFTER_RESULTS", "config_record"]

#: Per config class, the fields added after the sweep's results were stored (the input penalty and its
#: warmup, the layer decays, the conv border and symmetry, the warp, the finite-horizon objective): a
#: record holds one only when it is set.
ADDED_AFTER_RESULTS: dict[type, tuple[str, ...]] = {
    ModelConfig: ("spatial_layers", "border", "symmetric", "input_warp"),
    OptimiserConfig: ("input_penalty", "layer_decay", "input_penalty_warmup"),
    TrainConfig: ("horizon", "horizon_start", "horizon_discount"),
}


def config_record(config: Any) -> dict[str, Any]:
    """``dataclasses.asdict(config)`` less the :data:`ADDED_AFTER_RESULTS` fields left at their
    defaults: what identifies a config in run records and the sweep's fingerprints."""
    record = dataclasses.asdict(config)
    added = ADDED_AFTER_RESULTS.get(type(config), ())
    for field in dataclasses.fields(config):
        if field.name in added and getattr(config, field.name) == field.default:
            del record[field.name]
    return record
