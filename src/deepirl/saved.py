"""Saved reward models: a directory that rebuilds a trained model with identical predictions.

A saved model is a directory holding two files:

* ``model.json`` — the format name and version, a description of the model's *skeleton* (its class,
  feature depth, hidden widths, the inner model of a :class:`~deepirl.rewards.StandardisedReward` …), the
  dtype, and free-form ``metadata`` (the training configuration, the world it was trained on …).
* ``weights.eqx`` — every array leaf, written by ``eqx.tree_serialise_leaves``: weights, biases and
  the feature scaler's mean and std.

:func:`load_model` builds the skeleton from ``model.json`` (shapes only, nothing is initialised) and
deserialises ``weights.eqx`` into it, so the loaded model computes exactly what the saved one did.
Both files are written to temporary names and moved into place with ``os.replace``: an interrupted
save leaves the previous pair (or nothing), never a half-written file under the final name.

The description is the model's ``spec()``, and ``from_spec(spec, dtype)`` on the class it names
rebuilds the skeleton: the saveable classes are the model types of the registered methods
(:mod:`deepirl.methods`). Built in: :class:`~deepirl.rewards.LinearReward`, :class:`~deepirl.rewards.MLPReward`, :class:`~deepirl.rewards.ConvReward`,
:class:`~deepirl.rewards.StandardisedReward` around any of them, and the baselines'
:class:`~deepirl.baselines.LinearMaxEntResult`, :class:`~deepirl.baselines.GPIRLResult` and
:class:`~deepirl.baselines.NPBFIRLResult` (its kept samples and chain history).
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import uuid
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .baselines.gpirl import GPIRLResult
from .baselines.linear_maxent import LinearMaxEntResult
from .baselines.npbfirl import NPBFIRLResult
from .errors import DeepIRLWarning, InputError
from .rewards import ConvReward, FeatureScaler, LinearReward, MLPReward, StandardisedReward

__all__ = [
    "FORMAT",
    "FORMAT_VERSION",
    "SavedModel",
    "save_model",
    "load_model",
    "read_model_info",
    "predict",
    "check_features",
    "feature_depth",
    "model_from_spec",
    "atomic_write",
    "write_json",
    "json_ready",
]

FORMAT = "deepirl-model"
#: Bumped whenever a saved directory written by an older version could not be read back exactly.
FORMAT_VERSION = 1
MODEL_FILE = "model.json"
WEIGHTS_FILE = "weights.eqx"

SavedModel = LinearReward | MLPReward | ConvReward | StandardisedReward | LinearMaxEntResult | GPIRLResult | NPBFIRLResult


# --- atomic writes ---------------------------------------------------------------------------------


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


# --- describing a model and rebuilding its skeleton ------------------------------------------------


def _model_classes() -> dict[str, type]:
    """The saveable classes by name: the model types of every registered method (:mod:`deepirl.methods`)."""
    from .methods import model_classes

    return model_classes()


def _describe(model: Any) -> dict[str, Any]:
    """The JSON description (``model.spec()``) from which :func:`_skeleton` rebuilds ``model``'s structure."""
    classes = _model_classes()
    if not any(isinstance(model, cls) for cls in classes.values()):
        names = list(classes)
        raise InputError(
            f"cannot save a {type(model).__name__}; saved models are {', '.join(names[:-1])} or {names[-1]}"
        )
    return model.spec()


def model_from_spec(spec: dict[str, Any], dtype: Any) -> Any:
    """A model of the described structure, by its class's ``from_spec`` (values are irrelevant: under
    ``eval_shape`` nothing is computed, and :func:`load_model` reads the weights into it)."""
    kind = spec["class"]
    classes = _model_classes()
    if kind not in classes:
        raise InputError(f"unknown model class {kind!r}")
    return classes[kind].from_spec(spec, dtype)



def _skeleton(spec: dict[str, Any], dtype: Any) -> Any:
    """The model's structure with ``ShapeDtypeStruct`` leaves: nothing is initialised or computed."""
    return eqx.filter_eval_shape(model_from_spec, spec, dtype)


def _model_dtype(model: Any) -> str:
    """The dtype of the model's floating parameters (the first inexact leaf)."""
    leaves = [leaf for leaf in jax.tree.leaves(model) if eqx.is_inexact_array(leaf)]
    return str(leaves[0].dtype)


# --- save and load -------------------------------------------------------------------------------


def save_model(model: SavedModel, directory: str | os.PathLike, *, metadata: dict[str, Any] | None = None) -> Path:
    """Save ``model`` to ``directory`` (created if missing): ``model.json`` and ``weights.eqx``.

    ``metadata`` must be JSON-serialisable; it is stored as is and returned by :func:`read_model_info`.
    """
    directory = Path(directory)
    spec = _describe(model)
    record = {
        "format": FORMAT,
        "version": FORMAT_VERSION,
        "model": spec,
        "dtype": _model_dtype(model),
        "metadata": {} if metadata is None else metadata,
    }
    json.dumps(record)  # fail on unserialisable metadata before anything is written
    if directory.exists() and not directory.is_dir():
        raise InputError(f"cannot save a model to {directory}: it exists and is not a directory")
    directory.mkdir(parents=True, exist_ok=True)
    buffer = io.BytesIO()
    eqx.tree_serialise_leaves(buffer, model)
    weights = buffer.getvalue()
    # The description records the digest of its weights, so a save interrupted between the two
    # replacements (new weights, old description) is detected on loading instead of mixing models.
    record["weights_sha256"] = hashlib.sha256(weights).hexdigest()
    atomic_write(directory / WEIGHTS_FILE, lambda file: file.write(weights))
    write_json(directory / MODEL_FILE, record)
    return directory


def read_model_info(directory: str | os.PathLike) -> dict[str, Any]:
    """The checked contents of a saved model's ``model.json`` (format, model description, metadata)."""
    directory = Path(directory)
    if not directory.is_dir():
        raise InputError(f"no saved model at {directory}: not a directory")
    path = directory / MODEL_FILE
    if not path.is_file():
        raise InputError(f"no saved model at {directory}: {path} is missing")
    try:
        record = json.loads(path.read_bytes().decode("utf-8"))
    except UnicodeDecodeError as error:  # a binary file under the JSON name
        raise InputError(f"{path} is not a text file ({error.reason} at byte {error.start})") from None
    except json.JSONDecodeError as error:
        raise InputError(f"{path} is not valid JSON ({error})") from None
    if not isinstance(record, dict) or record.get("format") != FORMAT:
        raise InputError(f"{path} is not a deepirl model description (no \"format\": \"{FORMAT}\")")
    if record.get("version") != FORMAT_VERSION:
        raise InputError(
            f"{path} has format version {record.get('version')!r}; this deepirl reads version {FORMAT_VERSION}"
        )
    return record


def load_model(directory: str | os.PathLike) -> SavedModel:
    """The model saved in ``directory`` by :func:`save_model`, with bit-identical parameters."""
    directory = Path(directory)
    record = read_model_info(directory)
    weights = directory / WEIGHTS_FILE
    if not weights.is_file():
        raise InputError(f"no saved model at {directory}: {weights} is missing")
    data = weights.read_bytes()
    if "weights_sha256" not in record:
        raise InputError(f"{directory / MODEL_FILE} has no \"weights_sha256\": cannot check {weights} against it")
    if hashlib.sha256(data).hexdigest() != record["weights_sha256"]:
        raise InputError(
            f"{weights} does not match {directory / MODEL_FILE} (truncated, changed, or from an interrupted or mixed save)"
        )
    try:
        skeleton = _skeleton(record["model"], jnp.dtype(record["dtype"]))
    except (KeyError, TypeError, ValueError) as error:  # ValueError: InputError from a builder too
        detail = str(error) if isinstance(error, InputError) else repr(error)
        raise InputError(f"{directory / MODEL_FILE} has an invalid model description ({detail})") from None
    try:
        # Equinox refuses a stored array whose shape differs from the skeleton's.
        return eqx.tree_deserialise_leaves(io.BytesIO(data), skeleton)
    except (RuntimeError, EOFError, OSError, ValueError) as error:
        raise InputError(f"{weights} does not fit {directory / MODEL_FILE}: {error.__cause__ or error}") from None


# --- prediction ------------------------------------------------------------------------------------


def feature_depth(model: SavedModel) -> int:
    """The feature depth ``D`` the model expects (its description's ``in_features``)."""
    return int(model.spec()["in_features"])


def _cell(index: tuple[int, ...], names: tuple[str, ...]) -> str:
    """``row 2, col 0, channel 1``: a cell named by its axes (docs/conventions.md)."""
    return ", ".join(f"{name} {int(i)}" for name, i in zip(names, index))


#: Axis names of features and rewards by their number of axes: maps ``[H, W, D]`` / ``[H, W]``,
#: per-state arrays ``[S, D]`` / ``[S]``.
FEATURE_AXES = {3: ("row", "col", "channel"), 2: ("state", "channel")}
REWARD_AXES = {2: ("row", "col"), 1: ("state",)}


def _first_bad(bad: np.ndarray, values: np.ndarray, axes: dict[int, tuple[str, ...]] = FEATURE_AXES) -> str:
    """``row 2, col 0, channel 1 (nan); 7 cells in all`` for the first True cell of ``bad``."""
    first = tuple(np.argwhere(bad)[0])
    count = int(bad.sum())
    more = f"; {count} cells in all" if count > 1 else ""
    return f"{_cell(first, axes[bad.ndim])} ({values[first].item()!r}){more}"


def check_features(model: SavedModel, features: Any, *, name: str = "features") -> np.ndarray:
    """``features`` as an array of the model's float dtype, after the checks :func:`predict` makes.

    Refused with an :class:`InputError` that starts with ``name`` (a file name, say): anything but
    real numbers (strings, objects, complex), a layout other than ``[H, W, D]`` / ``[S, D]``, a depth
    other than the model's, no states, and a non-finite value (named by its first cell), including a
    finite value that overflows the model's dtype. Integer and boolean features (0/1 indicators, counts)
    are converted with a :class:`~deepirl.DeepIRLWarning`: the model computes in floating point, and
    an integer array is as often a wrong file as an intended input.
    """
    features = np.asarray(features)
    # Kinds: b bool, i/u integers, f floats. Complex, strings, objects, dates have no meaning here.
    if features.dtype.kind not in "biuf":
        raise InputError(f"{name}: features must be real numbers, got dtype {features.dtype}")
    depth = feature_depth(model)
    if features.ndim not in (2, 3) or features.shape[-1] != depth:
        got = f": depth {features.shape[-1]}, the model's is {depth}" if features.ndim in (2, 3) else ""
        raise InputError(
            f"{name}: the model expects features [H, W, {depth}] or [S, {depth}], "
            f"got shape {tuple(features.shape)}{got}"
        )
    inner = getattr(model, "model", model)  # a StandardisedReward's network
    if isinstance(inner, ConvReward) and features.ndim != 3:
        # Per-state rows have no spatial layout for the convolutions to use.
        raise InputError(f"{name}: a ConvReward expects features [H, W, {depth}] (a map), got shape {tuple(features.shape)}")
    if features.size == 0:
        raise InputError(f"{name}: no states (shape {tuple(features.shape)})")
    dtype = np.dtype(_model_dtype(model))
    if features.dtype.kind in "biu":
        warnings.warn(
            f"{name}: {features.dtype} features converted to {dtype}, the model's dtype", DeepIRLWarning, stacklevel=3
        )
    else:
        bad = ~np.isfinite(features)
        if bad.any():
            raise InputError(f"{name}: features are not finite at {_first_bad(bad, features)}")
    with np.errstate(over="ignore"):
        converted = features.astype(dtype)
    overflow = ~np.isfinite(converted)
    if overflow.any():
        raise InputError(f"{name}: features overflow {dtype} at {_first_bad(overflow, features)}")
    _check_transform_domain(model, converted, name)
    return converted


def _check_transform_domain(model: SavedModel, features: np.ndarray, name: str) -> None:
    """A ``log1p`` feature transform is defined for features > -1 only; below, the reward is NaN."""
    scaler = getattr(model, "scaler", None)
    if isinstance(scaler, FeatureScaler) and scaler.transform == "log1p":
        bad = ~(features > -1)
        if bad.any():
            raise InputError(
                f"{name}: the model's log1p feature transform needs features > -1, got {_first_bad(bad, features)}"
            )


def predict(model: SavedModel, features: Any, *, name: str = "features") -> np.ndarray:
    """The model's reward for ``features``: ``[H, W, D] → [H, W]`` or ``[S, D] → [S]``, any size.

    ``D`` must be the model's feature depth; a :class:`~deepirl.rewards.ConvReward` needs a map ``[H, W, D]``.
    The features are checked by :func:`check_features` (errors start with ``name``). A reward that is
    not finite all the same (finite features too large for the network) is an :class:`InputError`
    naming its first cell, never a NaN in the result.
    """
    features = check_features(model, features, name=name)
    reward = np.asarray(model(jnp.asarray(features)))
    bad = ~np.isfinite(reward)
    if bad.any():
        first = tuple(np.argwhere(bad)[0])
        raise InputError(
            f"{name}: the model's reward is not finite at {_first_bad(bad, reward, REWARD_AXES)} although the "
            f"features are finite; features there: {features[first].tolist()}"
        )
    return reward
