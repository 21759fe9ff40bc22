"""A saved cost model of ``deepirl train --data`` on the command line: telling it from a reward
model by the class its description names, loading it with the settings it was trained with,
``deepirl predict --map`` and ``deepirl evaluate --data``, and what its pictures show as the map
(``train --data``'s pictures and ``deepirl forecast`` use it too).
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError
from .files import write_record

__all__ = ["load_saved_model", "load_navigation_model", "model_cell", "predict_map", "evaluate_data", "map_picture",
           "base_arguments"]


def load_saved_model(directory: Path, *, cost_network: bool, needed: str) -> tuple[Any, dict[str, Any]]:
    """The model saved in ``directory`` (:func:`deepirl.saved.load_model`: either kind) and its metadata,
    refused unless it is a cost network (``cost_network``) or a reward model (not).

    Args:
        directory: a saved model directory (``--model``).
        cost_network: whether the command needs a cost network of ``deepirl train --data``, else a reward model.
        needed: what the refusal says after naming what ``directory`` holds ("--map needs a cost network …").

    Returns:
        The model and its description's metadata (``{}`` when it holds no JSON object).

    Raises:
        InputError: what :func:`deepirl.saved.load_model` refuses, or a model of the other kind, naming
            ``directory`` and the class it holds.
    """
    from ..navigation.network import COST_NETWORK_CLASSES
    from ..saved import load_model, read_model_info

    model = load_model(directory)
    holds_cost_network = isinstance(model, COST_NETWORK_CLASSES)
    if holds_cost_network != cost_network:
        holds = "a cost network of deepirl train --data" if holds_cost_network else "a reward model"
        raise InputError(f"{directory} holds {holds} ({type(model).__name__}); {needed}")
    metadata = read_model_info(directory).get("metadata")
    return model, metadata if isinstance(metadata, dict) else {}  # models saved from Python may carry anything


def load_navigation_model(directory: Path, needed: str) -> tuple[Any, dict[str, Any], Any]:
    """The cost network in ``directory``, its metadata, and the :class:`NavigationConfig` it was trained with.

    Args:
        directory: a saved model directory (``--model``), of this deepirl or an older one (``spec.json``).
        needed: what refusing a reward model says after naming it (:func:`load_saved_model`).

    Returns:
        The network, its metadata and its training settings.

    Raises:
        InputError: what :func:`load_saved_model` refuses, or metadata whose settings are not deepirl's.
    """
    from ..navigation.config import NavigationConfig

    network, metadata = load_saved_model(directory, cost_network=True, needed=needed)
    settings = dict(metadata.get("navigation") or {})
    if "hidden" in settings:
        settings["hidden"] = tuple(settings["hidden"])
    try:
        config = NavigationConfig(**settings)
    except TypeError as error:
        raise InputError(f"{directory}: its metadata's navigation settings are not deepirl's: {error}") from None
    return network, metadata, config


def model_cell(cell: int | None, metadata: dict[str, Any]) -> int | None:
    """The cell size a command pools maps with: ``--cell`` when given, else the one the model was
    trained with (``deepirl train --cell``, saved in its metadata), else None (the maps' own)."""
    return cell if cell is not None else metadata.get("cell")


def predict_map(args: argparse.Namespace) -> int:
    """``deepirl predict --model RUN/model --map FILE --out R.npy [--png R.png]``: reward = -cost."""
    from ..figures import save_figure
    from ..navigation.maps import load_map
    from .files import replaced_note, save_array

    network, metadata, _ = load_navigation_model(args.model, "--map needs a cost network of deepirl train --data (use --features)")
    features = load_map(args.map, model_cell(args.cell, metadata))
    reward = -np.asarray(network(features), np.float64)
    replaced = save_array(args.out, reward)
    print(f"reward (= -cost) {tuple(reward.shape)} in [{reward.min():.4g}, {reward.max():.4g}] -> {args.out}{replaced_note(replaced)}")
    if args.png is not None:
        from ..navigation.cost_figures import path_figure

        save_figure(path_figure(-reward, **base_arguments(features, metadata.get("channels")), title=str(args.map)), args.png)
        print(f"cost map picture -> {args.png}")
    return 0


def evaluate_data(args: argparse.Namespace) -> int:
    """``deepirl evaluate --model RUN/model --data DIR2 [--out M.json]``."""
    from ..navigation.datadir import load_dataset
    from ..navigation.scores import evaluate_dataset
    from .files import replaced_note

    network, metadata, config = load_navigation_model(args.model, "--data needs a cost network of deepirl train --data (use --env)")
    dataset = load_dataset(args.data, connectivity=config.connectivity, fill_gaps=args.fill_gaps, drop_repeats=args.drop_repeats,
                           cell=model_cell(args.cell, metadata))
    if dataset.num_channels != network.channels:
        raise InputError(f"{args.data} maps have {dataset.num_channels} channels; the model takes {network.channels}")
    scores = evaluate_dataset(network, float(metadata.get("constant_cost", 1.0)), dataset, config, seed=args.seed or 0)
    learned, constant = scores["learned"], scores["constant"]
    print(f"{dataset.summary()}:")
    print(f"  {'':24}{'learned':>10}{'constant':>10}")
    for key, label in (("nll_per_move", "NLL per move"), ("hausdorff_most_likely", "MHD most likely (cells)"),
                       ("hausdorff_sampled", f"MHD {scores['samples']} sampled"), ("most_likely_reached_goal", "most likely reaches goal")):
        print(f"  {label:24}{learned[key]:>10.4f}{constant[key]:>10.4f}")
    scores["beats_constant"] = bool(learned["nll_per_move"] < constant["nll_per_move"])
    if not scores["beats_constant"]:
        print(f"WARNING: the learned cost is not better than the best constant cost ({constant['cost']:.4g}) on these "
              f"paths: NLL per move {learned['nll_per_move']:.4f} against {constant['nll_per_move']:.4f}")
    if args.out is not None:
        existed = args.out.exists()
        write_record(args.out, {"data": str(args.data), "model": str(args.model), **scores})
        print(f"-> {args.out}{replaced_note(existed)}")
    return 0


def map_picture(features: Any, channels: Any) -> Any:
    """What a figure shows as the map: the terrain colours when the channels are the town's, else the features
    (which :func:`~deepirl.navigation.cost_figures.path_figure` draws in colour when they are an image's:
    :func:`~deepirl.navigation.map_images.rgb_image`)."""
    from ..navigation.map_images import terrain_image
    from ..navigation.terrain import TERRAIN_COLOURS, TERRAINS

    if channels is not None and tuple(channels)[:len(TERRAINS)] == TERRAINS:
        return terrain_image(features, TERRAIN_COLOURS)
    return features


def base_arguments(features: Any, channels: Any) -> dict[str, Any]:
    base = map_picture(features, channels)
    return {"base": base} if base is not features else {"base": features, "channel_names": None if channels is None else list(channels)}
