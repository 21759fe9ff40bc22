"""A sweep's output directory: one result file per cell, written atomically the moment it is done.

Layout of ``DIR``:

* ``sweep.json`` — the manifest: the profile the directory was started with and the presets run
  into it. One directory holds one profile; a second profile's cells would mix two protocols in one
  report, so :meth:`ResultStore.open` refuses it with an error naming both.
* ``cells/<id>.json`` — a cell's record (:func:`deepirl.paper.reproduce.cells.run_cell`), status ``done``
  or ``failed`` (with the error). Only ``done`` counts as finished; a failed cell is retried.
* ``cells/<id>.npz`` — the learned and true reward maps of a finished cell's training world,
  written before its JSON, so a JSON marked ``done`` always has its maps.

Every file is written to a temporary name of the writing process, flushed to disk and moved into
place (:func:`_write_bytes`): an interrupted sweep leaves complete files or none, and rerunning it
computes only what is missing.

Every record is checked when it is read (:meth:`ResultStore.record`): a cell file that cannot be
read, is not JSON, lacks what the report reads, belongs to another cell, or whose maps file is
missing or unreadable is reported on stderr and moved aside to ``<name>.corrupt`` (never deleted),
and the cell counts as not finished, so the sweep computes it again. The report reads the store
only through these methods, so it only ever sees checked records.
"""

from __future__ import annotations

import io
import json
import os
import sys
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from ...errors import InputError
from ..protocol import transfer_seeds
from ...storage import atomic_write
from .cells import SCORE_NAMES, cell_fingerprint
from .presets import PRESETS, Cell, Profile

__all__ = ["ResultStore", "SetAside", "MANIFEST", "FORMAT", "CORRUPT_SUFFIX"]

MANIFEST = "sweep.json"
FORMAT = "deepirl-sweep"
FORMAT_VERSION = 1
#: Appended to the name of a cell file that failed its checks when it is moved aside.
CORRUPT_SUFFIX = ".corrupt"
#: The first bytes of a zip file, which an .npz archive is.
_ZIP_MAGIC = b"PK\x03\x04"
#: The first bytes of a single array's .npy file.
_NPY_MAGIC = b"\x93NUMPY"


#: How to keep a sweep's cells when its manifest is damaged: each cell is checked against its
#: settings when it is read, so a manifest of the same profile cannot pass off other results.
_RECOVER = (
    "to keep the cells, replace it with the sweep.json of a new --out started with the same presets and "
    "profile (every cell is checked against its settings when read)"
)


def _read_json(path: Path) -> Any:
    """The manifest's JSON; anything unreadable is one InputError naming the file."""
    try:
        return json.loads(path.read_bytes().decode("utf-8"))
    except OSError as error:
        raise InputError(f"cannot read {path}: {error.strerror or error}") from None
    except UnicodeDecodeError:
        raise InputError(f"{path} is not text (not UTF-8): damaged, or not a sweep manifest; {_RECOVER}") from None
    except json.JSONDecodeError as error:
        raise InputError(f"{path} is not valid JSON ({error}): damaged, or not a sweep manifest; {_RECOVER}") from None


def _write_bytes(path: Path, data: bytes) -> Path:
    """``data`` to ``path`` atomically and on disk before the rename (:func:`deepirl.storage.atomic_write`).

    A lost rename needs no fsync of the directory: the cell then has no file and is computed again.
    """
    return atomic_write(path, lambda file: file.write(data))


def _write_json(path: Path, value: Any) -> Path:
    return _write_bytes(path, (json.dumps(value, indent=2) + "\n").encode())


def _check_manifest(path: Path, manifest: Any) -> dict[str, Any]:
    """The manifest if it is one this version reads, else an InputError naming the file and the problem."""
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
        raise InputError(f"{path} is not a deepirl sweep manifest (no \"format\": {FORMAT!r}); use another --out")
    version = manifest.get("version")
    if isinstance(version, bool) or not isinstance(version, int) or version < 1:
        raise InputError(f"{path}: \"version\" must be a positive integer, got {version!r}")
    if version > FORMAT_VERSION:
        raise InputError(
            f"{path} is a sweep of format version {version}, written by a newer deepirl; this one reads "
            f"version {FORMAT_VERSION}"
        )
    if not isinstance(manifest.get("profile"), dict):
        raise InputError(f"{path} records no profile (\"profile\" is {manifest.get('profile')!r}, not an object)")
    presets = manifest.get("presets")
    if not isinstance(presets, list) or not all(isinstance(name, str) for name in presets):
        raise InputError(f"{path}: \"presets\" must be a list of preset names, got {presets!r}")
    unknown = [name for name in presets if name not in PRESETS]
    if unknown:
        raise InputError(f"{path} lists unknown preset {unknown[0]!r}; presets: {', '.join(PRESETS)}")
    return manifest


def _is_number(value: Any, *, none: bool = False) -> bool:
    if value is None:
        return none
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _record_problem(cell: Cell, record: Any) -> str | None:
    """What is wrong with ``record`` as ``cell``'s stored record, or None.

    Checked: what the sweep and the report read (status, fingerprint, scores, seconds, error), so a
    record that passes never crashes them and never stands for another cell or other worlds. Extra
    keys are allowed. Whether the fingerprint matches is checked by :meth:`ResultStore.record`.
    """
    if not isinstance(record, dict):
        return f"holds a JSON {type(record).__name__}, not a cell record"
    if record.get("id") != cell.id:
        return f"is the record of cell {record.get('id')!r}, not of {cell.id}"
    status = record.get("status")
    if status == "failed":
        return None if isinstance(record.get("error"), str) else "is a failed record without its error message"
    if status != "done":
        return f"has status {status!r} (expected 'done' or 'failed')"
    missing = [key for key in ("fingerprint", "scores", "log_likelihood", "fit_seconds", "seconds") if key not in record]
    if missing:
        return f"is missing {', '.join(missing)}"
    if not isinstance(record["fingerprint"], str):
        return "has a fingerprint that is not a string"
    for key in ("fit_seconds", "seconds"):
        if not _is_number(record[key]):
            return f"has {key} {record[key]!r}, not a number"
    if not _is_number(record["log_likelihood"], none=True):
        return f"has log_likelihood {record['log_likelihood']!r}, not a number"
    scores = record["scores"]
    expected = [("training", 0, cell.seed)] + [("transfer", t, s) for t, s in enumerate(transfer_seeds(cell.run), 1)]
    if not isinstance(scores, list):
        return "has no list of score rows"
    if len(scores) != len(expected):
        return f"has {len(scores)} score rows, expected {len(expected)} (the training world and the transfer worlds)"
    for index, (row, (split, transfer, seed)) in enumerate(zip(scores, expected)):
        if not isinstance(row, dict):
            return f"has score row {index} that is not an object"
        if (row.get("split"), row.get("transfer"), row.get("world_seed")) != (split, transfer, seed):
            return (f"has score row {index} for ({row.get('split')!r}, transfer {row.get('transfer')!r}, world seed "
                    f"{row.get('world_seed')!r}), expected ({split!r}, transfer {transfer}, world seed {seed})")
        for name in SCORE_NAMES:
            if name not in row:
                return f"has score row {index} without {name}"
            if not _is_number(row[name], none=True):  # None: a non-finite score, as json_ready stores it
                return f"has score row {index} with {name} {row[name]!r}, not a number"
    return None


def _read_arrays(path: Path) -> tuple[dict[str, np.ndarray] | None, str | None]:
    """A cell's maps file: (``{"learned", "truth"}``, None), or (None, what is wrong with it)."""
    if not (path.exists() or path.is_symlink()):
        return None, "is missing"
    try:
        with open(path, "rb") as file:
            head = file.read(len(_NPY_MAGIC))
        # By its first bytes: np.load takes a file it does not recognise for a pickle and says so.
        if not head.startswith(_ZIP_MAGIC):
            what = "is empty" if not head else "is a single .npy array" if head == _NPY_MAGIC else "is not a zip file"
            return None, f"{what}, not an .npz archive"
        data = np.load(path)  # allow_pickle=False: a member holding objects is refused, never unpickled
        with data:
            arrays = {name: data[name] for name in data.files}  # reading each member checks its CRC
    # Each way a damaged file shows: truncated (BadZipFile, EOFError), not a zip or holding pickled
    # objects (ValueError), a damaged member (BadZipFile: bad CRC), unreadable (OSError).
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as error:
        return None, f"is unreadable ({type(error).__name__}: {error})"
    missing = [name for name in ("learned", "truth") if name not in arrays]
    if missing:
        return None, f"has no {' or '.join(missing)} map"
    learned, truth = arrays["learned"], arrays["truth"]
    if learned.ndim != 2 or learned.shape != truth.shape:
        return None, f"holds maps of shapes {learned.shape} and {truth.shape}, not two [H, W] maps of one shape"
    if not (np.issubdtype(learned.dtype, np.floating) and np.issubdtype(truth.dtype, np.floating)):
        return None, f"holds maps of dtypes {learned.dtype} and {truth.dtype}, not floating point"
    return arrays, None


class SetAside:
    """A cell file that failed its checks: where it was, where it is now, and what was wrong."""

    def __init__(self, cell: Cell, path: Path, problem: str, moved: list[tuple[Path, Path]]):
        self.cell, self.path, self.problem, self.moved = cell, path, problem, moved

    def __str__(self) -> str:
        moved = " and ".join(new.name for _, new in self.moved)
        return f"{self.path} {self.problem}; moved aside to {moved}: the cell counts as not finished and is computed again"


def _warn_on_stderr(message: str) -> None:
    print(f"deepirl reproduce: warning: {message}", file=sys.stderr, flush=True)


class ResultStore:
    """The result files of one sweep directory; open it with :meth:`open`.

    ``warn`` receives one line per cell file set aside (default: printed on stderr);
    :attr:`set_aside` lists them all.
    """

    def __init__(self, root: Path, manifest: dict[str, Any], *, warn: Callable[[str], None] | None = None):
        self.root = root
        self.manifest = manifest
        self.warn = _warn_on_stderr if warn is None else warn
        self.set_aside: list[SetAside] = []

    @classmethod
    def open(
        cls,
        root: str | Path,
        profile: Profile,
        presets: list[str] | tuple[str, ...],
        *,
        warn: Callable[[str], None] | None = None,
    ) -> ResultStore:
        """Open (or start) ``root`` for ``presets`` under ``profile``; records the presets in the manifest.

        Raises :class:`~deepirl.errors.InputError` (a ``ValueError``) naming the file if ``root`` is a
        file, holds files that are not a sweep, holds a manifest that is damaged or not deepirl's, is
        a sweep of another profile (other runs, N values, worlds or method options), or cannot be
        written.
        """
        root = Path(root)
        if root.exists() and not root.is_dir():
            raise InputError(f"--out {root} exists and is not a directory")
        path = root / MANIFEST
        if path.exists() or path.is_symlink():
            manifest = _check_manifest(path, _read_json(path))
            if manifest["profile"] != profile.as_dict():
                raise InputError(
                    f"{root} holds a sweep of profile {manifest['profile'].get('name')!r} with other settings "
                    f"than the {profile.name!r} profile asked for now ({path}); use another --out (results of two "
                    "profiles do not mix in one report)"
                )
        elif root.exists() and any(root.iterdir()):
            raise InputError(f"--out {root} is not empty and holds no {MANIFEST}: not a sweep directory")
        else:
            manifest = {"format": FORMAT, "version": FORMAT_VERSION, "profile": profile.as_dict(), "presets": []}
        manifest["presets"] = list(dict.fromkeys([*manifest["presets"], *presets]))
        try:
            (root / "cells").mkdir(parents=True, exist_ok=True)
        except OSError as error:
            raise InputError(f"cannot create the sweep directory {root / 'cells'}: {error.strerror or error}") from None
        _write_json(path, manifest)
        return cls(root, manifest, warn=warn)

    @property
    def presets(self) -> list[str]:
        """Every preset ever run into this directory (the report covers them all)."""
        return list(self.manifest["presets"])

    def _json(self, cell: Cell) -> Path:
        return self.root / "cells" / f"{cell.id}.json"

    def _arrays(self, cell: Cell) -> Path:
        return self.root / "cells" / f"{cell.id}.npz"

    def record(self, cell: Cell) -> dict[str, Any] | None:
        """The stored record of ``cell`` (done or failed), or None if it never finished.

        A record that fails its checks — unreadable, not JSON, missing what the report reads, another
        cell's, or ``done`` without a readable maps file — is set aside (:meth:`_set_aside`) and
        counts as never finished: a damaged file must neither stop the sweep nor pass for a result.
        A ``done`` record of other settings (another fingerprint) raises ``ValueError`` naming the file.
        """
        path = self._json(cell)
        if not (path.exists() or path.is_symlink()):
            return None
        try:
            record = json.loads(path.read_bytes().decode("utf-8"))
        except OSError as error:
            return self._set_aside(cell, path, f"cannot be read ({error.strerror or error})")
        except UnicodeDecodeError:
            return self._set_aside(cell, path, "is not text (not UTF-8)")
        except json.JSONDecodeError as error:
            return self._set_aside(cell, path, f"is not valid JSON ({error}; truncated?)")
        mine = isinstance(record, dict) and record.get("id") == cell.id and record.get("status") == "done"
        fingerprint = record.get("fingerprint") if mine else None
        if isinstance(fingerprint, str) and fingerprint != cell_fingerprint(cell):
            # Checked before the rest: a result of other settings is for the user to resolve (it may be
            # worth keeping), not damage to repair, even where its layout differs from today's too.
            raise InputError(
                f"{path} was computed with other settings than cell {cell.id} has now "
                "(changed method defaults or options); use another --out or delete that file to recompute it"
            )
        problem = _record_problem(cell, record)
        if problem is not None:
            return self._set_aside(cell, path, problem)
        if record["status"] == "done":
            _, problem = _read_arrays(self._arrays(cell))
            if problem is not None:
                return self._set_aside(cell, self._arrays(cell), f"{problem} (the maps of a finished cell)")
        return record

    def _set_aside(self, cell: Cell, path: Path, problem: str) -> None:
        """Move ``cell``'s files to ``<name>.corrupt`` (the next free ``.corrupt.K``), say so, return None.

        Moved, never deleted: the file may still hold something worth reading, and recomputing the
        cell would otherwise overwrite it. Both the record and the maps go, so the cell's files in
        ``cells/`` are always a matching pair from one computation.
        """
        moved = []
        for old in (self._json(cell), self._arrays(cell)):
            if not (old.exists() or old.is_symlink()):
                continue
            new = old.with_name(old.name + CORRUPT_SUFFIX)
            count = 1
            while new.exists() or new.is_symlink():
                count += 1
                new = old.with_name(f"{old.name}{CORRUPT_SUFFIX}.{count}")
            try:
                os.replace(old, new)
            except OSError as error:
                raise InputError(f"{path} {problem}, and moving {old} aside failed: {error.strerror or error}") from None
            moved.append((old, new))
        entry = SetAside(cell, path, problem, moved)
        self.set_aside.append(entry)
        self.warn(str(entry))
        return None

    def is_done(self, cell: Cell) -> bool:
        """Whether ``cell`` has a finished result computed under its current settings.

        A finished result with another fingerprint (the method's defaults or the cell's options
        changed since) raises ``ValueError`` naming the file (:meth:`record`): silently recomputing
        would overwrite it, silently keeping it would report numbers of other settings.
        """
        record = self.record(cell)  # checks the record, its maps and its fingerprint
        return record is not None and record["status"] == "done"

    def pending(self, cells: list[Cell]) -> list[Cell]:
        """The cells without a finished result, in order."""
        return [cell for cell in cells if not self.is_done(cell)]

    def write(self, cell: Cell, result: dict[str, Any]) -> Path:
        """Store a result of :func:`~deepirl.paper.reproduce.cells.run_cell_safely`: maps first, then the record.

        A failed result never replaces a finished one.
        """
        record = result["record"]
        if record["id"] != cell.id:
            raise InputError(f"result of cell {record['id']} handed in for cell {cell.id}")
        if record["status"] != "done" and self.is_done(cell):
            # Another process (a second sweep into this directory) finished the cell meanwhile: a
            # failure of the same computation must not overwrite the finished result.
            return self._json(cell)
        if result["arrays"]:
            buffer = io.BytesIO()
            np.savez(buffer, **result["arrays"])
            _write_bytes(self._arrays(cell), buffer.getvalue())
        return _write_json(self._json(cell), record)

    def arrays(self, cell: Cell) -> dict[str, np.ndarray]:
        """The reward maps of a finished cell: ``learned`` and ``truth``, ``[H, W]``."""
        arrays, problem = _read_arrays(self._arrays(cell))
        if problem is not None:
            raise InputError(f"{self._arrays(cell)} {problem}")
        return arrays
