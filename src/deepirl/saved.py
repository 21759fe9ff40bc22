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
save leaves the previous pair (or nothing), never a half-written file under the final name
(:mod:`deepirl.storage`, which cost networks share).

The description is the model's ``spec()``, and ``from_spec(spec, dtype)`` on the class it names
rebuilds the skeleton. A model that wraps another (standardised inputs, the input warp) describes it
under the key ``"model"``: the inner model is rebuilt first and handed over, ``from_spec(spec, dtype,
inner)``, so that no model class needs this module. The saveable classes are the model types of the registered methods
(:mod:`deepirl.methods`) and the classes registered with :func:`register_model_classes`. Built in:
:class:`~deepirl.rewards.LinearReward`, :class:`~deepirl.rewards.MLPReward`, :class:`~deepirl.rewards.ConvReward`,
:class:`~deepirl.rewards.StandardisedReward` around any of them, the baselines'
:class:`~deepirl.baselines.LinearMaxEntResult`, :class:`~deepirl.baselines.GPIRLResult` and
:class:`~deepirl.baselines.NPBFIRLResult` (its kept samples and chain history), and the own-data cost
networks :class:`~deepirl.navigation.network.ConvCost`, :class:`~deepirl.navigation.network.MLPCost` and
:class:`~deepirl.navigation.network.LinearCost`, which the top-level package registers by their module's
name (:func:`register_model_module`: imported on the first save or load, so neither this module nor
:mod:`deepirl.navigation` imports the other, and ``import deepirl`` does not load the own-data package).

An older deepirl saved cost networks in a format of their own: ``spec.json`` (format
``"deepirl-navigation-cost"``, version 1, the network's description under ``"network"``) beside the same
``weights.eqx``. :func:`load_model` and :func:`read_model_info` read such a directory too (its
``"kind"`` names the class), and :func:`save_model` replaces it.
"""

from __future__ import annotations

import importlib
import os
import warnings
from pathlib import Path
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .baselines.gpirl import GPIRLResult
from .baselines.linear_maxent import LinearMaxEntResult
from .baselines.npbfirl import NPBFIRLResult
from .errors import DeepIRLWarning, InputError
from .rewards import ConvReward, FeatureScaler, LinearReward, MLPReward, StandardisedReward
from .storage import ModuleFormat, load_module, read_description, save_module

__all__ = [
    "FORMAT",
    "FORMAT_VERSION",
    "SavedModel",
    "register_model_classes",
    "register_model_module",
    "save_model",
    "load_model",
    "read_model_info",
    "predict",
    "check_features",
    "feature_depth",
    "model_from_spec",
]

FORMAT = "deepirl-model"
#: Bumped whenever a saved directory written by an older version could not be read back exactly.
FORMAT_VERSION = 1
MODEL_FILE = "model.json"

#: The reward models: what :func:`predict` applies (the registered classes, the cost networks, are saved
#: and loaded alike, and applied to a map by calling them).
SavedModel = LinearReward | MLPReward | ConvReward | StandardisedReward | LinearMaxEntResult | GPIRLResult | NPBFIRLResult


# --- describing a model and rebuilding its skeleton ------------------------------------------------


#: The saveable classes that are no method's model type, by name (:func:`register_model_classes`).
_REGISTERED: dict[str, type] = {}


def register_model_classes(*classes: type) -> None:
    """Make ``classes`` saveable beside the registered methods' model types (:mod:`deepirl.methods`).

    A saved description names its class, so every class needs a name no other saveable class has,
    ``spec()`` (the JSON description, its ``"class"`` the class's name) and ``from_spec(spec, dtype)``
    (the skeleton :func:`load_model` reads the weights into). Registering a class again does nothing.

    Args:
        classes: the classes (the own-data cost networks, registered by :mod:`deepirl`).

    Raises:
        InputError: a class without ``spec`` and ``from_spec``, or a name another saveable class has.
    """
    for cls in classes:
        if not (callable(getattr(cls, "spec", None)) and callable(getattr(cls, "from_spec", None))):
            raise InputError(f"model class {cls.__name__} needs spec() and from_spec(spec, dtype)")
        known = _model_classes().get(cls.__name__)
        if known is not None and known is not cls:
            raise InputError(f"a saveable model class named {cls.__name__} is already known ({known.__module__})")
        _REGISTERED[cls.__name__] = cls


#: Modules whose saveable classes are registered on the first save or load (:func:`register_model_module`):
#: module name -> the name of its tuple of classes.
_PENDING_MODULES: dict[str, str] = {}


def register_model_module(module: str, attribute: str) -> None:
    """Register the classes ``module.attribute`` (a tuple) with :func:`register_model_classes` on the
    first save or load, not now: ``import deepirl`` names the own-data cost networks this way, so that
    it does not import the own-data package for them.

    Args:
        module: the module's full name (``"deepirl.navigation.network"``).
        attribute: the name of its tuple of saveable classes (``"COST_NETWORK_CLASSES"``).
    """
    _PENDING_MODULES[module] = attribute


def _registered_classes() -> dict[str, type]:
    """The classes of :func:`register_model_classes` by name, the pending modules' imported first."""
    for module in list(_PENDING_MODULES):
        attribute = _PENDING_MODULES.pop(module)  # first: registering looks the classes up again
        try:
            register_model_classes(*getattr(importlib.import_module(module), attribute))
        except BaseException:
            _PENDING_MODULES[module] = attribute  # not registered: tried again on the next save or load
            raise
    return _REGISTERED


def _model_classes() -> dict[str, type]:
    """The saveable classes by name: the model types of every registered method (:mod:`deepirl.methods`),
    then the classes of :func:`register_model_classes` and :func:`register_model_module`."""
    from .methods import model_classes

    return {**model_classes(), **_registered_classes()}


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
    if "model" in spec:  # a wrapper: its inner model first (module doc)
        return classes[kind].from_spec(spec, dtype, model_from_spec(spec["model"], dtype))
    return classes[kind].from_spec(spec, dtype)



def _skeleton(spec: dict[str, Any], dtype: Any) -> Any:
    """The model's structure with ``ShapeDtypeStruct`` leaves: nothing is initialised or computed."""
    return eqx.filter_eval_shape(model_from_spec, spec, dtype)


def _model_dtype(model: Any) -> str:
    """The dtype of the model's floating parameters (the first inexact leaf)."""
    leaves = [leaf for leaf in jax.tree.leaves(model) if eqx.is_inexact_array(leaf)]
    return str(leaves[0].dtype)


# --- save and load -------------------------------------------------------------------------------


#: The saved model's files (:mod:`deepirl.storage`): ``model.json`` holds the description.
MODEL = ModuleFormat(FORMAT, FORMAT_VERSION, MODEL_FILE, "model", "model", "deepirl model description")
#: The cost networks' files of an older deepirl (module doc): ``spec.json``, the description under ``"network"``.
LEGACY_COST_NETWORK = ModuleFormat("deepirl-navigation-cost", 1, "spec.json", "network", "cost network", "cost network description")
#: The class each ``"kind"`` of a :data:`LEGACY_COST_NETWORK` description is.
LEGACY_COST_CLASSES = {"conv": "ConvCost", "mlp": "MLPCost", "linear": "LinearCost"}


def save_model(model: Any, directory: str | os.PathLike, *, metadata: dict[str, Any] | None = None) -> Path:
    """Save ``model`` to ``directory`` (created if missing): ``model.json`` and ``weights.eqx``.

    ``metadata`` must be JSON-serialisable; it is stored as is and returned by :func:`read_model_info`.
    A cost network's ``spec.json`` of an older deepirl (module doc) in ``directory`` described the
    weights this save replaces, and is removed once the new pair is in place.

    Args:
        model: a saveable model: a reward network or a baseline's result (:data:`SavedModel`), or an
            own-data cost network (:func:`register_model_classes`).
        directory: the directory to write, created with its parents if missing; its two files are replaced.
        metadata: a JSON-serialisable dict stored with the model; None: ``{}``.

    Returns:
        ``directory`` as a :class:`~pathlib.Path`.

    Raises:
        InputError: a model of no saveable class, metadata that is not JSON-serialisable (nothing is written
            then), a ``directory`` that exists and is not a directory, or a file that cannot be written.
    """
    directory = save_module(model, directory, MODEL, structure=_describe(model), dtype=_model_dtype(model), metadata=metadata)
    if _is_legacy(directory):
        legacy = directory / LEGACY_COST_NETWORK.description_file
        try:
            legacy.unlink()
        except OSError as error:
            raise InputError(f"cannot remove {legacy}, which described the weights replaced: {error.strerror or error}") from None
    return directory


def _is_legacy(directory: Path) -> bool:
    """Whether ``directory`` holds a readable description of :data:`LEGACY_COST_NETWORK`."""
    try:
        read_description(directory, LEGACY_COST_NETWORK)
    except InputError:
        return False
    return True


def _format_of(directory: str | os.PathLike) -> ModuleFormat:
    """The format of the directory's saved model: :data:`MODEL` unless only a legacy ``spec.json`` is there."""
    directory = Path(directory)
    legacy = directory / LEGACY_COST_NETWORK.description_file
    return LEGACY_COST_NETWORK if legacy.is_file() and not (directory / MODEL_FILE).exists() else MODEL


def _legacy_description(network: Any) -> dict[str, Any]:
    """A :data:`LEGACY_COST_NETWORK` description as the current format's: its class named from its ``"kind"``."""
    kind = network.get("kind") if isinstance(network, dict) else None
    if kind not in LEGACY_COST_CLASSES:
        raise InputError(f"unknown cost network kind {kind!r}; kinds: {', '.join(LEGACY_COST_CLASSES)}")
    return {"class": LEGACY_COST_CLASSES[kind], **network}


def read_model_info(directory: str | os.PathLike) -> dict[str, Any]:
    """The checked contents of a saved model's description.

    Args:
        directory: a directory written by :func:`save_model`, or a cost network's of an older deepirl
            (``spec.json``, module doc).

    Returns:
        The description: ``"format"`` and ``"version"`` as written, ``"model"`` (the model's description,
        its ``"class"`` the class :func:`load_model` returns), ``"dtype"``, ``"metadata"`` and
        ``"weights_sha256"``. An older cost network's ``"network"`` is returned as ``"model"``, its
        class named from its ``"kind"``.

    Raises:
        InputError: a missing directory or description, or one that is not valid JSON of a format and
            version this deepirl reads.
    """
    kind = _format_of(directory)
    record = read_description(directory, kind)
    if kind is MODEL:
        return record
    path = Path(directory) / kind.description_file
    try:
        description = _legacy_description(record.pop(kind.structure_key))
    except InputError as error:
        raise InputError(f"{path} has an invalid {kind.what} description ({error})") from None
    return {**record, "model": description}


def load_model(directory: str | os.PathLike) -> Any:
    """The model saved in ``directory`` by :func:`save_model`, with bit-identical parameters.

    A cost network saved by an older deepirl (``spec.json``, module doc) loads too.

    Args:
        directory: a directory written by :func:`save_model`, or a cost network's of an older deepirl.

    Returns:
        The model, of the class its description names (a :data:`SavedModel` or a cost network), in the
        dtype it was saved in.

    Raises:
        InputError: a missing directory or file, a description that is not valid JSON of this format and
            version or describes no known model, or ``weights.eqx`` not matching it (SHA-256 or array shapes).
    """
    kind = _format_of(directory)
    if kind is MODEL:
        return load_module(directory, MODEL, _skeleton)
    return load_module(directory, kind, lambda network, dtype: _skeleton(_legacy_description(network), dtype))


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
    if isinstance(model, tuple(_registered_classes().values())):  # saveable, not a reward model: a cost network, say
        raise InputError(f"{name}: predict applies a reward model; a {type(model).__name__} is applied by calling it")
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

    Args:
        model: a trained or loaded model (:data:`SavedModel`).
        features: real features ``[H, W, D]`` or ``[S, D]``; integer and boolean ones are converted to the
            model's dtype with a :class:`~deepirl.DeepIRLWarning`.
        name: what the features are called at the start of an error message (a file name, say).

    Returns:
        The reward as a NumPy array ``[H, W]`` or ``[S]`` in the model's dtype, finite.

    Raises:
        InputError: features refused by :func:`check_features`, or a reward that is not finite.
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
