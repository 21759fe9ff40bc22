"""Markdown tables of bench/deepirl_select.py's results: one per results file, one row per candidate.

Run: ``python bench/select_tables.py [NAME ...]`` (default: every bench/results/deepirl_select_*.json), or
``python bench/select_tables.py --merge [--base LABEL] NAME NAME ...`` for one table over files of the
same setting, the gains over the candidate labelled ``LABEL`` (default: the first file's first).
Columns: the candidate's overrides, training and transfer EVD (mean ± s.e. over the runs; transfer
per run is the mean over its 4 transfer worlds), the mean held-out log-likelihood per pair over the
folds and runs (what selection sees), its gain over the first candidate paired over the runs (mean ±
s.e.: docs/deepirl.md's adoption rule), and in how many runs selection chose it; the last row is what
per-run selection scored. Not part of the test suite.
"""

from __future__ import annotations

import json
import statistics
import sys
from pathlib import Path

RESULTS = Path(__file__).parent / "results"


def _overrides(overrides: dict) -> str:
    return ", ".join(f"{k} {v}" for k, v in overrides.items()) or "recommended configs"


def paired_gain(runs: list[dict], i: int) -> tuple[float, float]:
    """Candidate ``i``'s held-out log-likelihood minus the first candidate's, mean ± s.e. over the runs."""
    gains = [r["selection"]["table"][i]["mean"] - r["selection"]["table"][0]["mean"] for r in runs]
    se = statistics.stdev(gains) / len(gains) ** 0.5 if len(gains) > 1 else float("nan")
    return statistics.mean(gains), se


def table(path: Path) -> str:
    if not path.exists():
        return f"{path.name}: not run\n"
    out = json.loads(path.read_text())
    summary = out.get("summary")
    if not summary:
        return f"{path.name}: no finished run\n"
    head = (f"**{path.stem.removeprefix('deepirl_select_')}** — {out['env']} {out['features']}, N = {out['demos']}"
            + (f", {', '.join(out['world'])}" if out.get("world") else "")
            + (f", every candidate {_overrides(out['set'])}" if out.get("set") else "")
            + f"; {summary['runs']} runs, {out['folds']} folds\n\n")
    rows = ["| candidate | training EVD | transfer EVD | held-out log-lik. per pair | gain over the first | chosen |",
            "|---|---|---|---|---|---|"]
    best = max(summary["candidates"], key=lambda r: r["held_out_ll"][0])
    for i, r in enumerate(summary["candidates"]):
        mark = "**" if r is best else ""
        gain = "" if i == 0 else "{:+.4f} ± {:.4f}".format(*paired_gain(out["runs"], i))
        rows.append(f"| {mark}{_overrides(r['overrides'])}{mark} | {r['training'][0]:.2f} ± {r['training'][1]:.2f} | "
                    f"{r['transfer'][0]:.2f} ± {r['transfer'][1]:.2f} | {r['held_out_ll'][0]:.4f} | {gain} | {r['chosen_in']} |")
    s = summary["selected"]
    rows.append(f"| selected per run | {s['training'][0]:.2f} ± {s['training'][1]:.2f} | "
                f"{s['transfer'][0]:.2f} ± {s['transfer'][1]:.2f} | | | |")
    return head + "\n".join(rows) + "\n"


def merged_table(names: list[str], base: str | None = None) -> str:
    """One table over several results files of one setting (same runs and folds, so same seeds): each
    file's candidates with its ``--set`` folded in, the gain paired over the runs two rows share."""
    rows: dict[str, dict[int, tuple[float, float, float]]] = {}
    head = None
    setting = None
    for name in names:
        out = json.loads((RESULTS / f"deepirl_select_{name}.json").read_text())
        this = {key: out.get(key) for key in ("env", "world", "features", "demos", "folds")}
        if setting is not None and this != setting:
            raise SystemExit(f"{name} is of another setting than {names[0]}: {this} against {setting}")
        setting = this
        head = head or (f"**{' + '.join(names)}** — {out['env']} {out['features']}, N = {out['demos']}"
                        + (f", {', '.join(out['world'])}" if out.get("world") else "") + f", {out['folds']} folds\n\n")
        for i, overrides in enumerate(out["candidates"]):
            merged = {**out.get("set", {}), **overrides}
            label = _overrides(dict(sorted(merged.items())))  # one label per candidate, whichever file
            for r in out["runs"]:
                c = r["candidates"][i]
                rows.setdefault(label, {})[r["run"]] = (r["selection"]["table"][i]["mean"], c["training_evd"], c["transfer_mean"])
    labels = list(rows)
    if base is not None:  # the current setting first: the gains are over it
        if base not in rows:
            raise SystemExit(f"--base {base!r} is none of the candidates: {', '.join(labels)}")
        labels = [base] + [label for label in labels if label != base]
    best = max(labels, key=lambda k: statistics.mean(v[0] for v in rows[k].values()))
    lines = ["| candidate | runs | training EVD | transfer EVD | held-out log-lik. per pair | gain over the first |",
             "|---|---|---|---|---|---|"]
    for label in labels:
        runs = sorted(rows[label])
        shared = sorted(set(runs) & set(rows[labels[0]]))
        gains = [rows[label][r][0] - rows[labels[0]][r][0] for r in shared]
        gain = "" if label == labels[0] else (f"{statistics.mean(gains):+.4f} ± {statistics.stdev(gains) / len(gains) ** 0.5:.4f}"
                                              if len(gains) > 1 else "")

        def mean_se(j):
            values = [rows[label][r][j] for r in runs]
            se = statistics.stdev(values) / len(values) ** 0.5 if len(values) > 1 else float("nan")
            return f"{statistics.mean(values):.2f} ± {se:.2f}"

        mark = "**" if label == best else ""
        lines.append(f"| {mark}{label}{mark} | {len(runs)} | {mean_se(1)} | {mean_se(2)} | "
                     f"{statistics.mean(rows[label][r][0] for r in runs):.4f} | {gain} |")
    return head + "\n".join(lines) + "\n"


def main() -> None:
    names = sys.argv[1:]
    if names[:1] == ["--merge"]:
        base = None
        if names[1:2] == ["--base"]:
            base, names = names[2], names[:1] + names[3:]
        print(merged_table(names[1:], base))
        return
    paths = [RESULTS / f"deepirl_select_{n}.json" for n in names] if names else sorted(RESULTS.glob("deepirl_select_*.json"))
    print("\n".join(table(p) for p in paths))


if __name__ == "__main__":
    main()
