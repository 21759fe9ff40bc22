"""Seconds and memory of one training epoch of the navigation model (own maps and paths), after compilation.

Run: ``taskset -c 1 python bench/navigation_speed.py [--sides 32 64 128 256] [--paths 100 1000 10000]
[--epochs 4] [--headline-only]``.

The issue's goal: one epoch over 1,000 paths on 250 maps of 64×64 with the default network in ≤ 20 s
on the project's 2-core CPU, cost linear in paths and in cells, peak memory ≤ 2 GB.

Data: ``town_dataset(paths / 4, 4, seed=0, config=TownConfig(height=side, width=side))`` — synthetic
towns with paths sampled from the model. Generating it is timed on its own and excluded. A pair whose
sampled path misses its goal is dropped by ``town_dataset``, so a run holds a few paths fewer than
asked; the tables give the paths actually trained on.

The measured quantity is the seconds of one training epoch with the default ``NavigationConfig``
(conv network (32, 32), batch 8, bucket 16, adam). The epoch is the loop of
:func:`deepirl.navigation.train.fit_navigation`, run here with the same functions in the same order:
``prepare_maps`` once, ``best_constant_cost`` once (the fit's starting cost; timed on its own as
``constant_cost_s`` and excluded from the epochs), ``initial_network`` with that cost, then per
epoch ``batch_indices`` shuffled by the config's seed and per batch ``batch_arrays``, ``train_step``,
``check_solution`` and the host read of the NLL. It is written out rather than read from
``fit_navigation(train, None, NavigationConfig(epochs=k)).history`` so that it can also record each
step's solver sweeps (and how many of the sweeps the vmapped solve runs are needed by a real goal:
``vmap_sweep_efficiency``), the host-side batch building and the fit's one-off costs. ``--check``
runs both on a small dataset and asserts that they give the same per-epoch training NLL (it guards
against the loop here drifting from ``fit_navigation``). The first epoch compiles; the reported
figure is the median of epochs 2 … k.

Yardstick, in the same process (``--headline-only`` or the headline row of the table): a per-path
Python loop over the same solver — for each path one jitted call that computes the network's costs
of its map and the gradient of that single path's NLL per move (``goal_log_likelihood_and_status``
with the path's own ``path_counts``) plus weight decay, then the same optimiser's update. It starts
from the batched run's parameters after its timed epochs (sweeps per solve depend on the costs, so
both loops then solve in the same regime), is timed on the first ``--yardstick-paths`` paths (after
one compiling call) and scaled to the whole epoch. The forward part alone (no gradient) is timed
per path at the same parameters, to split the value solve from the adjoint and backward pass.

Peak memory: every configuration runs in a fresh subprocess (``--single SIDE PATHS``) that prints
one JSON object; its ``ru_maxrss`` (KiB on Linux) is the peak resident set of that process, read once
after data generation and once at the end (so the training's own peak shows when it exceeds the
generation's).

Configurations whose estimated run time (from the rows measured before them: generation and epoch
cost extrapolated ∝ side³ across sides — sweeps per solve grow with the side — and ∝ paths within a
side) exceeds ``--run-budget``, or that would overrun ``--total-budget``, are marked
"skipped (est. N s)". Writes ``bench/results/navigation_speed.json`` and prints markdown tables;
``--append`` keeps the rows of an earlier invocation (and does not rerun them), so a table can be
filled in several invocations of a few minutes each, e.g. ``--headline-only --check`` first, then
``--append``, then ``--append --sides 256 --paths 16``.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

PATHS_PER_MAP = 4
HEADLINE = (64, 1000)
GOAL_SECONDS = 20.0
GOAL_PEAK_MIB = 2048.0


# --- one configuration, in this process ---------------------------------------------------------


def _rss_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _mode_args(config) -> tuple:
    """``(mode,)`` where ``train_step`` takes the goal-solve mode (``NavigationConfig.goal_solves``), else ``()``."""
    return (config.goal_solve_mode(),) if hasattr(config, "goal_solve_mode") else ()


def _mode(config) -> str:
    return config.goal_solve_mode() if hasattr(config, "goal_solve_mode") else "vmap"


def _epoch(prepared, params, static, opt_state, optimiser, settings, config, rng, dtype):
    """One epoch of fit_navigation's loop; returns the new state and the epoch's record."""
    import numpy as np

    from deepirl.navigation.planner import check_solution
    from deepirl.navigation.batches import batch_arrays, batch_indices
    from deepirl.navigation.train import train_step

    started, cpu_started = time.perf_counter(), time.process_time()
    host = 0.0
    total, moves, converged = 0.0, 0, True
    sweeps_mean, sweeps_max, goals, slots, useful, run = [], [], 0, 0, 0, 0
    for indices in batch_indices(prepared, config.batch, rng):
        t0 = time.perf_counter()
        arrays = batch_arrays(prepared, indices, config.batch, dtype)
        host += time.perf_counter() - t0
        params, opt_state, nll, status = train_step(params, static, opt_state, arrays, optimiser, settings,
                                                     *_mode_args(config), config.weight_decay)
        converged &= check_solution(status.converged, status.diverged)
        total += float(nll) * float(arrays["moves"])
        moves += int(arrays["moves"])
        sweeps = np.asarray(status.sweeps)
        real = int(sum(len(prepared[i].goals) for i in indices))
        goals += real
        slots += int(sweeps.shape[0])
        useful += int(sweeps[:real].sum())  # sweeps the real goals needed
        run += int(sweeps.shape[0]) * int(sweeps.max())  # sweeps the vmapped loop ran (all slots to the slowest)
        sweeps_mean.append(float(sweeps[:real].mean()) if real else 0.0)
        sweeps_max.append(int(sweeps.max()))
    record = {
        "seconds": time.perf_counter() - started,
        "cpu_seconds": time.process_time() - cpu_started,
        "vmap_sweep_efficiency": useful / max(run, 1),
        "host_batch_s": host,
        "train_nll": total / max(moves, 1),
        "steps": len(sweeps_max),
        "goal_solves": goals,
        "solve_slots": slots,  # goals solved by the vmapped step, padding goals included
        "sweeps_mean": statistics.mean(sweeps_mean),
        "sweeps_max_per_step_mean": statistics.mean(sweeps_max),
        "converged": bool(converged),
    }
    return params, opt_state, record


def _train_epochs(dataset, epochs: int, goal_solves: str | None = None, value_stop: str | None = None,
                  discount: float | None = None):
    """Per-epoch records of the default NavigationConfig's training loop on ``dataset``."""
    import equinox as eqx
    import numpy as np
    import optax

    from deepirl.mdp import float_dtype
    from deepirl.navigation.network import trainable
    from deepirl.navigation.batches import prepare_maps
    from deepirl.navigation.train import NavigationConfig, initial_network, best_constant_cost

    chosen = {"goal_solves": goal_solves, "value_stop": value_stop, "discount": discount}
    config = NavigationConfig(epochs=epochs, **{k: v for k, v in chosen.items() if v is not None})
    t0 = time.perf_counter()
    prepared = prepare_maps(dataset, config.bucket)
    prepare_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    constant, _ = best_constant_cost(prepared, config)  # fit_navigation starts from the best constant cost
    constant_s = time.perf_counter() - t0
    initial = constant if config.initial_cost is None else config.initial_cost
    network = initial_network(prepared, config, dataset.num_channels, initial)
    params, static = eqx.partition(network, trainable(network))
    optimiser = getattr(optax, config.optimiser)(config.learning_rate)
    opt_state = optimiser.init(params)
    settings = config.solver_settings()
    dtype = float_dtype()
    rng = np.random.default_rng(config.seed)
    history = []
    for _ in range(epochs):
        params, opt_state, record = _epoch(prepared, params, static, opt_state, optimiser, settings, config, rng, dtype)
        history.append(record)
    return config, prepared, {"prepare_s": prepare_s, "constant_cost_s": constant_s, "initial_cost": initial}, history, params


def _yardstick(dataset, prepared, config, limit: int, start) -> dict:
    """Seconds of the per-path loop: one jitted (costs + single-path gradient + update) call per path,
    starting from ``start`` (the batched run's parameters after its timed epochs, so that both solve
    in the same regime of costs: sweeps per solve depend on the costs) with a fresh optimiser state.
    Also times, per path and at the same parameters, the forward part alone (network, value solve,
    likelihood: no gradient), to split the solve from the adjoint and the backward pass."""
    import equinox as eqx
    import jax
    import jax.numpy as jnp
    import numpy as np
    import optax

    from deepirl.mdp import float_dtype
    from deepirl.navigation.network import trainable, weight_decay
    from deepirl.navigation.paths import path_counts
    from deepirl.navigation.planner import check_solution, goal_log_likelihood_and_status
    from deepirl.navigation.train import initial_network

    dtype = float_dtype()
    settings = config.solver_settings()
    decay = config.weight_decay
    by_name = {item.name: item for item in prepared}
    items = []  # (features [1,H,W,C], valid [1,H,W], goal [2], left, entered, moves) per path
    for path in dataset.paths:
        item = by_name[path.map]
        shape = item.valid.shape
        left, entered = path_counts(path.cells, shape, connectivity=config.connectivity)
        items.append((item.features[None].astype(dtype), item.valid[None], np.asarray(path.goal, np.int32),
                      left.astype(dtype), entered.astype(dtype), np.asarray(path.num_moves, dtype)))

    def objective(params, static, features, valid, goal, left, entered, moves):
        network = eqx.combine(params, static)
        reward = -network(features, valid)[0]
        ll, status = goal_log_likelihood_and_status(reward, valid[0], goal, left, entered, **settings)
        nll = -ll / jnp.maximum(moves, 1.0)
        return nll + decay * weight_decay(network), (nll, status)

    @eqx.filter_jit
    def path_step(params, static, opt_state, optimiser, features, valid, goal, left, entered, moves):
        (_, (nll, status)), grads = jax.value_and_grad(objective, has_aux=True)(
            params, static, features, valid, goal, left, entered, moves)
        updates, opt_state = optimiser.update(grads, opt_state, params)
        return eqx.apply_updates(params, updates), opt_state, nll, status

    @eqx.filter_jit
    def path_value(params, static, features, valid, goal, left, entered, moves):
        return objective(params, static, features, valid, goal, left, entered, moves)[1][0]

    network = initial_network(prepared, config, dataset.num_channels, 1.0)  # only its static part is used
    _, static = eqx.partition(network, trainable(network))
    params = start
    optimiser = getattr(optax, config.optimiser)(config.learning_rate)
    opt_state = optimiser.init(params)

    t0 = time.perf_counter()
    float(path_value(params, static, *items[0]))  # compiles
    _, _, nll, _ = path_step(params, static, opt_state, optimiser, *items[0])  # compiles
    float(nll)
    compile_s = time.perf_counter() - t0
    timed = items[:limit]
    sweeps, seconds, forward_s = [], 0.0, 0.0
    for arrays in timed:
        t0 = time.perf_counter()
        float(path_value(params, static, *arrays))
        t1 = time.perf_counter()
        params, opt_state, nll, status = path_step(params, static, opt_state, optimiser, *arrays)
        check_solution(status.converged, status.diverged)
        float(nll)
        t2 = time.perf_counter()
        forward_s += t1 - t0
        seconds += t2 - t1
        sweeps.append(int(status.sweeps))
    return {
        "paths_timed": len(timed),
        "paths_total": len(items),
        "seconds_timed": seconds,
        "s_per_path": seconds / len(timed),
        "epoch_s_scaled": seconds / len(timed) * len(items),
        "scaled": len(timed) < len(items),
        "first_call_s_compiles": compile_s,
        "forward_only_s_per_path": forward_s / len(timed),
        "forward_fraction": forward_s / seconds,
        "sweeps_mean": statistics.mean(sweeps),
    }


def run_single(side: int, paths: int, epochs: int, yardstick_paths: int, goal_solves: str | None,
               value_stop: str | None = None, discount: float | None = None) -> dict:
    import jax

    from deepirl import runtime
    from deepirl.navigation.example import town_dataset
    from deepirl.navigation.town import TownConfig

    threads = runtime.available_cores()
    if threads > 1:  # the same rule as deepirl train --cpu-threads auto for maps up to 256×256
        runtime.set_cpu_threads(1)
    maps = max(1, round(paths / PATHS_PER_MAP))
    t0 = time.perf_counter()
    town = town_dataset(maps, PATHS_PER_MAP, seed=0, config=TownConfig(height=side, width=side))
    generate_s = time.perf_counter() - t0
    dataset = town.dataset
    rss_after_data = _rss_mib()
    config, prepared, setup, history, trained = _train_epochs(dataset, epochs, goal_solves, value_stop, discount)
    warm = [h["seconds"] for h in history[1:]]
    epoch_s = statistics.median(warm)
    actual = len(dataset.paths)
    row = {
        "goal_solves": _mode(config),  # how a batch's goal solves ran: vmap (side by side) or map (one by one)
        "value_stop": config.value_stop,
        "discount": config.discount,
        "side": side,
        "cells": side * side,
        "maps": maps,
        "paths_asked": paths,
        "paths": actual,
        "dropped": town.dropped,
        "moves": sum(p.num_moves for p in dataset.paths),
        "epochs": epochs,
        "generate_s": generate_s,
        "prepare_s": setup["prepare_s"],
        "constant_cost_s": setup["constant_cost_s"],  # best_constant_cost: once per fit, before epoch 1
        "initial_cost": setup["initial_cost"],
        "first_epoch_s_compiles": history[0]["seconds"],
        "epoch_s_median": epoch_s,
        "epoch_s_min": min(warm),
        "epoch_s_max": max(warm),
        "epoch_s_all": [h["seconds"] for h in history],
        "s_per_1000_paths": epoch_s / actual * 1000.0,
        "us_per_path_cell": epoch_s / (actual * side * side) * 1e6,
        "host_batch_s_median": statistics.median(h["host_batch_s"] for h in history[1:]),
        "cpu_over_wall_timed_epochs": sum(h["cpu_seconds"] for h in history[1:]) / sum(warm),
        "vmap_sweep_efficiency": (statistics.mean(h["vmap_sweep_efficiency"] for h in history[1:])
                                  if _mode(config) == "vmap" else None),  # under map each solve stops on its own
        "solve_slots_per_epoch": history[-1]["solve_slots"],
        "goal_solves_per_epoch": history[-1]["goal_solves"],
        "steps_per_epoch": history[-1]["steps"],
        "sweeps_mean": statistics.mean(h["sweeps_mean"] for h in history),
        "sweeps_max_per_step_mean": statistics.mean(h["sweeps_max_per_step_mean"] for h in history),
        "train_nll": [h["train_nll"] for h in history],
        "converged": all(h["converged"] for h in history),
        "peak_rss_mib_after_data": rss_after_data,
        "cpu_threads": 1 if threads > 1 else "1 (one core)",
        "jax": jax.__version__,
    }
    if yardstick_paths > 0:
        row["yardstick"] = _yardstick(dataset, prepared, config, yardstick_paths, trained)
        row["yardstick_ratio"] = row["yardstick"]["epoch_s_scaled"] / epoch_s
    row["peak_rss_mib"] = _rss_mib()
    return row


def run_check() -> dict:
    """The loop here against fit_navigation on a small dataset: the same training NLL per epoch."""
    from deepirl.navigation.example import town_dataset
    from deepirl.navigation.town import TownConfig
    from deepirl.navigation.train import NavigationConfig, fit_navigation

    dataset = town_dataset(12, PATHS_PER_MAP, seed=0, config=TownConfig(height=32, width=32)).dataset
    _, _, _, history, _ = _train_epochs(dataset, 3)
    result = fit_navigation(dataset, None, NavigationConfig(epochs=3), progress=False)
    ours = [h["train_nll"] for h in history]
    theirs = [h["train_nll"] for h in result.history]
    same = all(abs(a - b) <= 1e-5 * max(1.0, abs(b)) for a, b in zip(ours, theirs))
    return {"bench_loop_train_nll": ours, "fit_navigation_train_nll": theirs, "same": same}


# --- the parent: one subprocess per configuration ---------------------------------------------------


def _subprocess(args: list[str], timeout: float) -> dict:
    command = [sys.executable, __file__, *args]
    try:
        done = subprocess.run(command, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return {"error": f"timed out after {timeout:.0f} s"}
    if done.returncode != 0:
        return {"error": f"exit {done.returncode}: {done.stderr.strip()[-800:]}"}
    return json.loads(done.stdout.strip().splitlines()[-1])


def _estimate(side: int, paths: int, epochs: int, measured: list[dict]) -> float | None:
    """Seconds of a run, from the measured rows: ∝ paths within a side, ∝ side³ across sides."""
    if not measured:
        return None
    same = [r for r in measured if r["side"] == side]
    ref = max(same, key=lambda r: r["paths"]) if same else max(measured, key=lambda r: (r["side"], r["paths"]))
    scale = (paths / ref["paths"]) * (side / ref["side"]) ** 3
    compile_s = max(0.0, ref["first_epoch_s_compiles"] - ref["epoch_s_median"])
    return 10.0 + compile_s + scale * (ref["generate_s"] + ref["prepare_s"] + ref.get("constant_cost_s", 0.0)
                                       + epochs * ref["epoch_s_median"])


def _default_mode() -> str:
    """The goal-solve mode the default NavigationConfig picks here (CPU): without starting JAX's backend."""
    from deepirl.navigation.train import NavigationConfig

    config = NavigationConfig()
    if not hasattr(config, "goal_solve_mode"):
        return "vmap"
    return config.goal_solves if config.goal_solves != "auto" else "map"  # auto: map on the CPU


def _uptime() -> str:
    try:
        return subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()
    except OSError:
        return "unknown"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sides", type=int, nargs="+", default=[32, 64, 128, 256])
    parser.add_argument("--paths", type=int, nargs="+", default=[100, 1000, 10000])
    parser.add_argument("--epochs", type=int, default=4, help="epochs per run; the first compiles (>= 4)")
    parser.add_argument("--headline-only", action="store_true", help="only 250 maps × 4 paths of 64×64")
    parser.add_argument("--yardstick-paths", type=int, default=200, help="paths the per-path loop is timed on")
    parser.add_argument("--run-budget", type=float, default=420.0, help="skip a run estimated to take longer (s)")
    parser.add_argument("--total-budget", type=float, default=3000.0, help="stop starting runs after this (s)")
    parser.add_argument("--goal-solves", choices=["vmap", "map"], default=None,
                        help="NavigationConfig.goal_solves (default: the config's default, auto)")
    parser.add_argument("--value-stop", choices=["all", "paths"], default=None,
                        help="NavigationConfig.value_stop (default: the config's); 'paths' writes "
                             "results/navigation_speed_value_stop_paths.json")
    parser.add_argument("--discount", type=float, default=None,
                        help="NavigationConfig.discount (default: the config's); another writes "
                             "results/navigation_speed[_value_stop_paths]_discount_<d>.json")
    parser.add_argument("--append", action="store_true",
                        help="keep the rows of the existing JSON that this invocation does not measure")
    parser.add_argument("--check", action="store_true", help="also check the bench loop against fit_navigation")
    parser.add_argument("--single", type=int, nargs=2, metavar=("SIDE", "PATHS"), help=argparse.SUPPRESS)
    parser.add_argument("--check-only", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.epochs < 4:
        parser.error("--epochs must be at least 4: one compiling epoch and at least 3 timed ones")
    if args.single:
        print(json.dumps(run_single(*args.single, args.epochs, args.yardstick_paths, args.goal_solves,
                                    args.value_stop, args.discount)))
        return
    if args.check_only:
        print(json.dumps(run_check()))
        return

    started = time.perf_counter()
    load_before = _uptime()
    out = {
        "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
                   f"affinity {sorted(os.sched_getaffinity(0)) if hasattr(os, 'sched_getaffinity') else '?'}",
        "python": platform.python_version(),
        "uptime_before": load_before,
        "config": "NavigationConfig() defaults: conv (32, 32), batch 8, bucket 16, adam 0.01, discount 0.99, tol 1e-4",
        "paths_per_map": PATHS_PER_MAP,
        "epochs_per_run": args.epochs,
        "goals": {"headline_epoch_s": GOAL_SECONDS, "peak_mib": GOAL_PEAK_MIB},
    }
    if args.check:
        out["check"] = _subprocess(["--check-only"], args.run_budget)
        print("check against fit_navigation:", json.dumps(out["check"]))

    configs = [HEADLINE] if args.headline_only else sorted(
        {(s, p) for s in args.sides for p in args.paths} | ({HEADLINE} if 64 in args.sides and 1000 in args.paths else set()),
        key=lambda c: (c[0] ** 3 * c[1], c))
    from deepirl.navigation.train import NavigationConfig

    value_stop = args.value_stop or NavigationConfig().value_stop
    out["value_stop"] = value_stop
    name = "navigation_speed" + ("" if value_stop == NavigationConfig().value_stop else f"_value_stop_{value_stop}")
    discount = NavigationConfig().discount if args.discount is None else args.discount
    out["discount"] = discount
    name += ("" if discount == NavigationConfig().discount else f"_discount_{discount:g}") + ".json"
    path = Path(__file__).parent / "results" / name
    old = json.loads(path.read_text()) if args.append and path.exists() else {}
    old_rows = old.get("rows", [])
    for r in old_rows:  # rows written before NavigationConfig had goal_solves ran the only mode there was
        r.setdefault("goal_solves", "vmap")
    mode = args.goal_solves or _default_mode()
    if "check" in old and "check" not in out:
        out["check"] = old["check"]
    rows, measured = [], [r for r in old_rows if "epoch_s_median" in r and r["goal_solves"] == mode]
    done_before = {(r["side"], r["paths_asked"]) for r in measured}
    for side, paths in configs:
        if (side, paths) in done_before:  # --append: measured by an earlier invocation, kept
            print(f"{side}×{side}, {paths} paths: kept from the earlier invocation", flush=True)
            continue
        estimate = _estimate(side, paths, args.epochs, measured)
        elapsed = time.perf_counter() - started
        label = f"{side}×{side}, {paths} paths"
        if estimate is not None and estimate > args.run_budget:
            rows.append({"goal_solves": mode, "side": side, "paths_asked": paths,
                         "skipped": f"skipped (est. {estimate:.0f} s)"})
            print(f"{label}: skipped (est. {estimate:.0f} s)", flush=True)
            continue
        if elapsed + (estimate or 0.0) > args.total_budget:
            rows.append({"goal_solves": mode, "side": side, "paths_asked": paths,
                         "skipped": f"skipped (est. {estimate or 0:.0f} s; total budget spent)"})
            print(f"{label}: skipped (total budget)", flush=True)
            continue
        yardstick = args.yardstick_paths if (side, paths) == HEADLINE else 0
        print(f"{label}: running (est. {'?' if estimate is None else f'{estimate:.0f} s'})", flush=True)
        t0 = time.perf_counter()
        row = _subprocess(["--single", str(side), str(paths), "--epochs", str(args.epochs),
                           "--yardstick-paths", str(yardstick)]
                          + (["--goal-solves", args.goal_solves] if args.goal_solves else [])
                          + (["--value-stop", args.value_stop] if args.value_stop else [])
                          + (["--discount", str(args.discount)] if args.discount is not None else []),
                          timeout=args.run_budget * 1.5 + 60)
        row.setdefault("goal_solves", mode)
        row.setdefault("side", side)
        row.setdefault("paths_asked", paths)
        row["wall_s"] = time.perf_counter() - t0
        row["uptime_after"] = _uptime()
        rows.append(row)
        if "error" in row:
            print(f"{label}: {row['error']}", flush=True)
        else:
            measured.append(row)
            print(f"{label}: epoch {row['epoch_s_median']:.2f} s, wall {row['wall_s']:.0f} s, "
                  f"peak {row['peak_rss_mib']:.0f} MiB; {row['uptime_after']}", flush=True)
    if old_rows:  # --append: a new measurement replaces an old row; a new skip does not replace a measurement
        merged = {(r["goal_solves"], r["side"], r["paths_asked"]): r for r in old_rows}
        for r in rows:
            key = (r["goal_solves"], r["side"], r["paths_asked"])
            if "epoch_s_median" in r or "epoch_s_median" not in merged.get(key, {}):
                merged[key] = r
        rows = sorted(merged.values(), key=lambda r: (r["goal_solves"] != mode, r["goal_solves"],
                                                      r["side"] ** 3 * r["paths_asked"], r["side"]))
        out["earlier_invocations"] = old.get("earlier_invocations", []) + [
            {k: old.get(k) for k in ("date", "uptime_before", "uptime_after")}]
    out["rows"] = rows
    measured = [r for r in rows if "epoch_s_median" in r and r["goal_solves"] == mode]
    out["uptime_after"] = _uptime()
    out["jax"] = measured[0]["jax"] if measured else None
    out["cpu_threads"] = measured[0]["cpu_threads"] if measured else None
    out["goal_solves"] = mode
    out["headlines"] = {}
    for head_mode in sorted({r["goal_solves"] for r in rows}, key=lambda m: m != mode):
        head = next((r for r in rows if "epoch_s_median" in r and r["goal_solves"] == head_mode
                     and (r["side"], r["paths_asked"]) == HEADLINE), None)
        if head is None:
            continue
        out["headlines"][head_mode] = {
            "goal_solves": head_mode, "side": 64, "maps": head["maps"], "paths": head["paths"],
            "epoch_s_median": head["epoch_s_median"], "goal_s": GOAL_SECONDS,
            "meets_goal": head["epoch_s_median"] <= GOAL_SECONDS,
            "yardstick_epoch_s": head["yardstick"]["epoch_s_scaled"],
            "yardstick_scaled_from_paths": head["yardstick"]["paths_timed"],
            "ratio_yardstick_over_batched": head["yardstick_ratio"],
            "batched_times_slower_than_yardstick": 1.0 / head["yardstick_ratio"],
            "peak_rss_mib": head["peak_rss_mib"], "peak_goal_mib": GOAL_PEAK_MIB,
            "meets_peak_goal": head["peak_rss_mib"] <= GOAL_PEAK_MIB,
        }
    if mode in out["headlines"]:
        out["headline"] = out["headlines"][mode]
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(out, indent=2))
    _print_tables(out)
    print(f"wrote {path}")


def _print_tables(out: dict) -> None:
    print(f"\njax {out.get('jax')}, CPU threads {out.get('cpu_threads')}; load before: {out['uptime_before']}")
    for h in out.get("headlines", {}).values():
        print(f"\ngoal solves: {h['goal_solves']}")
        print("\n| 64×64, maps | paths | batched epoch s, median (goal ≤ 20) | per-path loop epoch s | per-path ÷ batched "
              "| peak RSS MiB (goal ≤ 2048) |")
        print("|---:|---:|---:|---:|---:|---:|")
        print(f"| {h['maps']} | {h['paths']} | {h['epoch_s_median']:.2f} | {h['yardstick_epoch_s']:.1f} "
              f"(scaled from {h['yardstick_scaled_from_paths']}) | {h['ratio_yardstick_over_batched']:.2f} "
              f"| {h['peak_rss_mib']:.0f} |")
    print("\n| goal solves | side | maps | paths | epoch s (median) | s / 1000 paths | µs / path-cell | sweeps / solve "
          "| first epoch s | generate s | peak RSS MiB |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for r in out["rows"]:
        if "skipped" in r or "error" in r:
            print(f"| {r['goal_solves']} | {r['side']} | {max(1, round(r['paths_asked'] / PATHS_PER_MAP))} | {r['paths_asked']} | "
                  f"{r.get('skipped') or r.get('error')} | | | | | | |")
            continue
        print(f"| {r['goal_solves']} | {r['side']} | {r['maps']} | {r['paths']} | {r['epoch_s_median']:.3f} | {r['s_per_1000_paths']:.2f} | "
              f"{r['us_per_path_cell']:.3f} | {r['sweeps_mean']:.0f} | {r['first_epoch_s_compiles']:.1f} | "
              f"{r['generate_s']:.1f} | {r['peak_rss_mib']:.0f} |")


if __name__ == "__main__":
    main()
