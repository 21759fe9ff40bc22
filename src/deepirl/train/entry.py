"""DeepIRL's entry in the method registry (:mod:`deepirl.methods`): its default configs, its fit,
its ``deepirl train`` options and how they set the configs, its convergence note and the network a
sweep cell names.

The registry holds what every method shares; what only DeepIRL's three configs (``model``,
``optimiser``, ``train``) need lives here, so a new network option is one :class:`Option` in
:func:`_option_list` and one field in :func:`_apply_options`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from typing import Any

from ..mce import MCE_STARTS
from ..method_entry import FitSummary, MethodEntry, Option
from ..rewards import CONV_BORDERS, FEATURE_TRANSFORMS, ConvReward, LinearReward, MLPReward, StandardisedReward
from ..validation import positive_int_text, yes_no_text
from ..warp import InputWarp
from .configs import WARP_KINDS, ModelConfig, OptimiserConfig, TrainConfig
from .loop import fit

__all__ = ["deepirl_entry"]


def deepirl_entry() -> MethodEntry:
    """DeepIRL's :class:`MethodEntry` (registered by :mod:`deepirl.methods` as a built-in)."""
    return MethodEntry(
        "deepirl", "DeepIRL", (ModelConfig, OptimiserConfig, TrainConfig), _default_configs, _fit,
        (LinearReward, MLPReward, ConvReward, StandardisedReward, InputWarp), ("train", "iterations"),
        description="deepirl", options=_option_list(),
        apply_options=_apply_options, convergence_note=_convergence_note, single_thread_training=True,
        network=_network,
    )


def _default_configs(*, seed: int = 0) -> dict[str, Any]:
    return {"model": ModelConfig(), "optimiser": OptimiserConfig(), "train": TrainConfig(seed=seed)}


def _fit(problem, configs, *, checkpoint_dir=None, progress=None):
    result = fit(
        problem, configs["model"], configs["optimiser"], configs["train"], checkpoint_dir=checkpoint_dir, progress=progress,
    )
    summary = FitSummary(
        objective=float(result.objective),
        iterations=int(result.iterations),
        converged=bool(result.solver_converged),
        stopped_early=bool(result.stopped_early),
        unconverged_iterations=int(result.unconverged_iterations),
    )
    return result.model, summary


def _given(given: Mapping[str, Any], dest: str, default: Any) -> Any:
    value = given.get(dest)
    return default if value is None else value


def _apply_options(configs: dict[str, Any], given: Mapping[str, Any]) -> dict[str, Any]:
    model, optimiser, train = configs["model"], configs["optimiser"], configs["train"]
    standardise = _given(given, "standardise", model.standardise)
    # Raw features (--no-standardise) drop the default transform, which is part of standardising.
    transform = model.feature_transform if standardise else "identity"
    model = dataclasses.replace(
        model,
        kind=_given(given, "model", model.kind),
        hidden=tuple(_given(given, "hidden", model.hidden)),
        standardise=standardise,
        feature_transform=_given(given, "feature_transform", transform),
        input_warp=_given(given, "input_warp", _default_warp(model, given, standardise)),
        **_conv_fields(model, given),
    )
    optimiser = dataclasses.replace(
        optimiser,
        name=_given(given, "optimiser", optimiser.name),
        learning_rate=_given(given, "lr", optimiser.learning_rate),
        weight_decay=_given(given, "weight_decay", optimiser.weight_decay),
        input_penalty=_given(given, "input_penalty", optimiser.input_penalty),
        layer_decay=tuple(_given(given, "layer_decay", optimiser.layer_decay)),
        input_penalty_warmup=_given(given, "input_penalty_warmup", optimiser.input_penalty_warmup),
    )
    train = dataclasses.replace(
        train,
        iterations=_given(given, "iterations", train.iterations),
        restarts=_given(given, "restarts", train.restarts),
        max_iter=_given(given, "max_iter", train.max_iter),
        horizon=_given(given, "horizon", train.horizon),
        horizon_start=_given(given, "horizon_start", train.horizon_start),
        horizon_discount=_given(given, "horizon_discount", train.horizon_discount),
    )
    return {"model": model, "optimiser": optimiser, "train": train}


def _default_warp(model: Any, given: Mapping[str, Any], standardise: bool) -> int:
    """The defaults' input warp, unless the options chose a network or raw features it cannot go with."""
    kind = _given(given, "model", model.kind)
    return model.input_warp if standardise and kind in WARP_KINDS else 0


def _conv_fields(model: Any, given: Mapping[str, Any]) -> dict[str, Any]:
    """The conv-only fields: as given, else the defaults' — which a non-conv ``--model`` leaves out
    (the study's configs of raw features are a convolutional network's)."""
    kind = _given(given, "model", model.kind)
    names = ("spatial_layers", "border", "symmetric")
    if kind == "conv":
        return {name: _given(given, name, getattr(model, name)) for name in names}
    plain = {f.name: f.default for f in dataclasses.fields(model) if f.name in names}
    return {name: _given(given, name, plain[name]) for name in names}


def _option_list() -> tuple[Option, ...]:
    """DeepIRL's ``deepirl train`` options: the reward network, the optimiser and the trainer's solves."""
    def field(config: str, name: str, show: Callable[[Any], Any] = lambda value: value) -> Callable[[dict[str, Any]], Any]:
        return lambda configs: show(getattr(configs[config], name))

    return (
        Option("model", "--model", "reward network", {"choices": ("mlp", "linear", "conv")}, field("model", "kind")),
        Option("hidden", "--hidden", "hidden widths", {"type": positive_int_text, "nargs": "+", "metavar": "WIDTH"},
               field("model", "hidden")),
        Option("lr", "--lr", "learning rate", {"type": float}, field("optimiser", "learning_rate")),
        Option("weight_decay", "--weight-decay", "weight-decay prior lambda", {"type": float}, field("optimiser", "weight_decay")),
        Option("input_penalty", "--input-penalty",
               "group lasso rho on the first layer's weights per input feature (switches off unsupported features)",
               {"type": float}, field("optimiser", "input_penalty")),
        Option("input_penalty_warmup", "--input-penalty-warmup",
               "iterations over which --input-penalty ramps up from 0 (0: the full penalty from the first step); "
               "several (e.g. 0 300) train side by side and keep the highest objective",
               {"type": int, "nargs": "+", "metavar": "K"},
               field("optimiser", "input_penalty_warmup", lambda value: " ".join(map(str, value)) if isinstance(value, tuple) else value)),
        Option("layer_decay", "--layer-decay",
               "multipliers of --weight-decay per weight array, first layer to output (e.g. 1 1 0.1 for an MLP of 2 hidden layers)",
               {"type": float, "nargs": "+", "metavar": "SCALE"},
               field("optimiser", "layer_decay", lambda value: " ".join(f"{v:g}" for v in value) if value else "1 for every layer")),
        Option("optimiser", "--optimiser", "an optax optimiser name", {}, field("optimiser", "name")),
        Option("restarts", "--restarts", "random initialisations", {"type": positive_int_text}, field("train", "restarts")),
        Option("max_iter", "--max-iter", "sweep cap of every soft value iteration and visitation solve",
               {"type": positive_int_text}, field("train", "max_iter")),
        Option("horizon", "--horizon",
               "train on the finite-horizon MCE objective over this many decisions (imitation's) instead of the discounted one",
               {"type": positive_int_text}, field("train", "horizon", lambda value: "none (discounted)" if value is None else value)),
        Option("horizon_start", "--horizon-start",
               "--horizon: score the demonstrated actions (demonstrations, the default) or match occupancy from the MDP's start (initial, imitation's)",
               {"choices": MCE_STARTS}, field("train", "horizon_start")),
        Option("horizon_discount", "--horizon-discount", "--horizon: its discount (default the MDP's; 1 is allowed)",
               {"type": float}, field("train", "horizon_discount", lambda value: "the MDP's" if value is None else value)),
        Option("standardise", "--no-standardise",
               "feed raw features instead of standardising with the training world's statistics",
               {"action": "store_const", "const": False},
               field("model", "standardise", lambda value: "standardised" if value else "raw")),
        Option("feature_transform", "--feature-transform", "applied before standardising (log1p for distances)",
               {"choices": FEATURE_TRANSFORMS}, field("model", "feature_transform")),
        Option("input_warp", "--input-warp",
               "learned soft steps per input feature before the network (0: none; for rewards that jump with a feature)",
               {"type": int}, field("model", "input_warp")),
        Option("spatial_layers", "--spatial-layers", "--model conv: how many layers, from the first, are 3x3 (the rest 1x1)",
               {"type": int}, field("model", "spatial_layers")),
        Option("border", "--border",
               "--model conv: beyond the map, zeros (each layer zero-padded) or outside (raw map padded with empty cells)",
               {"choices": CONV_BORDERS}, field("model", "border")),
        Option("symmetric", "--symmetric",
               "--model conv: yes ties each 3x3 kernel to its 8 rotations and reflections (a reward that turns with the map)",
               {"type": yes_no_text, "metavar": "yes|no"},
               field("model", "symmetric", lambda value: "yes" if value else "no")),
    )


def _convergence_note(summary: FitSummary, model: Any) -> str | None:
    """Its soft value iteration and visitation solves (``converged``, ``unconverged_iterations``)."""
    if summary.converged:
        return None
    count, total = summary.unconverged_iterations, summary.iterations
    which = f"the solves of {count} of {total} iterations" if count else "some solves"
    return f"{which} did not converge (raise --max-iter or check --discount/terminal states)"


def _network(options: tuple[tuple[str, str, Any], ...]) -> str:
    return next((v for c, f, v in options if (c, f) == ("model", "kind")), "mlp")
