"""The ``deepirl`` command. Subcommands register themselves in :data:`COMMANDS`.

``deepirl world --env objectworld --seed 0 --out DIR`` builds one benchmark world and writes
``DIR/world.npz`` (``true_reward [H, W]`` and ``features_<kind> [H, W, D]`` for every feature kind),
``DIR/world.png`` (the reward map with the objects or cell colours drawn) and ``DIR/world.json``
(the config, seed and a few counts). A world option (``--size``, ``--colours`` …) exists for every
field of a registered benchmark's config; each applies only to the benchmarks that have it. The
world files of another world (or a train run's ``world.npz``) are replaced only with ``--overwrite``.

``deepirl train --env objectworld --features continuous --demos 64 --seed 0 --out DIR`` builds the
world of the seed, samples N expert demonstrations (``demonstration_key(seed)``), learns a reward
(``--algo deepirl``: :func:`deepirl.fit`; ``--algo maxent``: the linear-MaxEnt baseline;
``--algo gpirl``: GPIRL; ``--algo npbfirl``: NPB-FIRL, binary features only), scores it on
the world and on the run's four transfer worlds (SPEC §2.6: run = seed + 1) and writes
``DIR/run.json`` (the effective configuration, before any work), ``DIR/metrics.json`` (last), the
saved model ``DIR/model/`` (:mod:`deepirl.saved`), ``DIR/world.npz`` (as ``deepirl world`` writes
it), ``DIR/demos.npz`` (states, actions, mask) and ``DIR/reward.png``. Trainer options left out take
the measured recommendation for the feature kind (:func:`deepirl.train.recommended_configs`);
``--help`` shows those defaults, computed from it, and every run prints its configuration on stderr.
A rerun into the same DIR compares configurations with ``run.json``: the same run resumes from its
checkpoint (or, complete, is reported without training), a different one is refused unless
``--overwrite``, which first deletes what deepirl train writes there and nothing else. Solves or
fits that did not converge are named at the end of the summary line and in metrics.json.

``deepirl predict --model DIR/model --features F.npy|F.npz[:KEY] --out R.npy`` applies a saved model
to any feature array ``[H, W, D]`` or ``[S, D]`` (:func:`deepirl.saved.check_features` says which
are refused); ``deepirl evaluate --model DIR/model --env … --seed …`` scores it on any benchmark
world (EVD standard and soft, misprediction, correlation).

``deepirl reproduce PRESET|all --out DIR [--quick] [--executor local|ray]`` runs the paper's
experiments as a resumable sweep (:mod:`deepirl.reproduce`, docs/reproduce.md).

Every command takes ``--cpu-threads auto|all|K``: the size of XLA's CPU thread pool
(:mod:`deepirl.runtime`); ``auto`` gives DeepIRL training on maps up to 256×256 one thread, where
it is faster, and leaves JAX's default elsewhere.

Errors a user can cause print one line to stderr and exit non-zero, without a traceback; every
file read goes through :func:`load_array` or :func:`read_json`, which turn NumPy's, zipfile's and
JSON's errors for a damaged or foreign file into such a line. Each distinct deepirl warning is
printed once (:func:`reported_warnings`).
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import functools
import json
import pickle
import sys
import time
import types
import typing
import warnings
import zipfile
import zlib
from collections import Counter
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from . import runtime
from .errors import DeepIRLError, DeepIRLWarning, InputError
from .methods import METHODS

__all__ = ["main", "build_parser", "COMMANDS", "UsageError"]


class UsageError(Exception):
    """A mistake in the command line or its values; reported in one line."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> typing.NoReturn:  # argparse would print the usage too
        raise UsageError(f"{self.prog}: {message}")


# --- reading user files --------------------------------------------------------------------------
#
# Every file the command line reads goes through these helpers, so a damaged or foreign file is an
# InputError naming it (one line), never a NumPy, zipfile or JSON traceback. OSErrors (a missing
# file, a directory) pass through: main() reports them in one line with the path.

#: What NumPy raises for a file that is not (or no longer) an .npy/.npz it can read.
_ARRAY_FILE_ERRORS = (ValueError, EOFError, zipfile.BadZipFile, zlib.error, pickle.UnpicklingError)


def read_json(path: Path, *, what: str, hint: str = "") -> Any:
    """The JSON in ``path``; a file that is not JSON text is an InputError naming it (``what`` it is)."""
    try:
        return json.loads(path.read_bytes().decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as error:
        raise InputError(f"{path} is not valid JSON, so not a {what} ({error}){hint}") from None


def split_array_spec(text: str) -> tuple[Path, str | None]:
    """``F.npz:KEY`` -> ``(F.npz, KEY)``; any other text is a path (a colon elsewhere is part of it)."""
    path, colon, key = text.rpartition(":")
    if colon and path.lower().endswith(".npz"):
        return Path(path), key
    return Path(text), None


def _array_file_problem(error: Exception) -> str:
    """Why NumPy could not read a file, in a few words."""
    if isinstance(error, EOFError):
        return "empty or truncated"
    if isinstance(error, (zipfile.BadZipFile, zlib.error)):
        return f"a damaged .npz archive: {error}"
    if "pickled" in str(error) or "Object arrays" in str(error):
        return "not .npy/.npz numbers (text, a pickle, or Python objects)"
    return str(error).split(". ")[0]


def _npz_member(archive: Any, path: Path, key: str | None) -> np.ndarray:
    names = list(archive.files)
    if key is None:
        if len(names) == 1:
            return archive[names[0]]
        if not names:
            raise InputError(f"{path} is an .npz archive without arrays")
        raise InputError(f"{path} holds {len(names)} arrays ({', '.join(names)}); choose one as {path}:KEY")
    if key not in names:
        raise InputError(f"{path} has no array {key!r}; its arrays: {', '.join(names) or 'none'}")
    return archive[key]


def load_array(text: str) -> np.ndarray:
    """The array of ``F.npy``, the only array of ``F.npz``, or array ``KEY`` of ``F.npz:KEY``.

    Nothing is unpickled (``allow_pickle=False``): an object array is refused, not executed.
    """
    path, key = split_array_spec(text)
    with open(path, "rb") as file:
        try:
            loaded = np.load(file, allow_pickle=False)
            if isinstance(loaded, np.lib.npyio.NpzFile):
                with loaded:  # members are read (and their CRCs checked) here
                    return np.asarray(_npz_member(loaded, path, key))
        except InputError:
            raise
        except _ARRAY_FILE_ERRORS as error:
            raise InputError(f"{path} is not a readable .npy or .npz file: {_array_file_problem(error)}") from None
    if key is not None:
        raise InputError(f"{path} holds one .npy array, not an .npz archive: drop :{key}")
    return loaded


def _save_array(path: Path, array: np.ndarray) -> bool:
    """Write ``path`` as .npy under exactly that name (np.save would append .npy); True if it replaced a file."""
    from .saved import atomic_write

    existed = path.exists()
    atomic_write(path, lambda file: np.save(file, array))
    return existed


def _replaced(existed: bool) -> str:
    return " (replaced the earlier file)" if existed else ""


# --- warnings ------------------------------------------------------------------------------------


@contextlib.contextmanager
def reported_warnings() -> Iterator[list[str]]:
    """Collect warnings; on leaving, print each distinct deepirl warning once, as one line on stderr.

    A solve that does not converge can warn on every call (thousands in a fit); one line per distinct
    message, with its count, says it without drowning the output. The yielded list receives those
    lines (for metrics.json). Other warnings are shown as Python would have shown them.
    """
    lines: list[str] = []
    caught: list[warnings.WarningMessage] = []
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", DeepIRLWarning)
            yield lines
    finally:
        ours = Counter(str(w.message) for w in caught if issubclass(w.category, DeepIRLWarning))
        lines.extend(f"{text} ({count} times)" if count > 1 else text for text, count in ours.items())
        for line in lines:
            print(f"deepirl: warning: {line}", file=sys.stderr)
        for w in caught:
            if not issubclass(w.category, DeepIRLWarning):
                warnings.showwarning(w.message, w.category, w.filename, w.lineno)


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
    parser.add_argument(
        "--overwrite", action="store_true",
        help="replace world.npz, world.png and world.json of another world (or of a train run) in --out",
    )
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


def _check_out_is_directory(args: argparse.Namespace) -> None:
    if args.out.exists() and not args.out.is_dir():
        raise UsageError(f"deepirl {args.command}: --out {args.out} exists and is not a directory")


def _output_directory(args: argparse.Namespace) -> Path:
    _check_out_is_directory(args)
    args.out.mkdir(parents=True, exist_ok=True)
    return args.out


def save_world_arrays(world: Any, path: Path) -> None:
    """``world.npz``: ``true_reward [H, W]`` and ``features_<kind> [H, W, D]`` for every feature kind."""
    from .saved import atomic_write

    arrays = {"true_reward": np.asarray(world.reward_map)}
    arrays.update({f"features_{kind}": np.asarray(maps) for kind, maps in world.all_features().items()})
    atomic_write(path, lambda file: np.savez(file, **arrays))


#: The files ``deepirl world`` writes.
WORLD_FILES = ("world.npz", "world.png", "world.json")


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
    from .saved import json_ready

    earlier = read_json(out / "world.json", what="world description", hint="; pass --overwrite to replace it")
    earlier = {key: earlier.get(key) for key in world} if isinstance(earlier, dict) else {}
    changes = config_differences(earlier, json_ready(world))
    return f"another world ({changes})" if changes else None


def _run_world(args: argparse.Namespace) -> int:
    from .figures import save_figure, world_figure
    from .saved import json_ready, write_json

    config, world = _build_world(args)
    identity = {"env": args.env, "seed": args.seed, "config": dataclasses.asdict(config)}
    _check_out_is_directory(args)
    other = _world_differences(args.out, identity) if args.out.is_dir() else None
    if other is not None and not args.overwrite:
        raise InputError(
            f"--out {args.out} holds {other}; pass --overwrite to replace {', '.join(WORLD_FILES)}, or choose another --out"
        )
    out = _output_directory(args)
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
    "max_iter": "--max-iter",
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


# --- the defaults --help shows: read from the configs the methods use, never written out here -------

#: Demonstration counts probed exactly; between them a change is located by bisection. A default
#: that changed and changed back between two probes would be missed (none does: docs/deepirl.md).
_PROBES = (1, 2, 4, 8, 16, 32, 64, 128, 256, 512, 1024)


@functools.lru_cache(maxsize=None)
def _method_defaults(method: str, kind: str, demos: int) -> dict[str, Any] | None:
    """:func:`deepirl.methods.default_configs`, or None where the method refuses the feature kind."""
    from .methods import default_configs

    try:
        return default_configs(method, kind, demos)
    except InputError:
        return None


def _feature_kinds() -> tuple[str, ...]:
    """Every feature kind of the benchmark world classes, in the order they name them."""
    from .benchmarks.world import GridWorld

    kinds: dict[str, None] = {}
    classes = list(GridWorld.__subclasses__())
    while classes:
        cls = classes.pop(0)
        kinds.update(dict.fromkeys(cls.feature_kinds))
        classes.extend(cls.__subclasses__())
    return tuple(kinds)


def _show(value: Any) -> str:
    """A config value as the command line spells it: ``64 64``, ``0.003``, ``None``."""
    if isinstance(value, (tuple, list)):
        return " ".join(_show(v) for v in value)
    if isinstance(value, float):
        return f"{value:g}"
    return str(value)


def _first_change(value: Callable[[int], Any], low: int, high: int, values: dict[int, Any]) -> int:
    """The first N in (low, high] where ``value(N)`` differs from ``value(low)``; ``values`` caches."""
    while high - low > 1:
        middle = (low + high) // 2
        if middle not in values:
            values[middle] = value(middle)
        low, high = (middle, high) if values[middle] == values[low] else (low, middle)
    return high


def _over_demos(value: Callable[[int], Any]) -> str:
    """``0.003 (0.002 from N = 128)``: a default as a function of the number of demonstrations N."""
    values = {n: value(n) for n in _PROBES}
    changes = []
    for low, high in zip(_PROBES, _PROBES[1:]):
        while values[low] != values[high]:
            low = _first_change(value, low, high, values)
            changes.append(f"{_show(values[low])} from N = {low}")
    first = _show(values[_PROBES[0]])
    return f"{first} ({', '.join(changes)})" if changes else first


def defaults_text(method: str, field: Callable[[dict[str, Any]], Any]) -> str:
    """A method's default for one option per feature kind: ``3000 for continuous, 2000 for discrete,
    1000 otherwise``, computed from the configs it trains with (``field`` picks the value)."""
    def text(kind: str) -> str | None:
        if _method_defaults(method, kind, 1) is None:
            return None
        return _over_demos(lambda n: field(_method_defaults(method, kind, n)))

    otherwise = text("")  # a kind no method special-cases: the config classes' defaults
    groups: dict[str, list[str]] = {}
    for kind in _feature_kinds():
        described = text(kind)
        if described is not None and described != otherwise:
            groups.setdefault(described, []).append(kind)
    if not groups:
        return f"{otherwise}"
    return ", ".join([f"{value} for {' and '.join(kinds)}" for value, kinds in groups.items()] + [f"{otherwise} otherwise"])


def _deep_default(config: str, name: str, show: Callable[[Any], Any] = lambda v: v) -> str:
    return "default: " + defaults_text("deepirl", lambda configs: show(getattr(configs[config], name)))


def _iterations_help() -> str:
    deep = defaults_text("deepirl", lambda configs: configs["train"].iterations)
    units = {"maxent": "L-BFGS", "gpirl": "L-BFGS", "npbfirl": "MCMC sweeps"}
    baselines = [
        f"{method} {defaults_text(method, lambda configs, m=method: configs[m].max_iterations)} ({unit})"
        for method, unit in units.items()
    ]
    return f"training iterations; defaults: deepirl {deep}; " + "; ".join(baselines)


def _add_train_command(subparsers: Any) -> None:
    from .rewards import FEATURE_TRANSFORMS
    from .sampling import EXPERTS

    parser = subparsers.add_parser(
        "train",
        help="learn a reward from expert demonstrations on a benchmark world and score it",
        description=(
            "Build a world, sample N expert demonstrations, learn a reward (deep MaxEnt IRL or a baseline), "
            "score it on the world and on its 4 transfer worlds (SPEC 2.6); write DIR/run.json (the effective "
            "configuration, first), DIR/metrics.json, DIR/model/, DIR/world.npz, DIR/demos.npz and DIR/reward.png. "
            "Rerun with the same settings, an interrupted run resumes from its checkpoint and a complete one is "
            "reported without training again; a directory holding another run or other files is refused "
            "unless --overwrite."
        ),
    )
    _add_world_arguments(parser, feature_help="feature kind, e.g. continuous, discrete, neighbourhood", features_required=True)
    parser.add_argument("--algo", choices=ALGORITHMS, default="deepirl", help="deepirl (default), linear maxent, gpirl or npbfirl (binary features)")
    parser.add_argument("--demos", required=True, type=_positive_int, metavar="N", help="number of demonstrations")
    parser.add_argument("--out", required=True, type=Path, help="output directory (created if missing)")
    parser.add_argument(
        "--overwrite", action="store_true",
        help="replace an earlier run in --out: first delete the files deepirl train writes there "
        f"({', '.join(RUN_FILES)}, {'/, '.join(RUN_DIRECTORIES)}/); other files are kept",
    )
    parser.add_argument("--expert", choices=EXPERTS, default="soft", help="the demonstrator (default soft)")
    parser.add_argument("--iterations", type=_positive_int, default=None, help=_iterations_help())
    deep = parser.add_argument_group(
        "deepirl only (defaults: deepirl.train.recommended_configs, by feature kind and N)"
    )
    deep.add_argument("--model", choices=("mlp", "linear", "conv"), default=None, help="reward network; " + _deep_default("model", "kind"))
    deep.add_argument("--hidden", type=_positive_int, nargs="+", default=None, metavar="WIDTH", help="hidden widths; " + _deep_default("model", "hidden"))
    deep.add_argument("--lr", type=float, default=None, help="learning rate; " + _deep_default("optimiser", "learning_rate"))
    deep.add_argument("--weight-decay", type=float, default=None, help="weight-decay prior lambda; " + _deep_default("optimiser", "weight_decay"))
    deep.add_argument("--optimiser", default=None, help="an optax optimiser name; " + _deep_default("optimiser", "name"))
    deep.add_argument("--restarts", type=_positive_int, default=None, help="random initialisations; " + _deep_default("train", "restarts"))
    deep.add_argument(
        "--max-iter", type=_positive_int, default=None,
        help="sweep cap of every soft value iteration and visitation solve; " + _deep_default("train", "max_iter"),
    )
    deep.add_argument(
        "--no-standardise", dest="standardise", action="store_const", const=False, default=None,
        help="feed raw features instead of standardising with the training world's statistics; "
        + _deep_default("model", "standardise", lambda v: "standardised" if v else "raw"),
    )
    deep.add_argument(
        "--feature-transform", choices=FEATURE_TRANSFORMS, default=None,
        help="applied before standardising (log1p for distances); " + _deep_default("model", "feature_transform"),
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
            max_iter=_given(args, "max_iter", train.max_iter),
        )
        return {"model": model, "optimiser": optimiser, "train": train}
    given = [flag for dest, flag in _DEEP_OPTIONS.items() if getattr(args, dest) is not None]
    if given:
        raise UsageError(f"deepirl train: {given[0]} applies to --algo deepirl only")
    (name, config), = configs.items()
    return {name: dataclasses.replace(config, max_iterations=_given(args, "iterations", config.max_iterations))}


def _run_config(args: argparse.Namespace, world_config: Any, configs: dict[str, Any]) -> dict[str, Any]:
    """Everything that determines a run: what run.json, metrics.json and the model's metadata record."""
    return {
        "env": args.env,
        "world": dataclasses.asdict(world_config),
        "features": args.features,
        "algo": args.algo,
        "demos": args.demos,
        "expert": args.expert,
        "seed": args.seed,
        **{name: dataclasses.asdict(config) for name, config in configs.items()},
    }


def _config_lines(run: dict[str, Any]) -> list[str]:
    """The effective configuration in a few compact lines, every field of every config."""
    def show(value: Any) -> str:  # one token per field: hidden=64,64
        return ",".join(_show(v) for v in value) if isinstance(value, (tuple, list)) else _show(value)

    def fields(record: dict[str, Any]) -> str:
        return " ".join(f"{name}={show(value)}" for name, value in record.items())

    head = {key: run[key] for key in ("env", "seed", "features", "algo", "demos", "expert")}
    lines = [f"run: {fields(head)}", f"world: {fields(run['world'])}"]
    lines += [f"{name}: {fields(run[name])}" for name in run if name not in head and name != "world"]
    return lines


# --- the output directory of a run --------------------------------------------------------------------
#
# DIR/run.json (written before training) records the run's full configuration. A rerun compares its
# own with it: the same run resumes (deepirl: from the checkpoint) or, complete, is not repeated; a
# different one is refused, so the files of two runs never mix. --overwrite first deletes what
# deepirl train writes (and only that: a user's other files are kept).

RUN_MANIFEST = "run.json"
MANIFEST_FORMAT = "deepirl-run"
#: Files deepirl train writes at the top of DIR, and its directories with the files in them.
RUN_FILES = (RUN_MANIFEST, "metrics.json", "world.npz", "demos.npz", "reward.png")
RUN_DIRECTORIES = {"model": ("model.json", "weights.eqx"), "checkpoint": ("checkpoint.json", "checkpoint.eqx")}
#: What a complete run holds besides metrics.json, which is written last.
_COMPLETE_RUN = ("model/model.json", "model/weights.eqx", "world.npz", "demos.npz", "reward.png")


def _written_by_train(name: str, names: Sequence[str]) -> bool:
    from .saved import written_name

    # An atomic write's temporary sibling, left by an interrupted run, is the run's too.
    return name in names or written_name(name) in names


def scan_run_directory(out: Path) -> tuple[list[Path], list[Path]]:
    """The files in ``out`` that deepirl train writes, and every other entry (a user's, or a name of
    ours with the wrong kind, such as a file called ``model``)."""
    ours: list[Path] = []
    others: list[Path] = []
    for entry in sorted(out.iterdir()):
        inner_names = RUN_DIRECTORIES.get(entry.name)
        if inner_names is not None and entry.is_dir() and not entry.is_symlink():
            for inner in sorted(entry.iterdir()):
                (ours if inner.is_file() and _written_by_train(inner.name, inner_names) else others).append(inner)
        elif entry.is_file() and _written_by_train(entry.name, RUN_FILES):
            ours.append(entry)
        else:
            others.append(entry)
    return ours, others


def _remove_run_files(out: Path, ours: list[Path]) -> None:
    for path in ours:
        path.unlink()
    for name in RUN_DIRECTORIES:
        directory = out / name
        if directory.is_dir() and not any(directory.iterdir()):
            directory.rmdir()


_ABSENT = object()


def _brief(value: Any) -> str:
    """A JSON value for a one-line message: whole when short, ``{…}`` for a long record."""
    if value is _ABSENT:
        return "absent"
    text = json.dumps(value)
    return text if len(text) <= 40 else ("{…}" if isinstance(value, dict) else "[…]")


def config_differences(earlier: Any, now: Any, where: str = "", limit: int = 3) -> str:
    """``algo: maxent there, deepirl here; …``: where two JSON records differ ('' if nowhere)."""
    found: list[str] = []

    def walk(a: Any, b: Any, path: str) -> None:
        if isinstance(a, dict) and isinstance(b, dict):
            for key in [*b, *(k for k in a if k not in b)]:
                walk(a.get(key, _ABSENT), b.get(key, _ABSENT), f"{path}.{key}" if path else key)
        elif a != b:
            found.append(f"{path or 'the record'}: {_brief(a)} there, {_brief(b)} here")

    walk(earlier, now, where)
    more = f"; and {len(found) - limit} more" if len(found) > limit else ""
    return "; ".join(found[:limit]) + more


def _earlier_config(out: Path) -> tuple[Any, Path] | None:
    """The configuration of the run in ``out`` and the file it was read from: run.json, else
    metrics.json or the model's metadata (runs of a deepirl that wrote no manifest); None if none."""
    hint = "; pass --overwrite to replace the earlier run"
    manifest = out / RUN_MANIFEST
    if manifest.is_file():
        record = read_json(manifest, what="deepirl run manifest", hint=hint)
        if not (isinstance(record, dict) and record.get("format") == MANIFEST_FORMAT and "config" in record):
            raise InputError(f"{manifest} is not a deepirl run manifest (no \"format\": \"{MANIFEST_FORMAT}\"){hint}")
        return record["config"], manifest
    for path, field in ((out / "metrics.json", "config"), (out / "model" / "model.json", "metadata")):
        if path.is_file():
            record = read_json(path, what="deepirl record", hint=hint)
            if isinstance(record, dict) and isinstance(record.get(field), dict):
                return record[field], path
    return None


def _refuse(out: Path, why: str, remedy: str = "pass --overwrite to replace it") -> typing.NoReturn:
    raise InputError(f"--out {out} {why}; {remedy}, or choose another --out")


def prepare_run_directory(out: Path, config: dict[str, Any], *, overwrite: bool) -> str:
    """What ``out`` holds for a run of ``config``: ``"new"`` (nothing of a run: missing, empty, or
    just emptied by ``overwrite``), ``"unfinished"`` (this run, interrupted) or ``"complete"``.
    Another run, other files or a damaged record are refused with an InputError."""
    from .saved import json_ready

    if not out.is_dir():
        return "new"
    ours, others = scan_run_directory(out)
    clashes = [path for path in others if path.parent == out and (path.name in RUN_FILES or path.name in RUN_DIRECTORIES)]
    if clashes:  # e.g. a file called model: the run could not write there, --overwrite or not
        raise InputError(
            f"--out {out}: {clashes[0]} is not the {'directory' if clashes[0].name in RUN_DIRECTORIES else 'file'} "
            "deepirl train writes there; move it away, or choose another --out"
        )
    if overwrite:
        _remove_run_files(out, ours)
        if others:
            names = ", ".join(str(path.relative_to(out)) for path in others)
            print(f"deepirl train: --overwrite kept files deepirl train does not write: {names}", file=sys.stderr)
        return "new"
    if others:
        names = ", ".join(str(path.relative_to(out)) for path in others[:5])
        more = f" and {len(others) - 5} more" if len(others) > 5 else ""
        _refuse(
            out, f"holds files deepirl train does not write ({names}{more})",
            "pass --overwrite to train there all the same (they are kept; an earlier run's files are deleted)",
        )
    if not ours:
        return "new"
    earlier = _earlier_config(out)
    if earlier is None:
        _refuse(out, f"holds files of an earlier run whose configuration is unknown (no {RUN_MANIFEST})")
    changes = config_differences(earlier[0], json_ready(config))
    if changes:
        _refuse(out, f"holds a different run ({changes}; from {earlier[1]})")
    if not (out / "metrics.json").is_file():
        return "unfinished"
    missing = [name for name in _COMPLETE_RUN if not (out / name).is_file()]
    if missing:
        _refuse(out, f"holds a complete run with files missing ({', '.join(missing)})")
    return "complete"


def _write_manifest(out: Path, config: dict[str, Any]) -> None:
    from .saved import json_ready, write_json

    write_json(out / RUN_MANIFEST, {"format": MANIFEST_FORMAT, "version": 1, "config": json_ready(config)})


def checkpoint_history(directory: Path) -> dict[str, list] | None:
    """The per-iteration history in a deepirl checkpoint (``train._write_checkpoint``), or None when
    there is no complete checkpoint (fit then starts from iteration 0)."""
    meta = directory / "checkpoint.json"
    if not (meta.is_file() and (directory / "checkpoint.eqx").is_file()):
        return None
    hint = "; pass --overwrite to start the run again"
    record = read_json(meta, what="deepirl checkpoint", hint=hint)
    history = record.get("history") if isinstance(record, dict) else None
    if not (isinstance(history, dict) and isinstance(history.get("objective"), list)):
        raise InputError(f"{meta} is not a deepirl checkpoint (no per-iteration history){hint}")
    return history


def _resume_note(out: Path, config: dict[str, Any]) -> str:
    """What a rerun of an unfinished run does, for stderr."""
    history = checkpoint_history(out / "checkpoint") if config["algo"] == "deepirl" else None
    if history is None:
        return f"deepirl train: {out} holds an unfinished run of these settings without a checkpoint; starting it again"
    done, total = len(history["objective"]), config["train"]["iterations"]
    return f"deepirl train: resuming from iteration {done} of {total} ({out / 'checkpoint'})"


# --- fitting and reporting -------------------------------------------------------------------------


def _fit(args: argparse.Namespace, configs: dict[str, Any], world: Any, demos: Any) -> tuple[Any, dict[str, Any]]:
    """The trained model and a summary of how its fit ended."""
    from .methods import fit_method

    return fit_method(
        args.algo, world.mdp, world.features(args.features), demos, configs,
        checkpoint_dir=args.out / "checkpoint", progress=None,
    )


def convergence_warning(algo: str, model: Any, fit_summary: dict[str, Any]) -> str | None:
    """What did not converge in a fit, with the option that helps; None when everything did.

    DeepIRL: its soft value iteration and visitation solves (``FitResult.solver_converged`` and
    ``unconverged_iterations``). The baselines: their ``converged`` flag —
    L-BFGS stopping at its iteration cap (maxent, gpirl), a policy-iteration solve (npbfirl).
    """
    if algo == "deepirl":
        if fit_summary.get("solver_converged", True):
            return None
        count, total = fit_summary.get("unconverged_iterations"), fit_summary.get("iterations")
        which = f"the solves of {count} of {total} iterations" if count else "some solves"
        return f"{which} did not converge (raise --max-iter or check --discount/terminal states)"
    notes = []
    if not fit_summary.get("converged", True):
        notes.append({
            "maxent": f"L-BFGS stopped after {fit_summary.get('iterations')} iterations without converging (raise --iterations)",
            "gpirl": f"L-BFGS stopped after {fit_summary.get('iterations')} iterations without converging (raise --iterations)",
            "npbfirl": "policy-iteration solves of the MCMC chain did not converge (check --discount)",
        }[algo])
    if algo == "gpirl" and bool(np.asarray(getattr(model, "fallback", False))):
        notes.append("the final K_uu needed the eigendecomposition fallback (ill-conditioned kernel)")
    return "; ".join(notes) or None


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


def summary_text(metrics: dict[str, Any], out: Path) -> str:
    """The two lines a run ends with, from its metrics.json record."""
    run = metrics["config"]
    warning = metrics.get("convergence")
    flag = f" — WARNING: {warning}" if warning else ""
    return (
        f"{run['env']} seed {run['seed']}, {run['features']} features, {run['algo']}, N = {run['demos']}: "
        f"EVD train {metrics['evd_train']:.3f}, transfer {metrics['evd_transfer']:.3f} "
        f"(mean of {len(metrics['evd_transfer_all'])}), correlation {metrics['reward_correlation']:.3f}; "
        f"fit {metrics['seconds']:.1f} s{flag}\n"
        f"-> {out}/metrics.json, {out}/model, picture {out}/reward.png"
    )


def _report_complete(out: Path) -> int:
    """A rerun of a complete run: its summary again, without training (``--overwrite`` retrains)."""
    path = out / "metrics.json"
    metrics = read_json(path, what="deepirl metrics record", hint="; pass --overwrite to train again")
    try:
        text = summary_text(metrics, out)
    except (KeyError, TypeError, ValueError) as error:
        raise InputError(f"{path} lacks {error} of a complete run; pass --overwrite to train again") from None
    print(f"deepirl train: {out} already holds this run, complete; not training again (--overwrite retrains)", file=sys.stderr)
    print(text)
    return 0


def _run_train(args: argparse.Namespace) -> int:
    from .figures import save_figure
    from .metrics import held_out_log_likelihood, score_reward
    from .saved import predict, save_model
    from .sampling import demonstration_key, sample_expert_demonstrations

    started = time.perf_counter()
    config, world = _build_world(args)
    features = world.features(args.features)  # an unknown kind fails here, before any work
    configs = _algorithm_configs(args)
    run_config = _run_config(args, config, configs)
    _check_out_is_directory(args)
    state = prepare_run_directory(args.out, run_config, overwrite=args.overwrite)
    if state == "complete":
        return _report_complete(args.out)
    resume = _resume_note(args.out, run_config) if state == "unfinished" else None  # may refuse: before printing
    for line in _config_lines(run_config):
        print(f"deepirl train: {line}", file=sys.stderr)
    if resume is not None:
        print(resume, file=sys.stderr)
    out = _output_directory(args)
    _write_manifest(out, run_config)

    with reported_warnings() as warning_lines:
        demos = sample_expert_demonstrations(world, args.demos, key=demonstration_key(args.seed), expert=args.expert)
        fit_started = time.perf_counter()
        model, fit_summary = _fit(args, configs, world, demos)
        seconds = time.perf_counter() - fit_started
        learned = predict(model, features)
        train_scores = score_reward(world.mdp, world.true_reward, learned).as_dict()
        seeds, transfer = _transfer_scores(model, config, args.seed, args.features)
        log_likelihood = float(held_out_log_likelihood(world.mdp, learned, demos))
        log_likelihood_mean = float(held_out_log_likelihood(world.mdp, learned, demos, mean=True))
    convergence = convergence_warning(args.algo, model, fit_summary)
    evd_transfer_all = [score["evd"] for score in transfer]
    metrics = {
        "evd_train": train_scores["evd"],
        "evd_transfer": float(np.mean(evd_transfer_all)),
        "evd_transfer_all": evd_transfer_all,
        "log_likelihood": log_likelihood,
        "log_likelihood_mean": log_likelihood_mean,
        "reward_correlation": train_scores["correlation"],
        "seconds": seconds,
        "train_scores": train_scores,
        "transfer_seeds": list(seeds),
        "transfer_scores": transfer,
        "fit": fit_summary,
        "converged": convergence is None,
        "convergence": convergence,
        "warnings": warning_lines,
        "config": run_config,
    }
    save_model(model, out / "model", metadata=run_config)
    save_world_arrays(world, out / "world.npz")
    from .saved import atomic_write

    demo_arrays = {"states": np.asarray(demos.states), "actions": np.asarray(demos.actions), "mask": np.asarray(demos.mask)}
    atomic_write(out / "demos.npz", lambda file: np.savez(file, **demo_arrays))
    title = f"{args.env} seed {args.seed}, {args.features}, {args.algo}, N = {args.demos}: EVD {metrics['evd_train']:.3f}"
    save_figure(_reward_figure(world, learned, title), out / "reward.png")
    metrics["seconds_total"] = time.perf_counter() - started
    _write_metrics(out / "metrics.json", metrics)  # last: its presence marks the run complete
    print(summary_text(metrics, out))
    return 0


# --- deepirl predict / evaluate ----------------------------------------------------------------------


def _add_predict_command(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "predict",
        help="apply a saved model to a feature file",
        description=(
            "Apply a saved model to features ([H, W, D] or [S, D]) from F.npy, the only array of F.npz, or "
            "array KEY of F.npz:KEY; write the reward R.npy ([H, W] or [S]). Features must be finite real "
            "numbers of the model's depth D; integer or boolean features are converted to the model's float "
            "dtype, with a note on stderr."
        ),
    )
    parser.add_argument("--model", required=True, type=Path, help="a saved model directory (DIR/model of train)")
    parser.add_argument(
        "--features", required=True, metavar="F.npy|F.npz[:KEY]",
        help="a feature array [H, W, D] or [S, D]: an .npy file, an .npz with one array, or KEY of an .npz "
        "(e.g. DIR/world.npz:features_continuous)",
    )
    parser.add_argument("--out", required=True, type=Path, help="the .npy file to write (exactly this name)")
    parser.set_defaults(run=_run_predict)


def _run_predict(args: argparse.Namespace) -> int:
    from .saved import load_model, predict

    model = load_model(args.model)
    reward = predict(model, load_array(args.features), name=args.features)
    replaced = _save_array(args.out, reward)
    print(f"reward {tuple(reward.shape)} in [{reward.min():.4g}, {reward.max():.4g}] -> {args.out}{_replaced(replaced)}")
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


def _run_evaluate(args: argparse.Namespace) -> int:
    from .metrics import score_reward
    from .saved import load_model, predict, read_model_info

    model = load_model(args.model)
    metadata = read_model_info(args.model).get("metadata")
    metadata = metadata if isinstance(metadata, dict) else {}  # models saved from Python may carry anything
    config, world = _build_world(args)
    kind = _evaluation_kind(args, metadata, world)
    learned = predict(model, world.features(kind), name=f"{args.env} seed {args.seed} {kind!r} features")
    scores = score_reward(world.mdp, world.true_reward, learned).as_dict()
    replaced = ""
    if args.out is not None:
        record = {"model": str(args.model), "env": args.env, "seed": args.seed, "world": dataclasses.asdict(config)}
        replaced = _replaced(args.out.exists())
        _write_metrics(args.out, {**scores, "features": kind, **record})
    saved = f" -> {args.out}{replaced}" if args.out is not None else ""
    print(
        f"{args.env} seed {args.seed} ({world.height}x{world.width}): EVD {scores['evd']:.4f} "
        f"(soft {scores['evd_soft']:.4f}), misprediction {scores['misprediction']:.4f} "
        f"(soft {scores['misprediction_soft']:.4f}), correlation {scores['correlation']:.4f}{saved}"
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
        with reported_warnings():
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
