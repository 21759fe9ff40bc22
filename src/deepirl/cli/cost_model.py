"""A saved cost model of ``deepirl train --data`` on the command line: telling it from a benchmark
model, loading it with the settings it was trained with, ``deepirl predict --map`` and ``deepirl
evaluate --data``, and what its pictures show as the map (``train --data``'s pictures and
``deepirl forecast`` use it too).
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError
from .files import write_record

__all__ = ["is_navigation_model", "load_navigation_model", "model_cell", "predict_map", "evaluate_data", "map_picture",
           "base_arguments"]


def is_navigation_model(directory: Path) -> bool:
    from ..navigation.saved_network import SPEC_FILE

    return (Path(directory) / SPEC_FILE).exists()


def load_navigation_model(directory: Path) -> tuple[Any, dict[str, Any], Any]:
    """The cost network in ``directory``, its metadata, and the :class:`NavigationConfig` it was trained with."""
    from ..navigation.saved_network import load_cost_network, read_cost_network_info
    from ..navigation.config import NavigationConfig

    network = load_cost_network(directory)
    metadata = read_cost_network_info(directory).get("metadata") or {}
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

    if not is_navigation_model(args.model):
        raise InputError(f"--map needs a cost model of deepirl train --data; {args.model} is a benchmark model (use --features)")
    network, metadata, _ = load_navigation_model(args.model)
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

    if not is_navigation_model(args.model):
        raise InputError(f"--data needs a cost model of deepirl train --data; {args.model} is a benchmark model (use --env)")
    network, metadata, config = load_navigation_model(args.model)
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
