"""The method registry: every IRL method behind one interface, in the image of the benchmark registry.

A method is a :class:`MethodEntry`: its name and label, its config types, ``default_configs(feature_kind,
N, *, seed)``, the features it needs, ``fit`` (world → reward model and a summary), the model classes
it saves (each with ``spec()`` / ``from_spec()``, read by :mod:`deepirl.saved`), and what the command
line and the sweeps need to know of it (``--iterations``'s field and unit, its options, its
convergence note, whether it trains on one thread). ``deepirl train``, ``deepirl predict`` and
``deepirl reproduce`` read the registry, so adding a method is one module and one :func:`register`:

* :func:`default_configs` — the configs a method uses for a feature kind and a number of
  demonstrations (DeepIRL: :func:`deepirl.train.recommended_configs`; the baselines: their config
  classes with the pairings of the IRL toolkit), with the method's RNG seeded by ``seed``.
* :func:`fit_method` — fits those configs on a :class:`deepirl.Problem` and returns the learned
  reward model (anything :func:`deepirl.saved.predict` and :func:`deepirl.saved.save_model` accept)
  with a :class:`FitSummary` of how the fit ended, the same fields for every method.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from .errors import InputError

__all__ = [
    "METHODS", "FitSummary", "MethodEntry", "Option", "register", "unregister", "registered", "get_method", "model_classes",
    "default_configs", "fit_method",
]

#: The built-in methods, in the order the paper's figures list them (:func:`registered` adds any other).
METHODS = ("deepirl", "maxent", "gpirl", "npbfirl")


@dataclass(frozen=True)
class FitSummary:
    """How a fit ended, in the same fields for every method (``metrics.json``'s and a sweep record's ``fit``).

    * ``objective`` — the method's final objective (DeepIRL and linear MaxEnt: the negative MaxEnt
      log-likelihood with its penalty; GPIRL: the negative log posterior; NPB-FIRL: the negative log
      posterior of its estimate). Comparable within a method, not across methods.
    * ``iterations`` — iterations run, in the unit of the entry's ``iterations_unit`` (training
      iterations, L-BFGS iterations, MCMC sweeps).
    * ``converged`` — every solve and the optimiser met their tolerances (DeepIRL: every soft value
      iteration and visitation solve; L-BFGS: its stopping rule before the iteration cap; NPB-FIRL:
      every policy-iteration solve of the chain).
    * ``stopped_early`` — ended before its iteration budget by its own stopping rule (DeepIRL's
      early stop on the objective, L-BFGS's tolerances; NPB-FIRL runs all its sweeps: False).
    * ``unconverged_iterations`` — iterations whose inner solves stopped at their cap, where the
      method counts them (DeepIRL); None where it does not.
    """

    objective: float
    iterations: int
    converged: bool
    stopped_early: bool
    unconverged_iterations: int | None = None

    def as_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class Option:
    """A ``deepirl train`` option of a method: ``--flag`` stored under ``dest`` (None: not given).

    ``arguments`` are :meth:`argparse.ArgumentParser.add_argument`'s further keywords (``type``,
    ``choices``, ``nargs``, ``action``, ``const``, ``metavar``); ``help`` is completed by the default
    the method trains with, ``default_of(configs)`` read from its default configs per feature kind
    and N (``deepirl train --help`` computes it, never writes it out). The entry's ``apply_options``
    puts the given value into the configs.
    """

    dest: str
    flag: str
    help: str
    arguments: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    default_of: Callable[[dict[str, Any]], Any] | None = None


def _no_note(summary: FitSummary, model: Any) -> str | None:
    return None


def _no_network(options: tuple[tuple[str, str, Any], ...]) -> str:
    return ""


@dataclass(frozen=True)
class MethodEntry:
    """A registered method.

    * ``name`` — what ``--algo``, ``--methods`` and a sweep cell call it; ``label`` — its name in
      figures and tables; ``description`` — its entry in ``deepirl train --algo``'s help.
    * ``config_types`` — the frozen dataclasses of its configs; ``default_configs(feature_kind, N, *,
      seed)`` returns ``{name: config}`` (and raises :class:`InputError` for a feature kind it refuses).
    * ``fit(problem, configs, *, checkpoint_dir, progress)`` — ``(reward model, FitSummary)`` for a
      :class:`deepirl.Problem`; the model is callable on features and one of ``model_types``, whose classes have
      ``spec()`` and ``from_spec(spec, dtype)`` for :mod:`deepirl.saved`.
    * ``binary_features`` — it takes binary feature kinds only (sweeps skip the others).
    * ``iterations`` — ``(config name, field)`` that ``deepirl train --iterations`` sets;
      ``iterations_unit`` — what it counts, for the help (None: training iterations).
    * ``options`` — the further ``deepirl train`` options it takes (:class:`Option`; a method may
      share one another method declares, with the same dest and flag); ``apply_options(configs,
      given)`` applies ``{dest: value or None}`` (``iterations`` included) to its configs (None:
      ``--iterations`` sets the ``iterations`` field).
    * ``convergence_note(summary, model)`` — what did not converge, with the option that helps, or None.
    * ``single_thread_training`` — ``--cpu-threads auto`` runs its training on one thread (a long
      loop of small kernels, where one thread is faster).
    * ``network(options)`` — the reward network a sweep cell with these options trains ("" if none
      to name), the table's ``model`` column.
    """

    name: str
    label: str
    config_types: tuple[type, ...]
    default_configs: Callable[..., dict[str, Any]]
    fit: Callable[..., tuple[Any, FitSummary]]
    model_types: tuple[type, ...]
    iterations: tuple[str, str]
    description: str = ""
    binary_features: bool = False
    iterations_unit: str | None = None
    options: tuple[Option, ...] = ()
    apply_options: Callable[[dict[str, Any], Mapping[str, Any]], dict[str, Any]] | None = None
    convergence_note: Callable[[FitSummary, Any], str | None] = _no_note
    single_thread_training: bool = False
    network: Callable[[tuple[tuple[str, str, Any], ...]], str] = _no_network

    def configure(self, configs: dict[str, Any], given: Mapping[str, Any]) -> dict[str, Any]:
        """``configs`` with the command line's ``given`` options (None: not given) applied."""
        if self.apply_options is not None:
            return self.apply_options(configs, given)
        iterations = given.get("iterations")
        if iterations is None:
            return dict(configs)
        name, field = self.iterations
        return {**configs, name: dataclasses.replace(configs[name], **{field: iterations})}


_REGISTRY: dict[str, MethodEntry] = {}


def register(entry: MethodEntry, *, replace: bool = False) -> MethodEntry:
    """Register ``entry`` under ``entry.name``; its config and model types are checked."""
    name = entry.name
    if not isinstance(name, str) or not name or not name.replace("_", "").replace("-", "").isalnum():
        raise InputError(f"a method name must be a non-empty word, got {name!r}")
    for config_type in entry.config_types:
        if not dataclasses.is_dataclass(config_type) or not config_type.__dataclass_params__.frozen:
            raise InputError(f"config type {config_type!r} of {name!r} must be a frozen dataclass")
    for model_type in entry.model_types:
        if not (callable(getattr(model_type, "spec", None)) and callable(getattr(model_type, "from_spec", None))):
            raise InputError(f"model type {model_type.__name__} of {name!r} needs spec() and from_spec(spec, dtype)")
    for option in entry.options:
        if not isinstance(option, Option) or not option.flag.startswith("--"):
            raise InputError(f"option {option!r} of {name!r} must be an Option with a --flag")
        for other in (o for e in _REGISTRY.values() if e.name != name for o in e.options):
            if (other.dest == option.dest) != (other.flag == option.flag):
                raise InputError(f"option {option.flag} (dest {option.dest}) of {name!r} clashes with {other.flag} (dest {other.dest})")
    if name in _REGISTRY and not replace:
        raise InputError(f"a method named {name!r} is already registered (pass replace=True to override it)")
    _REGISTRY[name] = entry
    return entry


def unregister(name: str) -> None:
    """Remove a method registered with :func:`register` (a test's, say); the built-ins stay."""
    if name in METHODS:
        raise InputError(f"{name!r} is a built-in method and cannot be unregistered")
    _REGISTRY.pop(name, None)


def registered() -> tuple[str, ...]:
    """Names of all registered methods: the built-ins in the paper's order, then others as registered."""
    return tuple(_REGISTRY)


def get_method(name: str) -> MethodEntry:
    if name not in _REGISTRY:
        raise InputError(f"unknown method {name!r}; expected one of {', '.join(_REGISTRY)}")
    return _REGISTRY[name]


def model_classes() -> dict[str, type]:
    """Every saveable model class by name, in method order (what :mod:`deepirl.saved` rebuilds)."""
    return {cls.__name__: cls for entry in _REGISTRY.values() for cls in entry.model_types}


def default_configs(method: str, feature_kind: str, num_demos: int, *, seed: int = 0) -> dict[str, Any]:
    """The named configs of ``method`` for this setting, as ``{name: frozen dataclass}``.

    DeepIRL's three configs are called ``model``, ``optimiser`` and ``train``; each baseline has one,
    called by the method's name. Replace fields with :func:`dataclasses.replace` before fitting.
    """
    return get_method(method).default_configs(feature_kind, num_demos, seed=seed)


def fit_method(
    method: str,
    problem: Any,
    configs: dict[str, Any],
    *,
    checkpoint_dir: str | os.PathLike | None = None,
    progress: bool | None = None,
) -> tuple[Any, FitSummary]:
    """Fit ``method`` with ``configs`` (from :func:`default_configs`) on ``problem`` (a
    :class:`deepirl.Problem`); the model and a :class:`FitSummary`.

    ``checkpoint_dir`` applies to DeepIRL (:func:`deepirl.fit`), ``progress`` to DeepIRL and NPB-FIRL
    (whose MCMC reports each sweep); the other baselines' fits are single jitted L-BFGS runs.
    """
    model, summary = get_method(method).fit(problem, configs, checkpoint_dir=checkpoint_dir, progress=progress)
    if not isinstance(summary, FitSummary):
        raise TypeError(f"method {method!r}'s fit returned a {type(summary).__name__} summary, not a FitSummary")
    return model, summary


# --- the built-in methods ----------------------------------------------------------------------------


def _deepirl_configs(feature_kind: str, num_demos: int, *, seed: int = 0) -> dict[str, Any]:
    from .train import recommended_configs

    model, optimiser, train = recommended_configs(feature_kind, num_demos)
    return {"model": model, "optimiser": optimiser, "train": dataclasses.replace(train, seed=seed)}


def _deepirl_fit(problem, configs, *, checkpoint_dir=None, progress=None):
    from .train import fit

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


def _deepirl_options(configs: dict[str, Any], given: Mapping[str, Any]) -> dict[str, Any]:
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
    from .train.configs import WARP_KINDS

    kind = _given(given, "model", model.kind)
    return model.input_warp if standardise and kind in WARP_KINDS else 0


def _conv_fields(model: Any, given: Mapping[str, Any]) -> dict[str, Any]:
    """The conv-only fields: as given, else the defaults' — which a non-conv ``--model`` leaves out
    (the recommended configs of raw features are a convolutional network's)."""
    kind = _given(given, "model", model.kind)
    names = ("spatial_layers", "border", "symmetric")
    if kind == "conv":
        return {name: _given(given, name, getattr(model, name)) for name in names}
    plain = {f.name: f.default for f in dataclasses.fields(model) if f.name in names}
    return {name: _given(given, name, plain[name]) for name in names}


def _deepirl_option_list() -> tuple[Option, ...]:
    """DeepIRL's ``deepirl train`` options: the reward network, the optimiser and the trainer's solves."""
    from .mce import MCE_STARTS
    from .rewards import CONV_BORDERS, FEATURE_TRANSFORMS
    from .validation import positive_int_text, yes_no_text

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


def _deepirl_note(summary: FitSummary, model: Any) -> str | None:
    """Its soft value iteration and visitation solves (``converged``, ``unconverged_iterations``)."""
    if summary.converged:
        return None
    count, total = summary.unconverged_iterations, summary.iterations
    which = f"the solves of {count} of {total} iterations" if count else "some solves"
    return f"{which} did not converge (raise --max-iter or check --discount/terminal states)"


def _deepirl_network(options: tuple[tuple[str, str, Any], ...]) -> str:
    return next((v for c, f, v in options if (c, f) == ("model", "kind")), "mlp")


def _baseline_fit(
    name: str, function: str, *, reports_progress: bool = False, stops_early: bool = True,
) -> Callable[..., tuple[Any, FitSummary]]:
    """A baseline's ``deepirl.baselines.<function>(problem, config)`` as an entry's fit (``configs[name]``
    its config, given ``progress`` when it ``reports_progress``); the summary from its scalars. An
    L-BFGS fit (``stops_early``) that converged stopped by its tolerances, before its cap."""

    def fit(problem, configs, *, checkpoint_dir=None, progress=None):
        import jax

        from . import baselines

        config = configs[name]
        if reports_progress and progress is not None:
            config = dataclasses.replace(config, progress=progress)
        result = jax.block_until_ready(getattr(baselines, function)(problem, config))
        converged = bool(result.converged)
        summary = FitSummary(
            objective=float(result.objective), iterations=int(result.iterations), converged=converged,
            stopped_early=stops_early and converged,
        )
        return result, summary

    return fit


def _lbfgs_note(summary: FitSummary, model: Any) -> str | None:
    if summary.converged:
        return None
    return f"L-BFGS stopped after {summary.iterations} iterations without converging (raise --iterations)"


def _gpirl_note(summary: FitSummary, model: Any) -> str | None:
    import numpy as np

    notes = [note] if (note := _lbfgs_note(summary, model)) else []
    if bool(np.asarray(getattr(model, "fallback", False))):
        notes.append("the final K_uu needed the eigendecomposition fallback (ill-conditioned kernel)")
    return "; ".join(notes) or None


def _npbfirl_note(summary: FitSummary, model: Any) -> str | None:
    if summary.converged:
        return None
    return "policy-iteration solves of the MCMC chain did not converge (check --discount)"


def _maxent_configs(feature_kind: str, num_demos: int, *, seed: int = 0) -> dict[str, Any]:
    from .baselines import LinearMaxEntConfig

    return {"maxent": LinearMaxEntConfig(seed=seed)}


def _gpirl_configs(feature_kind: str, num_demos: int, *, seed: int = 0) -> dict[str, Any]:
    from .baselines import GPIRLConfig

    # The toolkit pairs continuous features with the warped kernel, discrete with plain ARD (SPEC §2.3).
    return {"gpirl": GPIRLConfig(warp=feature_kind == "continuous", seed=seed)}


def _npbfirl_configs(feature_kind: str, num_demos: int, *, seed: int = 0) -> dict[str, Any]:
    from .baselines import NPBFIRLConfig

    # Conjunctions of atomic binary features (SPEC §8.1): the toolkit runs FIRL on discrete features only.
    if feature_kind == "continuous":
        raise InputError(
            "npbfirl needs binary features (conjunctions of 0/1 features, SPEC 8.1); "
            "use --features discrete on objectworld or neighbourhood on binaryworld, not continuous"
        )
    return {"npbfirl": NPBFIRLConfig(seed=seed)}


def _register_builtins() -> None:
    from .baselines import GPIRLConfig, LinearMaxEntConfig, NPBFIRLConfig
    from .baselines.gpirl import GPIRLResult
    from .baselines.linear_maxent import LinearMaxEntResult
    from .baselines.npbfirl import NPBFIRLResult
    from .rewards import ConvReward, LinearReward, MLPReward, StandardisedReward
    from .warp import InputWarp
    from .train import ModelConfig, OptimiserConfig, TrainConfig

    register(MethodEntry(
        "deepirl", "DeepIRL", (ModelConfig, OptimiserConfig, TrainConfig), _deepirl_configs, _deepirl_fit,
        (LinearReward, MLPReward, ConvReward, StandardisedReward, InputWarp), ("train", "iterations"),
        description="deepirl", options=_deepirl_option_list(),
        apply_options=_deepirl_options, convergence_note=_deepirl_note, single_thread_training=True,
        network=_deepirl_network,
    ))
    register(MethodEntry(
        "maxent", "MaxEnt", (LinearMaxEntConfig,), _maxent_configs, _baseline_fit("maxent", "fit_linear_maxent"), (LinearMaxEntResult,),
        ("maxent", "max_iterations"), description="linear maxent", iterations_unit="L-BFGS", convergence_note=_lbfgs_note,
    ))
    register(MethodEntry(
        "gpirl", "GPIRL", (GPIRLConfig,), _gpirl_configs, _baseline_fit("gpirl", "fit_gpirl"), (GPIRLResult,),
        ("gpirl", "max_iterations"), description="gpirl", iterations_unit="L-BFGS", convergence_note=_gpirl_note,
    ))
    register(MethodEntry(
        "npbfirl", "NPB-FIRL", (NPBFIRLConfig,), _npbfirl_configs, _baseline_fit("npbfirl", "fit_npbfirl", reports_progress=True, stops_early=False), (NPBFIRLResult,),
        ("npbfirl", "max_iterations"), description="npbfirl (binary features)", binary_features=True,
        iterations_unit="MCMC sweeps", convergence_note=_npbfirl_note,
    ))


_register_builtins()
