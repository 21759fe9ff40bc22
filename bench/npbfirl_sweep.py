"""NPB-FIRL on the benchmark protocol (SPEC §2.5, §2.6, §8, §10.4).

8 runs on 32×32 Objectworld (C = 2, discrete features) or Binaryworld (the 9 neighbourhood colours),
world seeds 0–7, N = 32 expert demonstrations of length 8 (by default) from ``demonstration_key(seed)``;
each run's posterior-mean reward (default ``NPBFIRLConfig()``: η = 5, α = β = 1, a = 1, b = 9, σ = λ = 1,
300 sweeps, half burn-in) is scored by the standard EVD (SPEC §5.1) on the training world and on its 4
transfer worlds (seeds 1000·run + t). Reports mean ± standard error (``protocol_summary``), the wall
time per fit (the first run's includes compilation), the number of likelihood evaluations (policy
iterations) and the
chain's composite and selected-feature counts after burn-in, and for reference the EVD of a constant
reward (the greedy policy stays put everywhere). The runs go one after another in one process.
Writes bench/results/npbfirl_<env>_N<demos>.json and prints a Markdown table.

Usage: ``python bench/npbfirl_sweep.py [--env objectworld] [--seeds 8] [--demos 32] [--iterations 300]``.
Not part of the test suite.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import deepirl
from deepirl.baselines.npbfirl import NPBFIRLConfig, fit_npbfirl
from deepirl.metrics import expected_value_difference, protocol_summary
from deepirl.paper.protocol import evaluate_transfer, run_seed, sample_expert_demonstrations
from deepirl.sampling import demonstration_key
from deepirl.problem import Problem

#: The binary feature kind NPB-FIRL gets on each benchmark.
FEATURES = {"objectworld": "discrete", "binaryworld": "neighbourhood"}


def one_run(env: str, run: int, num_demos: int, iterations: int) -> dict:
    seed = run_seed(run)
    world = deepirl.make(env, seed=seed)
    kind = FEATURES[env]
    features = world.features(kind)
    demos = sample_expert_demonstrations(world, num_demos, key=demonstration_key(seed))
    begin = time.perf_counter()
    result = fit_npbfirl(Problem(world.mdp, features, demos), NPBFIRLConfig(max_iterations=iterations, progress=False))
    jax.block_until_ready(result.weights)
    seconds = time.perf_counter() - begin
    training = float(expected_value_difference(world.mdp, world.true_reward, result(features)))
    transfer = [float(s.evd) for s in evaluate_transfer(result, world.config, run, feature_kind=kind)]
    # The trivial reference: a constant reward, whose greedy policy stays put everywhere (SPEC §2.4, §3.2).
    constant = lambda maps: jnp.zeros(maps.shape[:-1])  # noqa: E731
    stay_transfer = [float(s.evd) for s in evaluate_transfer(constant, world.config, run, feature_kind=kind)]
    burn = NPBFIRLConfig(max_iterations=iterations).burn_in + 1  # history[0] is the initial state
    return {
        "run": run,
        "seed": seed,
        "fit_s": seconds,
        "evaluations": int(result.evaluations),
        "converged": bool(result.converged),
        "composites_mean": float(np.mean(np.asarray(result.num_composites)[burn:])),
        "selected_mean": float(np.mean(np.asarray(result.num_selected)[burn:])),
        "log_likelihood_last": float(result.log_likelihood[-1]),
        "training_evd": training,
        "transfer_evd": transfer,
        "stay_training_evd": float(expected_value_difference(world.mdp, world.true_reward, constant(features))),
        "stay_transfer_evd": stay_transfer,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", choices=tuple(FEATURES), default="objectworld")
    parser.add_argument("--seeds", type=int, default=8)
    parser.add_argument("--demos", type=int, default=32)
    parser.add_argument("--iterations", type=int, default=300)
    args = parser.parse_args()
    runs = []
    for run in range(1, args.seeds + 1):
        runs.append(one_run(args.env, run, args.demos, args.iterations))
        r = runs[-1]
        print(f"run {run}: training EVD {r['training_evd']:.2f}, transfer {np.mean(r['transfer_evd']):.2f}, "
              f"{r['fit_s']:.1f} s ({r['evaluations']} likelihood evaluations), "
              f"K {r['composites_mean']:.1f}, selected {r['selected_mean']:.1f}", flush=True)
    summary = protocol_summary([r["training_evd"] for r in runs], [e for r in runs for e in r["transfer_evd"]])
    stay = protocol_summary([r["stay_training_evd"] for r in runs], [e for r in runs for e in r["stay_transfer_evd"]])
    out = Path(__file__).parent / "results" / f"npbfirl_{args.env}_N{args.demos}.json"
    out.parent.mkdir(exist_ok=True)
    meta = {"env": args.env, "features": FEATURES[args.env], "seeds": args.seeds, "demos": args.demos,
            "iterations": args.iterations, "platform": platform.platform(), "jax": jax.__version__,
            "device": str(jax.devices()[0]), "x64": bool(jax.config.jax_enable_x64)}
    out.write_text(json.dumps({"meta": meta, "summary": summary, "stay": stay, "runs": runs}, indent=2))
    print("| world | features | N | training EVD | transfer EVD | \"stay\" training / transfer | s / fit "
          "| evaluations / fit | converged |")
    print("|---|---|---|---|---|---|---|---|---|")
    print(
        f"| {args.env} | {FEATURES[args.env]} | {args.demos} | {summary['training_mean']:.2f} ± {summary['training_se']:.2f} "
        f"| {summary['transfer_mean']:.2f} ± {summary['transfer_se']:.2f} "
        f"| {stay['training_mean']:.1f} / {stay['transfer_mean']:.1f} | {np.mean([r['fit_s'] for r in runs]):.0f} "
        f"| {np.mean([r['evaluations'] for r in runs]):.0f} | {sum(r['converged'] for r in runs)}/{args.seeds} |"
    )


if __name__ == "__main__":
    main()
