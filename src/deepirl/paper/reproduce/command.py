"""``deepirl reproduce PRESET ... | all --out DIR [--quick] [--executor local|ray] [--workers K]``.

:func:`add_parser` adds the subcommand to ``deepirl``'s subparsers; :func:`main` runs it alone.
Errors a user can cause (an unknown preset, a directory of another profile or a damaged manifest,
a stored result of other settings) raise :class:`~deepirl.errors.InputError` (a ``ValueError``)
with a message naming the file and what is wrong, before any cell runs. Progress goes to stderr
while the sweep runs: a bar on a terminal, a line per finished cell elsewhere
(:class:`~deepirl.paper.reproduce.executors.Progress`). An interrupt exits with status 130 and says what
is stored; a rerun resumes.
"""

from __future__ import annotations

import argparse
import sys
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from .executors import EXECUTORS, LocalExecutor, RayExecutor, SweepInterrupted, run_sweep
from .presets import FULL, PRESETS, QUICK, check_methods, get_preset, preset_cells
from .report import write_report
from .store import CORRUPT_SUFFIX, ResultStore
from ...errors import DeepIRLError, InputError

__all__ = ["add_parser", "run", "main", "build_parser"]

DESCRIPTION = (
    "Run the paper's experiments as a resumable sweep: every (method, setting, N, run) cell is written to "
    "DIR/cells/ as soon as it finishes, a rerun skips finished cells and retries failed ones; then write "
    "DIR/results.csv (and .parquet), one PNG per figure and DIR/report.md. Presets: "
    + ", ".join(PRESETS) + "; all runs every one."
)


def _configure(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    parser.add_argument("presets", nargs="+", metavar="PRESET", help=f"{', '.join(PRESETS)} or all")
    parser.add_argument("--out", required=True, type=Path, help="the sweep directory (created if missing)")
    parser.add_argument("--quick", action="store_true", help="a first look in minutes: fewer runs, N and colours, 16x16 worlds (the report lists every change)")
    parser.add_argument("--methods", nargs="+", default=None, metavar="METHOD", help="compute only these methods' cells (default: every method of the presets)")
    parser.add_argument("--executor", choices=EXECUTORS, default="local", help="local (default): this machine, one cell after another in each worker; ray: Ray tasks")
    parser.add_argument("--workers", type=int, default=None, help="local: K worker processes, each pinned to a core of its own where there are K (default 1: this process); ray: at most K cells at once (default: one per CPU)")
    parser.add_argument("--address", default=None, help="ray: a running cluster's address (default: start a local Ray instance)")
    parser.set_defaults(run=run)
    return parser


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add ``reproduce`` to a ``deepirl`` subparsers object (``parser.add_subparsers()``)."""
    parser = subparsers.add_parser(
        "reproduce", help="run the paper's experiments as a resumable sweep and write the report", description=DESCRIPTION,
    )
    return _configure(parser)


def build_parser() -> argparse.ArgumentParser:
    return _configure(argparse.ArgumentParser(prog="deepirl reproduce", description=DESCRIPTION))


def _preset_names(requested: Sequence[str]) -> list[str]:
    names = list(PRESETS) if "all" in requested else list(dict.fromkeys(requested))
    for name in names:
        get_preset(name)  # an unknown name raises, listing the presets
    return names


def _executor(args: argparse.Namespace) -> Any:
    if args.workers is not None and args.workers < 1:
        raise InputError(f"--workers must be a positive integer, got {args.workers}")
    if args.executor == "local":
        if args.address is not None:
            raise InputError("--address applies to --executor ray only")
        return LocalExecutor(workers=args.workers or 1)
    return RayExecutor(address=args.address, workers=args.workers)


def run(args: argparse.Namespace) -> int:
    """Run the sweep of ``args`` (from :func:`add_parser`); 0 if every cell finished, 1 if any failed."""
    names = _preset_names(args.presets)
    if args.methods is not None:
        check_methods(args.methods)
    profile = QUICK if args.quick else FULL
    executor = _executor(args)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        cells = preset_cells(names, profile, None if args.methods is None else tuple(args.methods))
    notes = list(dict.fromkeys(str(w.message) for w in caught))
    for note in notes:
        print(f"deepirl reproduce: note: {note}", file=sys.stderr)
    store = ResultStore.open(args.out, profile, names)
    try:
        outcome = run_sweep(cells, store, executor)
        # The report lists the damaged cell files found, here and while it reads the store.
        report = write_report(store, profile, notes=[f"Damaged cell file: {entry}" for entry in store.set_aside])
    except KeyboardInterrupt as interrupt:
        # One line, not a traceback: an interrupt is a way to stop a sweep, and every cell finished
        # before it is already on disk (run_sweep stores each result as it arrives).
        stored = f"{store.root / 'cells'} keeps every finished cell"
        if isinstance(interrupt, SweepInterrupted):
            done = interrupt.outcome
            stored = (f"{len(done.computed)} cells computed and {len(done.failed)} failed in this run are stored "
                      f"in {store.root / 'cells'}")
        print(f"deepirl reproduce: interrupted; {stored}: rerun the same command to compute the rest", file=sys.stderr)
        return 130  # the shell's status for SIGINT
    for cell, error in outcome.failed:
        print(f"deepirl reproduce: cell {cell.id} failed: {error}", file=sys.stderr)
    damaged = f", {len(store.set_aside)} damaged cell files set aside (*{CORRUPT_SUFFIX})" if store.set_aside else ""
    print(
        f"{len(cells)} cells ({', '.join(names)}, {profile.name} profile): {len(outcome.skipped)} already done, "
        f"{len(outcome.computed)} computed, {len(outcome.failed)} failed{damaged} -> {report}"
    )
    return 1 if outcome.failed else 0


def main(argv: Sequence[str] | None = None) -> int:
    """``deepirl reproduce`` on its own: parse ``argv``, run, report errors in one line."""
    try:
        return run(build_parser().parse_args(argv))
    except DeepIRLError as error:  # bad input; anything else is a bug and keeps its traceback
        print(f"deepirl reproduce: error: {error}", file=sys.stderr)
        return 1
    except OSError as error:  # a file the store does not wrap (the report's, say), as `deepirl` reports it
        where = f": {error.filename}" if error.filename else ""
        print(f"deepirl reproduce: error: {error.strerror or error}{where}", file=sys.stderr)
        return 1
