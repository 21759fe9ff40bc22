"""Linear MaxEnt IRL on the GPIRL paper's Objectworld protocol (SPEC §2.5, §2.6, §6, §10.1).

For each feature kind (discrete, continuous) and each prior (λ = 0 "MaxEnt", λ = 1 "MaxEnt/Lp"):
8 runs on 32×32 Objectworld with C = 2, seeds 0–7, N = 64 expert demonstrations of length 8; each
run's learned weights are scored by the standard EVD (SPEC §5.1) on the training world and on its 4
transfer worlds (seeds 1000·run + t). Reports mean ± standard error as in SPEC §2.6 (training:
std with n − 1 over 8 runs / √8; transfer: √(mean squared deviation) over the 32 pairs / √32), the
published values of [GP11] Fig. 1, and the time per fit (compilation excluded: one warm-up fit per
shape first). Writes bench/results/linear_maxent.json and prints a Markdown table.

Usage: ``python bench/linear_maxent_sweep.py [--seeds 8] [--demos 64]``. Not part of the test suite.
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
from deepirl.baselines import LinearMaxEntConfig, fit_linear_maxent
from deepirl.metrics import expected_value_difference, protocol_summary
from deepirl.paper.protocol import evaluate_transfer, run_seed, sample_expert_demonstrations
from deepirl.sampling import demonstration_key
from deepirl.problem import Problem

#: [GP11] Fig. 1 at N = 64 (SPEC §10.1): (training, transfer) EVD.
PUBLISHED = {
    ("discrete", 0.0): (10.2, 12.9),
    ("discrete", 1.0): (9.2, 11.8),
    ("continuous", 0.0): (13.3, 14.2),
    ("continuous", 1.0): (13.3, 14.2),
}
NAMES = {0.0: "MaxEnt", 1.0: "MaxEnt/Lp"}


def one_run(run: int, kind: str, l1: float, num_demos: int) -> dict:
    seed = run_seed(run)
    world = deepirl.make("objectworld", seed=seed)
    demos = sample_expert_demonstrations(world, num_demos, key=demonstration_key(seed))
    start = time.perf_counter()
    result = fit_linear_maxent(Problem(world.mdp, world.features(kind), demos), LinearMaxEntConfig(l1=l1))
    jax.block_until_ready(result.weights)
    seconds = time.perf_counter() - start
    training = float(expected_value_difference(world.mdp, world.true_reward, result(world.features(kind))))
    transfer = [float(s.evd) for s in evaluate_transfer(result, world.config, run, feature_kind=kind)]
    return {
        "run": run,
        "seed": seed,
        "fit_s": seconds,
        "iterations": int(result.iterations),
        "objective": float(result.objective),
        "gradient_l1": float(result.gradient_norm),
        "converged": bool(result.converged),
        "training_evd": training,
        "transfer_evd": transfer,
    }


def summarise(runs: list[dict]) -> dict:
    training = [r["training_evd"] for r in runs]
    transfer = [e for r in runs for e in r["transfer_evd"]]
    return {
        **protocol_summary(training, transfer),
        "fit_s_mean": float(np.mean([r["fit_s"] for r in runs])),
        "iterations_mean": float(np.mean([r["iterations"] for r in runs])),
        "converged": int(sum(r["converged"] for r in runs)),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=8)
    parser.add_argument("--demos", type=int, default=64)
    args = parser.parse_args()
    rows = []
    for kind in ("discrete", "continuous"):
        one_run(1, kind, 0.0, args.demos)  # warm-up: compile the fit for this feature shape
        for l1 in (0.0, 1.0):
            runs = [one_run(run, kind, l1, args.demos) for run in range(1, args.seeds + 1)]
            rows.append({"features": kind, "l1": l1, "method": NAMES[l1], **summarise(runs), "runs": runs})
            print(f"done {kind} {NAMES[l1]}", flush=True)
    out = Path(__file__).parent / "results" / "linear_maxent.json"
    out.parent.mkdir(exist_ok=True)
    meta = {"seeds": args.seeds, "demos": args.demos, "platform": platform.platform(), "jax": jax.__version__,
            "device": str(jax.devices()[0]), "x64": bool(jax.config.jax_enable_x64)}
    out.write_text(json.dumps({"meta": meta, "rows": rows}, indent=2))
    print("| features | method | training EVD | published | transfer EVD | published | s / fit | iterations | converged |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        train_pub, transfer_pub = PUBLISHED[(r["features"], r["l1"])]
        print(
            f"| {r['features']} | {r['method']} | {r['training_mean']:.1f} ± {r['training_se']:.1f} | {train_pub} "
            f"| {r['transfer_mean']:.1f} ± {r['transfer_se']:.1f} | {transfer_pub} | {r['fit_s_mean']:.2f} "
            f"| {r['iterations_mean']:.0f} | {r['converged']}/{args.seeds} |"
        )


if __name__ == "__main__":
    main()
