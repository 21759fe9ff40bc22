"""Users' own maps and paths on the command line: ``deepirl train --data`` (a saved cost model's
``predict --map`` and ``evaluate --data`` are :mod:`.cost_model`'s).

``deepirl train --data DIR --out RUN`` loads DIR (the own-data format, :mod:`deepirl.navigation.datadir`),
holds out whole maps (``--val-fraction``, or ``--val DIR2``), fits the goal-conditioned cost model
(:func:`deepirl.navigation.fit.fit_navigation`; held-out NLL drives early stopping) and writes
``RUN/run.json`` (first: the settings, and sha256 digests of the maps and of the paths read, so a
rerun on edited data is refused rather than reported as done), ``RUN/model/`` (the cost network and
what it was trained with: ``model.json`` and ``weights.eqx`` of :func:`deepirl.saved.save_model`),
``RUN/pictures/`` (the NLL curve; cost map, demonstrated path, most likely path and forecast
distribution of a few held-out maps) and ``RUN/metrics.json`` (last). The model is what ``deepirl
predict --map``, ``deepirl evaluate --data`` and ``deepirl forecast`` read.

A run of an older deepirl holds ``RUN/model/spec.json`` (the cost networks' former format) in place of
``model.json``: the commands read it, the same command reports the run complete or resumes it, and
the resumed run's save replaces it with ``model.json``.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError
from .files import read_json, write_record
from .cost_model import base_arguments
from .run_directory import RunLayout, config_differences, prepare_run_directory

#: Files ``deepirl train --data`` writes at the top of RUN.
DATA_RUN_FILES = ("run.json", "metrics.json", "selection.json")
#: What ``deepirl train --data`` writes in RUN (``--overwrite`` deletes these only): those files, and
#: every file in model/, pictures/ and checkpoint/.
DATA_RUN = RunLayout(DATA_RUN_FILES, {"model": None, "pictures": None, "checkpoint": None})
#: Held-out maps drawn in RUN/pictures.
PICTURED_MAPS = 3
#: The options ``deepirl train --data`` reads, by dest, and the NavigationConfig field each sets.
_DATA_FIELDS = {"model": "model", "hidden": "hidden", "lr": "learning_rate", "weight_decay": "weight_decay",
                "optimiser": "optimiser", "max_iter": "max_iter", "discount": "discount"}
#: The benchmark options that make no sense with --data, by dest. DeepIRL's own options that --data
#: does not read (its cost network has none of those settings) are refused too: see
#: :func:`_check_no_benchmark_options`, which takes them from the method registry, so a new option is
#: refused rather than ignored.
_BENCHMARK_ONLY = {"env": "--env", "features": "--features", "demos": "--demos", "expert": "--expert",
                   "iterations": "--iterations"}


def add_data_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``deepirl train --data`` (``--model``, ``--hidden``, ``--lr``, ``--weight-decay``,
    ``--optimiser``, ``--max-iter`` and ``--discount`` — the gamma of the goal-conditioned soft values,
    default 0.99 — are shared with the benchmark runs)."""
    from ..navigation.data import HOLD_OUT_MAPS_FROM
    from ..navigation.config import (GOALS_PER_STEP, MAX_WARMUP_STEPS, MIN_WARMUP_STEPS, SOLVE_STARTS, WARMUP_EPOCHS,
                                     NavigationConfig)
    from ..planning.goal.grid_sweeps import SOLVERS

    default = NavigationConfig()
    group = parser.add_argument_group(
        "own maps and paths (--data DIR: maps/NAME.npy|npz|png|tif, paths.csv, channels.txt; docs/own-data.md)"
    )
    group.add_argument("--data", type=Path, default=None, metavar="DIR",
                       help="train on your own maps and paths; with it, --discount is the soft values' gamma (default "
                       f"{default.discount}), --model conv|mlp|linear (default {default.model}), --hidden (default "
                       f"{' '.join(map(str, default.hidden))}), --lr (default {default.learning_rate}), --weight-decay "
                       f"(default {default.weight_decay}), --optimiser (default {default.optimiser}) and --max-iter "
                       f"(default {default.max_iter}) set the network and its solves")
    group.add_argument("--val", type=Path, default=None, metavar="DIR",
                       help="held-out maps and paths for early stopping (default: --val-fraction of DIR's maps or paths)")
    group.add_argument("--val-fraction", type=float, default=0.2, metavar="F",
                       help="fraction of DIR held out for early stopping: whole maps when at least "
                       f"{HOLD_OUT_MAPS_FROM} maps have paths, else paths drawn by --seed (default 0.2; 0: none, "
                       "train to --epochs)")
    group.add_argument("--connectivity", type=int, choices=(4, 8), default=default.connectivity,
                       help=f"neighbouring cells a move reaches (default {default.connectivity})")
    group.add_argument("--epochs", type=int, default=default.epochs, help=f"passes over the training paths (default {default.epochs})")
    group.add_argument("--batch", type=int, default=None, metavar="GOALS",
                       help=f"goals per step, drawn across maps; paths that share a goal share one solve (default "
                       f"{GOALS_PER_STEP}, or all goals when fewer)")
    group.add_argument("--warmup", type=int, default=None, metavar="STEPS",
                       help=f"steps over which the learning rate rises to --lr (default {WARMUP_EPOCHS:g} epochs' steps, "
                       f"{MIN_WARMUP_STEPS} to {MAX_WARMUP_STEPS})")
    group.add_argument("--patience", type=int, default=default.patience,
                       help=f"epochs without a better held-out NLL before stopping; 0: never (default {default.patience})")
    group.add_argument("--bucket", type=int, default=default.bucket,
                       help=f"map sides are padded up to a multiple of this, so sizes share compilations (default {default.bucket})")
    group.add_argument("--solver", choices=SOLVERS, default=default.solver,
                       help="the value solves' sweeps: fast-sweeping (Gauss-Seidel in alternating directions), jacobi, "
                       f"or auto: fast sweeping on the CPU, Jacobi elsewhere (default {default.solver}); the same values")
    group.add_argument("--solve-start", choices=SOLVE_STARTS, default=default.solve_start,
                       help="wander: start each goal's solve from its map's goal-free values (one extra solve per map "
                       "and step; fewer sweeps beyond the discount's horizon), cold, or auto: wander on maps wider than "
                       f"1 / (1 - discount) cells (default {default.solve_start}); the same values")
    group.add_argument("--fill-gaps", action="store_true",
                       help="fill a jump between non-neighbouring cells of a path with the straight line between them")
    group.add_argument("--drop-repeats", action="store_true", help="drop repeated cells of a path (no move) instead of refusing them")
    group.add_argument("--devices", type=_devices_text, default=None, metavar="N|all",
                       help="local JAX devices each step's goals are spread over (default 1; 0 or all: every local "
                       "device; on the CPU, XLA_FLAGS=--xla_force_host_platform_device_count=N makes N); the model is "
                       "the same up to float rounding, so a run may resume on another count")
    group.add_argument("--distributed", nargs="?", const="auto", default=None, metavar="ADDRESS:PORT,PROCESSES,ID",
                       help="join a multi-host run first (jax.distributed.initialize): auto detects SLURM, Open MPI "
                       "and the like, else the coordinator's address, the number of processes and this one's index; "
                       "also read from $DEEPIRL_DISTRIBUTED (docs/own-data.md, 'Several devices and hosts')")
    group.add_argument("--cell", type=int, default=None, metavar="PIXELS",
                       help="pool each map's pixels into grid cells of PIXELS x PIXELS pixels, the mean per band (default: "
                       "a map's maps/NAME.transform.json cell, else 1); paths.csv's points are pixels of the map files")


def _devices_text(text: str) -> int | str:
    """``--devices``: ``all`` or a non-negative integer (0 is all too); the count is checked against the
    local devices when the fit starts (:func:`deepirl.navigation.devices.device_count`)."""
    if text == "all":
        return text
    try:
        count = int(text)
    except ValueError:
        count = -1
    if count < 0:
        raise argparse.ArgumentTypeError(f"expected all or a non-negative integer, got {text!r}")
    return count


def _start_devices(args: argparse.Namespace) -> int:
    """``--distributed`` (or $DEEPIRL_DISTRIBUTED) first, since JAX refuses it after any computation;
    then ``--devices`` checked against the devices there are, before the data is read: the devices a
    step's goals are spread over (every process's, under ``--distributed``)."""
    from ..navigation.devices import goal_mesh, initialize_distributed, mesh_size

    note = initialize_distributed(args.distributed)
    if note is not None:
        print(f"deepirl train: {note}", file=sys.stderr)
    return mesh_size(goal_mesh(args.devices))


def _navigation_config(args: argparse.Namespace) -> Any:
    from ..navigation.config import NavigationConfig

    fields = {"connectivity": args.connectivity, "epochs": args.epochs, "batch": args.batch, "warmup": args.warmup,
              "patience": args.patience, "bucket": args.bucket, "solver": args.solver, "solve_start": args.solve_start,
              "seed": 0 if args.seed is None else args.seed}
    for dest, field in _DATA_FIELDS.items():
        if getattr(args, dest, None) is not None:
            fields[field] = tuple(getattr(args, dest)) if field == "hidden" else getattr(args, dest)
    return NavigationConfig(**fields)


def _check_no_benchmark_options(args: argparse.Namespace) -> None:
    from ..methods import get_method
    from .arguments import UsageError, world_option_flags

    unread = {option.dest: option.flag for option in get_method("deepirl").options if option.dest not in _DATA_FIELDS}
    world = {dest: flag for dest, flag in world_option_flags().items() if dest not in _DATA_FIELDS}
    benchmark_only = {**_BENCHMARK_ONLY, **unread, **world}
    given = [flag for dest, flag in benchmark_only.items() if getattr(args, dest, None) not in (None, "soft")]
    if args.algo != "deepirl":
        given.insert(0, "--algo")
    if given:
        raise UsageError(f"deepirl train: {given[0]} applies to benchmark runs (--env), not to --data")


def _load(args: argparse.Namespace, directory: Path) -> Any:
    from ..navigation.datadir import load_dataset

    return load_dataset(directory, connectivity=args.connectivity, fill_gaps=args.fill_gaps, drop_repeats=args.drop_repeats,
                        cell=args.cell)


def _repairs_note(dataset: Any, where: Path) -> str | None:
    repairs = {name: count for name, count in dataset.repairs.items() if count}
    if not repairs:
        return None
    return f"deepirl train: {where}: " + ", ".join(f"{name.replace('_', ' ')} {count}" for name, count in repairs.items())


def _unused_maps_note(dataset: Any, where: str, use: str) -> str | None:
    """``deepirl train: 2 maps have no paths and are not used for training: 'a', 'b'``, or None."""
    from ..validation import listed

    unused = dataset.maps_without_paths()
    if not unused:
        return None
    count = "1 map has no paths and is" if len(unused) == 1 else f"{len(unused)} maps have no paths and are"
    return f"deepirl train: {where}{count} not used {use}: {listed(unused, limit=10)}"


def data_digests(dataset: Any) -> dict[str, str]:
    """The sha256 digests of a dataset's maps and of its paths (as read, after repairs), which ``run.json``
    records: a run is its data, not only the directory it was read from."""
    from ..navigation.fit_checkpoints import dataset_digest

    return {part: dataset_digest(dataset, part) for part in ("maps", "paths")}


def _data_changes(out: Path, earlier: dict[str, Any], run_config: dict[str, Any]) -> str | None:
    """The refusal when the data that RUN was trained on differs from the data read now, else None."""
    now = run_config["digests"]
    before = earlier.get("digests")
    if not isinstance(before, dict):
        return (f"--out {out} holds a run recorded without the digests of its data (an older deepirl), so it is not known "
                "to be this data's; pass --overwrite to train again, or choose another --out")
    for key, flag in (("data", "--data"), ("val", "--val")):
        old, new = before.get(key), now.get(key)
        if not isinstance(old, dict) or new is None or earlier.get(key) != run_config.get(key):
            continue  # another directory (or none): config_differences names it
        changed = [part for part in ("maps", "paths") if old.get(part) != new[part]]
        if changed:
            digests = ", ".join(f"{part} digest {str(old.get(part))[:12]}… → {new[part][:12]}…" for part in changed)
            return (f"{flag} {run_config[key]}'s {' and '.join(changed)} changed since {out} was trained ({digests}); "
                    f"pass --overwrite to train again on them, or choose another --out")
    return None


def _recorded_run(out: Path) -> tuple[dict[str, Any], Path] | None:
    """The configuration RUN/run.json records (the run's settings and its data's digests), or None."""
    manifest = out / "run.json"
    if not manifest.is_file():
        return None
    record = read_json(manifest, what="deepirl run record", hint="; pass --overwrite to replace the earlier run")
    if not isinstance(record, dict):
        raise InputError(f"{manifest} is not a deepirl run record (not a JSON object); pass --overwrite to replace the earlier run")
    return record, manifest


def prepare_data_run(out: Path, run_config: dict[str, Any], overwrite: bool) -> str:
    """``"new"``, ``"unfinished"`` or ``"complete"`` (:func:`~deepirl.cli.run_directory.prepare_run_directory`
    with this run's layout); another run, a run on other data (its digests differ) or other files are refused."""
    def refusal(earlier: dict[str, Any], path: Path) -> str | None:
        changed = _data_changes(out, earlier, run_config)
        if changed:
            return changed
        differences = config_differences({k: v for k, v in earlier.items() if k != "digests"},
                                         {k: v for k, v in run_config.items() if k != "digests"})
        if differences:
            return f"--out {out} holds a different run ({differences}; from {path}); pass --overwrite to replace it, or choose another --out"
        return None

    return prepare_run_directory(out, run_config, overwrite=overwrite, layout=DATA_RUN, earlier_config=_recorded_run, refusal=refusal)


def _picture_maps(validation: Any, train: Any) -> tuple[Any, str]:
    source, split = (validation, "held-out") if validation is not None else (train, "training")
    names = [name for name in source.maps if source.paths_on(name)][:PICTURED_MAPS]
    return source.select_maps(names), split


def _draw_pictures(result: Any, train: Any, validation: Any, pictures: Path) -> list[str]:
    import jax.numpy as jnp

    from ..figures import save_figure
    from ..navigation import cost_figures as figures
    from ..navigation.paths import most_likely_path
    from ..planning.goal.grid_policy import expected_visitation

    pictures.mkdir(parents=True, exist_ok=True)
    written = []
    curve = figures.nll_curve_figure(result.history, constant_val=result.constant_val_nll,
                                     constant_train=result.constant_train_nll)
    written.append(str(save_figure(curve, pictures / "nll.png")))
    config = result.config
    settings = {"connectivity": config.connectivity, "discount": config.discount, "tol": config.tol, "max_iter": config.max_iter}
    chosen, split = _picture_maps(validation, train)
    for name, features in chosen.maps.items():
        path = chosen.paths_on(name)[0]
        cost = np.asarray(result.network(jnp.asarray(features)))
        valid = jnp.ones(cost.shape, bool)
        likely, _ = most_likely_path(-jnp.asarray(cost), valid, path.start, path.goal, **settings)
        forecast, _ = expected_visitation(-jnp.asarray(cost), valid, path.start, path.goal, **settings)
        figure = figures.path_figure(
            cost, demonstrated=path.cells, likely=likely, forecast=np.asarray(forecast),
            start=path.start, goal=path.goal, **base_arguments(features, train.channels),
            title=f"{split} map {name}, path {path.name}",
        )
        written.append(str(save_figure(figure, pictures / f"{name}.png")))
    return written


def train_on_data(args: argparse.Namespace) -> int:
    """``deepirl train --data DIR --out RUN``."""
    from ..navigation.fit import fit_navigation
    from ..saved import save_model
    from ..storage import json_ready, write_json
    from .own_data_select import choose_settings, selection_settings
    from .reporting import reported_warnings

    started = time.perf_counter()
    _check_no_benchmark_options(args)
    devices = _start_devices(args)
    config = _navigation_config(args)
    selecting = selection_settings(args, config)  # --select / --folds, checked before the data is read
    dataset = _load(args, args.data)
    for note in filter(None, [_repairs_note(dataset, args.data), _unused_maps_note(dataset, "", "for training")]):
        print(note, file=sys.stderr)
    if args.val is not None:
        train, validation = dataset, _load(args, args.val)
        notes = [_repairs_note(validation, args.val), _unused_maps_note(validation, f"--val {args.val}: ", "for the held-out NLL")]
        for note in filter(None, notes):
            print(note, file=sys.stderr)
        if validation.num_channels != train.num_channels:
            raise InputError(f"--val {args.val} maps have {validation.num_channels} channels, --data {args.data} maps "
                             f"{train.num_channels}")
        held_out_unit = "--val"
    elif args.val_fraction > 0:
        train, validation, held_out_unit = dataset.hold_out(args.val_fraction, seed=config.seed)
    else:
        train, validation, held_out_unit = dataset, None, "none"
    run_config = {
        "format": "deepirl-run", "data": str(args.data), "val": None if args.val is None else str(args.val), "val_fraction": args.val_fraction,
        "fill_gaps": args.fill_gaps, "drop_repeats": args.drop_repeats, "navigation": dataclasses.asdict(config),
        "cell": args.cell,
        "digests": {"data": data_digests(dataset), "val": None if args.val is None else data_digests(validation)},
    }
    if selecting is not None:
        run_config["select"] = selecting
    run_config = json_ready(run_config)
    state = prepare_data_run(args.out, run_config, args.overwrite)
    if state == "complete":
        metrics = read_json(args.out / "metrics.json", what="deepirl metrics record")
        print(f"deepirl train: {args.out} already holds this run, complete; not training again (--overwrite retrains)", file=sys.stderr)
        print(_summary_line(metrics, args.out))
        return 0
    if state == "unfinished":
        from ..checkpoints import CHECKPOINT_RECORD

        record = args.out / "checkpoint" / CHECKPOINT_RECORD
        done = len(read_json(record, what="checkpoint record").get("history", [])) if record.exists() else 0
        print(f"deepirl train: {args.out} holds this run, unfinished: resuming after epoch {done}", file=sys.stderr)
    args.out.mkdir(parents=True, exist_ok=True)
    write_json(args.out / "run.json", run_config)
    config, selection = choose_settings(args, train, config, selecting)  # RUN/selection.json; config unchanged without --select
    held_out = {"none": "nothing held out (--val-fraction 0): the last epoch is returned",
                "--val": f"held out (--val {args.val}): {validation.summary() if validation else ''}",
                "maps": f"held out for early stopping: whole maps, {validation.summary() if validation else ''}",
                "paths": f"held out for early stopping: paths (too few maps to hold whole maps out), "
                         f"{validation.summary() if validation else ''}"}[held_out_unit]
    print(f"deepirl train: training on {train.summary()}; {held_out}", file=sys.stderr)
    fields = " ".join(f"{k}={v}" for k, v in dataclasses.asdict(config).items())
    print(f"deepirl train: navigation: {fields}", file=sys.stderr)

    with reported_warnings() as warning_lines:
        result = fit_navigation(train, validation, config, progress=True, checkpoint_dir=args.out / "checkpoint",
                                devices=args.devices)
    metadata = {
        "kind": "navigation", "channels": list(train.channels), "navigation": dataclasses.asdict(config),
        "constant_cost": result.constant_cost, "data": str(args.data), "cell": args.cell,
    }
    save_model(result.network, args.out / "model", metadata=json_ready(metadata))  # replaces an older run's spec.json
    pictures = _draw_pictures(result, train, validation, args.out / "pictures")
    best = (result.history[result.best_epoch - 1] if result.best_epoch else  # epoch 0: the untrained network
            {"train_nll": result.constant_train_nll, "val_nll": result.returned_nll})
    metrics = {
        "train_nll": best["train_nll"], "val_nll": best.get("val_nll"),
        "constant_cost": result.constant_cost, "constant_train_nll": result.constant_train_nll,
        "constant_val_nll": result.constant_val_nll,
        "best_epoch": result.best_epoch, "epochs_run": len(result.history), "stopped_early": result.stopped_early,
        "converged": result.converged, "warnings": warning_lines, "held_out": held_out_unit,
        "returned_nll": result.returned_nll, "constant_nll": result.constant_nll, "judged_on": result.judged_on,
        "beats_constant": result.beats_constant, "problems": list(result.problems),
        "goals_per_step": result.goals_per_step, "steps_per_epoch": result.steps_per_epoch,
        "warmup_steps": result.warmup_steps, "devices": devices,
        "train": train.summary(), "validation": None if validation is None else validation.summary(),
        "train_moves": result.train_moves, "val_moves": result.val_moves, "repairs": dict(dataset.repairs),
        "seconds": result.seconds, "seconds_total": time.perf_counter() - started,
        "history": result.history, "pictures": pictures, "config": run_config,
    }
    if selection is not None:
        metrics["selection"] = selection
    write_record(args.out / "metrics.json", json_ready(metrics))
    print(_summary_line(metrics, args.out))
    return 0


def _summary_line(metrics: dict[str, Any], out: Path) -> str:
    def number(value: Any) -> str:
        return "n/a" if value is None else f"{value:.4f}"

    held_out = (f"held-out NLL/move {number(metrics['val_nll'])} (constant cost {number(metrics['constant_val_nll'])}), "
                if metrics.get("val_nll") is not None else "")
    warnings = []
    if not metrics.get("beats_constant", True):
        warnings.append(f"not better than the best constant cost on the {metrics.get('judged_on', 'held-out')} paths")
    if not metrics.get("converged", True):
        warnings.append("some solves stopped at --max-iter")
    warning = f" — WARNING: {'; '.join(warnings)} (see the warnings above and metrics.json 'problems')" if warnings else ""
    return (f"{held_out}train NLL/move {number(metrics['train_nll'])} (constant {number(metrics['constant_train_nll'])}); "
            f"best epoch {metrics['best_epoch']} of {metrics['epochs_run']}; {metrics['seconds']:.1f} s{warning}\n"
            f"-> {out}/metrics.json, {out}/model, pictures in {out}/pictures")
