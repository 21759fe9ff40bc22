"""``deepirl train``: learn a reward from expert demonstrations on a benchmark world and score it.

``deepirl train --env objectworld --features continuous --demos 64 --seed 0 --out DIR`` builds the
world of the seed, samples N expert demonstrations (``demonstration_key(seed)``), learns a reward
(``--algo deepirl``: :func:`deepirl.fit`; ``--algo maxent``: the linear-MaxEnt baseline;
``--algo gpirl``: GPIRL; ``--algo npbfirl``: NPB-FIRL, binary features only), scores it on
the world and on the run's four transfer worlds (SPEC §2.6: run = seed + 1) — the protocol run of
:func:`deepirl.paper.protocol.run_protocol`, which the sweep's cells share — and writes
``DIR/run.json`` (the effective configuration, before any work), ``DIR/metrics.json`` (last), the
saved model ``DIR/model/`` (:mod:`deepirl.saved`), ``DIR/world.npz`` (as ``deepirl world`` writes
it), ``DIR/demos.npz`` (states, actions, mask) and ``DIR/reward.png``. Trainer options left out take
the measured recommendation for the feature kind (:func:`deepirl.paper.recommended.study_configs`);
``--help`` shows those defaults, computed from it, and every run prints its configuration on stderr.
A rerun into the same DIR compares configurations with ``run.json``: the same run resumes from its
checkpoint (or, complete, is reported without training), a different one is refused unless
``--overwrite``, which first deletes what deepirl train writes there and nothing else
(:mod:`.run_directory`). Solves or fits that did not converge are named at the end of the summary
line and in metrics.json.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError
from ..methods import METHODS, FitSummary, Option, get_method, registered
from ..paper.records import config_record
from ..validation import positive_int_text
from .arguments import (
    UsageError, add_world_arguments, build_world, check_out_is_directory, output_directory, require_world_arguments,
    select_grid,
)
from .own_data import add_data_arguments, train_on_data
from .train_defaults import defaults_text, show_value
from .files import read_json, save_world_arrays, write_record
from .reporting import reported_warnings
from .run_directory import RUN_DIRECTORIES, RUN_FILES, prepare_run_directory, resume_note, write_manifest

#: The built-in methods; ``--algo`` accepts every method of the registry (:func:`deepirl.methods.registered`).
ALGORITHMS = METHODS
#: ``--algo``'s default.
DEFAULT_ALGORITHM = "deepirl"
def method_options() -> dict[str, tuple[Option, tuple[str, ...]]]:
    """Every registered method's ``deepirl train`` options by dest, with the methods that take each."""
    options: dict[str, tuple[Option, tuple[str, ...]]] = {}
    for method in registered():
        for option in get_method(method).options:
            first, takers = options.get(option.dest, (option, ()))
            options[option.dest] = (first, (*takers, method))
    return options


def _iterations_help() -> str:
    def default(method: str) -> str:
        entry = get_method(method)
        name, field = entry.iterations
        text = f"{method} {defaults_text(method, lambda configs: getattr(configs[name], field))}"
        return f"{text} ({entry.iterations_unit})" if entry.iterations_unit else text

    return "training iterations; defaults: " + "; ".join(default(method) for method in registered())


def _algo_help() -> str:
    """``deepirl (default), linear maxent, gpirl or npbfirl (binary features)``: the registry's descriptions."""
    texts = [
        (get_method(m).description or m) + (" (default)" if m == DEFAULT_ALGORITHM else "") for m in registered()
    ]
    return f"{', '.join(texts[:-1])} or {texts[-1]}" if len(texts) > 1 else texts[0]


def add_parser(subparsers: Any) -> None:
    from ..sampling import EXPERTS

    parser = subparsers.add_parser(
        "train",
        help="learn a cost map from your own maps and paths (--data), or a reward on a benchmark world (--env)",
        description=(
            "With --data DATA: learn a cost map from your own maps and demonstrated paths (docs/own-data.md), maps "
            "or paths held out for early stopping; write run.json (the settings and digests of the maps and paths read, "
            "first), model/, pictures/ and metrics.json in --out. With --env: build a benchmark world, "
            "sample N expert demonstrations, learn a reward (deep MaxEnt IRL or a baseline), "
            "score it on the world and on its 4 transfer worlds (SPEC 2.6); write DIR/run.json (the effective "
            "configuration, first), DIR/metrics.json, DIR/model/, DIR/world.npz, DIR/demos.npz and DIR/reward.png. "
            "Rerun with the same settings (and data), an interrupted run resumes from its checkpoint and a complete "
            "one is reported without training again; a directory holding another run or other files is refused "
            "unless --overwrite."
        ),
    )
    add_world_arguments(
        parser, feature_help="feature kind, e.g. continuous, discrete, neighbourhood (required without --data)",
        features_required=True,
        seed_help="world seed, a non-negative integer (required without --data); with --data the seed of the "
        "network's initialisation, the held-out maps and the batch order (default 0)",
    )
    parser.add_argument("--algo", choices=registered(), default=DEFAULT_ALGORITHM, help=_algo_help())
    parser.add_argument("--demos", type=positive_int_text, metavar="N", help="number of demonstrations (required without --data)")
    parser.add_argument("--out", required=True, type=Path, help="output directory (created if missing)")
    parser.add_argument(
        "--overwrite", action="store_true",
        help="replace an earlier run in --out: first delete the files deepirl train writes there "
        f"({', '.join(RUN_FILES)}, {'/, '.join(RUN_DIRECTORIES)}/); other files are kept",
    )
    parser.add_argument("--expert", choices=EXPERTS, default="soft", help="the demonstrator (default soft)")
    parser.add_argument("--iterations", type=positive_int_text, default=None, help=_iterations_help())
    groups: dict[tuple[str, ...], Any] = {}
    for option, takers in method_options().values():
        if takers not in groups:
            title = f"{' and '.join(takers)} only"
            if "deepirl" in takers:
                title += " (defaults: deepirl.paper.recommended.study_configs, by feature kind and N)"
            groups[takers] = parser.add_argument_group(title)
        text = option.help
        if option.default_of is not None:
            text += "; default: " + defaults_text(takers[0], option.default_of)
        groups[takers].add_argument(option.flag, dest=option.dest, default=None, help=text, **option.arguments)
    selection = parser.add_argument_group(
        "settings chosen from the demonstrations (deepirl.select_configs)",
        "choose among candidate settings by k-fold held-out log-likelihood of the demonstrations "
        "(whole trajectories held out; no true reward used), then train the choice on all of them",
    )
    selection.add_argument(
        "--select", action="append", default=None, metavar="FIELD=V1,V2,...", type=select_text,
        help="candidate values of a config field, e.g. weight_decay=1e-3,1e-2 or hidden=64:64,32:32 "
        "(repeatable: every combination is a candidate; fields as in deepirl.ModelConfig, OptimiserConfig, "
        "TrainConfig or the baseline's config; with --data: NavigationConfig fields, e.g. lr=0.003,0.01 "
        "(lr is learning_rate), weight_decay, hidden=32:32,64, model, discount, epochs, patience)",
    )
    selection.add_argument("--folds", type=positive_int_text, default=None,
                           help="folds of --select (default 4; with --data whole maps per fold when there are enough)")
    add_data_arguments(parser)
    parser.set_defaults(run=run)


def _select_value(text: str) -> Any:
    """One candidate value: an integer, a float, ``true``/``false``, ``a:b`` as a tuple, else the text."""
    if ":" in text:
        return tuple(_select_value(part) for part in text.split(":") if part)
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return {"true": True, "false": False}.get(text.lower(), text)


def select_text(text: str) -> tuple[str, list[Any]]:
    """``FIELD=V1,V2,...`` of ``--select`` as ``(field, values)``."""
    field, sep, values = text.partition("=")
    items = [v for v in values.split(",") if v.strip()]
    if not sep or not field.strip() or not items:
        raise argparse.ArgumentTypeError(f"{text!r}: expected FIELD=V1,V2,... (e.g. weight_decay=1e-3,1e-2)")
    return field.strip(), [_select_value(v.strip()) for v in items]


def _candidates(args: argparse.Namespace, configs: dict[str, Any]) -> list[dict[str, Any]] | None:
    """The ``--select`` candidates, each checked against the configs before any work."""
    from ..selection import apply_overrides, candidate_grid

    if not args.select:
        return None
    grid = select_grid(args.select)
    candidates = candidate_grid(grid)
    for candidate in candidates:
        apply_overrides(configs, candidate)
    return candidates


def _algorithm_configs(args: argparse.Namespace, num_features: int | None = None) -> dict[str, Any]:
    """The configs of the chosen algorithm, built (and so checked) before any work is done: the
    study's configs for the feature kind and its depth (:func:`deepirl.paper.recommended.study_configs`),
    with the options given on the command line replacing their fields."""
    from ..paper.recommended import study_configs

    configs = study_configs(args.algo, args.features, args.demos, seed=args.seed, num_features=num_features)
    entry = get_method(args.algo)
    for dest, (option, takers) in method_options().items():
        if args.algo not in takers and getattr(args, dest, None) is not None:
            raise UsageError(f"deepirl train: {option.flag} applies to --algo {' or '.join(takers)} only")
    options = {dest: getattr(args, dest) for dest in ("iterations", *(option.dest for option in entry.options))}
    return entry.configure(configs, options)


def _run_config(args: argparse.Namespace, world_config: Any, configs: dict[str, Any]) -> dict[str, Any]:
    """Everything that determines a run: what run.json, metrics.json and the model's metadata record."""
    return {
        "env": args.env,
        "world": dataclasses.asdict(world_config),
        "features": args.features,
        "algo": args.algo,
        "demos": args.demos,
        "expert": args.expert,
        "seed": args.seed,
        **{name: config_record(config) for name, config in configs.items()},
    }


def _config_lines(run: dict[str, Any]) -> list[str]:
    """The effective configuration in a few compact lines, every field of every config."""
    def show(value: Any) -> str:  # one token per field: hidden=64,64
        return ",".join(show_value(v) for v in value) if isinstance(value, (tuple, list)) else show_value(value)

    def fields(record: dict[str, Any]) -> str:
        return " ".join(f"{name}={show(value)}" for name, value in record.items())

    head = {key: run[key] for key in ("env", "seed", "features", "algo", "demos", "expert")}
    lines = [f"run: {fields(head)}", f"world: {fields(run['world'])}"]
    lines += [f"{name}: {fields(run[name])}" for name in run if name not in head and name != "world"]
    return lines


# --- fitting and reporting -------------------------------------------------------------------------


def convergence_warning(algo: str, model: Any, fit_summary: FitSummary) -> str | None:
    """What did not converge in a fit, with the option that helps; None when everything did.

    The method's registry entry says (:attr:`deepirl.methods.MethodEntry.convergence_note`): DeepIRL
    its soft value iteration and visitation solves (:class:`~deepirl.methods.FitSummary`'s ``converged``
    and ``unconverged_iterations``); the baselines their ``converged`` flag — L-BFGS stopping at its
    iteration cap (maxent, gpirl), a policy-iteration solve (npbfirl).
    """
    return get_method(algo).convergence_note(fit_summary, model)


def _reward_figure(world: Any, learned: np.ndarray, title: str) -> Any:
    from ..paper.benchmarks.world_figures import world_overlay
    from ..figures import reward_maps_figure

    # MaxEnt IRL fixes a reward only up to shift and scale: compare shapes on a [0, 1] scale.
    figure = reward_maps_figure(world.reward_map, {"learned": learned}, normalise=True, overlay=world_overlay(world))
    figure.suptitle(title)
    return figure


def _number(value: Any) -> str:
    """A score for the summary; metrics.json stores a non-finite one (a constant reward's correlation) as null."""
    if value is None:
        return "undefined"
    if not isinstance(value, (int, float)):
        raise TypeError(f"a score {value!r}")
    return f"{value:.3f}"


def summary_text(metrics: dict[str, Any], out: Path) -> str:
    """The two lines a run ends with, from its metrics.json record."""
    run = metrics["config"]
    warning = metrics.get("convergence")
    flag = f" — WARNING: {warning}" if warning else ""
    return (
        f"{run['env']} seed {run['seed']}, {run['features']} features, {run['algo']}, N = {run['demos']}: "
        f"EVD train {_number(metrics['evd_train'])}, transfer {_number(metrics['evd_transfer'])} "
        f"(mean of {len(metrics['evd_transfer_all'])}), correlation {_number(metrics['reward_correlation'])}; "
        f"fit {metrics['seconds']:.1f} s{flag}\n"
        f"-> {out}/metrics.json, {out}/model, picture {out}/reward.png"
    )


def _report_complete(out: Path) -> int:
    """A rerun of a complete run: its summary again, without training (``--overwrite`` retrains)."""
    path = out / "metrics.json"
    metrics = read_json(path, what="deepirl metrics record", hint="; pass --overwrite to train again")
    try:
        text = summary_text(metrics, out)
    except (KeyError, TypeError, ValueError) as error:
        raise InputError(f"{path} lacks {error} of a complete run; pass --overwrite to train again") from None
    print(f"deepirl train: {out} already holds this run, complete; not training again (--overwrite retrains)", file=sys.stderr)
    print(text)
    return 0


def run(args: argparse.Namespace) -> int:
    from ..figures import save_figure
    from ..paper.protocol import run_protocol
    from ..saved import save_model
    from ..storage import atomic_write

    if args.data is not None:
        return train_on_data(args)
    require_world_arguments(args, "demos")
    args.folds = 4 if args.folds is None else args.folds  # None: not given (--data refuses --folds without --select)
    started = time.perf_counter()
    config, world = build_world(args)
    features = world.features(args.features)  # an unknown kind fails here, before any work
    configs = _algorithm_configs(args, num_features=int(features.shape[-1]))
    candidates = _candidates(args, configs)
    run_config = _run_config(args, config, configs)
    if candidates is not None:
        # Flat, so the configuration lines show it as "select: folds=4 weight_decay=0.001 0.01".
        run_config["select"] = {"folds": args.folds, **{field: values for field, values in args.select}}
    check_out_is_directory(args)
    state = prepare_run_directory(args.out, run_config, overwrite=args.overwrite)
    if state == "complete":
        return _report_complete(args.out)
    resume = resume_note(args.out, run_config) if state == "unfinished" else None  # may refuse: before printing
    for line in _config_lines(run_config):
        print(f"deepirl train: {line}", file=sys.stderr)
    if resume is not None:
        print(resume, file=sys.stderr)
    out = output_directory(args)
    write_manifest(out, run_config)

    with reported_warnings() as warning_lines:
        result = run_protocol(
            args.algo, world, args.seed, args.features, args.demos, configs,
            expert=args.expert, checkpoint_dir=args.out / "checkpoint", progress=None,
            candidates=candidates, folds=args.folds, selection_record=args.out / "selection.json",
            selection_progress=lambda line: print(f"deepirl train: select: {line}", file=sys.stderr, flush=True),
        )
    if result.selection is not None:
        chosen = ", ".join(f"{k}={show_value(v)}" for k, v in result.selection.best.items())
        print(f"deepirl train: selected {chosen} by {args.folds}-fold held-out log-likelihood", file=sys.stderr)
    convergence = convergence_warning(args.algo, result.model, result.fit_summary)
    evd_transfer_all = [score["evd"] for score in result.transfer_scores]
    metrics = {
        "evd_train": result.train_scores["evd"],
        "evd_transfer": float(np.mean(evd_transfer_all)),
        "evd_transfer_all": evd_transfer_all,
        "log_likelihood": result.log_likelihood,
        "log_likelihood_mean": result.log_likelihood_mean,
        "reward_correlation": result.train_scores["correlation"],
        "seconds": result.fit_seconds,
        "train_scores": result.train_scores,
        "transfer_seeds": list(result.transfer_seeds),
        "transfer_scores": result.transfer_scores,
        "fit": result.fit_summary.as_dict(),
        "converged": convergence is None,
        "convergence": convergence,
        "warnings": warning_lines,
        "config": run_config,
    }
    if result.selection is not None:
        metrics["selection"] = result.selection.as_dict()
        metrics["selected_configs"] = {name: config_record(c) for name, c in result.configs.items()}
    model_metadata = run_config if result.selection is None else {**run_config, "selected": result.selection.best}
    save_model(result.model, out / "model", metadata=model_metadata)
    save_world_arrays(world, out / "world.npz")
    demos = result.demos
    demo_arrays = {"states": np.asarray(demos.states), "actions": np.asarray(demos.actions), "mask": np.asarray(demos.mask)}
    atomic_write(out / "demos.npz", lambda file: np.savez(file, **demo_arrays))
    title = f"{args.env} seed {args.seed}, {args.features}, {args.algo}, N = {args.demos}: EVD {metrics['evd_train']:.3f}"
    save_figure(_reward_figure(world, result.learned, title), out / "reward.png")
    metrics["seconds_total"] = time.perf_counter() - started
    write_record(out / "metrics.json", metrics)  # last: its presence marks the run complete
    print(summary_text(metrics, out))
    return 0
