"""The ``deepirl`` command. Subcommands register themselves in :data:`COMMANDS`.

``deepirl world --env objectworld --seed 0 --out DIR`` builds one benchmark world and writes
``DIR/world.npz`` (``true_reward [H, W]`` and ``features_<kind> [H, W, D]`` for every feature kind),
``DIR/world.png`` (the reward map with the objects or cell colours drawn) and ``DIR/world.json``
(the config, seed and a few counts). A world option (``--size``, ``--colours`` …) exists for every
field of a registered benchmark's config; each applies only to the benchmarks that have it.

``deepirl train --env objectworld --features continuous --demos 64 --seed 0 --out DIR`` builds the
world of the seed, samples N expert demonstrations (``demonstration_key(seed)``), learns a reward
(``--algo deepirl``: :func:`deepirl.fit`; ``--algo maxent``: the linear-MaxEnt baseline;
``--algo gpirl``: GPIRL; ``--algo npbfirl``: NPB-FIRL, binary features only), scores it on
the world and on the run's four transfer worlds (SPEC §2.6: run = seed + 1) and writes
``DIR/metrics.json``, the saved model ``DIR/model/`` (:mod:`deepirl.saved`), ``DIR/world.npz`` (as
``deepirl world`` writes it), ``DIR/demos.npz`` (states, actions, mask) and ``DIR/reward.png``.
Trainer options left out take the measured recommendation for the feature kind
(:func:`deepirl.train.recommended_configs`: the config classes' defaults, except raw features, lr 0.01
and 2000 iterations for Objectworld's discrete indicators).

``deepirl predict --model DIR/model --features F.npy --out R.npy`` applies a saved model to any
feature array ``[H, W, D]`` or ``[S, D]``; ``deepirl evaluate --model DIR/model --env … --seed …``
scores it on any benchmark world (EVD standard and soft, misprediction, correlation).

``deepirl reproduce PRESET|all --out DIR [--quick] [--executor local|ray]`` runs the paper's
experiments as a resumable sweep (:mod:`deepirl.reproduce`, docs/reproduce.md).

Every command takes ``--cpu-threads auto|all|K``: the size of XLA's CPU thread pool
(:mod:`deepirl.runtime`); ``auto`` gives DeepIRL training on maps up to 256×256 one thread, where
it is faster, and leaves JAX's default elsewhere.

Errors a user can cause print one line to stderr and exit non-zero, without a traceback.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
import types
import typing
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from . import runtime
from .errors import DeepIRLError, InputError
from .methods import METHODS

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


def _add_world_options(parser: argparse.ArgumentParser) -> None:
    """``--size``, ``--colours`` …: one option per config field of any registered benchmark."""
    for field, (kind, defaults) in _world_options().items():
        where = ", ".join(f"{env} default {value}" for env, value in defaults.items())
        if kind is bool:
            parser.add_argument(_flag(field), dest=field, action=argparse.BooleanOptionalAction, default=None, help=where)
        else:
            parser.add_argument(_flag(field), dest=field, type=kind, default=None, metavar=kind.__name__.upper(), help=where)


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
    _add_world_options(parser)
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
            raise UsageError(f"deepirl {args.command}: {_flag(field)} does not apply to {args.env}")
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


def _build_world(args: argparse.Namespace) -> tuple[Any, Any]:
    """The benchmark config and world of ``--env``, ``--seed`` and the world options."""
    from .benchmarks import make, world_config

    config = world_config(args.env, **_world_overrides(args))
    return config, make(args.env, seed=args.seed, **dataclasses.asdict(config))


def _output_directory(args: argparse.Namespace) -> Path:
    if args.out.exists() and not args.out.is_dir():
        raise UsageError(f"deepirl {args.command}: --out {args.out} exists and is not a directory")
    args.out.mkdir(parents=True, exist_ok=True)
    return args.out


def save_world_arrays(world: Any, path: Path) -> None:
    """``world.npz``: ``true_reward [H, W]`` and ``features_<kind> [H, W, D]`` for every feature kind."""
    arrays = {"true_reward": np.asarray(world.reward_map)}
    arrays.update({f"features_{kind}": np.asarray(maps) for kind, maps in world.all_features().items()})
    np.savez(path, **arrays)


def _run_world(args: argparse.Namespace) -> int:
    from .figures import save_figure, world_figure

    config, world = _build_world(args)
    out = _output_directory(args)
    save_world_arrays(world, out / "world.npz")
    title = f"{args.env}, seed {args.seed}"
    save_figure(world_figure(world, title=title), out / "world.png")
    summary = _summary(world)
    record = {"env": args.env, "seed": args.seed, "config": dataclasses.asdict(config), "summary": summary}
    (out / "world.json").write_text(json.dumps(record, indent=2) + "\n")
    counts = f", {summary['objects']} objects" if "objects" in summary else ""
    print(
        f"{title}: {world.height}x{world.width}{counts}, {summary['positive_fraction']:.1%} positive, "
        f"{summary['negative_fraction']:.1%} negative cells -> {out}"
    )
    return 0


# --- deepirl train ---------------------------------------------------------------------------------

#: The methods ``--algo`` accepts (the registry in :mod:`deepirl.methods`).
ALGORITHMS = METHODS
#: Options of the deep trainer, with their dest; None means "not given" (the config's default is used).
_DEEP_OPTIONS = {
    "model": "--model",
    "hidden": "--hidden",
    "lr": "--lr",
    "weight_decay": "--weight-decay",
    "optimiser": "--optimiser",
    "restarts": "--restarts",
    "standardise": "--no-standardise",
    "feature_transform": "--feature-transform",
}


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"invalid int value: {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {value}")
    return value


def _add_world_arguments(parser: argparse.ArgumentParser, *, feature_help: str, features_required: bool) -> None:
    from .benchmarks import registered

    parser.add_argument("--env", required=True, choices=registered(), help="the benchmark")
    parser.add_argument("--seed", required=True, type=int, help="world seed (a non-negative integer)")
    parser.add_argument("--features", required=features_required, metavar="KIND", help=feature_help)
    _add_world_options(parser)


def _add_train_command(subparsers: Any) -> None:
    from .rewards import FEATURE_TRANSFORMS
    from .sampling import EXPERTS

    parser = subparsers.add_parser(
        "train",
        help="learn a reward from expert demonstrations on a benchmark world and score it",
        description=(
            "Build a world, sample N expert demonstrations, learn a reward (deep MaxEnt IRL or a baseline), "
            "score it on the world and on its 4 transfer worlds (SPEC 2.6); write DIR/metrics.json, DIR/model/, "
            "DIR/world.npz, DIR/demos.npz and DIR/reward.png."
        ),
    )
    _add_world_arguments(parser, feature_help="feature kind, e.g. continuous, discrete, neighbourhood", features_required=True)
    parser.add_argument("--algo", choices=ALGORITHMS, default="deepirl", help="deepirl (default), linear maxent, gpirl or npbfirl (binary features)")
    parser.add_argument("--demos", required=True, type=_positive_int, metavar="N", help="number of demonstrations")
    parser.add_argument("--out", required=True, type=Path, help="output directory (created if missing)")
    parser.add_argument("--expert", choices=EXPERTS, default="soft", help="the demonstrator (default soft)")
    parser.add_argument("--iterations", type=_positive_int, default=None, help="deepirl default 1000, maxent 500, gpirl 2000 (L-BFGS), npbfirl 300 (MCMC sweeps)")
    deep = parser.add_argument_group("deepirl only (defaults: deepirl.train.recommended_configs for the feature kind)")
    deep.add_argument("--model", choices=("mlp", "linear", "conv"), default=None, help="reward network (mlp)")
    deep.add_argument("--hidden", type=_positive_int, nargs="+", default=None, metavar="WIDTH", help="hidden widths (64 64)")
    deep.add_argument("--lr", type=float, default=None, help="learning rate (0.1)")
    deep.add_argument("--weight-decay", type=float, default=None, help="weight-decay prior lambda (0.01)")
    deep.add_argument("--optimiser", default=None, help="an optax optimiser name (adagrad)")
    deep.add_argument("--restarts", type=_positive_int, default=None, help="random initialisations (1)")
    deep.add_argument(
        "--no-standardise", dest="standardise", action="store_const", const=False, default=None,
        help="feed raw features (default: standardise with the training world's statistics)",
    )
    deep.add_argument(
        "--feature-transform", choices=FEATURE_TRANSFORMS, default=None,
        help="applied before standardising: identity, or log1p for distances (continuous: log1p)",
    )
    parser.set_defaults(run=_run_train)


def _given(args: argparse.Namespace, dest: str, default: Any) -> Any:
    value = getattr(args, dest)
    return default if value is None else value


def _algorithm_configs(args: argparse.Namespace) -> dict[str, Any]:
    """The configs of the chosen algorithm, built (and so checked) before any work is done: the
    method's defaults for the feature kind (:func:`deepirl.methods.default_configs`), with the
    options given on the command line replacing their fields."""
    from .methods import default_configs

    configs = default_configs(args.algo, args.features, args.demos, seed=args.seed)
    if args.algo == "deepirl":
        model, optimiser, train = configs["model"], configs["optimiser"], configs["train"]
        standardise = _given(args, "standardise", model.standardise)
        # Raw features (--no-standardise) drop the default transform, which is part of standardising.
        transform = model.feature_transform if standardise else "identity"
        model = dataclasses.replace(
            model,
            kind=_given(args, "model", model.kind),
            hidden=tuple(_given(args, "hidden", model.hidden)),
            standardise=standardise,
            feature_transform=_given(args, "feature_transform", transform),
        )
        optimiser = dataclasses.replace(
            optimiser,
            name=_given(args, "optimiser", optimiser.name),
            learning_rate=_given(args, "lr", optimiser.learning_rate),
            weight_decay=_given(args, "weight_decay", optimiser.weight_decay),
        )
        train = dataclasses.replace(
            train,
            iterations=_given(args, "iterations", train.iterations),
            restarts=_given(args, "restarts", train.restarts),
        )
        return {"model": model, "optimiser": optimiser, "train": train}
    given = [flag for dest, flag in _DEEP_OPTIONS.items() if getattr(args, dest) is not None]
    if given:
        raise UsageError(f"deepirl train: {given[0]} applies to --algo deepirl only")
    (name, config), = configs.items()
    return {name: dataclasses.replace(config, max_iterations=_given(args, "iterations", config.max_iterations))}


def _fit(args: argparse.Namespace, configs: dict[str, Any], world: Any, demos: Any) -> tuple[Any, dict[str, Any]]:
    """The trained model and a summary of how its fit ended."""
    from .methods import fit_method

    return fit_method(
        args.algo, world.mdp, world.features(args.features), demos, configs,
        checkpoint_dir=args.out / "checkpoint", progress=None,
    )


def _write_metrics(path: Path, record: dict[str, Any]) -> None:
    from .saved import json_ready, write_json

    write_json(path, json_ready(record))


def _transfer_scores(model: Any, config: Any, seed: int, kind: str) -> tuple[tuple[int, ...], list[dict[str, float]]]:
    """Scores on the transfer worlds of the run whose training world has ``seed`` (run = seed + 1)."""
    from .metrics import evaluate_transfer, transfer_seeds
    from .saved import predict

    run = seed + 1  # SPEC 2.6: run r trains on world seed r - 1 (metrics.run_seed)
    scores = evaluate_transfer(lambda features: predict(model, features), config, run, feature_kind=kind)
    return transfer_seeds(run), [score.as_dict() for score in scores]


def _reward_figure(world: Any, learned: np.ndarray, title: str) -> Any:
    from .figures import reward_maps_figure

    # MaxEnt IRL fixes a reward only up to shift and scale: compare shapes on a [0, 1] scale.
    figure = reward_maps_figure(world.reward_map, {"learned": learned}, normalise=True, world=world)
    figure.suptitle(title)
    return figure


def _run_train(args: argparse.Namespace) -> int:
    from .figures import save_figure
    from .metrics import held_out_log_likelihood, score_reward
    from .saved import predict, save_model
    from .sampling import demonstration_key, sample_expert_demonstrations

    started = time.perf_counter()
    config, world = _build_world(args)
    features = world.features(args.features)  # an unknown kind fails here, before any work
    configs = _algorithm_configs(args)
    out = _output_directory(args)
    demos = sample_expert_demonstrations(world, args.demos, key=demonstration_key(args.seed), expert=args.expert)
    fit_started = time.perf_counter()
    model, fit_summary = _fit(args, configs, world, demos)
    seconds = time.perf_counter() - fit_started

    learned = predict(model, features)
    train_scores = score_reward(world.mdp, world.true_reward, learned).as_dict()
    seeds, transfer = _transfer_scores(model, config, args.seed, args.features)
    evd_transfer_all = [score["evd"] for score in transfer]
    run_config = {
        "env": args.env,
        "world": dataclasses.asdict(config),
        "features": args.features,
        "algo": args.algo,
        "demos": args.demos,
        "expert": args.expert,
        "seed": args.seed,
        **{name: dataclasses.asdict(config) for name, config in configs.items()},
    }
    metrics = {
        "evd_train": train_scores["evd"],
        "evd_transfer": float(np.mean(evd_transfer_all)),
        "evd_transfer_all": evd_transfer_all,
        "log_likelihood": float(held_out_log_likelihood(world.mdp, learned, demos)),
        "log_likelihood_mean": float(held_out_log_likelihood(world.mdp, learned, demos, mean=True)),
        "reward_correlation": train_scores["correlation"],
        "seconds": seconds,
        "train_scores": train_scores,
        "transfer_seeds": list(seeds),
        "transfer_scores": transfer,
        "fit": fit_summary,
        "config": run_config,
    }
    save_model(model, out / "model", metadata=run_config)
    save_world_arrays(world, out / "world.npz")
    np.savez(out / "demos.npz", states=np.asarray(demos.states), actions=np.asarray(demos.actions), mask=np.asarray(demos.mask))
    title = f"{args.env} seed {args.seed}, {args.features}, {args.algo}, N = {args.demos}: EVD {metrics['evd_train']:.3f}"
    save_figure(_reward_figure(world, learned, title), out / "reward.png")
    metrics["seconds_total"] = time.perf_counter() - started
    _write_metrics(out / "metrics.json", metrics)
    print(
        f"{args.env} seed {args.seed}, {args.features} features, {args.algo}, N = {args.demos}: "
        f"EVD train {metrics['evd_train']:.3f}, transfer {metrics['evd_transfer']:.3f} (mean of {len(seeds)}), "
        f"correlation {metrics['reward_correlation']:.3f}; fit {seconds:.1f} s\n"
        f"-> {out}/metrics.json, {out}/model, picture {out}/reward.png"
    )
    return 0


# --- deepirl predict / evaluate ----------------------------------------------------------------------


def _add_predict_command(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "predict",
        help="apply a saved model to a feature file",
        description="Apply a saved model to features F.npy ([H, W, D] or [S, D]); write the reward R.npy ([H, W] or [S]).",
    )
    parser.add_argument("--model", required=True, type=Path, help="a saved model directory (DIR/model of train)")
    parser.add_argument("--features", required=True, type=Path, help="a .npy feature array [H, W, D] or [S, D]")
    parser.add_argument("--out", required=True, type=Path, help="the .npy file to write")
    parser.set_defaults(run=_run_predict)


def _run_predict(args: argparse.Namespace) -> int:
    from .saved import load_model, predict

    model = load_model(args.model)
    reward = predict(model, np.load(args.features))
    np.save(args.out, reward)
    print(f"reward {tuple(reward.shape)} in [{reward.min():.4g}, {reward.max():.4g}] -> {args.out}")
    return 0


def _add_evaluate_command(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "evaluate",
        help="score a saved model on a benchmark world",
        description="Score a saved model on one benchmark world: EVD (standard and soft), misprediction, correlation.",
    )
    parser.add_argument("--model", required=True, type=Path, help="a saved model directory (DIR/model of train)")
    _add_world_arguments(parser, feature_help="feature kind (default: the one the model was trained on)", features_required=False)
    parser.add_argument("--out", type=Path, default=None, help="also write the scores to this JSON file")
    parser.set_defaults(run=_run_evaluate)


def _run_evaluate(args: argparse.Namespace) -> int:
    from .metrics import score_reward
    from .saved import load_model, predict, read_model_info

    model = load_model(args.model)
    kind = args.features or read_model_info(args.model)["metadata"].get("features")
    config, world = _build_world(args)
    scores = score_reward(world.mdp, world.true_reward, predict(model, world.features(kind))).as_dict()
    if args.out is not None:
        record = {"model": str(args.model), "env": args.env, "seed": args.seed, "world": dataclasses.asdict(config)}
        _write_metrics(args.out, {**scores, "features": kind or world.default_feature_kind, **record})
    print(
        f"{args.env} seed {args.seed} ({world.height}x{world.width}): EVD {scores['evd']:.4f} "
        f"(soft {scores['evd_soft']:.4f}), misprediction {scores['misprediction']:.4f} "
        f"(soft {scores['misprediction_soft']:.4f}), correlation {scores['correlation']:.4f}"
    )
    return 0


# --- entry point -----------------------------------------------------------------------------------

def _add_reproduce_command(subparsers: Any) -> None:
    from .reproduce import add_parser

    add_parser(subparsers)


#: Subcommands: name -> function adding its parser to the subparsers.
COMMANDS: dict[str, Callable[[Any], None]] = {
    "world": _add_world_command,
    "train": _add_train_command,
    "predict": _add_predict_command,
    "evaluate": _add_evaluate_command,
    "reproduce": _add_reproduce_command,
}


def _cpu_threads(text: str) -> str | int:
    if text in ("auto", "all"):
        return text
    try:
        threads = int(text)
    except ValueError:
        threads = 0
    if threads < 1:
        raise argparse.ArgumentTypeError(f"expected auto, all or a positive integer, got {text!r}")
    return threads


def _problem_states(args: argparse.Namespace) -> int | None:
    """States of the command's largest map where the arguments tell it before any computation."""
    size = getattr(args, "size", None)
    if size is not None:
        return int(size) ** 2
    return None  # the benchmarks' default, 32×32


def _automatic_cpu_threads(args: argparse.Namespace) -> int | None:
    """``--cpu-threads auto``: a thread count, or None for JAX's default (one per core)."""
    # Only DeepIRL training is one long loop of small kernels, where one thread is faster; the
    # baselines call jitted functions many times from SciPy, which one thread makes slower.
    if not (args.command == "train" and args.algo == "deepirl"):
        return None
    return runtime.automatic_threads(_problem_states(args))


def _configure_cpu_threads(args: argparse.Namespace) -> None:
    """Apply ``--cpu-threads`` before the command computes anything (:mod:`deepirl.runtime`)."""
    choice = args.cpu_threads
    if choice == "all":
        return
    if choice != "auto":
        try:
            runtime.set_cpu_threads(choice)
        except (RuntimeError, NotImplementedError, ValueError) as error:
            raise InputError(f"--cpu-threads {choice}: {error}") from None
        return
    threads = _automatic_cpu_threads(args)
    # auto is an optimisation: where it cannot apply (another platform, a backend already started
    # by a caller of main(), one core) the command runs with JAX's default.
    if threads is None or threads >= runtime.available_cores() or not runtime.can_set_threads():
        return
    if not runtime.backend_started():
        runtime.set_cpu_threads(threads)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="deepirl", description="Maximum Entropy Deep Inverse Reinforcement Learning in JAX.")
    subparsers = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for add in COMMANDS.values():
        add(subparsers)
    for command in subparsers.choices.values():
        command.add_argument(
            "--cpu-threads", type=_cpu_threads, default="auto", metavar="auto|all|K",
            help="threads XLA computes with on the CPU: auto (default) uses one for DeepIRL training "
            "on maps up to 256x256, where it is faster, and JAX's default (one per core) otherwise; "
            "all: one per core; K: K threads",
        )
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``deepirl`` command; returns the exit status (0 on success)."""
    try:
        args = build_parser().parse_args(argv)
        _configure_cpu_threads(args)
        return args.run(args)
    except UsageError as error:
        print(f"{error}", file=sys.stderr)
        return 2
    except DeepIRLError as error:  # bad input; anything else is a bug and keeps its traceback
        print(f"deepirl: error: {error}", file=sys.stderr)
        return 1
    except OSError as error:
        where = f": {error.filename}" if error.filename else ""
        print(f"deepirl: error: {error.strerror or error}{where}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
