"""Choosing the navigation model's settings from the demonstrated paths alone: K-fold held-out NLL per move.

A user's own data has no true cost, so a setting (learning rate, weight decay, network size,
discount …) is judged by how likely the demonstrated paths it did not see are under the cost it
learned. :func:`select_navigation` takes a grid ``{field: [v1, v2, …]}`` of
:class:`~deepirl.navigation.config.NavigationConfig` fields; every combination is a candidate.

**Folds.** The paths are dealt into K folds of whole paths (:func:`navigation_folds`): when at least
K maps have paths, by *map* — a map's paths all lie in one fold, so a fold's score is that of new
maps, as ``deepirl train --data``'s held-out maps are; otherwise by *path* — paths of one map may lie
in different folds, so the score is that of new paths on maps the fit has seen (the features, never
the held-out paths), which flatters every candidate alike. The deal is drawn with
``numpy.random.default_rng(seed)``; every candidate sees the same folds.

**Early stopping never sees the score fold.** A cell (candidate, fold) fits on the other K - 1
folds. Of those, ``val_fraction`` is held out again for the fit's early stopping and its choice of
epoch, by the rule ``deepirl train --data`` holds out its own (:meth:`Dataset.hold_out
<deepirl.navigation.data.Dataset.hold_out>`: whole maps when enough maps have paths, else paths),
so the procedure scored is the one that will train the chosen setting. ``val_fraction=0`` fits
``epochs`` epochs and keeps the last, as ``deepirl train --data --val-fraction 0`` does. Either way
the score fold reaches neither the fit nor its early stopping; it is read once, by
:func:`~deepirl.navigation.likelihood.negative_log_likelihood`, after the fit. Fitting the K - 1 folds without a hold-out and early-stopping on the score fold would
choose the epoch by the very paths that score it: an optimistic score, and one that favours
settings which overfit fast.

**The score.** A candidate's score is its NLL per move over all held-out moves: the folds' NLLs per
move averaged with their moves as weights. Its standard error is that of the weighted mean,
``sqrt(K / (K - 1) * sum_i w_i^2 (x_i - mean)^2)`` with ``w_i`` the folds' shares of the moves (for
equal folds, ``std / sqrt(K)``). The least mean wins; ties go to the first candidate. Beside each
fold stands the best constant cost of that fold's fit (fitted on its training paths), scored on the
same held-out paths: the yardstick of every report. A fit whose solves diverge (``discount`` 1 and
too low a cost) scores infinity; if every candidate does, nothing can be chosen (an error).

**Resuming.** With ``record_path`` every finished cell is written there atomically; a rerun with
the same data, grid, folds, seed, ``val_fraction`` and base config takes the cells stored there and
fits only the others. A record of another selection is refused, naming what differs, unless
``overwrite``.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import time
import warnings
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import DivergedError, InputError
from ..storage import json_ready, write_json
from ..validation import check_int, check_real
from .fit_checkpoints import dataset_digest
from .data import Dataset

__all__ = ["NavigationSelection", "navigation_grid", "navigation_candidates", "navigation_folds", "select_navigation",
           "SELECTION_FORMAT", "FIELD_ALIASES"]

SELECTION_FORMAT = "deepirl-navigation-selection"
#: Other names a grid may use for a field: the ``deepirl train --data`` option names.
FIELD_ALIASES = {"lr": "learning_rate"}
#: Fields a grid may not vary: the paths were checked under the data's connectivity.
_FIXED = {"connectivity": "the paths were checked under the data's connectivity; load them under the other one instead"}


@dataclasses.dataclass(frozen=True)
class NavigationSelection:
    """What :func:`select_navigation` measured.

    ``best``: the winning candidate's fields; ``config``: the base config with them; ``table``: per
    candidate (in grid order) its fields, each fold's held-out NLL per move and moves, the mean and
    standard error, the constant cost's NLL per fold and its mean, the best epochs and seconds;
    ``fold_by``: ``"maps"`` or ``"paths"``; ``folds`` / ``seed`` / ``val_fraction``: how the folds and
    the fits' hold-outs were drawn.
    """

    best: dict[str, Any]
    config: Any
    table: list[dict[str, Any]]
    folds: int
    fold_by: str
    seed: int
    val_fraction: float
    fold_moves: list[int]

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready: what ``metrics.json`` records under ``selection``."""
        return json_ready({"best": dict(self.best), "folds": self.folds, "fold_by": self.fold_by, "seed": self.seed,
                           "val_fraction": self.val_fraction, "fold_moves": list(self.fold_moves), "table": list(self.table)})


# --- candidates -------------------------------------------------------------------------------------------


def _field_name(name: Any, fields: Sequence[str]) -> str:
    if not isinstance(name, str):
        raise InputError(f"select: a field name must be text, got {name!r}")
    field = FIELD_ALIASES.get(name, name.replace("-", "_"))
    if field in _FIXED:
        raise InputError(f"select: {name} cannot be selected: {_FIXED[field]}")
    if field not in fields:
        raise InputError(f"select: {name!r} is not a NavigationConfig field (fields: {', '.join(fields)}; "
                         f"{', '.join(f'{a} = {f}' for a, f in FIELD_ALIASES.items())})")
    return field


def _value(field: str, value: Any) -> Any:
    if isinstance(value, list):
        value = tuple(value)
    if field == "hidden" and isinstance(value, (int, np.integer)) and not isinstance(value, bool):
        value = (int(value),)  # hidden=64: one hidden layer
    return value


def navigation_grid(base_config: Any, grid: Mapping[str, Sequence[Any]]) -> dict[str, list[Any]]:
    """``grid`` by NavigationConfig field name (``lr`` is ``learning_rate``), each value as the config
    takes it (a list as a tuple, one int for ``hidden`` as one layer) and checked by it: an unknown
    field or a refused value is an :class:`~deepirl.InputError` naming both."""
    from .config import NavigationConfig

    if not isinstance(base_config, NavigationConfig):
        raise InputError(f"base_config must be a NavigationConfig, got {type(base_config).__name__}")
    if not isinstance(grid, Mapping) or not grid:
        raise InputError("select: the grid must map at least one NavigationConfig field to its candidate values")
    fields = [f.name for f in dataclasses.fields(NavigationConfig)]
    values: dict[str, list[Any]] = {}
    for name, given in grid.items():
        field = _field_name(name, fields)
        if field in values:
            raise InputError(f"select: {field} given twice (as {name!r} too)")
        if isinstance(given, (str, bytes)) or not isinstance(given, Sequence):
            raise InputError(f"select: the candidate values of {name} must be a list, got {given!r}")
        if not given:
            raise InputError(f"select: no candidate values for {name}")
        values[field] = []
        for value in given:
            value = _value(field, value)
            try:
                dataclasses.replace(base_config, **{field: value})
            except (InputError, TypeError, ValueError) as error:
                raise InputError(f"select: {name}={value!r} is refused: {error}") from None
            values[field].append(value)
    return values


def navigation_candidates(base_config: Any, grid: Mapping[str, Sequence[Any]]) -> list[dict[str, Any]]:
    """Every combination of ``grid`` (``{field: [v1, v2, …]}``, the first field varying slowest) as
    field dicts, each checked by the config: an unknown field or a value the config refuses is an
    :class:`~deepirl.InputError` naming both. ``lr`` is ``learning_rate``; a single int for ``hidden``
    is one layer."""
    from ..selection import candidate_grid

    return candidate_grid(navigation_grid(base_config, grid))


# --- folds ---------------------------------------------------------------------------------------------------


def _with_paths(dataset: Dataset, paths: Sequence[Any]) -> Dataset:
    """The dataset of ``paths`` and the maps they lie on (in the dataset's order)."""
    used = {path.map for path in paths}
    return Dataset(maps={name: features for name, features in dataset.maps.items() if name in used},
                   paths=tuple(paths), channels=dataset.channels, connectivity=dataset.connectivity,
                   repairs=dict(dataset.repairs))


def navigation_folds(dataset: Dataset, folds: int, seed: int = 0) -> tuple[str, list[tuple[Dataset, Dataset]]]:
    """``(fold_by, [(training folds, held-out fold), …])``: K folds of whole paths, each held out once.

    ``fold_by`` is ``"maps"`` when at least ``folds`` maps have paths — the maps are shuffled by
    ``seed`` and dealt into K groups whose counts differ by at most one, each map with all its paths —
    and ``"paths"`` otherwise: the paths are shuffled and dealt so. Maps without paths are in no fold.
    """
    folds = check_int("folds", folds, 2)
    if not isinstance(dataset, Dataset):
        raise InputError(f"dataset must be a navigation Dataset, got {type(dataset).__name__}")
    rng = np.random.default_rng(seed)
    names = [name for name in dataset.maps if dataset.paths_on(name)]
    if len(names) >= folds:
        groups = np.array_split(rng.permutation(len(names)), folds)
        splits = []
        for group in groups:
            held = set(group.tolist())
            splits.append((dataset.select_maps([n for i, n in enumerate(names) if i not in held]),
                           dataset.select_maps([n for i, n in enumerate(names) if i in held])))
        return "maps", splits
    paths = list(dataset.paths)
    if len(paths) < folds:
        raise InputError(f"{folds} folds need at least {folds} paths (whole paths are held out); the data has {len(paths)}")
    splits = []
    for group in np.array_split(rng.permutation(len(paths)), folds):
        held = set(group.tolist())
        splits.append((_with_paths(dataset, [p for i, p in enumerate(paths) if i not in held]),
                       _with_paths(dataset, [p for i, p in enumerate(paths) if i in held])))
    return "paths", splits


def _hold_out(train: Dataset, val_fraction: float, seed: int, fold: int) -> tuple[Dataset, Dataset | None, str | None]:
    """``(fit data, early-stopping data, "maps" | "paths" | None)`` from the training folds alone, by the
    rule ``deepirl train --data`` holds out its own (:meth:`~deepirl.navigation.data.Dataset.hold_out`)."""
    try:
        fit, val, unit = train.hold_out(val_fraction, seed)
    except InputError as error:
        raise InputError(f"fold {fold}'s training folds ({train.summary()}): {error}; use fewer folds or "
                         "val_fraction 0 (--val-fraction 0)") from None
    return (fit, None, None) if unit == "none" else (fit, val, unit)


# --- the record ----------------------------------------------------------------------------------------------


def _read_cells(path: Path, identity: dict[str, Any], overwrite: bool) -> dict[str, dict[str, Any]]:
    """The finished cells stored at ``path`` by the same selection; another selection's record is refused."""
    if not path.exists() or overwrite:
        return {}
    try:
        record = json.loads(path.read_text())
    except (OSError, ValueError) as error:
        raise InputError(f"{path}: not a readable selection record ({error}); delete it to select again") from None
    if not isinstance(record, dict) or record.get("format") != SELECTION_FORMAT or not isinstance(record.get("identity"), dict):
        raise InputError(f"{path} is not a deepirl navigation selection record; delete it or choose another place")
    earlier = record["identity"]
    differences = [key for key in [*identity, *(k for k in earlier if k not in identity)] if earlier.get(key) != identity.get(key)]
    if differences:
        shown = "; ".join(f"{key}: {_brief(earlier.get(key))} there, {_brief(identity.get(key))} here" for key in differences[:3])
        raise InputError(f"{path} holds another selection ({shown}); delete it or overwrite it to select again")
    cells = record.get("cells")
    return dict(cells) if isinstance(cells, dict) else {}


def _brief(value: Any) -> str:
    text = value if isinstance(value, str) and len(value) <= 20 else json.dumps(value, sort_keys=True)
    if isinstance(value, str) and len(value) > 20:  # a digest
        text = value[:12] + "…"
    return text if len(text) <= 80 else text[:77] + "…"


# --- the selection -------------------------------------------------------------------------------------------


def _describe(candidate: Mapping[str, Any]) -> str:
    def show(value: Any) -> str:
        return ":".join(map(str, value)) if isinstance(value, (tuple, list)) else str(value)

    return " ".join(f"{field}={show(value)}" for field, value in candidate.items()) or "(the base config)"


def _fit_cell(train: Dataset, held: Dataset, config: Any, val_fraction: float, seed: int, fold: int,
              devices: int | str | None = None) -> dict[str, Any]:
    """Fit on the training folds (early stopping on a part of them) and score the held-out fold, each
    step's goals spread over ``devices`` (:func:`~deepirl.navigation.fit.fit_navigation`)."""
    import jax.numpy as jnp

    from ..mdp import float_dtype
    from .batches import prepare_maps
    from .devices import goal_mesh
    from .likelihood import ConstantCost, negative_log_likelihood
    from .fit import fit_navigation

    started = time.perf_counter()
    fit, val, held_out_by = _hold_out(train, val_fraction, seed, fold)
    prepared = prepare_maps(held, config.bucket)
    mesh = goal_mesh(devices)
    with warnings.catch_warnings(record=True) as caught:  # one fit's warnings go into its cell, not K x N to the user
        warnings.simplefilter("always")
        try:
            result = fit_navigation(fit, val, config, progress=False, devices=devices)
            nll, moves, converged = negative_log_likelihood(result.network, prepared, config, mesh=mesh)
            diverged = None
        except DivergedError as error:
            result, nll, moves, converged, diverged = None, math.inf, sum(p.num_moves for p in held.paths), False, str(error)
    noted = list(dict.fromkeys(f"{w.category.__name__}: {str(w.message).splitlines()[0]}" for w in caught))
    cell = {"nll": nll, "moves": int(moves), "converged": bool(converged and (result is None or result.converged)),
            "diverged": diverged, "warnings": noted, "validation": held_out_by, "best_epoch": None, "epochs_run": None,
            "constant_cost": None, "constant_nll": None, "seconds": None}
    if result is not None:
        constant = ConstantCost(jnp.asarray(result.constant_cost, float_dtype()))
        try:
            constant_nll = negative_log_likelihood(constant, prepared, config, mesh=mesh)[0]
        except DivergedError:
            constant_nll = math.inf
        cell.update(best_epoch=result.best_epoch, epochs_run=len(result.history),
                    constant_cost=result.constant_cost, constant_nll=constant_nll)
    cell["seconds"] = time.perf_counter() - started
    return cell


def _weighted(values: Sequence[float | None], weights: Sequence[int]) -> tuple[float, float]:
    """The weighted mean of ``values`` and its standard error (module docstring); inf if any is not finite."""
    x = np.asarray([math.inf if v is None else float(v) for v in values])
    if not np.all(np.isfinite(x)):
        return math.inf, math.nan
    w = np.asarray(weights, float)
    w = w / w.sum() if w.sum() > 0 else np.full(len(x), 1.0 / len(x))
    mean = float(np.sum(w * x))
    k = len(x)
    stderr = float(math.sqrt(k / (k - 1) * float(np.sum(w ** 2 * (x - mean) ** 2)))) if k > 1 else math.nan
    return mean, stderr


def select_navigation(
    dataset: Dataset,
    base_config: Any,
    grid: Mapping[str, Sequence[Any]],
    *,
    folds: int = 4,
    seed: int = 0,
    val_fraction: float = 0.2,
    progress: Callable[[str], None] | None = None,
    record_path: str | os.PathLike | None = None,
    overwrite: bool = False,
    devices: int | str | None = None,
) -> NavigationSelection:
    """The candidate of ``grid`` with the least K-fold held-out NLL per move on ``dataset``'s paths
    (module docstring: the folds, the fits' own hold-out for early stopping, the score, resuming).

    ``base_config``: the :class:`~deepirl.navigation.config.NavigationConfig` the candidates change;
    ``grid``: ``{field: [values]}`` (:func:`navigation_candidates`); ``progress``: receives one line
    per (candidate, fold) cell; ``record_path``: the JSON record the cells are written to, one by one,
    and resumed from; ``overwrite``: start afresh over another selection's record there. The chosen
    candidate is not refitted here: train ``result.config`` on all the data. ``devices``: what every
    fit's steps are spread over (:func:`~deepirl.navigation.fit.fit_navigation`); not part of the
    record's identity, since it changes the fits only by float rounding.
    """
    from ..selection import candidate_grid

    values = navigation_grid(base_config, grid)  # every value checked before any fit
    candidates = candidate_grid(values)
    folds = check_int("folds", folds, 2)
    seed = check_int("seed", seed, 0)
    val_fraction = check_real("val_fraction", val_fraction, 0.0, 1.0, open_high=True)
    fold_by, splits = navigation_folds(dataset, folds, seed)
    fold_moves = [sum(p.num_moves for p in held.paths) for _, held in splits]
    identity = json_ready({"data": dataset_digest(dataset), "grid": values, "folds": folds, "fold_by": fold_by,
                           "seed": seed, "val_fraction": val_fraction, "base": dataclasses.asdict(base_config)})
    path = None if record_path is None else Path(record_path)
    cells = _read_cells(path, identity, overwrite) if path is not None else {}

    def record(extra: dict[str, Any] | None = None) -> None:
        if path is not None:
            write_json(path, json_ready({"format": SELECTION_FORMAT, "identity": identity, "cells": cells, **(extra or {})}))

    for index, candidate in enumerate(candidates):
        config = dataclasses.replace(base_config, **candidate)
        for fold, (train, held) in enumerate(splits, start=1):
            key = f"{index}/{fold}"
            stored = cells.get(key)
            if isinstance(stored, dict) and stored.get("candidate") == json_ready(candidate) and "nll" in stored:
                if progress is not None:
                    progress(f"{_describe(candidate)}, fold {fold}/{folds}: stored, held-out NLL/move {_number(stored['nll'])}")
                continue
            cell = {"candidate": candidate, "fold": fold, **_fit_cell(train, held, config, val_fraction, seed, fold, devices)}
            cells[key] = json_ready(cell)
            record()
            if progress is not None:
                note = f"DIVERGED ({cell['diverged']})" if cell["diverged"] else (
                    f"held-out NLL/move {_number(cell['nll'])} (constant cost {_number(cell['constant_nll'])}), "
                    f"best epoch {cell['best_epoch']} of {cell['epochs_run']}, {cell['seconds']:.1f} s")
                if cell["warnings"]:
                    note += f"; warned: {cell['warnings'][0]}"
                progress(f"{_describe(candidate)}, fold {fold}/{folds}: {note}")

    table = []
    for index, candidate in enumerate(candidates):
        row_cells = [cells[f"{index}/{fold}"] for fold in range(1, folds + 1)]
        nlls = [c["nll"] for c in row_cells]
        constants = [c["constant_nll"] for c in row_cells]
        mean, stderr = _weighted(nlls, fold_moves)
        constant_mean, _ = _weighted(constants, fold_moves)
        table.append({"candidate": json_ready(candidate), "fold_nll": nlls, "fold_moves": fold_moves, "mean": mean,
                      "stderr": stderr, "constant_fold_nll": constants, "constant_mean": constant_mean,
                      "best_epochs": [c["best_epoch"] for c in row_cells], "converged": all(c["converged"] for c in row_cells),
                      "seconds": sum(c["seconds"] or 0.0 for c in row_cells)})
    best = min(range(len(table)), key=lambda i: (table[i]["mean"], i))
    if not math.isfinite(table[best]["mean"]):
        raise InputError("every candidate's fits diverged on some fold (discount 1 and costs below the moves' entropy?); "
                         "no setting can be chosen")
    selection = NavigationSelection(best=dict(candidates[best]), config=dataclasses.replace(base_config, **candidates[best]),
                                    table=table, folds=folds, fold_by=fold_by, seed=seed, val_fraction=val_fraction,
                                    fold_moves=fold_moves)
    record({"best": json_ready(selection.best), "table": json_ready(table)})
    return selection


def _number(value: Any) -> str:
    return "inf" if value is None or not math.isfinite(value) else f"{value:.4f}"
