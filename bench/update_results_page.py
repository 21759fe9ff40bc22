"""Refresh docs/results.md from the committed full sweep: the report, the figures and every table.

Run: ``python bench/update_results_page.py`` after ``deepirl reproduce all --out docs/results/full``
has computed more cells (or while it runs; it reads only finished cells). It rewrites
docs/results/full's ``results.csv``/``.parquet``, figures and ``report.md`` (without computing any
cell), then replaces the tables under the page's three figure sections with the output of
``bench/results_tables.py``. The prose — the status line, the cell-time table and the claims —
stays as it is: edit it by hand to match the new tables. Not part of the test suite.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from deepirl.paper.reproduce.presets import FULL
from deepirl.paper.reproduce.report import write_report
from deepirl.paper.reproduce.store import ResultStore

ROOT = Path(__file__).resolve().parent.parent
SWEEP = ROOT / "docs" / "results" / "full"
PAGE = ROOT / "docs" / "results.md"
#: (the figure line a section's tables follow, the heading after them, the results_tables.py kind)
SECTIONS = (
    ("![binaryworld-demos](results/full/binaryworld-demos.png)", "## Raw inputs", "demos"),
    ("![spatial](results/full/spatial.png)", "## Distractors", "spatial"),
    ("![distractors](results/full/distractors.png)", "## Reconstructions", "distractors"),
)


def tables(kind: str) -> str:
    script = ROOT / "bench" / "results_tables.py"
    output = subprocess.run(
        [sys.executable, str(script), str(SWEEP / "results.csv"), kind], capture_output=True, text=True, check=True
    ).stdout
    return output.strip("\n") + "\n"


def replace_between(text: str, start_marker: str, end_marker: str, body: str) -> str:
    if start_marker not in text:
        raise SystemExit(f"{PAGE}: no line {start_marker!r} to put the tables after")
    start = text.index(start_marker) + len(start_marker)
    end = text.index(end_marker, start)
    return text[:start] + "\n\n" + body + "\n" + text[end:]


def main() -> None:
    # No presets named: the store keeps the ones its manifest records.
    write_report(ResultStore.open(SWEEP, FULL, []), FULL)
    page = PAGE.read_text()
    for start_marker, end_marker, kind in SECTIONS:
        page = replace_between(page, start_marker, end_marker, tables(kind))
    PAGE.write_text(page)
    print(f"rewrote the report in {SWEEP} and the tables of {PAGE}")


if __name__ == "__main__":
    main()
