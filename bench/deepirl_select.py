"""DeepIRL settings chosen from the demonstrations (k-fold held-out likelihood), scored by EVD.

For one benchmark setting (world, feature kind, N) and each protocol run (world seed run − 1, its
expert demonstrations, SPEC §2.6) this fits every candidate on all the demonstrations and scores it
by EVD on the training world and its 4 transfer worlds — for reporting: what each setting would give —
and runs :func:`deepirl.select_configs` (k folds over the trajectories, demonstrations only) to see
which candidate a user without the true reward would pick, and what that pick scores. Each candidate's
held-out gain over the first one (list the current setting first) is paired over the runs, with its
standard error: docs/deepirl.md adopts a change when the gain exceeds it. Results go to
bench/results/deepirl_select_<name>.json after every run, so an interrupted sweep resumes.

Usage: ``taskset -c 1 python bench/deepirl_select.py NAME --features continuous --demos 128
--grid weight_decay=1e-3,2e-3,1e-2 --grid input_penalty=0,0.01 [--seeds 8] [--folds 4]
[--env objectworld] [--world colours=12] [--set FIELD=VALUE ...]``. ``--set`` changes the recommended configs for every
candidate (e.g. ``--set iterations=2000``). Not part of the test suite.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import platform
import statistics
import time
from pathlib import Path

import numpy as np

import deepirl
from deepirl import runtime
from deepirl.methods import fit_method
from deepirl.metrics import expected_value_difference
from deepirl.paper.protocol import evaluate_transfer, run_demonstrations, run_seed, world_of_seed
from deepirl.saved import predict
from deepirl.selection import apply_overrides, candidate_grid, select_configs
from deepirl.paper.records import config_record
from deepirl.paper.recommended import study_configs


def _value(text: str):
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    if "," in text or text.startswith("("):
        return tuple(_value(x) for x in text.strip("()").split(",") if x)
    return {"true": True, "false": False}.get(text.lower(), text)


def _pairs(items: list[str], many: bool) -> dict:
    out = {}
    for item in items:
        name, _, values = item.partition("=")
        if many:
            out[name] = [_value(v) for v in values.split(";" if "(" in values else ",")]
        else:
            out[name] = _value(values)
    return out


def _scores(model, world, kind: str, run: int) -> dict:
    learned = predict(model, world.features(kind))
    training = float(expected_value_difference(world.mdp, world.true_reward, learned))
    transfer = [float(s.evd) for s in evaluate_transfer(lambda f: predict(model, f), world.config, run, feature_kind=kind)]
    return {"training_evd": training, "transfer_evd": transfer, "transfer_mean": float(np.mean(transfer))}


def one_run(run: int, args, base: dict, candidates: list[dict]) -> dict:
    seed = run_seed(run)
    world_config = dataclasses.replace(deepirl.make(args.env, seed=0).config, **_pairs(args.world, many=False))
    world = world_of_seed(world_config, seed)
    demos = run_demonstrations(world, seed, args.demos)
    problem = deepirl.Problem(world.mdp, world.features(args.features), demos)
    depth = int(problem.features.shape[-1])
    configs = apply_overrides(study_configs("deepirl", args.features, args.demos, seed=seed, num_features=depth), base)
    per_candidate = []
    for overrides in candidates:
        t0 = time.perf_counter()
        model, summary = fit_method("deepirl", problem, apply_overrides(configs, overrides), progress=False)
        per_candidate.append({"overrides": overrides, "fit_s": time.perf_counter() - t0,
                              "iterations": summary.iterations, "objective": summary.objective,
                              **_scores(model, world, args.features, run)})
    t0 = time.perf_counter()
    selection = select_configs("deepirl", problem, configs, candidates, folds=args.folds, seed=seed)
    chosen = candidates.index(selection.best)
    return {"run": run, "seed": seed, "num_features": depth, "candidates": per_candidate, "selection": selection.as_dict(),
            "selection_s": time.perf_counter() - t0, "chosen": chosen, "chosen_scores": per_candidate[chosen]}


def _summary(runs: list[dict], candidates: list[dict]) -> dict:
    def mean_se(values):
        values = list(values)
        se = statistics.stdev(values) / len(values) ** 0.5 if len(values) > 1 else float("nan")
        return [statistics.mean(values), se]

    def held_out(r, i):
        return r["selection"]["table"][i]["mean"]

    rows = []
    for i, overrides in enumerate(candidates):
        rows.append({"overrides": overrides,
                     "training": mean_se(r["candidates"][i]["training_evd"] for r in runs),
                     "transfer": mean_se(r["candidates"][i]["transfer_mean"] for r in runs),
                     "held_out_ll": mean_se(held_out(r, i) for r in runs),
                     # Paired over runs against the first candidate (list the current setting first):
                     # the adoption rule of docs/deepirl.md compares the gain with its standard error.
                     "held_out_gain": mean_se(held_out(r, i) - held_out(r, 0) for r in runs),
                     # The fit's own objective on all the demonstrations (mean log-likelihood per pair
                     # with the prior, of the candidate's own prior), paired the same way: where two
                     # candidates share the objective and differ in how they optimise it, it says
                     # which reaches the higher optimum.
                     "objective_gain": mean_se(r["candidates"][i].get("objective", float("nan"))
                                               - r["candidates"][0].get("objective", float("nan")) for r in runs),
                     "chosen_in": sum(r["chosen"] == i for r in runs)})
    selected = {"training": mean_se(r["chosen_scores"]["training_evd"] for r in runs),
                "transfer": mean_se(r["chosen_scores"]["transfer_mean"] for r in runs)}
    return {"runs": len(runs), "candidates": rows, "selected": selected}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("name")
    parser.add_argument("--env", default="objectworld")
    parser.add_argument("--features", required=True)
    parser.add_argument("--demos", type=int, required=True)
    parser.add_argument("--grid", action="append", default=[], help="FIELD=V1,V2,... (repeatable)")
    parser.add_argument("--set", action="append", default=[], help="FIELD=VALUE for every candidate")
    parser.add_argument("--world", action="append", default=[], help="FIELD=VALUE of the world config (e.g. colours=12)")
    parser.add_argument("--seeds", type=int, default=8)
    parser.add_argument("--folds", type=int, default=4)
    args = parser.parse_args()
    runtime.set_cpu_threads(1)
    base = _pairs(args.set, many=False)
    candidates = candidate_grid(_pairs(args.grid, many=True)) if args.grid else [{}]
    path = Path(__file__).parent / "results" / f"deepirl_select_{args.name}.json"
    old = json.loads(path.read_text()) if path.exists() else {}
    same = old.get("candidates") == json.loads(json.dumps(candidates)) and old.get("set") == json.loads(json.dumps(base))
    runs = old.get("runs", []) if same else []
    out = {"env": args.env, "world": args.world, "features": args.features, "demos": args.demos, "folds": args.folds,
           "set": base, "candidates": candidates, "python": platform.python_version(), "runs": runs}
    for run in range(1, args.seeds + 1):
        if any(r["run"] == run for r in runs):
            continue
        t0 = time.perf_counter()
        record = one_run(run, args, base, candidates)
        runs.append(record)
        out["configs_of_run_1"] = {k: config_record(v) for k, v in
                                   apply_overrides(study_configs("deepirl", args.features, args.demos, num_features=record["num_features"]), base).items()}
        out["summary"] = _summary(sorted(runs, key=lambda r: r["run"]), candidates)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(out, indent=1, default=str))
        best = record["chosen_scores"]
        print(f"run {run}: chose {record['selection']['best']} -> {best['training_evd']:.3f} / {best['transfer_mean']:.3f}; "
              + "; ".join(f"{c['overrides']} {c['training_evd']:.2f}/{c['transfer_mean']:.2f}" for c in record["candidates"])
              + f" ({time.perf_counter() - t0:.0f} s)", flush=True)
    summary = out.get("summary")
    if summary:
        for row in summary["candidates"]:
            print(f"{row['overrides']}: {row['training'][0]:.3f} ± {row['training'][1]:.3f} / "
                  f"{row['transfer'][0]:.3f} ± {row['transfer'][1]:.3f}, held-out LL {row['held_out_ll'][0]:.4f} "
                  f"(gain over the first {row['held_out_gain'][0]:+.4f} ± {row['held_out_gain'][1]:.4f}; "
                  f"training objective {row['objective_gain'][0]:+.4f} ± {row['objective_gain'][1]:.4f}), "
                  f"chosen {row['chosen_in']}x")
        s = summary["selected"]
        print(f"selected: {s['training'][0]:.3f} ± {s['training'][1]:.3f} / {s['transfer'][0]:.3f} ± {s['transfer'][1]:.3f}")


if __name__ == "__main__":
    main()
