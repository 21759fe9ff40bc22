"""Files that survive interruption: atomic writes, strict JSON, and saved Equinox modules.

A saved module is a directory of two files (:mod:`deepirl.saved`'s models: reward models and the
own-data cost networks alike):

* a description (``model.json``; an older deepirl's cost networks had ``spec.json``) — the format's
  name and version, the module's structure (its ``spec()``), its dtype, free-form ``metadata`` and
  the SHA-256 of the weights;
* ``weights.eqx`` — every array leaf, written by ``eqx.tree_serialise_leaves``.

Both files are written to temporary names and moved into place with ``os.replace``, weights
first: an interrupted save leaves the previous pair (or nothing), never a half-written file under a
final name, and the digest catches the one mix an interruption can leave (new weights, old
description). Every missing, damaged or mismatched file is an :class:`~deepirl.InputError` that
names it.
"""

from __future__ import annotations

import dataclasses
import hashlib
import io
import json
import os
import uuid
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from .errors import InputError

__all__ = [
    "TEMPORARY_SUFFIX",
    "written_name",
    "atomic_write",
    "json_ready",
    "write_json",
    "ModuleFormat",
    "WEIGHTS_FILE",
    "save_module",
    "read_description",
    "load_module",
]


# --- atomic writes and JSON ------------------------------------------------------------------------


#: The suffix of :func:`atomic_write`'s temporary siblings, ``NAME.PID.HEX.tmp``.
TEMPORARY_SUFFIX = ".tmp"


def written_name(name: str) -> str | None:
    """The file a temporary sibling of :func:`atomic_write` (an old ``NAME.tmp`` too) was for, else None."""
    if not name.endswith(TEMPORARY_SUFFIX):
        return None
    base = name[: -len(TEMPORARY_SUFFIX)]
    parts = base.rsplit(".", 2)
    if len(parts) == 3 and parts[1].isdigit() and len(parts[2]) == 8:
        return parts[0]
    return base


def atomic_write(path: str | os.PathLike, write: Callable[[IO[bytes]], Any]) -> Path:
    """Write ``path`` via ``write(file)`` on a temporary sibling, then ``os.replace`` it into place.

    Readers see the old file or the complete new one, never a partial write. The temporary name is
    this process's own, so two processes writing one file cannot interleave their bytes in a shared
    temporary file and rename the mixture into place (the last complete write wins), and the data
    is fsynced before the rename, so a power cut cannot leave the new name over an empty or partial
    file (delayed allocation). A file system error is an :class:`InputError` naming the file.
    """
    path = Path(path)
    tmp = path.with_name(f"{path.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}{TEMPORARY_SUFFIX}")
    try:
        with open(tmp, "xb") as file:
            write(file)
            file.flush()
            os.fsync(file.fileno())
        os.replace(tmp, path)
    except OSError as error:
        raise InputError(f"cannot write {path}: {error.strerror or error}") from None
    finally:
        try:
            tmp.unlink(missing_ok=True)
        except OSError:  # the directory itself is gone or unusable: the error above says so
            pass
    return path


def json_ready(value: Any) -> Any:
    """Tuples as lists and non-finite floats as None, so records stay strict JSON and compare after a round trip."""
    if isinstance(value, dict):
        return {str(k): json_ready(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_ready(v) for v in value]
    if isinstance(value, (np.floating, float)):
        return float(value) if np.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    return value


def write_json(path: str | os.PathLike, record: Any) -> Path:
    """Write ``record`` as indented JSON, atomically."""
    text = json.dumps(record, indent=2) + "\n"
    return atomic_write(path, lambda file: file.write(text.encode()))


# --- saved modules ---------------------------------------------------------------------------------------


WEIGHTS_FILE = "weights.eqx"


@dataclasses.dataclass(frozen=True)
class ModuleFormat:
    """One kind of saved module: its format tag and version, where its description lives, and what
    the messages call it.

    ``format``/``version`` are written into the description and checked on reading (a version is
    bumped whenever an older directory could not be read back exactly); ``description_file`` is
    the description's name in the directory; ``structure_key`` the description's field holding the
    module's ``spec()``; ``what`` names the kind in messages ("model", "cost network");
    ``description`` is how a description of another format is refused ("deepirl model description").
    """

    format: str
    version: int
    description_file: str
    structure_key: str
    what: str
    description: str


def save_module(
    module: Any, directory: str | os.PathLike, kind: ModuleFormat, *, structure: dict[str, Any], dtype: str,
    metadata: dict[str, Any] | None = None,
) -> Path:
    """Save ``module`` to ``directory`` (created if missing) as ``kind``'s description and ``weights.eqx``.

    ``structure`` is what :func:`load_module`'s ``skeleton`` rebuilds the module from; ``metadata``
    must be JSON-serialisable (refused before anything is written) and is returned by
    :func:`read_description`.
    """
    directory = Path(directory)
    record = {
        "format": kind.format,
        "version": kind.version,
        kind.structure_key: structure,
        "dtype": dtype,
        "metadata": {} if metadata is None else metadata,
    }
    try:
        json.dumps(record)
    except (TypeError, ValueError) as error:
        raise InputError(f"metadata is not JSON-serialisable: {error}") from None
    if directory.exists() and not directory.is_dir():
        raise InputError(f"cannot save a {kind.what} to {directory}: it exists and is not a directory")
    directory.mkdir(parents=True, exist_ok=True)
    buffer = io.BytesIO()
    eqx.tree_serialise_leaves(buffer, module)
    weights = buffer.getvalue()
    # The description records the digest of its weights, so a save interrupted between the two
    # replacements (new weights, old description) is detected on loading instead of mixing modules.
    record["weights_sha256"] = hashlib.sha256(weights).hexdigest()
    atomic_write(directory / WEIGHTS_FILE, lambda file: file.write(weights))
    write_json(directory / kind.description_file, record)
    return directory


def read_description(directory: str | os.PathLike, kind: ModuleFormat) -> dict[str, Any]:
    """The checked contents of a saved module's description: format, version, structure, dtype, metadata."""
    directory = Path(directory)
    if not directory.is_dir():
        raise InputError(f"no saved {kind.what} at {directory}: not a directory")
    path = directory / kind.description_file
    if not path.is_file():
        raise InputError(f"no saved {kind.what} at {directory}: {path} is missing")
    try:
        record = json.loads(path.read_bytes().decode("utf-8"))
    except UnicodeDecodeError as error:  # a binary file under the JSON name
        raise InputError(f"{path} is not a text file ({error.reason} at byte {error.start})") from None
    except json.JSONDecodeError as error:
        raise InputError(f"{path} is not valid JSON ({error})") from None
    if not isinstance(record, dict) or record.get("format") != kind.format:
        raise InputError(f"{path} is not a {kind.description} (no \"format\": \"{kind.format}\")")
    if record.get("version") != kind.version:
        raise InputError(f"{path} has format version {record.get('version')!r}; this deepirl reads version {kind.version}")
    for name in (kind.structure_key, "dtype"):
        if name not in record:
            raise InputError(f"{path} lacks {name!r}")
    return record


def load_module(directory: str | os.PathLike, kind: ModuleFormat, skeleton: Callable[[Any, Any], Any]) -> Any:
    """The module saved by :func:`save_module` in ``directory``, with bit-identical parameters.

    ``skeleton(structure, dtype)`` builds the module's structure from its description (shapes only;
    the weights are read into it). An error it raises is reported as an invalid description.
    """
    directory = Path(directory)
    record = read_description(directory, kind)
    description, weights = directory / kind.description_file, directory / WEIGHTS_FILE
    if not weights.is_file():
        raise InputError(f"no saved {kind.what} at {directory}: {weights} is missing")
    data = weights.read_bytes()
    if "weights_sha256" not in record:
        raise InputError(f"{description} has no \"weights_sha256\": cannot check {weights} against it")
    if hashlib.sha256(data).hexdigest() != record["weights_sha256"]:
        raise InputError(f"{weights} does not match {description} (truncated, changed, or from an interrupted or mixed save)")
    try:
        structure = skeleton(record[kind.structure_key], jnp.dtype(record["dtype"]))
    except (KeyError, TypeError, ValueError) as error:  # ValueError: an InputError of a builder too
        detail = str(error) if isinstance(error, InputError) else repr(error)
        raise InputError(f"{description} has an invalid {kind.what} description ({detail})") from None
    try:
        # Equinox refuses a stored array whose shape differs from the skeleton's.
        return eqx.tree_deserialise_leaves(io.BytesIO(data), structure)
    except (RuntimeError, EOFError, OSError, ValueError) as error:
        raise InputError(f"{weights} does not fit {description}: {error.__cause__ or error}") from None
