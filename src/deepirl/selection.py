"""Choosing a method's settings from the demonstrations alone: k-fold held-out log-likelihood.

A user has no true reward, so every choice a fit makes — weight decay, penalty strengths,
architecture, number of iterations — has to be judged by the demonstrations. :func:`select_configs`
splits the trajectories into ``folds`` groups (whole trajectories, shuffled by ``seed``), fits each
candidate on all groups but one and scores the held-out group by its mean log-likelihood per
(state, action) pair under the learned reward's soft policy
(:func:`deepirl.metrics.held_out_log_likelihood`). The candidate with the highest mean over the
folds wins; the caller then fits it on all the demonstrations (:func:`deepirl.methods.fit_method`,
or ``deepirl train --select``, which does both).

Candidates are overrides of the method's configs (:func:`deepirl.methods.default_configs`), written
``{"weight_decay": 1e-3}`` (a field name that exactly one of the configs has) or
``{"optimiser.weight_decay": 1e-3}``; :func:`candidate_grid` builds the product of value lists.
Every candidate sees the same folds and seeds, so their scores differ by the setting alone.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import math
import os
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .demos import Demonstrations
from .errors import InputError
from .problem import Problem
from .storage import json_ready, write_json
from .validation import check_int

__all__ = ["SelectionResult", "candidate_grid", "apply_overrides", "trajectory_folds", "select_configs"]


@dataclasses.dataclass(frozen=True)
class SelectionResult:
    """What :func:`select_configs` measured.

    ``best``: the winning candidate's overrides; ``configs``: the configs with them applied;
    ``table``: per candidate (in the order given) its overrides, the held-out mean log-likelihood
    per pair of every fold, their mean and standard error, and the seconds its fits took;
    ``folds`` / ``seed``: how the trajectories were split.
    """

    best: dict[str, Any]
    configs: dict[str, Any]
    table: list[dict[str, Any]]
    folds: int
    seed: int

    def as_dict(self) -> dict[str, Any]:
        return {"best": dict(self.best), "folds": self.folds, "seed": self.seed, "table": list(self.table)}


def candidate_grid(values: Mapping[str, Sequence[Any]]) -> list[dict[str, Any]]:
    """Every combination of ``{"field": [v1, v2, …], …}``, as override dicts (the first field varies slowest)."""
    names = list(values)
    for name in names:
        if isinstance(values[name], (str, bytes)) or not isinstance(values[name], Iterable):
            raise InputError(f"candidate values of {name!r} must be a list, got {values[name]!r}")
        if len(list(values[name])) == 0:
            raise InputError(f"no candidate values for {name!r}")
    return [dict(zip(names, combo)) for combo in itertools.product(*(list(values[n]) for n in names))]


def _target(configs: Mapping[str, Any], name: str) -> tuple[str, str]:
    """``(config name, field)`` that an override ``name`` sets; an error naming the choices otherwise."""
    if "." in name:
        config, field = name.split(".", 1)
        if config not in configs:
            raise InputError(f"override {name!r}: no config {config!r}; configs: {', '.join(configs)}")
        fields = {f.name for f in dataclasses.fields(configs[config])}
        if field not in fields:
            raise InputError(f"override {name!r}: {config} has no field {field!r}; fields: {', '.join(sorted(fields))}")
        return config, field
    owners = [c for c, value in configs.items() if dataclasses.is_dataclass(value)
              and name in {f.name for f in dataclasses.fields(value)}]
    if not owners:
        known = sorted({f"{c}.{f.name}" for c, v in configs.items() if dataclasses.is_dataclass(v) for f in dataclasses.fields(v)})
        raise InputError(f"override {name!r}: no config has that field; fields: {', '.join(known)}")
    if len(owners) > 1:
        raise InputError(f"override {name!r} is a field of {' and '.join(owners)}: write {owners[0]}.{name}")
    return owners[0], name


def apply_overrides(configs: Mapping[str, Any], overrides: Mapping[str, Any]) -> dict[str, Any]:
    """``configs`` with the candidate's fields replaced (each config's own checks run again)."""
    result = dict(configs)
    for name, value in overrides.items():
        config, field = _target(result, name)
        if isinstance(value, list):
            value = tuple(value)
        result[config] = dataclasses.replace(result[config], **{field: value})
    return result


def _subset(demos: Demonstrations, rows: np.ndarray) -> Demonstrations:
    return Demonstrations(np.asarray(demos.states)[rows], np.asarray(demos.actions)[rows], np.asarray(demos.mask)[rows])


def trajectory_folds(demos: Demonstrations, folds: int, seed: int = 0) -> list[tuple[Demonstrations, Demonstrations]]:
    """``folds`` (training, held-out) splits of the trajectories: each trajectory is held out once.

    Trajectories are shuffled by ``seed`` and dealt into groups whose sizes differ by at most one.
    """
    folds = check_int("folds", folds, 2)
    count = demos.num_trajectories
    if count < folds:
        raise InputError(f"{folds} folds need at least {folds} demonstrations (whole trajectories are held out); got {count}")
    order = np.random.default_rng(seed).permutation(count)
    groups = np.array_split(order, folds)
    splits = []
    for held in groups:
        kept = np.setdiff1d(order, held)
        splits.append((_subset(demos, np.sort(kept)), _subset(demos, np.sort(held))))
    return splits


def select_configs(
    method: str,
    problem: Problem,
    configs: Mapping[str, Any],
    candidates: Sequence[Mapping[str, Any]],
    *,
    folds: int = 4,
    seed: int = 0,
    progress: Callable[[str], None] | None = None,
    record_path: str | os.PathLike | None = None,
) -> SelectionResult:
    """The candidate of highest k-fold held-out log-likelihood per pair (module docstring).

    ``configs``: the method's starting configs; ``candidates``: override dicts (at least one; an
    empty dict is the starting configs themselves). ``progress``, when given, receives one line per
    candidate. ``record_path``: a JSON file the table is written to after every candidate; a rerun
    with the same method, configs, candidates, folds and seed takes the candidates stored there
    instead of fitting them again (an interrupted selection resumes). Uses the demonstrations only —
    no true reward, no EVD.

    Args:
        method: a registered method (:func:`deepirl.methods.registered`: ``"deepirl"``, ``"maxent"``,
            ``"gpirl"``, ``"npbfirl"`` built in).
        problem: the :class:`~deepirl.Problem`; its demonstrations are split by whole trajectories.
        configs: the method's configs by name, as :func:`deepirl.methods.default_configs` gives them.
        candidates: override dicts, ``{"field": value}`` or ``{"config.field": value}`` (a list becomes a tuple).
        folds: k, at least 2 and at most the number of trajectories.
        seed: the seed of the trajectories' shuffle into folds (not of the fits, which the configs seed).
        progress: called with one line of text per candidate; None: silent.
        record_path: the JSON file of the table, written after every candidate; None: not written.

    Returns:
        The :class:`SelectionResult`: ``best`` (the winner's overrides), ``configs`` (with them applied),
        ``table`` (per candidate in the order given: ``overrides``, ``fold_log_likelihood``, ``mean``,
        ``stderr``, ``seconds``), ``folds`` and ``seed``. A candidate that gives some held-out pair
        probability 0 scores ``mean = -inf``.

    Raises:
        InputError: no candidates, an override naming no field (or a field of two configs) or a value its
            config refuses, ``folds`` below 2 or above the number of trajectories, an unknown method, an
            unreadable ``record_path``, or every candidate scoring ``-inf``.
    """
    from .methods import fit_method
    from .saved import predict

    candidates = [dict(c) for c in candidates]
    if not candidates:
        raise InputError("select_configs needs at least one candidate")
    resolved = [apply_overrides(configs, c) for c in candidates]  # every override checked before any fit
    splits = trajectory_folds(problem.demos, folds, seed)
    identity = json_ready({"method": method, "folds": int(folds), "seed": int(seed),
                           "configs": {name: dataclasses.asdict(c) for name, c in configs.items() if dataclasses.is_dataclass(c)},
                           "demonstrations": _demonstrations_digest(problem.demos)})
    stored = _stored_rows(record_path, identity)
    table = []
    for overrides, candidate_configs in zip(candidates, resolved):
        key = json.dumps(json_ready(overrides), sort_keys=True)
        if key in stored:
            table.append(stored[key])
            if progress is not None:
                progress(f"{_describe(overrides)}: stored, held-out log-likelihood per pair {stored[key]['mean']:.4f}")
            continue
        started = time.perf_counter()
        scores = []
        for kept, held in splits:
            model, _ = fit_method(method, Problem(problem.mdp, problem.features, kept), candidate_configs, progress=False)
            learned = predict(model, problem.features)
            scores.append(_held_out_score(problem.mdp, learned, held, candidate_configs))
        finite = [s for s in scores if math.isfinite(s)]
        mean = float(np.mean(scores)) if len(finite) == len(scores) else -math.inf
        stderr = float(np.std(scores, ddof=1) / math.sqrt(len(scores))) if len(finite) == len(scores) else math.nan
        row = {"overrides": overrides, "fold_log_likelihood": scores, "mean": mean, "stderr": stderr,
               "seconds": time.perf_counter() - started}
        table.append(row)
        if record_path is not None:
            write_json(record_path, {"identity": identity, "table": json_ready(table)})
        if progress is not None:
            progress(f"{_describe(overrides)}: held-out log-likelihood per pair {mean:.4f} ± {stderr:.4f}")
    best_index = max(range(len(table)), key=lambda i: table[i]["mean"])
    if not math.isfinite(table[best_index]["mean"]):
        raise InputError("every candidate gave some held-out demonstration probability 0; no setting can be chosen")
    return SelectionResult(dict(candidates[best_index]), resolved[best_index], table, int(folds), int(seed))


def _held_out_score(mdp: Any, learned: Any, held: Demonstrations, configs: Mapping[str, Any]) -> float:
    """The held-out log-likelihood per pair under the model the configs train: the discounted
    soft policy, or with ``TrainConfig.horizon`` the time-indexed one (the demonstrated actions'
    exact log-likelihood, whichever start the training used)."""
    from .mce import mce_log_likelihood
    from .metrics import held_out_log_likelihood

    train = configs.get("train")
    horizon = getattr(train, "horizon", None)
    if horizon is None:
        return float(held_out_log_likelihood(mdp, learned, held, mean=True))
    total = mce_log_likelihood(mdp, np.asarray(learned).reshape(-1), held, horizon,
                               discount=train.horizon_discount, start="demonstrations")
    return float(total) / max(float(held.num_pairs), 1.0)


def _demonstrations_digest(demos: Demonstrations) -> str:
    digest = hashlib.sha256()
    for array in (demos.states, demos.actions, demos.mask):
        digest.update(np.ascontiguousarray(np.asarray(array)).tobytes())
    return digest.hexdigest()[:16]


def _stored_rows(path: str | os.PathLike | None, identity: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """The rows of an earlier selection of the same problem and settings stored at ``path``, by overrides."""
    if path is None or not Path(path).exists():
        return {}
    try:
        record = json.loads(Path(path).read_text())
    except (OSError, json.JSONDecodeError) as error:
        raise InputError(f"{path}: not a readable selection record ({error}); delete it to select again") from None
    if record.get("identity") != identity:
        return {}
    rows = {}
    for row in record.get("table", []):
        if row.get("mean") is None:  # -inf is stored as null: recompute
            continue
        rows[json.dumps(row["overrides"], sort_keys=True)] = row
    return rows


def _describe(overrides: Mapping[str, Any]) -> str:
    return ", ".join(f"{k}={v}" for k, v in overrides.items()) or "(the defaults)"
