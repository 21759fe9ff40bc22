"""The ``deepirl`` command. Subcommands register themselves in :data:`COMMANDS`.

``deepirl world --env objectworld --seed 0 --out DIR`` builds one benchmark world and writes
``DIR/world.npz`` (``true_reward [H, W]`` and ``features_<kind> [H, W, D]`` for every feature kind),
``DIR/world.png`` (the reward map with the objects or cell colours drawn) and ``DIR/world.json``
(the config, seed and a few counts). A world option (``--size``, ``--colours`` …) exists for every
field of a registered benchmark's config; each applies only to the benchmarks that have it.

Errors a user can cause print one line to stderr and exit non-zero, without a traceback.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import types
import typing
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["main", "build_parser", "COMMANDS", "UsageError"]


class UsageError(Exception):
    """A mistake in the command line or its values; reported in one line."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> typing.NoReturn:  # argparse would print the usage too
        raise UsageError(f"{self.prog}: {message}")


# --- deepirl world --------------------------------------------------------------------------------


def _option_type(hint: Any) -> Any:
    """The scalar type of a config field's annotation (``int | None`` -> ``int``)."""
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        hint = next(arg for arg in typing.get_args(hint) if arg is not type(None))
    return hint


def _world_options() -> dict[str, tuple[Any, dict[str, Any]]]:
    """Every config field of every registered benchmark: ``{field: (type, {benchmark: default})}``."""
    from .benchmarks import get_benchmark, registered

    options: dict[str, tuple[Any, dict[str, Any]]] = {}
    for name in registered():
        config_type = get_benchmark(name).config_type
        hints = typing.get_type_hints(config_type)
        for field in dataclasses.fields(config_type):
            kind, defaults = options.setdefault(field.name, (_option_type(hints[field.name]), {}))
            defaults[name] = field.default
    return options


def _flag(field: str) -> str:
    return "--" + field.replace("_", "-")


def _add_world_command(subparsers: Any) -> None:
    from .benchmarks import registered

    parser = subparsers.add_parser(
        "world",
        help="build one benchmark world and write world.npz, world.png and world.json",
        description="Build one benchmark world; write DIR/world.npz, DIR/world.png and DIR/world.json.",
    )
    parser.add_argument("--env", required=True, choices=registered(), help="the benchmark")
    parser.add_argument("--seed", required=True, type=int, help="world seed (a non-negative integer)")
    parser.add_argument("--out", required=True, type=Path, help="output directory (created if missing)")
    for field, (kind, defaults) in _world_options().items():
        where = ", ".join(f"{env} default {value}" for env, value in defaults.items())
        if kind is bool:
            parser.add_argument(_flag(field), dest=field, action=argparse.BooleanOptionalAction, default=None, help=where)
        else:
            parser.add_argument(_flag(field), dest=field, type=kind, default=None, metavar=kind.__name__.upper(), help=where)
    parser.set_defaults(run=_run_world)


def _world_overrides(args: argparse.Namespace) -> dict[str, Any]:
    """The world options given on the command line; one that the chosen benchmark lacks is an error."""
    from .benchmarks import get_benchmark

    fields = {f.name for f in dataclasses.fields(get_benchmark(args.env).config_type)}
    overrides = {}
    for field in _world_options():
        value = getattr(args, field)
        if value is None:
            continue
        if field not in fields:
            raise UsageError(f"deepirl world: {_flag(field)} does not apply to {args.env}")
        overrides[field] = value
    return overrides


def _summary(world: Any) -> dict[str, Any]:
    reward = np.asarray(world.reward_map)
    summary = {
        "height": world.height,
        "width": world.width,
        "positive_fraction": float(np.mean(reward > 0)),
        "negative_fraction": float(np.mean(reward < 0)),
    }
    if hasattr(world, "num_objects"):
        summary["objects"] = int(world.num_objects)
    if hasattr(world, "blue"):
        summary["blue_fraction"] = float(np.mean(np.asarray(world.blue)))
    return summary


def _run_world(args: argparse.Namespace) -> int:
    from .benchmarks import make, world_config
    from .figures import save_figure, world_figure

    config = world_config(args.env, **_world_overrides(args))
    world = make(args.env, seed=args.seed, **dataclasses.asdict(config))
    if args.out.exists() and not args.out.is_dir():
        raise UsageError(f"deepirl world: --out {args.out} exists and is not a directory")
    args.out.mkdir(parents=True, exist_ok=True)
    arrays = {"true_reward": np.asarray(world.reward_map)}
    arrays.update({f"features_{kind}": np.asarray(maps) for kind, maps in world.all_features().items()})
    np.savez(args.out / "world.npz", **arrays)
    title = f"{args.env}, seed {args.seed}"
    save_figure(world_figure(world, title=title), args.out / "world.png")
    summary = _summary(world)
    record = {"env": args.env, "seed": args.seed, "config": dataclasses.asdict(config), "summary": summary}
    (args.out / "world.json").write_text(json.dumps(record, indent=2) + "\n")
    counts = f", {summary['objects']} objects" if "objects" in summary else ""
    print(
        f"{title}: {world.height}x{world.width}{counts}, {summary['positive_fraction']:.1%} positive, "
        f"{summary['negative_fraction']:.1%} negative cells -> {args.out}"
    )
    return 0


# --- entry point -----------------------------------------------------------------------------------

#: Subcommands: name -> function adding its parser to the subparsers (later: train, predict, evaluate).
COMMANDS: dict[str, Callable[[Any], None]] = {"world": _add_world_command}


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="deepirl", description="Maximum Entropy Deep Inverse Reinforcement Learning in JAX.")
    subparsers = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for add in COMMANDS.values():
        add(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``deepirl`` command; returns the exit status (0 on success)."""
    try:
        args = build_parser().parse_args(argv)
        return args.run(args)
    except UsageError as error:
        print(f"{error}", file=sys.stderr)
        return 2
    except ValueError as error:
        print(f"deepirl: error: {error}", file=sys.stderr)
        return 1
    except OSError as error:
        where = f": {error.filename}" if error.filename else ""
        print(f"deepirl: error: {error.strerror or error}{where}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
