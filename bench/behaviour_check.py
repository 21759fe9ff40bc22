"""Fingerprints of what deepirl's commands write, to show that a redesign changes no behaviour.

    git worktree add ../before COMMIT                  # the code before the change
    python bench/behaviour_check.py --work DIR --source ../before/src --write FINGERPRINTS.json   # record
    python bench/behaviour_check.py --work DIR --compare FINGERPRINTS.json                        # check

It runs, one after another, each command pinned to one core (``taskset``, so JAX's CPU pool has one
thread and the numbers do not depend on the machine's load), with the ``deepirl`` installed beside
the Python that runs this script:

* the town example of docs/own-data.md: ``deepirl town`` (training and test towns), ``deepirl train
  --data``, ``deepirl evaluate``, ``deepirl predict --png`` and ``deepirl forecast``;
* ``deepirl train`` on a small continuous Objectworld for every built-in method (few iterations), and
  ``deepirl evaluate`` of each saved model on another world;
* ``deepirl reproduce all`` on a copy of ``docs/results/full``, which must compute no cell (else the
  check stops) and write the committed report, table and figures again.

Every file written is fingerprinted by the SHA-256 of its bytes, a Parquet table by that of its
contents (the file's footer names the version of the library that wrote it); JSON files first lose the fields
that hold wall-clock times or the host (:data:`VOLATILE_KEYS`) and the work directory's name, and text printed on stdout is
fingerprinted line by line with its numbers of seconds masked. ``--compare`` names every file that
differs, is missing or is new, and exits with status 1 if any does.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
#: JSON fields whose values differ from run to run without any change of behaviour (and any whose
#: name holds "seconds"). Paths are not among them: the commands run inside the work directory on
#: relative paths, and the work directory's own name is replaced before hashing.
VOLATILE_KEYS = {"elapsed", "started", "finished", "created", "time", "timestamp", "hostname", "host", "python",
                 "pid", "versions"}
SECONDS = re.compile(r"\d+(\.\d+)?\s*(s|min|ms)\b|\d+:\d\d(:\d\d)?|\d+(\.\d+)?(s|it)/(it|s)")
#: Every built-in method and the feature kind it is run on (NPB-FIRL takes binary features only).
METHODS = {"deepirl": "continuous", "maxent": "continuous", "gpirl": "continuous", "npbfirl": "discrete"}


def _volatile(key: str) -> bool:
    return key in VOLATILE_KEYS or "seconds" in key  # seconds, seconds_total, search_seconds, ...


def _strip(value):
    if isinstance(value, dict):
        return {k: _strip(v) for k, v in sorted(value.items()) if not _volatile(k)}
    if isinstance(value, list):
        return [_strip(v) for v in value]
    return value


def fingerprint(path: Path, work: Path) -> str:
    if path.suffix == ".parquet":  # the table, not the file: its footer names the writing library's version
        import pyarrow.parquet as pq

        table = pq.read_table(path).to_pydict()
        return hashlib.sha256(json.dumps(table, sort_keys=True, default=repr).encode()).hexdigest()
    if path.suffix == ".json":
        try:
            data = json.loads(path.read_text().replace(str(work), "<work>"))
        except (UnicodeDecodeError, json.JSONDecodeError):
            pass
        else:
            return hashlib.sha256(json.dumps(_strip(data), sort_keys=True).encode()).hexdigest()
    return hashlib.sha256(path.read_bytes()).hexdigest()


CORE = "0"
#: Where the commands import deepirl from: None for the installed one, else a source tree's ``src``
#: (put first on ``PYTHONPATH``; e.g. a ``git worktree`` of the commit before a change).
SOURCE: Path | None = None


def deepirl(*args: str, cwd: Path) -> str:
    command = ["taskset", "-c", CORE, str(Path(sys.executable).parent / "deepirl"), *args]
    env = dict(os.environ) if SOURCE is None else dict(os.environ, PYTHONPATH=str(SOURCE))
    print("$ deepirl", " ".join(args), flush=True)
    done = subprocess.run(command, cwd=cwd, env=env, capture_output=True, text=True)
    if done.returncode != 0:
        sys.exit(f"deepirl {' '.join(args)} failed ({done.returncode}):\n{done.stdout}\n{done.stderr}")
    return done.stdout


def masked_lines(text: str) -> str:
    return "\n".join(SECONDS.sub("<t>", line) for line in text.splitlines())


def run_all(work: Path) -> dict[str, str]:
    if work.exists():
        shutil.rmtree(work)
    work.mkdir(parents=True)
    printed: dict[str, str] = {}
    # the town example (docs/own-data.md)
    deepirl("town", "--out", "town", cwd=work)
    deepirl("town", "--out", "town-test", "--maps", "6", "--seed", "1000", cwd=work)
    printed["town train"] = deepirl("train", "--data", "town", "--out", "town-run", cwd=work)
    printed["town evaluate"] = deepirl("evaluate", "--model", "town-run/model", "--data", "town-test",
                                       "--out", "town-evaluate.json", cwd=work)
    first_map = str(sorted((work / "town-test" / "maps").iterdir())[0].relative_to(work))
    deepirl("predict", "--model", "town-run/model", "--map", first_map, "--out", "town-cost.npy",
            "--png", "town-cost.png", cwd=work)
    deepirl("forecast", "--model", "town-run/model", "--map", first_map, "--start", "2", "2", "--goal", "60", "60",
            "--out", "town-forecast.png", cwd=work)
    # the paper path: every built-in method on a small world, and the model evaluated on another
    for method, features in METHODS.items():
        printed[f"train {method}"] = deepirl("train", "--env", "objectworld", "--features", features, "--algo", method,
                                             "--demos", "8", "--seed", "0", "--size", "12", "--iterations", "20",
                                             "--out", f"train-{method}", cwd=work)
        printed[f"evaluate {method}"] = deepirl("evaluate", "--model", f"train-{method}/model", "--env", "objectworld",
                                                "--seed", "5", "--size", "12", "--features", features, cwd=work)
    # the committed sweep: nothing to compute, the same report
    results = ROOT / "docs" / "results" / "full" if SOURCE is None else SOURCE.parent / "docs" / "results" / "full"
    shutil.copytree(results, work / "results")
    printed["reproduce all"] = deepirl("reproduce", "all", "--out", "results", cwd=work)
    if " 0 computed, 0 failed" not in printed["reproduce all"]:
        sys.exit(f"deepirl reproduce all computed cells of the committed sweep:\n{printed['reproduce all']}")
    prints = {f"stdout: {name}": hashlib.sha256(masked_lines(text.replace(str(work), "<work>")).encode()).hexdigest()
              for name, text in printed.items()}
    files = {str(p.relative_to(work)): fingerprint(p, work) for p in sorted(work.rglob("*")) if p.is_file()}
    return {**files, **prints}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--work", type=Path, required=True, help="a scratch directory (deleted first)")
    what = parser.add_mutually_exclusive_group(required=True)
    what.add_argument("--write", type=Path, help="write the fingerprints here")
    what.add_argument("--compare", type=Path, help="compare with fingerprints written before")
    parser.add_argument("--core", default=CORE, help="the core every command is pinned to (default 0)")
    parser.add_argument("--source", type=Path, help="import deepirl from this src directory (default: the installed one)")
    args = parser.parse_args()
    globals()["CORE"], globals()["SOURCE"] = args.core, args.source and args.source.resolve()
    found = run_all(args.work)
    if args.write:
        args.write.write_text(json.dumps(found, indent=1, sort_keys=True) + "\n")
        print(f"{len(found)} fingerprints written to {args.write}")
        return
    before = json.loads(args.compare.read_text())
    changed = sorted(k for k in before.keys() & found.keys() if before[k] != found[k])
    missing, new = sorted(before.keys() - found.keys()), sorted(found.keys() - before.keys())
    for label, names in (("changed", changed), ("missing", missing), ("new", new)):
        for name in names:
            print(f"{label}: {name}")
    if changed or missing or new:
        sys.exit(f"{len(changed)} changed, {len(missing)} missing, {len(new)} new of {len(before)}")
    print(f"all {len(before)} fingerprints identical")


if __name__ == "__main__":
    main()
