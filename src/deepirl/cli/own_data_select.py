"""``deepirl train --data DIR --select FIELD=V1,V2 [--folds K]``: the network's settings chosen from the paths.

With ``--select`` the run first chooses among the candidates (every combination of the ``--select``
values, NavigationConfig fields; ``lr`` is ``learning_rate``) by K-fold held-out NLL per move on the
training part of the data (:func:`deepirl.navigation.fit_selection.select_navigation`) — everything but
``--val`` or the ``--val-fraction`` maps, which stay unseen until the chosen setting's own early
stopping; each fold's fit early-stops on ``--val-fraction`` of its own training folds (with
``--val-fraction 0`` it trains ``--epochs``, as the run does) — prints the table on stderr, records every finished
(candidate, fold) in ``RUN/selection.json`` (an interrupted selection resumes from it), and then
trains the chosen setting as a run without ``--select`` would. ``metrics.json`` gets ``selection``:
the table and the choice. ``--folds`` without ``--select`` is a usage error.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
from typing import Any

from ..storage import json_ready
from .arguments import UsageError, select_grid

#: The selection's record in RUN (``--overwrite`` deletes it with the run's other files).
SELECTION_FILE = "selection.json"
#: ``--folds``' default.
DEFAULT_FOLDS = 4


def selection_settings(args: argparse.Namespace, config: Any) -> dict[str, Any] | None:
    """``{"folds": K, "grid": {field: values}}`` of ``--select`` / ``--folds``, every value checked against
    ``config`` before the data is loaded (what run.json records as ``select``); None without ``--select``."""
    from ..navigation.fit_selection import navigation_grid

    if not args.select:
        if args.folds is not None:
            raise UsageError("deepirl train: --folds applies to --select; give --select FIELD=V1,V2,... too")
        return None
    grid = select_grid(args.select)
    folds = DEFAULT_FOLDS if args.folds is None else args.folds
    if folds < 2:
        raise UsageError(f"deepirl train: --folds must be at least 2, got {folds}")
    return json_ready({"folds": folds, "grid": navigation_grid(config, grid)})


def choose_settings(args: argparse.Namespace, train: Any, config: Any,
                    settings: dict[str, Any] | None) -> tuple[Any, dict[str, Any] | None]:
    """``(config to train, metrics' selection)``: ``config`` and None without ``--select``; else the
    selection on ``train`` (RUN/selection.json), its table printed on stderr, and the chosen config."""
    from ..navigation.fit_selection import select_navigation

    if settings is None:
        return config, None
    folds = settings["folds"]
    inner = args.val_fraction
    print(f"deepirl train: select: {_count(settings['grid'])} candidates x {folds} folds on {train.summary()}; each fit "
          + (f"early-stops on {inner:g} of its training folds" if inner > 0 else f"trains {config.epochs} epochs"),
          file=sys.stderr)
    selection = select_navigation(
        train, config, settings["grid"], folds=folds, seed=config.seed, val_fraction=inner,
        progress=lambda line: print(f"deepirl train: select: {line}", file=sys.stderr, flush=True),
        record_path=args.out / SELECTION_FILE, devices=getattr(args, "devices", None),
    )
    for line in selection_table(selection):
        print(line, file=sys.stderr)
    record = {**selection.as_dict(), "navigation": dataclasses.asdict(selection.config)}
    return selection.config, record


def _count(grid: dict[str, list[Any]]) -> int:
    return math.prod(len(values) for values in grid.values())


def _show(value: Any) -> str:
    if isinstance(value, (list, tuple)):
        return ":".join(map(str, value))
    return f"{value:g}" if isinstance(value, float) else str(value)


def _number(value: Any) -> str:
    return "inf" if value is None or not math.isfinite(value) else f"{value:.4f}"


def selection_table(selection: Any) -> list[str]:
    """The selection's table, one line per candidate (the chosen one starred), and the choice."""
    by = "whole maps" if selection.fold_by == "maps" else "paths (fewer maps with paths than folds: a map's paths may lie in several)"
    lines = [f"deepirl train: select: held-out NLL per move, {selection.folds} folds of {by}, seed {selection.seed}"]
    names = [" ".join(f"{k}={_show(v)}" for k, v in row["candidate"].items()) for row in selection.table]
    width = max(12, *map(len, names))
    folds = "".join(f"{f'fold {k}':>9}" for k in range(1, selection.folds + 1))
    lines.append(f"    {'candidate':<{width}}{folds}{'mean':>9}{'s.e.':>8}{'constant':>10}")
    best = _key(selection.best)
    for name, row in zip(names, selection.table):
        mark = "*" if _key(row["candidate"]) == best else " "
        cells = "".join(f"{_number(v):>9}" for v in row["fold_nll"])
        stderr = "n/a" if row["stderr"] is None or not math.isfinite(row["stderr"]) else f"{row['stderr']:.4f}"
        lines.append(f"  {mark} {name:<{width}}{cells}{_number(row['mean']):>9}{stderr:>8}{_number(row['constant_mean']):>10}")
    chosen = " ".join(f"{k}={_show(v)}" for k, v in selection.best.items())
    lines.append(f"deepirl train: selected {chosen} (least mean held-out NLL per move); training it as usual")
    return lines


def _key(value: Any) -> str:
    return json.dumps(json_ready(value), sort_keys=True)
