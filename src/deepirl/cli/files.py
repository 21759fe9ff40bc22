"""Reading and writing user files.

Every file the command line reads goes through :func:`load_array` or :func:`read_json`, so a damaged
or foreign file is an InputError naming it (one line), never a NumPy, zipfile or JSON traceback.
OSErrors (a missing file, a directory) pass through: :func:`deepirl.cli.main` reports them in one
line with the path.
"""

from __future__ import annotations

import json
import pickle
import zipfile
import zlib
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError

#: What NumPy raises for a file that is not (or no longer) an .npy/.npz it can read.
_ARRAY_FILE_ERRORS = (ValueError, EOFError, zipfile.BadZipFile, zlib.error, pickle.UnpicklingError)


# --- reading ---------------------------------------------------------------------------------------


def read_json(path: Path, *, what: str, hint: str = "") -> Any:
    """The JSON in ``path``; a file that is not JSON text is an InputError naming it (``what`` it is)."""
    try:
        return json.loads(path.read_bytes().decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as error:
        raise InputError(f"{path} is not valid JSON, so not a {what} ({error}){hint}") from None


def split_array_spec(text: str) -> tuple[Path, str | None]:
    """``F.npz:KEY`` -> ``(F.npz, KEY)``; any other text is a path (a colon elsewhere is part of it)."""
    path, colon, key = text.rpartition(":")
    if colon and path.lower().endswith(".npz"):
        return Path(path), key
    return Path(text), None


def _array_file_problem(error: Exception) -> str:
    """Why NumPy could not read a file, in a few words."""
    if isinstance(error, EOFError):
        return "empty or truncated"
    if isinstance(error, (zipfile.BadZipFile, zlib.error)):
        return f"a damaged .npz archive: {error}"
    if "pickled" in str(error) or "Object arrays" in str(error):
        return "not .npy/.npz numbers (text, a pickle, or Python objects)"
    return str(error).split(". ")[0]


def _npz_member(archive: Any, path: Path, key: str | None) -> np.ndarray:
    names = list(archive.files)
    if key is None:
        if len(names) == 1:
            return archive[names[0]]
        if not names:
            raise InputError(f"{path} is an .npz archive without arrays")
        raise InputError(f"{path} holds {len(names)} arrays ({', '.join(names)}); choose one as {path}:KEY")
    if key not in names:
        raise InputError(f"{path} has no array {key!r}; its arrays: {', '.join(names) or 'none'}")
    return archive[key]


def load_array(text: str) -> np.ndarray:
    """The array of ``F.npy``, the only array of ``F.npz``, or array ``KEY`` of ``F.npz:KEY``.

    Nothing is unpickled (``allow_pickle=False``): an object array is refused, not executed.
    """
    path, key = split_array_spec(text)
    with open(path, "rb") as file:
        try:
            loaded = np.load(file, allow_pickle=False)
            if isinstance(loaded, np.lib.npyio.NpzFile):
                with loaded:  # members are read (and their CRCs checked) here
                    return np.asarray(_npz_member(loaded, path, key))
        except InputError:
            raise
        except _ARRAY_FILE_ERRORS as error:
            raise InputError(f"{path} is not a readable .npy or .npz file: {_array_file_problem(error)}") from None
    if key is not None:
        raise InputError(f"{path} holds one .npy array, not an .npz archive: drop :{key}")
    return loaded


# --- writing ---------------------------------------------------------------------------------------


def save_array(path: Path, array: np.ndarray) -> bool:
    """Write ``path`` as .npy under exactly that name (np.save would append .npy); True if it replaced a file."""
    from ..storage import atomic_write

    existed = path.exists()
    atomic_write(path, lambda file: np.save(file, array))
    return existed


def replaced_note(existed: bool) -> str:
    """What a command's last line adds when its output file replaced one."""
    return " (replaced the earlier file)" if existed else ""


def write_record(path: Path, record: dict[str, Any]) -> None:
    """A JSON record (metrics.json, evaluate's scores), NumPy values and all."""
    from ..storage import json_ready, write_json

    write_json(path, json_ready(record))


def save_world_arrays(world: Any, path: Path) -> None:
    """``world.npz``: ``true_reward [H, W]`` and ``features_<kind> [H, W, D]`` for every feature kind."""
    from ..storage import atomic_write

    arrays = {"true_reward": np.asarray(world.reward_map)}
    arrays.update({f"features_{kind}": np.asarray(maps) for kind, maps in world.all_features().items()})
    atomic_write(path, lambda file: np.savez(file, **arrays))
