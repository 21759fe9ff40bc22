"""A sweep's output directory: one result file per cell, written atomically the moment it is done.

Layout of ``DIR``:

* ``sweep.json`` — the manifest: the profile the directory was started with and the presets run
  into it. One directory holds one profile; a second profile's cells would mix two protocols in one
  report, so :meth:`ResultStore.open` refuses it with an error naming both.
* ``cells/<id>.json`` — a cell's record (:func:`deepirl.reproduce.cells.run_cell`), status ``done``
  or ``failed`` (with the error). Only ``done`` counts as finished; a failed cell is retried.
* ``cells/<id>.npz`` — the learned and true reward maps of a finished cell's training world,
  written before its JSON, so a JSON marked ``done`` always has its maps.

Every file is written to a temporary name and moved into place (:func:`deepirl.saved.atomic_write`):
an interrupted sweep leaves complete files or none, and rerunning it computes only what is missing.
"""

from __future__ import annotations

import io
import json
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError
from ..saved import atomic_write, write_json
from .cells import cell_fingerprint
from .presets import Cell, Profile

__all__ = ["ResultStore", "MANIFEST", "FORMAT"]

MANIFEST = "sweep.json"
FORMAT = "deepirl-sweep"
FORMAT_VERSION = 1


def _read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as error:
        raise InputError(f"{path} is not valid JSON ({error}); it was not written by deepirl reproduce") from None


class ResultStore:
    """The result files of one sweep directory; open it with :meth:`open`."""

    def __init__(self, root: Path, manifest: dict[str, Any]):
        self.root = root
        self.manifest = manifest

    @classmethod
    def open(cls, root: str | Path, profile: Profile, presets: list[str] | tuple[str, ...]) -> ResultStore:
        """Open (or start) ``root`` for ``presets`` under ``profile``; records the presets in the manifest.

        Raises ``ValueError`` if ``root`` is a file, holds files that are not a sweep, or is a sweep
        of another profile (other runs, N values, worlds or method options).
        """
        root = Path(root)
        if root.exists() and not root.is_dir():
            raise InputError(f"--out {root} exists and is not a directory")
        path = root / MANIFEST
        if path.exists():
            manifest = _read_json(path)
            if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
                raise InputError(f"{path} is not a deepirl sweep manifest")
            if manifest.get("profile") != profile.as_dict():
                raise InputError(
                    f"{root} holds a sweep of profile {manifest.get('profile', {}).get('name')!r} with other settings "
                    f"than the {profile.name!r} profile asked for now; use another --out (results of two profiles "
                    "do not mix in one report)"
                )
        elif root.exists() and any(root.iterdir()):
            raise InputError(f"--out {root} is not empty and holds no {MANIFEST}: not a sweep directory")
        else:
            manifest = {"format": FORMAT, "version": FORMAT_VERSION, "profile": profile.as_dict(), "presets": []}
        manifest["presets"] = list(dict.fromkeys([*manifest["presets"], *presets]))
        (root / "cells").mkdir(parents=True, exist_ok=True)
        write_json(path, manifest)
        return cls(root, manifest)

    @property
    def presets(self) -> list[str]:
        """Every preset ever run into this directory (the report covers them all)."""
        return list(self.manifest["presets"])

    def _json(self, cell: Cell) -> Path:
        return self.root / "cells" / f"{cell.id}.json"

    def _arrays(self, cell: Cell) -> Path:
        return self.root / "cells" / f"{cell.id}.npz"

    def record(self, cell: Cell) -> dict[str, Any] | None:
        """The stored record of ``cell`` (done or failed), or None if it never finished."""
        path = self._json(cell)
        return _read_json(path) if path.exists() else None

    def is_done(self, cell: Cell) -> bool:
        """Whether ``cell`` has a finished result computed under its current settings.

        A finished result with another fingerprint (the method's defaults or the cell's options
        changed since) raises ``ValueError`` naming the file: silently recomputing would overwrite
        it, silently keeping it would report numbers of other settings.
        """
        record = self.record(cell)
        if record is None or record.get("status") != "done":
            return False
        if record.get("fingerprint") != cell_fingerprint(cell):
            raise InputError(
                f"{self._json(cell)} was computed with other settings than cell {cell.id} has now "
                "(changed method defaults or options); use another --out or delete that file to recompute it"
            )
        return True

    def pending(self, cells: list[Cell]) -> list[Cell]:
        """The cells without a finished result, in order."""
        return [cell for cell in cells if not self.is_done(cell)]

    def write(self, cell: Cell, result: dict[str, Any]) -> Path:
        """Store a result of :func:`~deepirl.reproduce.cells.run_cell_safely`: maps first, then the record."""
        record = result["record"]
        if record["id"] != cell.id:
            raise InputError(f"result of cell {record['id']} handed in for cell {cell.id}")
        if result["arrays"]:
            buffer = io.BytesIO()
            np.savez(buffer, **result["arrays"])
            atomic_write(self._arrays(cell), lambda file: file.write(buffer.getvalue()))
        return write_json(self._json(cell), record)

    def arrays(self, cell: Cell) -> dict[str, np.ndarray]:
        """The reward maps of a finished cell: ``learned`` and ``truth``, ``[H, W]``."""
        with np.load(self._arrays(cell)) as data:
            return {name: data[name] for name in data.files}
