"""GPIRL on the GPIRL paper's Objectworld protocol (SPEC §2.5, §2.6, §7, §10.1).

8 runs on 32×32 Objectworld with C = 2, seeds 0–7, N = 32 expert demonstrations of length 8 (by
default), discrete features with the plain ARD kernel or (``--features continuous``) continuous
features with the warped kernel (the toolkit's pairings, SPEC §2.3); each run's learned GP reward is
scored by the standard EVD (SPEC §5.1) on the training world and on its 4 transfer worlds (seeds
1000·run + t). Reports mean ± standard error as in SPEC §2.6 (``protocol_summary``), the published
[GP11] Fig. 1 values, and the wall time per fit. The number of inducing points differs between runs
(it is the number of distinct demonstrated states), so each fit compiles its own shape: the time
includes compilation (reported separately by ``--warm-up``, which fits every run twice).
Writes bench/results/gpirl_<features>_N<N>.json per N and prints a Markdown table.

Usage: ``python bench/gpirl_sweep.py [--seeds 8] [--demos 32 [64 ...]] [--features discrete] [--warm-up]``. Not part of the test suite.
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
from deepirl.baselines.gpirl import GPIRLConfig, fit_gpirl
from deepirl.metrics import (
    expected_value_difference,
    protocol_summary,
)
from deepirl.paper.protocol import evaluate_transfer, run_seed, sample_expert_demonstrations
from deepirl.sampling import demonstration_key
from deepirl.problem import Problem

#: [GP11] Fig. 1 (SPEC §10.1): features → N → (training, transfer) EVD.
PUBLISHED = {
    "discrete": {4: (5.8, 5.9), 8: (0.5, 0.5), 16: (0.5, 0.5), 32: (0.4, 0.45), 64: (0.25, 0.3), 128: (0.15, 0.1)},
    "continuous": {4: (10.2, 10.4), 8: (1.1, 1.3), 16: (0.4, 0.5), 32: (0.35, 0.35), 64: (0.05, 0.05),
                   128: (0.0, 0.05)},
}


def one_run(run: int, num_demos: int, kind: str, warm_up: bool) -> dict:
    seed = run_seed(run)
    world = deepirl.make("objectworld", seed=seed)
    features = world.features(kind)
    demos = sample_expert_demonstrations(world, num_demos, key=demonstration_key(seed))
    times = []
    for _ in range(2 if warm_up else 1):
        start = time.perf_counter()
        result = fit_gpirl(Problem(world.mdp, features, demos), GPIRLConfig(warp=kind == "continuous"))
        jax.block_until_ready(result.params)
        times.append(time.perf_counter() - start)
    training = float(expected_value_difference(world.mdp, world.true_reward, result(features)))
    transfer = [float(s.evd) for s in evaluate_transfer(result, world.config, run, feature_kind=kind)]
    lambdas = np.asarray(result.lambdas)
    return {
        "run": run,
        "seed": seed,
        "fit_s": times[-1],
        "first_fit_s": times[0],
        "inducing": int(result.inducing_states.shape[0]),
        "iterations": int(result.iterations),
        "objective": float(result.objective),
        "gradient_l1": float(result.gradient_norm),
        "converged": bool(result.converged),
        "fallback": bool(result.fallback),
        "beta": float(result.beta),
        "lambdas_above_0.1": int(np.sum(lambdas > 0.1)),
        "training_evd": training,
        "transfer_evd": transfer,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=8)
    parser.add_argument("--demos", type=int, nargs="+", default=[32], help="one sweep per N")
    parser.add_argument("--features", choices=("discrete", "continuous"), default="discrete")
    parser.add_argument("--warm-up", action="store_true", help="fit each run twice and time the second")
    args = parser.parse_args()
    print("| features | N | training EVD | published | transfer EVD | published | s / fit | iterations (mean) | converged |")
    print("|---|---|---|---|---|---|---|---|---|")
    for num_demos in args.demos:
        print(sweep(args, num_demos), flush=True)


def sweep(args: argparse.Namespace, num_demos: int) -> str:
    """All runs at one N: writes bench/results/gpirl_<features>_N<N>.json, returns the table row."""
    runs = []
    for run in range(1, args.seeds + 1):
        runs.append(one_run(run, num_demos, args.features, args.warm_up))
        r = runs[-1]
        print(f"N {num_demos} run {run}: training EVD {r['training_evd']:.2f}, transfer {np.mean(r['transfer_evd']):.2f}, "
              f"{r['fit_s']:.1f} s, n_u {r['inducing']}", flush=True)
    summary = protocol_summary([r["training_evd"] for r in runs], [e for r in runs for e in r["transfer_evd"]])
    out = Path(__file__).parent / "results" / f"gpirl_{args.features}_N{num_demos}.json"
    out.parent.mkdir(exist_ok=True)
    meta = {"seeds": args.seeds, "demos": num_demos, "features": args.features, "platform": platform.platform(),
            "jax": jax.__version__, "device": str(jax.devices()[0]), "x64": bool(jax.config.jax_enable_x64)}
    out.write_text(json.dumps({"meta": meta, "summary": summary, "runs": runs}, indent=2))
    published = PUBLISHED[args.features].get(num_demos, ("–", "–"))
    return (
        f"| {args.features} | {num_demos} | {summary['training_mean']:.2f} ± {summary['training_se']:.2f} | {published[0]} "
        f"| {summary['transfer_mean']:.2f} ± {summary['transfer_se']:.2f} | {published[1]} "
        f"| {np.mean([r['fit_s'] for r in runs]):.1f} | {np.mean([r['iterations'] for r in runs]):.0f} "
        f"| {sum(r['converged'] for r in runs)}/{args.seeds} |"
    )

if __name__ == "__main__":
    main()
