"""Training settings of ``deepirl train --data`` across dataset shapes: from one map with many paths to
many maps with few (docs/own-data.md, "Training settings, measured").

Each *shape* is a synthetic town dataset (``deepirl.navigation.example.town_dataset``) whose true cost
is known: ``one-map`` (one 64x64 town, 300 paths), ``towns`` (24 towns, 6 paths each: the example),
``many-maps`` (250 towns, 4 paths each), ``2500-maps`` (2,500 towns of 32x32, 4 paths each). Every setting is trained with ``deepirl train --data``'s
held-out rule (``Dataset.hold_out(0.2)``: paths when fewer than 5 maps, else whole maps), and scored
on a test set the fit never sees: new paths on the same map (``one-map``) or new towns. Reported per
run: the Spearman correlation of learned and true cost on the test towns' passable cells (least and
mean over the towns), the held-out NLL per move the fit chose its epoch by, the test NLL per move of the learned cost,
of the best constant cost and of the true cost, the fraction of the gap between constant and true
closed, the highest training NLL of any epoch (a blow-up shows there), epochs, and seconds.

    taskset -c 1 python bench/goal_steps.py --shapes one-map towns --out /tmp/goal_steps.jsonl \
        --settings "" "warmup=0" "batch=32" "learning_rate=0.003"

A setting is a comma-separated list of ``NavigationConfig`` fields (``""``: the defaults). Results
are appended as JSON lines, one per (shape, setting, seed); a line already in ``--out`` is not rerun.
"""

from __future__ import annotations

import argparse
import ast
import json
import sys
import time
import warnings
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

SHAPES = {  # name: (maps, paths per map, test maps, test paths per map, side)
    "one-map": (1, 300, 1, 100, 64),
    "towns": (24, 6, 6, 6, 64),
    "many-maps": (250, 4, 6, 6, 64),
    "2500-maps": (2500, 4, 6, 6, 32),
}


class TrueCost(eqx.Module):
    """The towns' known cost as a cost model (what their paths were sampled from)."""

    table: jax.Array

    def __call__(self, features, valid=None):
        from deepirl.navigation.terrain import BUILDING, SLOPE_CHANNEL, SLOPE_COST, TERRAINS

        features = jnp.asarray(features)
        slope = features[..., SLOPE_CHANNEL] * (1.0 - features[..., BUILDING])
        return features[..., :len(TERRAINS)] @ self.table + SLOPE_COST * slope


def true_cost_model() -> TrueCost:
    from deepirl.navigation.terrain import TERRAINS, TRUE_COST

    return TrueCost(jnp.asarray([TRUE_COST[name] for name in TERRAINS], jnp.float32))


def parse_setting(text: str) -> dict:
    fields = {}
    for item in filter(None, (part.strip() for part in text.split(","))):
        name, _, value = item.partition("=")
        fields[name.strip()] = ast.literal_eval(value.strip())
    return fields


def datasets(shape: str, seed: int):
    from deepirl.navigation.example import town_dataset

    from deepirl.navigation.town import TownConfig

    maps, paths, test_maps, test_paths, side = SHAPES[shape]
    towns = TownConfig(height=side, width=side)
    data = town_dataset(maps, paths, seed=seed * 10_000, config=towns)
    if shape == "one-map":  # new walkers on the same town: its paths drawn again with other endpoints
        from deepirl.navigation.data import dataset_from_arrays

        more = town_dataset(1, paths + test_paths, seed=seed * 10_000, config=towns).dataset
        seen = {tuple(map(tuple, p.cells)) for p in data.dataset.paths}
        fresh = [p for p in more.paths if tuple(map(tuple, p.cells)) not in seen][-test_paths:]
        test = dataset_from_arrays(more.maps, {p.name: (p.map, p.cells) for p in fresh}, channels=more.channels)
        test_towns = data.towns
    else:
        made = town_dataset(test_maps, test_paths, seed=seed * 10_000 + 5_000, config=towns)
        test, test_towns = made.dataset, made.towns
    return data.dataset, test, test_towns


def run(shape: str, setting: str, seed: int) -> dict:
    from deepirl.navigation.batches import prepare_maps
    from deepirl.navigation.config import NavigationConfig
    from deepirl.navigation.likelihood import ConstantCost, negative_log_likelihood
    from deepirl.navigation.fit import fit_navigation

    data, test, towns = datasets(shape, seed)
    train, val, unit = data.hold_out(0.2, seed=seed)
    config = NavigationConfig(seed=seed, **parse_setting(setting))
    started = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = fit_navigation(train, val, config, progress=False)
    seconds = time.perf_counter() - started
    test_maps = prepare_maps(test, config.bucket)
    learned = negative_log_likelihood(result.network, test_maps, config)[0]
    constant = negative_log_likelihood(ConstantCost(jnp.asarray(result.constant_cost, jnp.float32)), test_maps, config)[0]
    true = negative_log_likelihood(true_cost_model(), test_maps, config)[0]
    from scipy.stats import spearmanr

    ranks = [spearmanr(np.asarray(result.network(test.maps[name]))[town.passable], town.cost[town.passable]).correlation
             for name, town in towns.items() if name in test.maps]
    return {
        "shape": shape, "setting": setting, "seed": seed, "held_out": unit,
        "train_paths": len(train.paths), "goals_per_step": result.goals_per_step,
        "steps_per_epoch": result.steps_per_epoch, "warmup_steps": result.warmup_steps,
        "val_nll": result.returned_nll, "constant_val_nll": result.constant_nll,
        "test_nll": learned, "constant_test_nll": constant, "true_test_nll": true,
        "closed": (constant - learned) / (constant - true),
        "spearman_min": float(min(ranks)), "spearman_mean": float(np.mean(ranks)),
        "peak_train_nll": max(r["train_nll"] for r in result.history), "constant_train_nll": result.constant_train_nll,
        "first_train_nll": result.history[0]["train_nll"],
        "best_epoch": result.best_epoch, "epochs": len(result.history), "seconds": seconds,
        "warnings": sorted({str(w.message)[:120] for w in caught}),
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--shapes", nargs="+", default=list(SHAPES), choices=list(SHAPES))
    parser.add_argument("--settings", nargs="+", default=[""], help='comma-separated NavigationConfig fields; "" the defaults')
    parser.add_argument("--seeds", nargs="+", type=int, default=[0])
    parser.add_argument("--out", type=Path, required=True, help="JSON lines, appended; lines already there are skipped")
    args = parser.parse_args(argv)
    done = set()
    if args.out.exists():
        for line in args.out.read_text().splitlines():
            record = json.loads(line)
            done.add((record["shape"], record["setting"], record["seed"]))
    for shape in args.shapes:
        for seed in args.seeds:
            for setting in args.settings:
                if (shape, setting, seed) in done:
                    continue
                record = run(shape, setting, seed)
                with open(args.out, "a") as file:
                    file.write(json.dumps(record) + "\n")
                print(f"{shape:10} {setting or 'defaults':28} seed {seed}: closed {record['closed']:.3f}  test "
                      f"{record['test_nll']:.4f} (constant {record['constant_test_nll']:.4f}, true {record['true_test_nll']:.4f})  "
                      f"Spearman {record['spearman_min']:.3f}-{record['spearman_mean']:.3f}  "
                      f"peak train {record['peak_train_nll']:.3f} (constant {record['constant_train_nll']:.3f})  "
                      f"epoch {record['best_epoch']}/{record['epochs']}  {record['seconds']:.0f} s", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
