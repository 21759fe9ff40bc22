"""What several commands parse: the parser class and :class:`UsageError`, the world options, ``--out``
and ``--cpu-threads``.

A world option (``--size``, ``--colours`` …) exists for every field of a registered benchmark's
config; each applies only to the benchmarks that have it (another is a :class:`UsageError`).

Every command takes ``--cpu-threads auto|all|K``: the size of XLA's CPU thread pool
(:mod:`deepirl.runtime`); ``auto`` gives DeepIRL training on maps up to 256×256 one thread, where
it is faster, and leaves JAX's default elsewhere.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import types
import typing
from pathlib import Path
from typing import Any

from .. import runtime
from ..errors import InputError


class UsageError(Exception):
    """A mistake in the command line or its values; reported in one line."""


class Parser(argparse.ArgumentParser):
    def error(self, message: str) -> typing.NoReturn:  # argparse would print the usage too
        raise UsageError(f"{self.prog}: {message}")


# --- the world options -----------------------------------------------------------------------------


def _option_type(hint: Any) -> Any:
    """The scalar type of a config field's annotation (``int | None`` -> ``int``)."""
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        hint = next(arg for arg in typing.get_args(hint) if arg is not type(None))
    return hint


def _world_options() -> dict[str, tuple[Any, dict[str, Any]]]:
    """Every config field of every registered benchmark: ``{field: (type, {benchmark: default})}``."""
    from ..paper.benchmarks import get_benchmark, registered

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


def world_option_flags() -> dict[str, str]:
    """``{dest: --flag}`` of the world options (:func:`add_world_options`)."""
    return {field: _flag(field) for field in _world_options()}


def add_world_options(parser: argparse.ArgumentParser) -> None:
    """``--size``, ``--colours`` …: one option per config field of any registered benchmark."""
    for field, (kind, defaults) in _world_options().items():
        where = ", ".join(f"{env} default {value}" for env, value in defaults.items())
        if kind is bool:
            parser.add_argument(_flag(field), dest=field, action=argparse.BooleanOptionalAction, default=None, help=where)
        else:
            parser.add_argument(_flag(field), dest=field, type=kind, default=None, metavar=kind.__name__.upper(), help=where)


def add_world_arguments(parser: argparse.ArgumentParser, *, feature_help: str, features_required: bool,
                        seed_help: str = "world seed (a non-negative integer)") -> None:
    """``--env``, ``--seed``, ``--features`` and the world options (train and evaluate). ``--env`` and
    ``--seed`` (and ``--features`` where ``features_required``) are required of benchmark runs, which
    :func:`require_world_arguments` checks: the same commands also take ``--data`` instead."""
    from ..paper.benchmarks import registered

    parser.add_argument("--env", default=None, choices=registered(), help="the benchmark (required without --data)")
    parser.add_argument("--seed", default=None, type=int, help=seed_help)
    parser.add_argument("--features", default=None, metavar="KIND", help=feature_help)
    parser.set_defaults(features_required=features_required)
    add_world_options(parser)


def require_world_arguments(args: argparse.Namespace, *also: str) -> None:
    """A benchmark run's required options (``--env``, ``--seed``, ``--features`` where required, and
    ``also``, by dest): the usage error argparse gives for missing ones."""
    dests = ["env", "seed", *(["features"] if args.features_required else []), *also]
    missing = [f"--{dest.replace('_', '-')}" for dest in dests if getattr(args, dest, None) is None]
    if missing:
        raise UsageError(f"deepirl {args.command}: the following arguments are required: {', '.join(missing)}")


def _world_overrides(args: argparse.Namespace) -> dict[str, Any]:
    """The world options given on the command line; one that the chosen benchmark lacks is an error."""
    from ..paper.benchmarks import get_benchmark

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


def build_world(args: argparse.Namespace) -> tuple[Any, Any]:
    """The benchmark config and world of ``--env``, ``--seed`` and the world options."""
    from ..paper.benchmarks import make, world_config

    config = world_config(args.env, **_world_overrides(args))
    return config, make(args.env, seed=args.seed, **dataclasses.asdict(config))


# --- --out -----------------------------------------------------------------------------------------


def check_out_is_directory(args: argparse.Namespace) -> None:
    if args.out.exists() and not args.out.is_dir():
        raise UsageError(f"deepirl {args.command}: --out {args.out} exists and is not a directory")


def output_directory(args: argparse.Namespace) -> Path:
    check_out_is_directory(args)
    args.out.mkdir(parents=True, exist_ok=True)
    return args.out


# --- --cpu-threads ---------------------------------------------------------------------------------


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


def add_cpu_threads_option(command: argparse.ArgumentParser) -> None:
    """``--cpu-threads auto|all|K``, which every command takes."""
    command.add_argument(
        "--cpu-threads", type=_cpu_threads, default="auto", metavar="auto|all|K",
        help="threads XLA computes with on the CPU: auto (default) uses one for DeepIRL training "
        "on maps up to 256x256, where it is faster, and JAX's default (one per core) otherwise; "
        "all: one per core; K: K threads",
    )


def _problem_states(args: argparse.Namespace) -> int | None:
    """States of the command's largest map where the arguments tell it before any computation."""
    size = getattr(args, "size", None)
    if size is not None:
        return int(size) ** 2
    return None  # the benchmarks' default, 32×32


def _spreads_over_devices(args: argparse.Namespace) -> bool:
    """Whether ``train --data`` spreads its steps over several devices or processes (``--devices``,
    ``--distributed`` or $DEEPIRL_DISTRIBUTED). One thread would then be wrong twice: it pins XLA's
    worker threads, which run the devices' programs, to one core, and it starts JAX's backend, after
    which ``jax.distributed.initialize`` is refused."""
    from ..navigation.devices import DISTRIBUTED_ENV

    distributed = getattr(args, "distributed", None) is not None or bool(os.environ.get(DISTRIBUTED_ENV))
    return distributed or getattr(args, "devices", None) not in (None, 1)


def _automatic_cpu_threads(args: argparse.Namespace) -> int | None:
    """``--cpu-threads auto``: a thread count, or None for JAX's default (one per core)."""
    # A method's registry entry says whether its training is one long loop of small kernels, where
    # one thread is faster (DeepIRL); the baselines' fits run larger kernels, which one thread slows.
    if args.command != "train":
        return None
    if getattr(args, "data", None) is not None and _spreads_over_devices(args):
        return None
    from ..methods import get_method

    if not get_method(args.algo).single_thread_training:
        return None
    return runtime.automatic_threads(_problem_states(args))


def configure_cpu_threads(args: argparse.Namespace) -> None:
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


def select_grid(pairs: list[tuple[str, list[Any]]]) -> dict[str, list[Any]]:
    """``--select FIELD=V1,V2`` (repeatable) as ``{field: values}``; a field given twice is a :class:`UsageError`."""
    grid: dict[str, list[Any]] = {}
    for field, values in pairs:
        if field in grid:
            raise UsageError(f"deepirl train: --select {field} given twice")
        grid[field] = values
    return grid
