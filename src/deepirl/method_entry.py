"""What a registered method is (:mod:`deepirl.methods` holds the registry): a :class:`MethodEntry`, the
:class:`Option` s it adds to ``deepirl train``, and the :class:`FitSummary` every fit returns.

A module of its own, below the registry, so that a method's entry (DeepIRL's is
:mod:`deepirl.train.entry`) can build itself without importing the registry that imports it.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

__all__ = ["FitSummary", "MethodEntry", "Option"]


@dataclass(frozen=True)
class FitSummary:
    """How a fit ended, in the same fields for every method (``metrics.json``'s and a sweep record's ``fit``).

    * ``objective`` — the method's final objective (DeepIRL: the best MaxEnt log-likelihood with its
      prior, ``L_D + L_θ``, which it maximises — mean per pair by default; linear MaxEnt: the negative
      MaxEnt log-likelihood with its penalty, which L-BFGS minimises; GPIRL: the negative log
      posterior; NPB-FIRL: the negative log posterior of its estimate). Comparable within a method,
      not across methods.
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
    the method trains with, ``default_of(configs)`` read from the configs it trains with per feature kind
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
    * ``config_types`` — the frozen dataclasses of its configs; ``default_configs(*, seed)`` returns
      ``{name: config}``, its defaults with its RNG seeded by ``seed``.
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
