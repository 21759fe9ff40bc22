"""The settings the paper's study trains each method with: :func:`study_configs`.

The tuned values are data, ``recommended.json`` beside this module: per method and benchmark feature
kind, each field a constant or a table by the number of demonstrations N, optionally adjusted by the
features' depth D, each with where it was measured (docs/results/deepirl-measurements.md has the
tables). A field the table does not name keeps its class default, which is also what
:func:`deepirl.methods.default_configs` gives outside the study.
"""

from __future__ import annotations

import dataclasses
import functools
import json
from pathlib import Path
from typing import Any

from ..errors import InputError
from ..methods import get_method

__all__ = ["study_configs", "recommended_configs", "recommended_table", "setting_value", "RECOMMENDED_FILE"]

#: The table of tuned settings.
RECOMMENDED_FILE = Path(__file__).with_name("recommended.json")

#: How a ``from_features`` rule bounds the value from its depth on.
_DEPTH_RULES = {"at_most": min, "at_least": max, "exactly": lambda value, bound: bound}


@functools.cache
def recommended_table() -> dict[str, Any]:
    """``recommended.json``, read once: ``{method: {feature kind: {config name: {field: setting}}}}``."""
    return json.loads(RECOMMENDED_FILE.read_text())


def _as_field_value(value: Any) -> Any:
    """JSON's lists as the tuples the config fields hold."""
    return tuple(_as_field_value(v) for v in value) if isinstance(value, list) else value


def setting_value(setting: dict[str, Any], num_demonstrations: int, num_features: int | None) -> Any:
    """One field's value from its table entry: ``value``, or the first ``by_demonstrations`` row whose
    smallest N ``num_demonstrations`` reaches; then its ``from_features`` rule, from that depth on
    (``num_features`` None: the benchmark's default depth, below every rule's)."""
    if "by_demonstrations" in setting:
        value = next(v for smallest, v in setting["by_demonstrations"] if num_demonstrations >= smallest)
    else:
        value = setting["value"]
    if "from_features" in setting and num_features is not None:
        depth, rule, bound = setting["from_features"]
        if num_features >= depth:
            value = _DEPTH_RULES[rule](value, bound)
    return _as_field_value(value)


def study_configs(
    method: str, feature_kind: str, num_demos: int, *, seed: int = 0, num_features: int | None = None,
) -> dict[str, Any]:
    """The configs the study fits ``method`` with on a benchmark ``feature_kind`` with ``num_demos``
    demonstrations, as ``{name: frozen dataclass}``: the method's defaults
    (:func:`deepirl.methods.default_configs`, its RNG seeded by ``seed``) with the table's settings
    for the feature kind. ``num_features`` is the features' depth D where known (a benchmark world's
    :func:`deepirl.paper.benchmarks.feature_depth`): DeepIRL's warp of continuous features, the
    input penalty's warmups and the discrete input penalty's floor depend on it.

    Raises :class:`InputError` for a feature kind the table says the method refuses (NPB-FIRL on
    continuous features), and for N or D below 1.
    """
    if int(num_demos) < 1:
        raise InputError(f"num_demonstrations must be positive, got {num_demos}")
    if num_features is not None and int(num_features) < 1:
        raise InputError(f"num_features must be positive, got {num_features}")
    configs = get_method(method).default_configs(seed=seed)
    tuned = recommended_table().get(method, {}).get(feature_kind, {})
    if "refused" in tuned:
        raise InputError(tuned["refused"])
    for name, settings in tuned.items():
        if name == "about":
            continue
        values = {field: setting_value(setting, num_demos, num_features) for field, setting in settings.items()}
        configs[name] = dataclasses.replace(configs[name], **values)
    return configs


def recommended_configs(feature_kind: str, num_demonstrations: int, num_features: int | None = None) -> tuple[Any, Any, Any]:
    """DeepIRL's study configs for a feature kind as ``(ModelConfig, OptimiserConfig, TrainConfig)``
    (seed 0), to pass to :func:`deepirl.fit`."""
    configs = study_configs("deepirl", feature_kind, num_demonstrations, num_features=num_features)
    return configs["model"], configs["optimiser"], configs["train"]
