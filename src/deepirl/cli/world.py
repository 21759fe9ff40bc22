"""``deepirl world``: build one benchmark world and write its files.

``deepirl world --env objectworld --seed 0 --out DIR`` builds one benchmark world and writes
``DIR/world.npz`` (``true_reward [H, W]`` and ``features_<kind> [H, W, D]`` for every feature kind),
``DIR/world.png`` (the reward map with the objects or cell colours drawn) and ``DIR/world.json``
(the config, seed and a few counts). A world option (``--size``, ``--colours`` …) exists for every
field of a registered benchmark's config; each applies only to the benchmarks that have it. The
world files of another world (or a train run's ``world.npz``) are replaced only with ``--overwrite``.
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError
from .arguments import add_world_options, build_world, check_out_is_directory, output_directory
from .files import read_json, save_world_arrays
from .run_directory import config_differences

#: The files ``deepirl world`` writes.
WORLD_FILES = ("world.npz", "world.png", "world.json")


def add_parser(subparsers: Any) -> None:
    from ..paper.benchmarks import registered

    parser = subparsers.add_parser(
        "world",
        help="build one benchmark world and write world.npz, world.png and world.json",
        description="Build one benchmark world; write DIR/world.npz, DIR/world.png and DIR/world.json.",
    )
    parser.add_argument("--env", required=True, choices=registered(), help="the benchmark")
    parser.add_argument("--seed", required=True, type=int, help="world seed (a non-negative integer)")
    parser.add_argument("--out", required=True, type=Path, help="output directory (created if missing)")
    parser.add_argument(
        "--overwrite", action="store_true",
        help="replace world.npz, world.png and world.json of another world (or of a train run) in --out",
    )
    add_world_options(parser)
    parser.set_defaults(run=run)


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


def _world_differences(out: Path, world: dict[str, Any]) -> str | None:
    """Why the world files in ``out`` are not those of ``world`` (env, seed, config), or None.

    The same world's files are rewritten with the same content; another world's (or a train run's
    world.npz, which has no world.json) would be silently replaced, so they need ``--overwrite``.
    """
    present = [name for name in WORLD_FILES if (out / name).exists()]
    if not present:
        return None
    if not (out / "world.json").is_file():
        return f"{', '.join(present)} without world.json (not written by deepirl world)"
    from ..storage import json_ready

    earlier = read_json(out / "world.json", what="world description", hint="; pass --overwrite to replace it")
    earlier = {key: earlier.get(key) for key in world} if isinstance(earlier, dict) else {}
    changes = config_differences(earlier, json_ready(world))
    return f"another world ({changes})" if changes else None


def run(args: argparse.Namespace) -> int:
    from ..paper.benchmarks.world_figures import world_figure
    from ..figures import save_figure
    from ..storage import json_ready, write_json

    config, world = build_world(args)
    identity = {"env": args.env, "seed": args.seed, "config": dataclasses.asdict(config)}
    check_out_is_directory(args)
    other = _world_differences(args.out, identity) if args.out.is_dir() else None
    if other is not None and not args.overwrite:
        raise InputError(
            f"--out {args.out} holds {other}; pass --overwrite to replace {', '.join(WORLD_FILES)}, or choose another --out"
        )
    out = output_directory(args)
    save_world_arrays(world, out / "world.npz")
    title = f"{args.env}, seed {args.seed}"
    save_figure(world_figure(world, title=title), out / "world.png")
    summary = _summary(world)
    write_json(out / "world.json", json_ready({**identity, "summary": summary}))
    counts = f", {summary['objects']} objects" if "objects" in summary else ""
    replaced = f" (replaced {other})" if other is not None else ""
    print(
        f"{title}: {world.height}x{world.width}{counts}, {summary['positive_fraction']:.1%} positive, "
        f"{summary['negative_fraction']:.1%} negative cells -> {out}{replaced}"
    )
    return 0
