"""DeepIRL (Algorithm 1) on the benchmarks' protocol: EVD over 8 world seeds with transfer.

Each setting is (world, feature kind, N, optimiser); each of 8 runs trains on the world of seed
run − 1 with N expert demonstrations of length 8 and is scored by the standard EVD (SPEC §5.1) on
its training world and its 4 transfer worlds (SPEC §2.6). Prints mean ± standard error per
setting and writes bench/results/deepirl_sweep.json. Not part of the test suite.

Usage: ``python bench/deepirl_sweep.py [--seeds 8] [--settings NAME ...] [--iterations 1000]``;
``--list`` shows the settings.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import jax
import numpy as np

import deepirl
from deepirl.metrics import expected_value_difference, protocol_summary
from deepirl.paper.protocol import evaluate_transfer, run_seed, sample_expert_demonstrations
from deepirl.sampling import demonstration_key

#: name -> (env, features, N, learning rate, weight decay, standardise, published reference)
SETTINGS = {
    "ow-cont-64": ("objectworld", "continuous", 64, 0.1, 1e-2, True, "GPIRL ≈ 0.05 / 0.05"),
    "ow-cont-128": ("objectworld", "continuous", 128, 0.1, 1e-3, True, "GPIRL ≈ 0 / 0.05"),
    "ow-disc-64": ("objectworld", "discrete", 64, 0.01, 1e-2, False, "GPIRL 0.25 / 0.3"),
    "ow-disc-128": ("objectworld", "discrete", 128, 0.01, 1e-3, False, "GPIRL 0.15 / 0.1"),
    "bw-64": ("binaryworld", "neighbourhood", 64, 0.1, 1e-2, True, "GPIRL [DGP] 0.4 / 16"),
    "bw-128": ("binaryworld", "neighbourhood", 128, 0.1, 1e-3, True, "GPIRL [DGP] 0.2 / 15.2"),
}


def one_run(run: int, setting: tuple, iterations: int, restarts: int, optimiser: str = "adagrad") -> dict:
    env, kind, num_demos, lr, decay, standardise, _, hidden = setting
    seed = run_seed(run)
    world = deepirl.make(env, seed=seed)
    demos = sample_expert_demonstrations(world, num_demos, key=demonstration_key(seed))
    problem = deepirl.Problem(world.mdp, world.features(kind), demos)
    result = deepirl.fit(
        problem,
        deepirl.ModelConfig(hidden=hidden, standardise=standardise),
        deepirl.OptimiserConfig(optimiser, learning_rate=lr, weight_decay=decay),
        deepirl.TrainConfig(iterations=iterations, restarts=restarts, seed=seed),
        progress=False,
    )
    training = float(expected_value_difference(world.mdp, world.true_reward, result.model(world.features(kind))))
    transfer = [float(s.evd) for s in evaluate_transfer(result.model, world.config, run, feature_kind=kind)]
    return {"run": run, "seed": seed, "fit_s": result.seconds, "iterations": result.iterations,
            "training_evd": training, "transfer_evd": transfer, "solver_converged": result.solver_converged}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=8)
    parser.add_argument("--iterations", type=int, default=1000)
    parser.add_argument("--restarts", type=int, default=1)
    parser.add_argument("--settings", nargs="+", default=list(SETTINGS))
    parser.add_argument("--lr", type=float, help="override the settings' learning rate")
    parser.add_argument("--decay", type=float, help="override the settings' weight decay")
    parser.add_argument("--hidden", type=int, nargs="+", help="override the hidden widths (default 64 64)")
    parser.add_argument("--standardise", choices=("yes", "no"), help="override feature standardisation")
    parser.add_argument("--optimiser", default="adagrad", help="an optax optimiser name")
    parser.add_argument("--list", action="store_true")
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "deepirl_sweep.json")
    args = parser.parse_args()
    if args.list:
        for name, setting in SETTINGS.items():
            print(name, setting)
        return
    rows = []
    print("| setting | N | lr | decay | training EVD | transfer EVD | s / fit | reference (train / transfer) |")
    print("|---|---|---|---|---|---|---|---|")
    for name in args.settings:
        setting = list(SETTINGS[name])
        if args.lr is not None:
            setting[3] = args.lr
        if args.decay is not None:
            setting[4] = args.decay
        if args.standardise is not None:
            setting[5] = args.standardise == "yes"
        setting.append(tuple(args.hidden) if args.hidden else (64, 64))
        start = time.perf_counter()
        runs = [one_run(run, setting, args.iterations, args.restarts, args.optimiser) for run in range(1, args.seeds + 1)]
        summary = protocol_summary([r["training_evd"] for r in runs], [e for r in runs for e in r["transfer_evd"]])
        fit_s = float(np.median([r["fit_s"] for r in runs[1:]] or [runs[0]["fit_s"]]))  # run 1 compiles
        rows.append({"setting": name, "config": setting, **summary, "fit_s_median": fit_s,
                     "wall_s": time.perf_counter() - start, "runs": runs})
        print(f"| {name} | {setting[2]} | {setting[3]} | {setting[4]} | {summary['training_mean']:.2f} ± "
              f"{summary['training_se']:.2f} | {summary['transfer_mean']:.2f} ± {summary['transfer_se']:.2f} | "
              f"{fit_s:.2f} | {setting[6]} |", flush=True)
    meta = {"seeds": args.seeds, "iterations": args.iterations, "restarts": args.restarts,
            "platform": platform.platform(), "jax": jax.__version__, "device": str(jax.devices()[0])}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"meta": meta, "rows": rows}, indent=2))


if __name__ == "__main__":
    main()
