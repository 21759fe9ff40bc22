"""``deepirl evaluate``: score a saved model on a benchmark world.

``deepirl evaluate --model DIR/model --env … --seed …`` scores a saved model on any benchmark world
(EVD standard and soft, misprediction, correlation), with the feature kind it was trained on unless
``--features`` says otherwise; ``--out`` also writes the scores as JSON. ``deepirl evaluate --model
RUN/model --data DIR2`` scores a cost model of ``deepirl train --data`` on DIR2's paths
(:mod:`deepirl.navigation.scores`).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path
from typing import Any

from ..errors import InputError
from .arguments import add_world_arguments, build_world, require_world_arguments
from .files import replaced_note, write_record


def add_parser(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "evaluate",
        help="score a cost model on your own maps and paths (--data), or a saved model on a benchmark world",
        description=(
            "With --data DIR: score a cost model of train --data on your own maps and paths — NLL per move, "
            "modified Hausdorff distance of the most likely and of sampled paths, how often the most likely path "
            "reaches the goal — beside the best constant cost. Else score a saved model on one benchmark world: "
            "EVD (standard and soft), misprediction, correlation."
        ),
    )
    parser.add_argument("--model", required=True, type=Path, help="a saved model directory (DIR/model of train)")
    add_world_arguments(parser, feature_help="feature kind (default: the one the model was trained on)", features_required=False,
                        seed_help="world seed (required without --data); with --data the seed of the sampled paths (default 0)")
    parser.add_argument("--out", type=Path, default=None, help="also write the scores to this JSON file")
    own = parser.add_argument_group("own maps and paths (a cost model of deepirl train --data)")
    own.add_argument("--data", type=Path, default=None, metavar="DIR",
                     help="score on DIR's paths: NLL per move, modified Hausdorff distance of the most likely and of 16 "
                     "sampled paths, beside the best constant cost")
    own.add_argument("--fill-gaps", action="store_true", help="as deepirl train --fill-gaps")
    own.add_argument("--drop-repeats", action="store_true", help="as deepirl train --drop-repeats")
    own.add_argument("--cell", type=int, default=None, metavar="PIXELS", help="as deepirl train --cell")
    parser.set_defaults(run=run)


def _evaluation_kind(args: argparse.Namespace, metadata: dict[str, Any], world: Any) -> str:
    """--features, else the kind the model was trained on (its metadata), else the world's default."""
    if args.features is not None:
        return args.features
    kind = metadata.get("features")
    if kind is None:
        print(
            f"deepirl evaluate: {args.model} records no feature kind; using {args.env}'s default "
            f"{world.default_feature_kind!r} (pass --features to choose)",
            file=sys.stderr,
        )
        return world.default_feature_kind
    if not isinstance(kind, str) or kind not in world.feature_kinds:
        trained = f" of {metadata['env']}" if isinstance(metadata.get("env"), str) else ""
        raise InputError(
            f"{args.model} was trained on {kind!r} features{trained}, which {args.env} does not have "
            f"(kinds: {', '.join(world.feature_kinds)}); pass --features"
        )
    return kind


def run(args: argparse.Namespace) -> int:
    from ..metrics import score_reward
    from ..saved import predict
    from .cost_model import evaluate_data, load_saved_model

    if args.data is not None:
        return evaluate_data(args)
    require_world_arguments(args)
    model, metadata = load_saved_model(args.model, cost_network=False, needed="--env needs a reward model: pass --data DIR")
    config, world = build_world(args)
    kind = _evaluation_kind(args, metadata, world)
    learned = predict(model, world.features(kind), name=f"{args.env} seed {args.seed} {kind!r} features")
    scores = score_reward(world.mdp, world.true_reward, learned).as_dict()
    replaced = ""
    if args.out is not None:
        record = {"model": str(args.model), "env": args.env, "seed": args.seed, "world": dataclasses.asdict(config)}
        replaced = replaced_note(args.out.exists())
        write_record(args.out, {**scores, "features": kind, **record})
    saved = f" -> {args.out}{replaced}" if args.out is not None else ""
    print(
        f"{args.env} seed {args.seed} ({world.height}x{world.width}): EVD {scores['evd']:.4f} "
        f"(soft {scores['evd_soft']:.4f}), misprediction {scores['misprediction']:.4f} "
        f"(soft {scores['misprediction_soft']:.4f}), correlation {scores['correlation']:.4f}{saved}"
    )
    return 0
