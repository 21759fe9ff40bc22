"""``deepirl town``: write the shipped example dataset, synthetic towns with paths sampled from a known cost.

``deepirl town --out DATA [--maps 24] [--paths 6] [--size 64] [--seed 0]`` writes DATA in the own-data
format (``maps/town000.npy`` … with the channels road, pavement, grass, rough, building, slope;
``paths.csv``; ``channels.txt``) and, beside it for scoring, ``true_cost/NAME.npy`` (the cost the paths
were sampled from) and ``town.json`` (how it was made). ``deepirl train --data DATA`` learns from it.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError


def add_parser(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "town",
        help="write the example dataset: synthetic towns and paths sampled from their known cost",
        description=(
            "Write an example dataset in the format of your own maps and paths, to try train --data on "
            "(benchmark worlds come from deepirl world): DIR in the own-data format (maps/NAME.npy, paths.csv, "
            "channels.txt) from synthetic towns "
            "whose paths are sampled from the goal-conditioned model of a known cost (pavement cheapest, then "
            "grass, road, rough ground, buildings; plus slope); true_cost/NAME.npy and town.json beside it."
        ),
    )
    parser.add_argument("--out", required=True, type=Path, metavar="DIR", help="the dataset directory to write")
    parser.add_argument("--maps", type=int, default=24, help="number of towns (default 24)")
    parser.add_argument("--paths", type=int, default=6, help="paths per town (default 6)")
    parser.add_argument("--size", type=int, nargs="+", default=[64], metavar="SIDE",
                        help="map side, or height and width (default 64)")
    parser.add_argument("--seed", type=int, default=0, help="town i is made from seed + i (default 0)")
    parser.add_argument("--connectivity", type=int, choices=(4, 8), default=8, help="moves of the walkers (default 8)")
    parser.add_argument("--discount", type=float, default=0.99, help="gamma of the walkers' soft values (default 0.99)")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing dataset in DIR")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from ..navigation.datadir import write_dataset
    from ..navigation.example import town_dataset
    from ..navigation.town import TownConfig
    from ..storage import atomic_write, json_ready, write_json

    if len(args.size) not in (1, 2):
        raise InputError(f"--size takes a side or a height and a width, got {len(args.size)} numbers")
    height, width = (args.size * 2)[:2]
    config = TownConfig(height=height, width=width)
    made = town_dataset(args.maps, args.paths, seed=args.seed, config=config, connectivity=args.connectivity,
                        discount=args.discount)
    write_dataset(args.out, made.dataset, overwrite=args.overwrite)
    truth = args.out / "true_cost"
    truth.mkdir(exist_ok=True)
    for name, cost in made.true_costs().items():
        atomic_write(truth / f"{name}.npy", lambda file, cost=cost: np.save(file, cost))
    record = {"format": "deepirl-town", "maps": args.maps, "paths_per_map": args.paths, "seed": args.seed,
              "connectivity": args.connectivity, "discount": args.discount, "town": dataclasses.asdict(config),
              "dropped_pairs": made.dropped}
    write_json(args.out / "town.json", json_ready(record))
    dropped = f" ({made.dropped} start-goal pairs dropped: no sample reached the goal)" if made.dropped else ""
    print(f"{made.dataset.summary()}{dropped} -> {args.out} (true costs in {truth})", file=sys.stdout)
    return 0
