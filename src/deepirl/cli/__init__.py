"""The ``deepirl`` command. Subcommands register themselves in :data:`COMMANDS`.

One module per command, each with its ``add_parser(subparsers)`` and its user documentation:
:mod:`.world` (``deepirl world``: one benchmark world's files), :mod:`.train` (``deepirl train``:
build a world, sample demonstrations, fit, score on the training and transfer worlds, save),
:mod:`.predict` (``deepirl predict``: a saved model applied to a feature file), :mod:`.evaluate`
(``deepirl evaluate``: a saved model scored on a benchmark world), :mod:`.reproduce`
(``deepirl reproduce``: the paper's experiments, :mod:`deepirl.paper.reproduce`), :mod:`.town` (``deepirl
town``: the example dataset of own maps and paths) and :mod:`.forecast` (``deepirl forecast``: a
cost model's forecast from a start to a goal); :mod:`.own_data` holds ``train --data`` and
:mod:`.cost_model` the ``--data``/``--map`` modes of evaluate and predict. What several commands
share: :mod:`.arguments` (the parser, the world options, ``--out`` and ``--cpu-threads``),
:mod:`.files` (reading and writing user files), :mod:`.run_directory` (a train run's ``run.json``
and ``--overwrite``, and the record comparison ``deepirl world`` uses too) and :mod:`.reporting`
(warnings).

Every command takes ``--cpu-threads auto|all|K``: the size of XLA's CPU thread pool
(:mod:`deepirl.runtime`, :mod:`.arguments`).

Errors a user can cause print one line to stderr and exit non-zero, without a traceback; every
file read goes through :func:`load_array` or :func:`read_json`, which turn NumPy's, zipfile's and
JSON's errors for a damaged or foreign file into such a line. Each distinct deepirl warning is
printed once (:func:`reported_warnings`).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from typing import Any

from ..errors import DeepIRLError
from . import evaluate, forecast, predict, reproduce, town, train, world
from .arguments import Parser, UsageError, add_cpu_threads_option, configure_cpu_threads
from .reporting import reported_warnings

__all__ = ["main", "build_parser", "COMMANDS", "UsageError"]


#: Subcommands: name -> function adding its parser to the subparsers.
COMMANDS: dict[str, Callable[[Any], None]] = {
    "world": world.add_parser,
    "train": train.add_parser,
    "predict": predict.add_parser,
    "evaluate": evaluate.add_parser,
    "reproduce": reproduce.add_parser,
    "town": town.add_parser,
    "forecast": forecast.add_parser,
}


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(prog="deepirl", description=(
        "Maximum Entropy Deep Inverse Reinforcement Learning in JAX: learn a cost map from your own maps and "
        "demonstrated paths (town writes an example; train --data, evaluate --data, predict --map, forecast), or a "
        "reward on the paper's benchmark worlds (world, train --env, evaluate, predict, reproduce)."))
    subparsers = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for add in COMMANDS.values():
        add(subparsers)
    for command in subparsers.choices.values():
        add_cpu_threads_option(command)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``deepirl`` command; returns the exit status (0 on success)."""
    try:
        args = build_parser().parse_args(argv)
        configure_cpu_threads(args)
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
