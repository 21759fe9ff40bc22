"""The output directory of a train run: its ``run.json`` manifest, resuming and ``--overwrite``.

DIR/run.json (written before training) records the run's full configuration. A rerun compares its
own with it: the same run resumes (deepirl: from the checkpoint) or, complete, is not repeated; a
different one is refused, so the files of two runs never mix. --overwrite first deletes what
deepirl train writes (and only that: a user's other files are kept). ``deepirl world`` compares its
world.json the same way (:func:`config_differences`).
"""

from __future__ import annotations

import json
import sys
import typing
from collections.abc import Sequence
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


def _written_by_train(name: str, names: Sequence[str]) -> bool:
    from ..storage import written_name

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
    from ..storage import json_ready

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
