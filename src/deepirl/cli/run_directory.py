"""The output directory of a train run, on a benchmark world (``--env``) or on own data (``--data``):
its ``run.json`` manifest, resuming and ``--overwrite``.

DIR/run.json (written before training) records the run's full configuration. A rerun compares its
own with it: the same run resumes (from the checkpoint) or, complete, is not repeated; a different
one is refused, so the files of two runs never mix. --overwrite first deletes what deepirl train
writes (and only that: a user's other files are kept). What a run writes is its :class:`RunLayout`
(:data:`TRAIN_RUN` here; the own-data run's in :mod:`deepirl.cli.own_data`). ``deepirl world``
compares its world.json the same way (:func:`config_differences`).
"""

from __future__ import annotations

import dataclasses
import json
import sys
import typing
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from ..checkpoints import CHECKPOINT_RECORD, CHECKPOINT_STATE
from ..errors import InputError
from .files import read_json

RUN_MANIFEST = "run.json"
MANIFEST_FORMAT = "deepirl-run"
#: Files deepirl train writes at the top of DIR, and its directories with the files in them.
RUN_FILES = (RUN_MANIFEST, "metrics.json", "world.npz", "demos.npz", "reward.png", "selection.json")
RUN_DIRECTORIES = {"model": ("model.json", "weights.eqx"), "checkpoint": (CHECKPOINT_RECORD, CHECKPOINT_STATE)}
#: What a complete run holds besides metrics.json, which is written last.
_COMPLETE_RUN = ("model/model.json", "model/weights.eqx", "world.npz", "demos.npz", "reward.png")


@dataclasses.dataclass(frozen=True)
class RunLayout:
    """What one kind of run writes in its directory: ``files`` at the top, ``directories`` (each with
    the names of the files in it that the run writes, or None where every file in it is the run's),
    and what a ``complete`` run holds besides metrics.json, which it writes last."""

    files: tuple[str, ...]
    directories: Mapping[str, tuple[str, ...] | None]
    complete: tuple[str, ...] = ()


#: ``deepirl train`` on a benchmark world.
TRAIN_RUN = RunLayout(RUN_FILES, RUN_DIRECTORIES, _COMPLETE_RUN)


def _written_by_train(name: str, names: Sequence[str]) -> bool:
    from ..storage import written_name

    # An atomic write's temporary sibling, left by an interrupted run, is the run's too.
    return name in names or written_name(name) in names


def scan_run_directory(out: Path, layout: RunLayout = TRAIN_RUN) -> tuple[list[Path], list[Path]]:
    """The files in ``out`` that deepirl train writes, and every other entry (a user's, or a name of
    ours with the wrong kind, such as a file called ``model``)."""
    ours: list[Path] = []
    others: list[Path] = []
    for entry in sorted(out.iterdir()):
        if entry.name in layout.directories and entry.is_dir() and not entry.is_symlink():
            inner_names = layout.directories[entry.name]
            for inner in sorted(entry.iterdir()):
                written = inner.is_file() and (inner_names is None or _written_by_train(inner.name, inner_names))
                (ours if written else others).append(inner)
        elif entry.is_file() and _written_by_train(entry.name, layout.files):
            ours.append(entry)
        else:
            others.append(entry)
    return ours, others


def _remove_run_files(out: Path, ours: list[Path], layout: RunLayout) -> None:
    for path in ours:
        path.unlink()
    for name in layout.directories:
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


def prepare_run_directory(
    out: Path, config: dict[str, Any], *, overwrite: bool, layout: RunLayout = TRAIN_RUN,
    earlier_config: Callable[[Path], tuple[Any, Path] | None] | None = None,
    refusal: Callable[[Any, Path], str | None] | None = None,
) -> str:
    """What ``out`` holds for a run of ``config``: ``"new"`` (nothing of a run: missing, empty, or
    just emptied by ``overwrite``), ``"unfinished"`` (this run, interrupted) or ``"complete"``.
    Another run, other files or a damaged record are refused with an InputError.

    ``layout`` is what the run writes; ``earlier_config(out)`` reads the earlier run's configuration
    and the file it came from (None: none recorded; default: a ``run.json`` manifest, else an older
    deepirl's records); ``refusal(earlier, path)`` is the message refusing an earlier run that is not
    this one, or None (default: the fields of ``config`` that differ).
    """
    from ..storage import json_ready

    if out.exists() and not out.is_dir():
        raise InputError(f"--out {out} exists and is not a directory")
    if not out.is_dir():
        return "new"
    ours, others = scan_run_directory(out, layout)
    clashes = [path for path in others if path.parent == out and (path.name in layout.files or path.name in layout.directories)]
    if clashes:  # e.g. a file called model: the run could not write there, --overwrite or not
        raise InputError(
            f"--out {out}: {clashes[0]} is not the {'directory' if clashes[0].name in layout.directories else 'file'} "
            "deepirl train writes there; move it away, or choose another --out"
        )
    if overwrite:
        _remove_run_files(out, ours, layout)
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
    earlier = (earlier_config or _earlier_config)(out)
    if earlier is None:
        _refuse(out, f"holds files of an earlier run whose configuration is unknown (no {RUN_MANIFEST})")
    if refusal is not None:
        message = refusal(*earlier)
        if message:
            raise InputError(message)
    else:
        changes = config_differences(earlier[0], json_ready(config))
        if changes:
            _refuse(out, f"holds a different run ({changes}; from {earlier[1]})")
    if not (out / "metrics.json").is_file():
        return "unfinished"
    missing = [name for name in layout.complete if not (out / name).is_file()]
    if missing:
        _refuse(out, f"holds a complete run with files missing ({', '.join(missing)})")
    return "complete"


def write_manifest(out: Path, config: dict[str, Any]) -> None:
    """``run.json``: the run's configuration, written before any work."""
    from ..storage import json_ready, write_json

    write_json(out / RUN_MANIFEST, {"format": MANIFEST_FORMAT, "version": 1, "config": json_ready(config)})


def checkpoint_history(directory: Path) -> dict[str, list] | None:
    """The per-iteration history in a deepirl checkpoint (:mod:`deepirl.checkpoints`), or None when
    there is no complete checkpoint (fit then starts from iteration 0)."""
    meta = directory / CHECKPOINT_RECORD
    if not (meta.is_file() and (directory / CHECKPOINT_STATE).is_file()):
        return None
    hint = "; pass --overwrite to start the run again"
    record = read_json(meta, what="deepirl checkpoint", hint=hint)
    history = record.get("history") if isinstance(record, dict) else None
    if not (isinstance(history, dict) and isinstance(history.get("objective"), list)):
        raise InputError(f"{meta} is not a deepirl checkpoint (no per-iteration history){hint}")
    return history


def resume_note(out: Path, config: dict[str, Any]) -> str:
    """What a rerun of an unfinished run does, for stderr."""
    history = checkpoint_history(out / "checkpoint") if config["algo"] == "deepirl" else None
    if history is None:
        return f"deepirl train: {out} holds an unfinished run of these settings without a checkpoint; starting it again"
    done, total = len(history["objective"]), config["train"]["iterations"]
    return f"deepirl train: resuming from iteration {done} of {total} ({out / 'checkpoint'})"
