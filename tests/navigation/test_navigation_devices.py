"""A step's goals spread over several devices (``fit_navigation(devices=N)``, ``deepirl train --devices``):
the same loss, gradient and fit as on one device, within float tolerance; too many devices refused.

XLA_FLAGS must be set before JAX starts and this process's JAX has long started with one CPU device,
so the 2-device checks run this file as a script in a fresh interpreter with
``--xla_force_host_platform_device_count=2``, and the several-host check as two processes joined by
``jax.distributed`` over localhost (one CPU device each, gloo collectives).
"""

from __future__ import annotations

import functools
import json
import os
import socket
import subprocess
import sys

import jax
import numpy as np
import pytest

from deepirl.cli import build_parser, main
from deepirl.cli.arguments import UsageError
from deepirl.errors import InputError
from deepirl.navigation.devices import device_count, distributed_settings, goal_mesh, padded_slots, step_goals

SCRIPT = os.path.abspath(__file__)
#: A fit small enough to compile in a few seconds: 3 random 12x12 maps, 12 paths, 3 goals per step (so
#: 2 devices get a padded, inactive goal), one hidden layer.
FIT = {"epochs": 3, "batch": 3, "hidden": (6,), "bucket": 16}


def tiny_dataset():
    from deepirl.navigation.data import dataset_from_arrays

    rng = np.random.default_rng(0)
    maps = {name: rng.random((12, 12, 2)).astype(np.float32) for name in "abc"}
    paths = {}
    for m, name in enumerate(maps):
        for k in range(4):
            row = 2 + 2 * k
            paths[f"{name}{k}"] = (name, [(row, c) for c in range(1 + m, 9)] + [(row + 1, 9)])
    return dataset_from_arrays(maps, paths)


def _run_script(*args: str, env: dict[str, str] | None = None) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, SCRIPT, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "JAX_PLATFORMS": "cpu", **(env or {})})


def _result(process: subprocess.Popen, timeout: float = 180) -> dict:
    out, err = process.communicate(timeout=timeout)
    assert process.returncode == 0, err[-3000:]
    return json.loads(out.strip().splitlines()[-1])


def _close(a, b, rtol, atol=0.0):
    np.testing.assert_allclose(np.asarray(a, float), np.asarray(b, float), rtol=rtol, atol=atol)


# --- in this process (one device) ---------------------------------------------------------------------


def test_one_device_is_no_mesh_and_too_many_is_an_input_error_naming_both():
    local = jax.local_device_count()
    assert goal_mesh(None) is None and goal_mesh(1) is None  # one process, one device: the unsharded step
    assert device_count(None) == 1 and device_count(0) == device_count("all") == local
    assert step_goals(16, None) == 16
    # Map slots padded to a multiple of the devices by repeating the first (no goal points at them).
    slots = np.arange(6).reshape(3, 2)
    assert padded_slots(slots, 2).tolist() == [[0, 1], [2, 3], [4, 5], [0, 1]] and padded_slots(slots, 3) is slots
    with pytest.raises(InputError, match=rf"devices = {local + 1} .* {local} local cpu device"):
        device_count(local + 1)
    for bad in (-1, 1.5, "two", True):
        with pytest.raises(InputError, match="devices must be"):
            device_count(bad)
    from deepirl.navigation.fit import fit_navigation

    with pytest.raises(InputError, match=rf"devices = {local + 1}"):  # before any work
        fit_navigation(tiny_dataset(), devices=local + 1)


def test_cli_devices_and_distributed_flags(tmp_path, capsys):
    parse = build_parser().parse_args
    base = ["train", "--data", str(tmp_path), "--out", str(tmp_path / "run")]
    assert parse(base).devices is None and parse(base).distributed is None
    assert parse([*base, "--devices", "2"]).devices == 2
    assert parse([*base, "--devices", "all"]).devices == "all" and parse([*base, "--devices", "0"]).devices == 0
    assert parse([*base, "--distributed"]).distributed == "auto"
    assert parse([*base, "--distributed", "10.0.0.1:1234,2,1"]).distributed == "10.0.0.1:1234,2,1"
    with pytest.raises(UsageError, match="--devices: expected all or a non-negative integer"):
        parse([*base, "--devices", "-1"])
    local = jax.local_device_count()
    assert main([*base, "--devices", str(local + 1)]) == 1  # refused before the data is read
    err = capsys.readouterr().err
    assert f"devices = {local + 1}" in err and f"{local} local" in err and "xla_force_host_platform_device_count" in err
    # --cpu-threads auto: one thread for one device, JAX's default pool for several or for --distributed.
    from deepirl.cli.arguments import _automatic_cpu_threads

    assert _automatic_cpu_threads(parse(base)) == 1
    assert _automatic_cpu_threads(parse([*base, "--devices", "2"])) is None
    assert _automatic_cpu_threads(parse([*base, "--distributed"])) is None
    assert distributed_settings("auto") == {}
    assert distributed_settings("10.0.0.1:1234,2,1") == {"coordinator_address": "10.0.0.1:1234", "num_processes": 2,
                                                         "process_id": 1}
    for bad in ("10.0.0.1,2,1", "h:1,2", "h:1,two,0", "h:1,2,2"):
        with pytest.raises(InputError, match="--distributed"):
            distributed_settings(bad)


# --- 2 devices, 2 processes -----------------------------------------------------------------------------


@functools.lru_cache(maxsize=1)
def _reference_fit() -> dict:
    """The 1-device float64 fit, in this process (computed while the other interpreters run)."""
    from deepirl.navigation.config import NavigationConfig
    from deepirl.navigation.fit import fit_navigation

    with jax.enable_x64(True):
        result = fit_navigation(tiny_dataset(), None, NavigationConfig(**FIT), progress=False)
    return _fit_record(result)


def _fit_record(result) -> dict:
    import equinox as eqx

    params = [np.asarray(leaf).ravel().tolist() for leaf in jax.tree_util.tree_leaves(eqx.filter(result.network, eqx.is_array))]
    return {"history": [h["train_nll"] for h in result.history], "constant_cost": result.constant_cost,
            "steps_per_epoch": result.steps_per_epoch, "returned_nll": result.returned_nll, "params": params}


def _same_fit(record: dict, reference: dict) -> None:
    """In float64 the fits agree to rounding: the constant search and the returned network's NLL (the
    evaluation's path), every epoch's training NLL and the trained parameters."""
    assert record["steps_per_epoch"] == reference["steps_per_epoch"]
    _close(record["history"], reference["history"], rtol=1e-9)
    _close(record["constant_cost"], reference["constant_cost"], rtol=1e-12)
    _close(record["returned_nll"], reference["returned_nll"], rtol=1e-9)
    for one, other in zip(reference["params"], record["params"]):
        _close(other, one, rtol=1e-9, atol=1e-12)


def test_two_devices_give_the_one_device_nll_and_fit():
    two_devices = _run_script("--two-devices", env={"XLA_FLAGS": "--xla_force_host_platform_device_count=2"})
    reference = _reference_fit()
    result = _result(two_devices)
    # float32: a step's NLL (a random network, 3 goals: 2 goal rows per device, one of them padding)
    # and the held-out evaluation's NLL on 1 and on 2 devices.
    assert result["goal_rows"] == [3, 4]
    _close(result["step_nll"][1], result["step_nll"][0], rtol=1e-5)
    _close(result["nll"][1], result["nll"][0], rtol=1e-5)
    _same_fit(result["fit"], reference)


@pytest.mark.slow
def test_two_processes_joined_by_jax_distributed_give_the_one_device_fit():
    port = _free_port()
    processes = [_run_script("--process", str(k), str(port), env={"XLA_FLAGS": ""}) for k in range(2)]
    reference = _reference_fit()
    hosts = [_result(process) for process in processes]
    assert [host["process"] for host in hosts] == [[0, 2], [1, 2]]  # process index, devices of the mesh
    for host in hosts:
        _same_fit(host, reference)


def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("localhost", 0))
        return probe.getsockname()[1]


# --- run as a script: the checks that need a fresh interpreter ------------------------------------------


def _two_device_checks() -> dict:
    import equinox as eqx

    from deepirl.mdp import float_dtype
    from deepirl.navigation.batches import goal_batch_arrays, goal_batches, prepare_maps
    from deepirl.navigation.config import NavigationConfig
    from deepirl.navigation.devices import place_step
    from deepirl.navigation.likelihood import _evaluate_batch, negative_log_likelihood
    from deepirl.navigation.fit import fit_navigation, initial_network

    assert jax.local_device_count() == 2
    config = NavigationConfig(**FIT)
    prepared = prepare_maps(tiny_dataset(), config.bucket)
    network = initial_network(prepared, config, 2, 2.0)
    # Random output weights, so the cost map is not one constant.
    network = eqx.tree_at(lambda n: n.weights[-1], network,
                          0.3 * jax.random.normal(jax.random.key(1), network.weights[-1].shape))
    refs = goal_batches(prepared, config.batch, None)[0]
    record = {"goal_rows": [], "step_nll": [], "nll": []}
    for count in (1, 2):
        mesh = goal_mesh(count)
        arrays = goal_batch_arrays(prepared, refs, step_goals(config.batch, mesh), float_dtype())
        ll, _ = _evaluate_batch(network, place_step(arrays, mesh), config.solver_settings(), config.goal_solve_mode(), mesh)
        record["goal_rows"].append(len(arrays["active"]))
        record["step_nll"].append(-float(ll) / float(arrays["moves"]))
        record["nll"].append(negative_log_likelihood(network, prepared, config, mesh=mesh)[0])
    with jax.enable_x64(True):
        record["fit"] = _fit_record(fit_navigation(tiny_dataset(), None, config, progress=False, devices=2))
    return record


def _process_check(process: int, port: int) -> dict:
    from deepirl.navigation.config import NavigationConfig
    from deepirl.navigation.devices import initialize_distributed
    from deepirl.navigation.fit import fit_navigation

    initialize_distributed(f"localhost:{port},2,{process}")
    with jax.enable_x64(True):
        fit = fit_navigation(tiny_dataset(), None, NavigationConfig(**FIT), progress=False, devices=1)
    return {**_fit_record(fit), "process": [jax.process_index(), jax.device_count()]}


if __name__ == "__main__":
    sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.dirname(SCRIPT))))  # the repository: tests' own imports, run from anywhere
    if sys.argv[1] == "--two-devices":
        print(json.dumps(_two_device_checks()))
    else:
        print(json.dumps(_process_check(int(sys.argv[2]), int(sys.argv[3]))))
