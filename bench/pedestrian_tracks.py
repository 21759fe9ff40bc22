"""Train and test a cost map on each converted pedestrian scene; write a markdown table of the scores.

For every scene directory under ``--root`` that holds ``train/``, ``val/`` and ``test/`` own-data
directories (as ``bench/pedestrian_data.py`` writes them: ROOT/eth, ROOT/hotel, ROOT/zara01, ...),
this runs::

    deepirl train --data ROOT/SCENE/train --val ROOT/SCENE/val --out RUNS/SCENE/run --fill-gaps --drop-repeats [TRAIN-ARGS]
    deepirl evaluate --model RUNS/SCENE/run/model --data ROOT/SCENE/test --fill-gaps --drop-repeats --out RUNS/SCENE/test.json

(the ``deepirl`` beside this interpreter, e.g. .venv/bin/deepirl, unless ``--deepirl``) and writes to
``--report`` one markdown table, a row per scene: the test NLL per move and the modified Hausdorff
distance (cells) of the most likely path, for the learned cost and the best constant cost; the
held-out (val) and training NLL per move, learned / constant; the best epoch of the epochs run; the
training seconds (as train reports them) and the wall seconds of train and of evaluate. Each scene's
commands and their output go to RUNS/SCENE/train.log and RUNS/SCENE/evaluate.log; a scene whose train
or evaluate fails gets a row saying so and the others still run. The run directory is RUNS/SCENE/run,
with nothing else in it: deepirl train refuses an --out holding other files, so the logs and test.json
sit beside it, and the same command again reports the complete run instead of refusing it.

Nothing is tuned: the trainer's defaults are used, plus whatever ``--train-args "..."`` passes through
(split like a shell line). A run directory that already holds a complete run with the same settings is
reported, not retrained (deepirl train's own rule); ``--overwrite`` passes ``--overwrite`` to train.
Pin it to one core as the trainer's timings assume: ``taskset -c 1 python bench/pedestrian_tracks.py ...``
(child processes inherit the affinity).

Usage::

    taskset -c 1 python bench/pedestrian_tracks.py --root /work/data --runs /work/data/runs \\
        --report /work/data/pedestrian_tracks.md [--scenes eth hotel] [--train-args "--epochs 10"]
"""

from __future__ import annotations

import argparse
import json
import shlex
import subprocess
import sys
import time
from pathlib import Path

FLAGS = ["--fill-gaps", "--drop-repeats"]


def scenes_under(root: Path) -> list[str]:
    return sorted(d.name for d in root.iterdir()
                  if d.is_dir() and all((d / split / "paths.csv").is_file() for split in ("train", "val", "test")))


def run(command: list[str], log: Path) -> tuple[int, float]:
    """Run ``command``, its stdout and stderr to ``log`` (the command line first); (exit status, seconds)."""
    started = time.perf_counter()
    with open(log, "a") as handle:
        handle.write("$ " + shlex.join(command) + "\n")
        handle.flush()
        status = subprocess.run(command, stdout=handle, stderr=subprocess.STDOUT).returncode
    return status, time.perf_counter() - started


def last_lines(log: Path, n: int = 3) -> str:
    lines = [line.strip() for line in log.read_text(errors="replace").replace("\r", "\n").splitlines() if line.strip()]
    return " / ".join(lines[-n:])


def split_sizes(scene_dir: Path) -> str:
    """Pedestrians per split, counted from the paths.csv files (distinct path ids)."""
    counts = []
    for split in ("train", "val", "test"):
        with open(scene_dir / split / "paths.csv") as handle:
            next(handle)
            counts.append(len({line.split(",", 1)[0] for line in handle if line.strip()}))
    return " / ".join(str(c) for c in counts)


def number(value, digits: int = 3) -> str:
    return "—" if value is None else f"{value:.{digits}f}"


def one_scene(scene: str, root: Path, runs: Path, deepirl: str, train_args: list[str], overwrite: bool) -> dict:
    data, out = root / scene, runs / scene
    out.mkdir(parents=True, exist_ok=True)
    run_dir = out / "run"
    row = {"scene": scene, "people": split_sizes(data)}
    train = [deepirl, "train", "--data", str(data / "train"), "--val", str(data / "val"), "--out", str(run_dir), *FLAGS,
             *train_args, *(["--overwrite"] if overwrite else [])]
    print(f"{scene}: training ... ({out / 'train.log'})", flush=True)
    status, row["train_wall"] = run(train, out / "train.log")
    if status != 0:
        row["error"] = f"train exit {status}: {last_lines(out / 'train.log')}"
        return row
    evaluate = [deepirl, "evaluate", "--model", str(run_dir / "model"), "--data", str(data / "test"), *FLAGS,
                "--out", str(out / "test.json")]
    print(f"{scene}: evaluating on the test split ... ({out / 'evaluate.log'})", flush=True)
    status, row["eval_wall"] = run(evaluate, out / "evaluate.log")
    if status != 0:
        row["error"] = f"evaluate exit {status}: {last_lines(out / 'evaluate.log')}"
        return row
    metrics = json.loads((run_dir / "metrics.json").read_text())
    test = json.loads((out / "test.json").read_text())
    row.update(
        grid=metrics.get("train", ""),
        test_nll=test["learned"]["nll_per_move"], test_nll_c=test["constant"]["nll_per_move"],
        test_mhd=test["learned"]["hausdorff_most_likely"], test_mhd_c=test["constant"]["hausdorff_most_likely"],
        val_nll=metrics.get("val_nll"), val_nll_c=metrics.get("constant_val_nll"),
        train_nll=metrics.get("train_nll"), train_nll_c=metrics.get("constant_train_nll"),
        best_epoch=metrics.get("best_epoch"), epochs=metrics.get("epochs_run"), seconds=metrics.get("seconds"),
        constant_cost=metrics.get("constant_cost"), repairs=metrics.get("repairs"),
    )
    return row


def table(rows: list[dict]) -> str:
    head = ("| scene | people train / val / test | test NLL/move learned | constant | test MHD most likely (cells) "
            "learned | constant | val NLL/move learned / constant | train NLL/move learned / constant | best epoch / "
            "epochs | train s (reported) | train wall s | evaluate wall s |")
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for r in rows:
        if "error" in r:
            lines.append(f"| {r['scene']} | {r['people']} | failed: {r['error'].replace('|', '/')} |" + " |" * (head.count("|") - 4))
            continue
        lines.append(
            f"| {r['scene']} | {r['people']} | {number(r['test_nll'])} | {number(r['test_nll_c'])} | "
            f"{number(r['test_mhd'], 2)} | {number(r['test_mhd_c'], 2)} | {number(r['val_nll'])} / {number(r['val_nll_c'])} | "
            f"{number(r['train_nll'])} / {number(r['train_nll_c'])} | {r['best_epoch']} / {r['epochs']} | "
            f"{number(r['seconds'], 1)} | {number(r.get('train_wall'), 1)} | {number(r.get('eval_wall'), 1)} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--root", type=Path, required=True, help="folder of converted scenes (ROOT/SCENE/{train,val,test})")
    parser.add_argument("--runs", type=Path, required=True, help="RUNS/SCENE/run (train's --out), "
                        "RUNS/SCENE/{test.json,train.log,evaluate.log}")
    parser.add_argument("--report", type=Path, required=True, help="markdown file to write the table to")
    parser.add_argument("--scenes", nargs="+", default=None, help="only these scenes (default: every scene under --root)")
    parser.add_argument("--train-args", default="", help="extra flags for deepirl train, one string (e.g. \"--epochs 10\")")
    parser.add_argument("--deepirl", default=str(Path(sys.executable).with_name("deepirl")),
                        help="the deepirl command (default: the one beside this Python)")
    parser.add_argument("--overwrite", action="store_true", help="pass --overwrite to deepirl train")
    args = parser.parse_args(argv)

    scenes = args.scenes or scenes_under(args.root)
    if not scenes:
        parser.error(f"--root {args.root}: no scene folders with train/, val/ and test/ paths.csv")
    missing = [s for s in scenes if s not in scenes_under(args.root)]
    if missing:
        parser.error(f"--root {args.root}: no train/val/test under {', '.join(missing)}")
    train_args = shlex.split(args.train_args)
    rows = []
    for scene in scenes:
        rows.append(one_scene(scene, args.root, args.runs, args.deepirl, train_args, args.overwrite))
        print(f"{scene}: " + (rows[-1]["error"] if "error" in rows[-1] else
                              f"test NLL/move {rows[-1]['test_nll']:.4f} (constant {rows[-1]['test_nll_c']:.4f}), "
                              f"MHD {rows[-1]['test_mhd']:.2f} (constant {rows[-1]['test_mhd_c']:.2f})"), flush=True)
    text = ["# Pedestrian tracks: learned cost vs the best constant cost\n",
            f"Data: {args.root} ({', '.join(scenes)}); runs: {args.runs}; train flags: "
            f"`{' '.join([*FLAGS, *train_args]) or 'defaults'}`. NLL per move in nats, MHD in grid cells.\n",
            table(rows)]
    details = [f"- {r['scene']}: {r['grid']}; best constant cost {number(r['constant_cost'], 3)}; repairs {r['repairs']}"
               for r in rows if "error" not in r]
    if details:
        text.append("\n".join(details) + "\n")
    args.report.parent.mkdir(parents=True, exist_ok=True)
    args.report.write_text("\n".join(text))
    print(f"-> {args.report}")
    return 0 if all("error" not in r for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
