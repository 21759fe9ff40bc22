"""A saved cost network: a directory holding ``spec.json`` (the network's description, its dtype, the
metadata it was trained with, the SHA-256 of the weights) and ``weights.eqx``, both written atomically
(:mod:`deepirl.storage`); loading rebuilds the network from its description
(:func:`deepirl.navigation.network.cost_network_from_spec`) with bit-identical parameters.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from ..errors import InputError
from ..storage import ModuleFormat, load_module, read_description, save_module
from .network import ConvCost, CostNetwork, LinearCost, MLPCost, cost_network_from_spec

__all__ = ["save_cost_network", "load_cost_network", "read_cost_network_info", "SPEC_FILE"]

SPEC_FILE = "spec.json"
FORMAT = "deepirl-navigation-cost"
FORMAT_VERSION = 1

#: A saved cost network's files (:mod:`deepirl.storage`): ``spec.json`` holds the description.
COST_NETWORK = ModuleFormat(FORMAT, FORMAT_VERSION, SPEC_FILE, "network", "cost network", "cost network description")


def save_cost_network(module: CostNetwork, directory: str | os.PathLike, metadata: dict[str, Any] | None = None) -> Path:
    """Save ``module`` to ``directory`` (created if missing) as ``spec.json`` and ``weights.eqx``.

    Both files are written atomically; ``spec.json`` holds the description, the dtype, ``metadata``
    (JSON-serialisable; :func:`read_cost_network_info` returns it) and the SHA-256 of the weights, so
    a save interrupted between the two files is detected on loading (:mod:`deepirl.storage`).

    Args:
        module: a :class:`ConvCost`, :class:`MLPCost` or :class:`LinearCost`.
        directory: where to save (a path).
        metadata: JSON-serialisable extra information, or None.

    Returns:
        The directory, as a :class:`~pathlib.Path`.
    """
    if not isinstance(module, (ConvCost, MLPCost, LinearCost)):
        raise InputError(f"cannot save a {type(module).__name__} as a cost network")
    return save_module(module, directory, COST_NETWORK, structure=module.spec(), dtype=str(module.dtype), metadata=metadata)


def read_cost_network_info(directory: str | os.PathLike) -> dict[str, Any]:
    """The checked contents of a saved cost network's ``spec.json`` (description, dtype, metadata)."""
    return read_description(directory, COST_NETWORK)


def load_cost_network(directory: str | os.PathLike) -> CostNetwork:
    """The network saved by :func:`save_cost_network` in ``directory``, with bit-identical parameters.

    A missing, corrupted or mismatched file is an :class:`~deepirl.InputError` naming it.
    """
    return load_module(directory, COST_NETWORK, cost_network_from_spec)
