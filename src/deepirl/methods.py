"""The method registry: every IRL method behind one interface, in the image of the benchmark registry.

A method is a :class:`MethodEntry`: its name and label, its config types, ``default_configs(*, seed)``,
the features it needs, ``fit`` (world → reward model and a summary), the model classes
it saves (each with ``spec()`` / ``from_spec()``, read by :mod:`deepirl.saved`), and what the command
line and the sweeps need to know of it (``--iterations``'s field and unit, its options, its
convergence note, whether it trains on one thread). ``deepirl train``, ``deepirl predict`` and
``deepirl reproduce`` read the registry, so adding a method is one module and one :func:`register`:

* :func:`default_configs` — a method's configs at their class defaults, with its RNG seeded by
  ``seed`` (the settings the paper's study tuned per benchmark feature kind and N are
  :func:`deepirl.paper.recommended.study_configs`, read from a table).
* :func:`fit_method` — fits those configs on a :class:`deepirl.Problem` and returns the learned
  reward model (anything :func:`deepirl.saved.predict` and :func:`deepirl.saved.save_model` accept)
  with a :class:`FitSummary` of how the fit ended, the same fields for every method.

DeepIRL's entry (its options and how they set its three configs) is :mod:`deepirl.train.entry`;
the baselines' entries, small, are here.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Callable
from typing import Any

import jax
import numpy as np

from . import baselines
from .baselines import GPIRLConfig, GPIRLResult, LinearMaxEntConfig, LinearMaxEntResult, NPBFIRLConfig, NPBFIRLResult
from .errors import InputError
from .method_entry import FitSummary, MethodEntry, Option
from .train.entry import deepirl_entry

__all__ = [
    "METHODS", "FitSummary", "MethodEntry", "Option", "register", "unregister", "registered", "get_method", "model_classes",
    "default_configs", "fit_method",
]

#: The built-in methods, in the order the paper's figures list them (:func:`registered` adds any other).
METHODS = ("deepirl", "maxent", "gpirl", "npbfirl")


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


def default_configs(method: str, *, seed: int = 0) -> dict[str, Any]:
    """The named configs of ``method`` at its class defaults, its RNG seeded by ``seed``, as ``{name:
    frozen dataclass}``. (The settings the paper's study tuned per benchmark feature kind are
    :func:`deepirl.paper.recommended.study_configs`.)

    DeepIRL's three configs are called ``model``, ``optimiser`` and ``train``; each baseline has one,
    called by the method's name. Replace fields with :func:`dataclasses.replace` before fitting.
    """
    return get_method(method).default_configs(seed=seed)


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


def _baseline_fit(
    name: str, function: str, *, reports_progress: bool = False, stops_early: bool = True,
) -> Callable[..., tuple[Any, FitSummary]]:
    """A baseline's ``deepirl.baselines.<function>(problem, config)`` as an entry's fit (``configs[name]``
    its config, given ``progress`` when it ``reports_progress``); the summary from its scalars. An
    L-BFGS fit (``stops_early``) that converged stopped by its tolerances, before its cap."""

    def fit(problem, configs, *, checkpoint_dir=None, progress=None):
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
    notes = [note] if (note := _lbfgs_note(summary, model)) else []
    if bool(np.asarray(getattr(model, "fallback", False))):
        notes.append("the final K_uu needed the eigendecomposition fallback (ill-conditioned kernel)")
    return "; ".join(notes) or None


def _npbfirl_note(summary: FitSummary, model: Any) -> str | None:
    if summary.converged:
        return None
    return "policy-iteration solves of the MCMC chain did not converge (check --discount)"


def _maxent_configs(*, seed: int = 0) -> dict[str, Any]:
    return {"maxent": LinearMaxEntConfig(seed=seed)}


def _gpirl_configs(*, seed: int = 0) -> dict[str, Any]:
    return {"gpirl": GPIRLConfig(seed=seed)}


def _npbfirl_configs(*, seed: int = 0) -> dict[str, Any]:
    return {"npbfirl": NPBFIRLConfig(seed=seed)}


def _register_builtins() -> None:
    register(deepirl_entry())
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
