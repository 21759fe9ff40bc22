"""Where the seconds before a fit's first epoch go: ``deepirl train --data``'s start-up, phase by phase.

Run: ``taskset -c 1 python bench/startup_phases.py DATA [--epochs 1] [--val-fraction 0.2]``, DATA a
dataset directory (e.g. ``deepirl town --out DATA --maps 25 --paths 4 --size 512``).

It runs :func:`deepirl.navigation.fit.fit_navigation` as the CLI does (the dataset loaded with
``load_dataset``, held-out maps by ``hold_out(val_fraction, seed)``, the default
``NavigationConfig`` with ``epochs``) and records the wall-clock time of every progress event the
fit reports — each evaluation of the best-constant search, each "compiling" notice, each step and
epoch — by a subclass of its progress bar. From those it prints the phases: loading, the
best-constant search (every evaluation with the cost it tried, so the slow ones show), the
held-out evaluation of epoch 0, each first step of a new shape (compile + run), and the epochs.
Writes ``bench/results/startup_phases.json``.
"""

from __future__ import annotations

import argparse
import importlib
import json
import math
import time
from pathlib import Path

RESULTS = Path(__file__).resolve().parent / "results"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("data", type=Path)
    parser.add_argument("--epochs", type=int, default=1)
    parser.add_argument("--val-fraction", type=float, default=0.2)
    parser.add_argument("--out", type=Path, default=RESULTS / "startup_phases.json")
    args = parser.parse_args()

    started = time.perf_counter()
    import jax

    jax.config.update("jax_platforms", "cpu")
    from deepirl.navigation import NavigationConfig, load_dataset
    training = importlib.import_module("deepirl.navigation.fit")
    from deepirl.navigation.training_progress import TrainingProgress

    events: list[dict] = []

    class Recorder(TrainingProgress):
        def constant_search(self, evaluation, evaluations, cost):
            events.append({"t": time.perf_counter(), "event": "constant", "k": evaluation, "n": evaluations})
            super().constant_search(evaluation, evaluations, cost)

        def compiling(self, epoch, what):
            events.append({"t": time.perf_counter(), "event": "compiling", "what": what, "epoch": epoch})
            super().compiling(epoch, what)

        def step(self, epoch, step, steps, *rest):
            events.append({"t": time.perf_counter(), "event": "step", "epoch": epoch, "step": step, "steps": steps})
            super().step(epoch, step, steps, *rest)

        def epoch(self, epoch, *rest):
            events.append({"t": time.perf_counter(), "event": "epoch", "epoch": epoch})
            super().epoch(epoch, *rest)

    training.TrainingProgress = Recorder
    imported = time.perf_counter()
    dataset = load_dataset(args.data)
    config = NavigationConfig(epochs=args.epochs)
    train, validation, _ = dataset.hold_out(args.val_fraction, seed=config.seed)
    loaded = time.perf_counter()
    tried: list[float] = []
    search = training.best_constant_cost

    def recording_search(prepared, cfg, **kwargs):  # the costs the search tries, in order
        from deepirl.navigation import likelihood

        original = likelihood.negative_log_likelihood

        def spy(network, *a, **k):
            if isinstance(network, likelihood.ConstantCost):
                tried.append(float(network.cost))
            return original(network, *a, **k)

        likelihood.negative_log_likelihood = spy
        try:
            return search(prepared, cfg, **kwargs)
        finally:
            likelihood.negative_log_likelihood = original

    training.best_constant_cost = recording_search
    fit_started = time.perf_counter()
    result = training.fit_navigation(train, validation, config, progress=True)
    finished = time.perf_counter()

    rows = [("import", imported - started), ("load + hold out", loaded - imported)]
    previous = fit_started
    constants = [e for e in events if e["event"] == "constant"]
    for event, cost in zip(constants, tried):
        rows.append((f"constant search {event['k']}/{event['n']} (c = {cost:.4g})", event["t"] - previous))
        previous = event["t"]
    if constants:
        rows.append(("constant search, total", constants[-1]["t"] - fit_started))
    for index, event in enumerate(events):
        if event["event"] != "compiling":
            continue
        following = next((e for e in events[index + 1:] if e["event"] in ("step", "compiling", "epoch")), None)
        end = following["t"] if following else finished
        rows.append((f"{event['what']} (compile + first run)", end - event["t"]))
    first_step = next((e for e in events if e["event"] == "step"), None)
    if first_step is not None:
        rows.append(("before the first step is done", first_step["t"] - started))
    for record in result.history:
        rows.append((f"epoch {record['epoch']}", record["seconds"]))
    rows.append(("total", finished - started))
    width = max(len(name) for name, _ in rows)
    for name, seconds in rows:
        print(f"{name.ljust(width)}  {seconds:8.2f} s")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({
        "data": str(args.data), "train": train.summary(), "validation": validation.summary() if validation else None,
        "phases": [{"phase": name, "seconds": round(seconds, 3)} for name, seconds in rows],
        "constant_cost": result.constant_cost,
        "best_epoch_nll": None if math.isnan(result.returned_nll) else result.returned_nll,
    }, indent=1))


if __name__ == "__main__":
    main()
