"""Seconds for a 1000-iteration DeepIRL fit on 32×32 Objectworld after compilation (issue 4's goal: ≤ 1.5 s).

Run: ``python bench/fit_speed.py [--features continuous discrete] [--worlds 5] [--demos 64] [--cpu-threads 1|all]``.

For each feature kind the script fits world seeds 0 … W−1 one after another in one process with the
recommended configs (``deepirl.paper.recommended.recommended_configs``) fixed at 1000 iterations and early
stopping off, so every fit runs the same number of steps. The first fit compiles the training
step; the rest reuse it (the step takes the problem as an argument), so their median is the time
"after compilation". The first fit's time is printed beside it. ``--cpu-threads 1`` (default, what
``deepirl --cpu-threads auto`` picks for a 32×32 map) starts JAX with one CPU thread, ``all`` with
JAX's default pool (docs/performance.md). Writes ``bench/results/fit_speed.json``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import statistics
import time
from pathlib import Path

import deepirl
from deepirl import runtime
from deepirl.paper.protocol import sample_expert_demonstrations
from deepirl.sampling import demonstration_key
from deepirl.problem import Problem
from deepirl.paper.recommended import recommended_configs
from deepirl.train import fit

ITERATIONS = 1000


def time_fits(feature_kind: str, worlds: int, num_demos: int, threads: str) -> dict:
    model, optimiser, train = recommended_configs(feature_kind, num_demos)
    train = dataclasses.replace(train, iterations=ITERATIONS, patience=0)
    seconds, sweeps = [], []
    for seed in range(worlds):
        world = deepirl.make("objectworld", seed=seed)
        demos = sample_expert_demonstrations(world, num_demos, key=demonstration_key(seed))
        problem = Problem(world.mdp, world.features(feature_kind), demos)
        start = time.perf_counter()
        result = fit(problem, model, optimiser, dataclasses.replace(train, seed=seed), progress=False)
        seconds.append(time.perf_counter() - start)
        sweeps.append(statistics.mean(result.history["sweeps"]))
        assert result.iterations == ITERATIONS
    warm = seconds[1:]
    return {
        "features": feature_kind,
        "demos": num_demos,
        "cpu_threads": threads,
        "hidden": list(model.hidden),
        "first_fit_s": seconds[0],
        "median_fit_s": statistics.median(warm),
        "min_fit_s": min(warm),
        "max_fit_s": max(warm),
        "ms_per_iteration": 1e3 * statistics.median(warm) / ITERATIONS,
        "sweeps_per_iteration": statistics.mean(sweeps),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--features", nargs="+", default=["continuous", "discrete"])
    parser.add_argument("--worlds", type=int, default=5, help="world seeds 0 … W−1 (the first compiles), W >= 2")
    parser.add_argument("--demos", type=int, default=64)
    parser.add_argument("--cpu-threads", choices=["1", "all"], default="1", help="XLA's CPU pool: one thread or one per core")
    args = parser.parse_args()
    if args.worlds < 2:
        parser.error("--worlds must be at least 2: the first fit compiles")
    threads = args.cpu_threads if runtime.available_cores() > 1 else "1 (one core)"
    if args.cpu_threads == "1" and runtime.available_cores() > 1:
        runtime.set_cpu_threads(1)
    rows = [time_fits(kind, args.worlds, args.demos, threads) for kind in args.features]
    print("| features | N | CPU threads | first fit s (compiles) | 1000 iterations s, median (min–max) | ms / iteration | sweeps / iteration |")
    print("|---|---:|---|---:|---|---:|---:|")
    for r in rows:
        print(
            f"| {r['features']} | {r['demos']} | {r['cpu_threads']} | {r['first_fit_s']:.2f} | {r['median_fit_s']:.2f} "
            f"({r['min_fit_s']:.2f}–{r['max_fit_s']:.2f}) | {r['ms_per_iteration']:.2f} | {r['sweeps_per_iteration']:.0f} |"
        )
    out = Path(__file__).parent / "results" / "fit_speed.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(rows, indent=2))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
