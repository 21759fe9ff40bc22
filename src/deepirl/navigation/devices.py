"""A step's goals spread over several JAX devices (``fit_navigation(..., devices=N)``, ``deepirl train
--data --devices N``).

The goal axis of a step's arrays (``goal_map``, ``goal_cell``, ``left``, ``entered``, ``active``:
:func:`deepirl.navigation.batches.goal_batch_arrays`) is split over a one-axis :class:`~jax.sharding.Mesh`
(axis :data:`GOAL_AXIS`), and so are the map slots of ``features``: each device runs the network on
its share of the step's maps and the costs are all-gathered (on 64x64 maps the network costs as much
as the solves, and running it on every map on every device made 2 devices no faster than one). The
validity masks, the move count and the network's parameters are replicated. Each device solves its
own goals (:mod:`deepirl.navigation.likelihood` runs them under ``jax.shard_map``) and the
log-likelihood and its gradient are summed across devices by an explicit ``psum``. A step's goal count is padded with inactive goals (which cost no solve
under ``lax.map``) to a multiple of the device count. The number of devices is hardware, not model:
the trained network is the same within floating-point tolerance (the sums are taken in another order).

Several hosts: after ``jax.distributed.initialize`` the mesh takes ``devices`` local devices of every
process (:func:`goal_mesh`); every process builds the same step arrays from the same data and seed and
hands its own devices their slices (:func:`place_step`), so no host sends another its data.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from ..errors import InputError

__all__ = ["GOAL_AXIS", "GOAL_KEYS", "MAP_KEYS", "DISTRIBUTED_ENV", "device_count", "goal_mesh", "mesh_size",
           "step_goals", "padded_slots", "place_step", "replicate", "unreplicate", "initialize_distributed", "distributed_settings"]

#: The mesh axis a step's goals are split over.
GOAL_AXIS = "goals"
#: The arrays of a step (:func:`~deepirl.navigation.batches.goal_batch_arrays`) that have one row per goal.
GOAL_KEYS = ("goal_map", "goal_cell", "left", "entered", "active")
#: The arrays of a step with one row per map slot.
MAP_KEYS = ("features", "valid")
#: The environment variable that asks ``deepirl train --data`` for ``jax.distributed.initialize``
#: (the same values as ``--distributed``: ``auto`` or ``ADDRESS:PORT,PROCESSES,PROCESS_ID``).
DISTRIBUTED_ENV = "DEEPIRL_DISTRIBUTED"


def device_count(devices: int | str | None) -> int:
    """How many local devices ``devices`` asks for: None and 1 are one (no mesh), ``0`` or ``"all"``
    every local device; more than this process has is an :class:`~deepirl.InputError` naming both."""
    local = jax.local_device_count()
    if devices is None:
        return 1
    if devices == "all":
        return local
    if isinstance(devices, bool) or not isinstance(devices, (int, np.integer)) or devices < 0:
        raise InputError(f"devices must be a non-negative integer or 'all' (0 and 'all': every local device), got {devices!r}")
    count = int(devices) or local
    if count > local:
        raise InputError(f"devices = {count} asks for more devices than this process has: {local} local "
                         f"{jax.default_backend()} device{'s' if local != 1 else ''} (on the CPU, set "
                         f"XLA_FLAGS=--xla_force_host_platform_device_count={count} before starting Python)")
    return count


def goal_mesh(devices: int | str | None) -> Mesh | None:
    """The one-axis mesh a step's goals are split over, or None for one device in one process (the
    unsharded step, which is what ``devices=None`` and ``1`` give: today's program, bit for bit).

    The mesh takes the first ``devices`` local devices of every process, in process order: under
    ``jax.distributed`` a step's goals are spread over all hosts' chosen devices."""
    count = device_count(devices)
    if count == 1 and jax.process_count() == 1:
        return None
    chosen = [device for process in range(jax.process_count())
              for device in sorted(jax.local_devices(process_index=process), key=lambda d: d.id)[:count]]
    return Mesh(np.array(chosen), (GOAL_AXIS,))


def mesh_size(mesh: Mesh | None) -> int:
    """Devices of ``mesh`` (1 without one)."""
    return 1 if mesh is None else int(mesh.devices.size)


def step_goals(goals_per_step: int, mesh: Mesh | None) -> int:
    """The goal rows of a step's arrays: ``goals_per_step`` rounded up to a multiple of the mesh's
    devices, so every device gets as many; the extra rows are inactive goals (no solve under ``lax.map``)."""
    size = mesh_size(mesh)
    return -(-goals_per_step // size) * size


def _placed(array: np.ndarray, sharding: NamedSharding) -> jax.Array:
    # Every process holds the whole array (it built the same step): each hands its own devices their
    # slices, which works with one process and with several (device_put needs the devices addressable).
    return jax.make_array_from_callback(np.shape(array), sharding, lambda index: np.asarray(array)[index])


def padded_slots(array: np.ndarray, size: int) -> np.ndarray:
    """``array``'s map slots (axis 0) padded to a multiple of ``size`` by repeating the first, as the
    batch builder pads them to :func:`~deepirl.navigation.batches.map_slots`: no goal points at the
    extra slots."""
    extra = -len(array) % size
    return array if not extra else np.concatenate([array, np.repeat(array[:1], extra, axis=0)])


def place_step(arrays: Mapping[str, Any], mesh: Mesh | None) -> Mapping[str, Any]:
    """A step's arrays on ``mesh`` (``arrays`` itself without a mesh): the goal rows and the map slots
    of ``features`` split over its devices (each device runs the network on its share of the maps), the
    rest — ``valid``, which every device's solves read for any map, and ``moves`` — replicated. The goal
    count must be a multiple of the devices (:func:`step_goals`); the map slots are padded to one here."""
    if mesh is None:
        return arrays
    size = mesh_size(mesh)
    goals = len(arrays["active"])
    if goals % size:
        raise ValueError(f"a step's {goals} goals do not split over {size} devices; build it with step_goals()")
    split, whole = NamedSharding(mesh, PartitionSpec(GOAL_AXIS)), NamedSharding(mesh, PartitionSpec())
    maps = {key: padded_slots(arrays[key], size) for key in MAP_KEYS}
    return {key: _placed(maps.get(key, value), split if key in GOAL_KEYS or key == "features" else whole)
            for key, value in arrays.items()}


def replicate(tree: Any, mesh: Mesh | None) -> Any:
    """The arrays of ``tree`` (parameters, optimiser state) copied onto every device of ``mesh``;
    other leaves (None, Python values) as they are. Without a mesh, ``tree``."""
    if mesh is None:
        return tree
    whole = NamedSharding(mesh, PartitionSpec())
    return jax.tree_util.tree_map(lambda leaf: _placed(np.asarray(leaf), whole) if isinstance(leaf, (jax.Array, np.ndarray))
                                  else leaf, tree)


def unreplicate(tree: Any, mesh: Mesh | None) -> Any:
    """``tree``'s replicated arrays as ordinary single-device arrays (a returned network should not
    pin its callers to the training mesh's devices); ``tree`` itself without a mesh."""
    if mesh is None:
        return tree
    return jax.tree_util.tree_map(lambda leaf: jnp.asarray(np.asarray(leaf)) if isinstance(leaf, jax.Array) else leaf,
                                  tree)


# --- several hosts -------------------------------------------------------------------------------------


def distributed_settings(text: str) -> dict[str, Any]:
    """``--distributed`` (or :data:`DISTRIBUTED_ENV`) as ``jax.distributed.initialize``'s keywords:
    ``auto`` leaves them to JAX's detection (SLURM, Open MPI, a TPU pod …), and
    ``ADDRESS:PORT,PROCESSES,PROCESS_ID`` names the coordinator, the number of processes and this
    process's index (0 on the coordinator's host)."""
    text = text.strip()
    if text == "auto":
        return {}
    parts = [part.strip() for part in text.split(",")]
    if len(parts) != 3 or ":" not in parts[0]:
        raise InputError(f"--distributed expects auto or ADDRESS:PORT,PROCESSES,PROCESS_ID (e.g. 10.0.0.1:1234,2,0), got {text!r}")
    try:
        processes, process = int(parts[1]), int(parts[2])
    except ValueError:
        raise InputError(f"--distributed: PROCESSES and PROCESS_ID must be integers, got {parts[1]!r} and {parts[2]!r}") from None
    if processes < 1 or not 0 <= process < processes:
        raise InputError(f"--distributed: PROCESS_ID must lie in 0 .. PROCESSES - 1, got process {process} of {processes}")
    return {"coordinator_address": parts[0], "num_processes": processes, "process_id": process}


def initialize_distributed(text: str | None) -> str | None:
    """Join the processes of a multi-host run (``jax.distributed.initialize``) when ``text`` (the
    ``--distributed`` value) or else :data:`DISTRIBUTED_ENV` asks for it; nothing otherwise. Returns
    a note for the user, or None. It must run before any JAX computation (JAX refuses it afterwards)."""
    text = text if text is not None else os.environ.get(DISTRIBUTED_ENV) or None
    if text is None:
        return None
    settings = distributed_settings(text)
    try:
        jax.distributed.initialize(**settings)
    except (RuntimeError, ValueError) as error:
        raise InputError(f"--distributed {text}: jax.distributed.initialize failed: {error}") from None
    return (f"jax.distributed: process {jax.process_index()} of {jax.process_count()}, "
            f"{jax.local_device_count()} local of {jax.device_count()} devices")
