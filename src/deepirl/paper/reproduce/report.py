"""The outputs of a sweep: a tidy table, one PNG per figure and ``report.md``.

* ``results.csv`` / ``results.parquet`` — one row per (cell, evaluated world): the cell's fields,
  ``split`` (training / transfer), ``transfer`` (0 for the training world, 1–4), the world seed,
  every score of :func:`deepirl.metrics.score_reward`, the training log-likelihood per pair and the
  cell's seconds. Parquet is written with pyarrow when it is installed (``deepirl[report]``).
* ``<preset>.png`` — EVD against N (or C) per method with standard-error shading, training and
  transfer panels (SPEC §2.6 aggregation, :func:`deepirl.metrics.protocol_summary`); the
  reconstructions preset draws one PNG per world, ground truth beside each learned reward.
* ``report.md`` — the profile and what it changes, each figure, a table of means ± s.e., failed cells.
"""

from __future__ import annotations

import csv
import io
import math
import warnings
from collections import defaultdict
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from ..benchmarks import build_world
from ..benchmarks.world_figures import world_overlay
from ...figures import new_figure, reward_maps_figure, save_figure
from ...methods import get_method, registered
from ...metrics import protocol_summary
from ...storage import atomic_write
from .cells import SCORE_NAMES
from .presets import COMPARED, DISTRACTOR_DEMOS, Cell, Profile, get_preset
from .store import ResultStore

__all__ = ["table_rows", "write_table", "write_report", "COLUMNS", "summarise"]

#: Columns of the tidy table, in order.
COLUMNS = (
    "cell", "method", "model", "env", "size", "colours", "features", "demos", "run", "split", "transfer",
    "world_seed", *SCORE_NAMES, "log_likelihood", "fit_seconds", "seconds",
)
#: The curves of the spatial experiment (:func:`network_label`).
NETWORK_LABELS = ("MLPReward on designed features", "ConvReward on raw inputs")
SPLITS = ("training", "transfer")


def _world_fields(cell: Cell) -> dict[str, Any]:
    config = cell.world_config()
    return {"size": config.size, "colours": getattr(config, "colours", None)}


def cell_rows(cell: Cell, record: dict[str, Any]) -> list[dict[str, Any]]:
    """The table rows of one finished cell: its training world and its transfer worlds."""
    common = {
        "cell": cell.id, "method": cell.method, "model": cell.model_kind, "env": cell.env, **_world_fields(cell),
        "features": cell.features, "demos": cell.demos, "run": cell.run,
        "fit_seconds": record["fit_seconds"], "seconds": record["seconds"],
    }
    return [
        {**common, **score, "log_likelihood": record["log_likelihood"] if score["split"] == "training" else None}
        for score in record["scores"]
    ]


def table_rows(store: ResultStore, cells: Iterable[Cell]) -> list[dict[str, Any]]:
    rows = []
    for cell in cells:
        if store.is_done(cell):
            rows += cell_rows(cell, store.record(cell))
    return [{column: row[column] for column in COLUMNS} for row in rows]


def _csv_value(value: Any) -> Any:
    return "" if value is None else value


def write_table(rows: list[dict[str, Any]], directory: Path) -> list[Path]:
    """``results.csv`` and, with pyarrow, ``results.parquet``; returns the paths written."""

    def write_csv(file: Any) -> None:
        text = io.StringIO()
        writer = csv.DictWriter(text, fieldnames=COLUMNS, lineterminator="\n")
        writer.writeheader()
        writer.writerows({k: _csv_value(v) for k, v in row.items()} for row in rows)
        file.write(text.getvalue().encode())

    written = [atomic_write(directory / "results.csv", write_csv)]
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        return written
    table = pa.Table.from_pylist(rows, schema=_schema(pa))
    written.append(atomic_write(directory / "results.parquet", lambda file: pq.write_table(table, file)))
    return written


def _schema(pa: Any) -> Any:
    """Explicit column types, so an empty or all-None column still has its type."""
    strings = {"cell", "method", "model", "env", "features", "split"}
    integers = {"size", "colours", "demos", "run", "transfer", "world_seed"}
    return pa.schema([
        (name, pa.string() if name in strings else pa.int64() if name in integers else pa.float64()) for name in COLUMNS
    ])


# --- aggregation ----------------------------------------------------------------------------------


def summarise(rows: list[dict[str, Any]], metric: str = "evd") -> dict[str, float]:
    """Mean and s.e. of ``metric`` over one setting's rows as SPEC §2.6 aggregates them; ``runs``
    counts the finished runs. With one run the s.e. is NaN (and no shading is drawn)."""
    training = [r[metric] for r in rows if r["split"] == "training"]
    transfer = [r[metric] for r in rows if r["split"] == "transfer"]
    values = {"runs": len(training)}
    if len(training) >= 2 and transfer:
        return {**values, **protocol_summary(training, transfer)}
    return {**values, "training_mean": float(np.mean(training)) if training else math.nan, "training_se": math.nan,
            "transfer_mean": float(np.mean(transfer)) if transfer else math.nan, "transfer_se": math.nan}


def _label(method: str) -> str:
    """A method's name in figures and tables: its registry entry's ``label`` (the paper's spelling)."""
    return get_method(method).label if method in registered() else method


def method_label(row: dict[str, Any]) -> str:
    """The method's name; a DeepIRL network other than the per-state MLP is named too."""
    label = _label(row["method"])
    return f"{label} ConvReward" if row["model"] == "conv" else label


def network_label(row: dict[str, Any]) -> str:
    """The spatial experiment's curves: both DeepIRL, told apart by network and input."""
    return "ConvReward on raw inputs" if row["model"] == "conv" else "MLPReward on designed features"


def label_order() -> tuple[str, ...]:
    """One colour per curve label in every figure, whichever curves a panel has: the paper's methods
    (in its legend order), the spatial experiment's curves, then any other registered method's."""
    others = tuple(_label(m) for m in registered() if m not in COMPARED)
    return (*(_label(m) for m in COMPARED), *NETWORK_LABELS, *others)


def _colour(label: str) -> str:
    order = label_order()
    return f"C{order.index(label) % 10}" if label in order else "C9"


@dataclass(frozen=True)
class Panel:
    """One plot: rows where ``select`` holds, ``split`` values, EVD against ``x``."""

    title: str
    select: Callable[[dict[str, Any]], bool]
    split: str
    x: str
    label: Callable[[dict[str, Any]], str] = method_label


def _grouped(rows: list[dict[str, Any]], panel: Panel) -> dict[str, dict[Any, list[dict[str, Any]]]]:
    series: dict[str, dict[Any, list[dict[str, Any]]]] = defaultdict(lambda: defaultdict(list))
    for row in rows:
        if panel.select(row):
            series[panel.label(row)][row[panel.x]].append(row)
    return series


def _draw_panel(ax: Any, rows: list[dict[str, Any]], panel: Panel) -> None:
    for label, points in _grouped(rows, panel).items():
        xs = sorted(points)
        stats = [summarise(points[v]) for v in xs]
        mean = np.array([s[f"{panel.split}_mean"] for s in stats])
        se = np.array([s[f"{panel.split}_se"] for s in stats])
        ax.plot(xs, mean, marker="o", label=label, color=_colour(label))
        ax.fill_between(xs, mean - se, mean + se, color=_colour(label), alpha=0.2, linewidth=0)
    if panel.x == "demos":
        ax.set_xscale("log", base=2)
        ax.set_xlabel("N (demonstrations)")
    else:
        ax.set_xlabel("C (colours)")
    ax.xaxis.set_major_formatter("{x:g}")
    ax.set_ylabel("EVD")
    ax.set_ylim(bottom=0)
    ax.set_title(panel.title)
    ax.grid(alpha=0.3)


def evd_figure(rows: list[dict[str, Any]], panels: list[Panel], title: str, *, columns: int = 2) -> Figure:
    """Panels of EVD curves (mean ± s.e. shading per series), one legend for all."""
    grid_rows = math.ceil(len(panels) / columns)
    figure = new_figure(columns, grid_rows, width=5.0, height=3.8, title_inches=0.0)
    axes = figure.subplots(grid_rows, columns, squeeze=False).ravel()
    for ax, panel in zip(axes, panels):
        _draw_panel(ax, rows, panel)
    for ax in axes[len(panels):]:
        ax.set_visible(False)
    handles = {}
    for ax in axes[: len(panels)]:
        handles.update({label: h for h, label in zip(*ax.get_legend_handles_labels())})
    if handles:
        figure.legend(list(handles.values()), list(handles), loc="outside lower center", ncols=min(len(handles), 4))
    figure.suptitle(title)
    return figure


def _split_panels(name: str, select: Callable[[dict[str, Any]], bool], x: str, label=method_label) -> list[Panel]:
    return [Panel(f"{name}, {split}", select, split, x, label) for split in SPLITS]


def _is(**fields: Any) -> Callable[[dict[str, Any]], bool]:
    return lambda row: all(row[k] == v for k, v in fields.items())


#: The panels of each preset's EVD figure (reconstructions draw reward maps instead).
PANELS: dict[str, list[Panel]] = {
    "objectworld-demos": _split_panels("continuous", _is(features="continuous"), "demos")
    + _split_panels("discrete", _is(features="discrete"), "demos"),
    "binaryworld-demos": _split_panels("Binaryworld", _is(env="binaryworld"), "demos"),
    "spatial": _split_panels("Objectworld (continuous / raw)", _is(env="objectworld"), "demos", network_label)
    + _split_panels("Binaryworld (neighbourhood / raw)", _is(env="binaryworld"), "demos", network_label),
    "distractors": _split_panels(f"continuous, N = {DISTRACTOR_DEMOS}", _is(features="continuous"), "colours")
    + _split_panels(f"discrete, N = {DISTRACTOR_DEMOS}", _is(features="discrete"), "colours"),
}


# --- reconstructions --------------------------------------------------------------------------------


def reconstruction_figures(store: ResultStore, cells: list[Cell]) -> dict[str, Figure]:
    """Per world setting, the ground truth (objects or colours drawn on it) beside each method's
    learned reward, every map min-max normalised: MaxEnt IRL fixes a reward only up to shift and scale."""
    settings: dict[tuple, list[Cell]] = defaultdict(list)
    for cell in cells:
        if store.is_done(cell):
            settings[(cell.env, cell.world, cell.features, cell.demos, cell.run)].append(cell)
    figures = {}
    for (env, _, kind, demos, run), group in settings.items():
        world = build_world(group[0].world_config(), seed=group[0].seed)
        learned = {_label(c.method): store.arrays(c)["learned"] for c in group}
        figure = reward_maps_figure(world.reward_map, learned, normalise=True, overlay=world_overlay(world))
        figure.suptitle(f"{env}, {kind} features, N = {demos}, world seed {group[0].seed}")
        figures[f"reconstructions-{env}"] = figure
    return figures


# --- report.md --------------------------------------------------------------------------------------


def _format(mean: float, se: float) -> str:
    if math.isnan(mean):
        return "–"
    return f"{mean:.2f}" if math.isnan(se) else f"{mean:.2f} ± {se:.2f}"


def _setting(row: dict[str, Any]) -> str:
    world = row["env"] if row["env"] != "objectworld" or row["colours"] == 2 else f"objectworld C = {row['colours']}"
    return f"{world}, {row['features']}"


def means_table(rows: list[dict[str, Any]]) -> list[str]:
    """Markdown rows: setting, method, N, C, runs, training and transfer EVD mean ± s.e."""
    groups: dict[tuple, list[dict[str, Any]]] = defaultdict(list)
    for row in rows:
        # World, colours as a number (C = 4 before C = 10), features, method, N.
        key = (row["env"], row["colours"] or 0, row["features"], method_label(row), row["demos"])
        groups[key].append(row)
    lines = ["| setting | method | N | runs | training EVD | transfer EVD | s / cell |", "|---|---|---|---|---|---|---|"]
    for (_, _, _, label, demos), group in sorted(groups.items(), key=lambda item: item[0]):
        setting = _setting(group[0])
        s = summarise(group)
        seconds = np.mean([r["seconds"] for r in group if r["split"] == "training"])
        lines.append(
            f"| {setting} | {label} | {demos} | {s['runs']} | {_format(s['training_mean'], s['training_se'])} "
            f"| {_format(s['transfer_mean'], s['transfer_se'])} | {seconds:.1f} |"
        )
    return lines


def _profile_lines(profile: Profile) -> list[str]:
    lines = [f"Profile **{profile.name}**: {profile.runs} runs (world seeds 0–{profile.runs - 1}), 4 transfer worlds "
             f"per run (seeds 1000·run + t), N ∈ {{{', '.join(map(str, profile.demos))}}}, "
             f"distractor colours C ∈ {{{', '.join(map(str, profile.colours))}}}; mean ± standard error as SPEC §2.6."]
    if profile.changes:
        lines += ["", "What this profile changes from the paper's protocol (SPEC §2.6):", ""]
        lines += [f"* {change}" for change in profile.changes]
    return lines


def write_report(store: ResultStore, profile: Profile, *, notes: Iterable[str] = ()) -> Path:
    """Write the table, the figures and ``report.md`` for every preset run into ``store``."""
    out = store.root
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        by_preset = {name: get_preset(name).cells(profile) for name in store.presets}
    notes = [*notes, *dict.fromkeys(str(w.message) for w in caught)]
    all_cells = list(dict.fromkeys(c for cells in by_preset.values() for c in cells))
    rows = table_rows(store, all_cells)
    write_table(rows, out)
    lines = ["# deepirl reproduce", "", *_profile_lines(profile), ""]
    lines += [f"Table of every cell and world: `results.csv` ({len(rows)} rows)"
              + (", `results.parquet`." if (out / "results.parquet").exists() else "; install `deepirl[report]` for Parquet.")]
    lines += [f"* {note}" for note in notes]
    for name, cells in by_preset.items():
        preset = get_preset(name)
        ids = {c.id for c in cells}
        preset_rows = [r for r in rows if r["cell"] in ids]
        done = len({r["cell"] for r in preset_rows})
        lines += ["", f"## {preset.title} — {name} ({preset.figure})", "", f"{done} of {len(cells)} cells finished.", ""]
        if name == "reconstructions":
            for figure_name, figure in reconstruction_figures(store, cells).items():
                save_figure(figure, out / f"{figure_name}.png")
                lines += [f"![{figure_name}]({figure_name}.png)", ""]
        elif preset_rows:
            save_figure(evd_figure(preset_rows, PANELS[name], f"{preset.title} ({preset.figure})"), out / f"{name}.png")
            lines += [f"![{name}]({name}.png)", ""]
        lines += means_table(preset_rows)
    failed = [(c, store.record(c)) for c in all_cells]
    failed = [(c, r) for c, r in failed if r is not None and r.get("status") == "failed"]
    if failed:
        lines += ["", "## Failed cells (retried on the next run)", ""]
        lines += [f"* `{c.id}`: {r['error']}" for c, r in failed]
    text = "\n".join(lines) + "\n"
    return atomic_write(out / "report.md", lambda file: file.write(text.encode()))
