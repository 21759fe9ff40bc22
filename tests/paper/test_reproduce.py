"""`deepirl reproduce`: presets, cells, the resumable store, the executors and the report, on 8x8 worlds."""

from __future__ import annotations

import csv
import io
import json
import shutil

import numpy as np
import pytest
from matplotlib.image import imread

import deepirl.paper.protocol as protocol_module
from deepirl.metrics import protocol_summary
from deepirl.paper.protocol import transfer_seeds
from deepirl.paper.reproduce import FULL, QUICK, PRESETS, Cell, Profile, RayExecutor, ResultStore, main, preset_cells, run_sweep, write_report
from deepirl.paper.reproduce.cells import SCORE_NAMES
from deepirl.paper.reproduce.executors import LocalExecutor, Progress
from deepirl.paper.reproduce.presets import get_preset
from deepirl.paper.reproduce.report import COLUMNS

# 8x8 worlds, few iterations: every cell is seconds, mostly compilation.
TINY = Profile(
    "tiny",
    runs=2,
    demos=(8,),
    colours=(2, 3),
    world=(("size", 8),),
    options=(
        ("deepirl", (("train", "iterations", 20), ("model", "hidden", (8, 8)))),
        ("maxent", (("maxent", "max_iterations", 20),)),
    ),
    changes=("8x8 worlds, 20 iterations: a test profile",),
)
METHODS = ("deepirl", "maxent")
PRESET = "objectworld-demos"


class CountingFit:
    """Wraps ``fit_method``: counts calls per cell and raises for the cells in ``fail``."""

    def __init__(self, fit, fail=()):
        self.fit, self.fail, self.calls = fit, set(fail), []

    def __call__(self, method, problem, configs, **kwargs):
        self.calls.append((method, int(problem.demos.states.shape[0]), configs))
        if method in self.fail:
            raise RuntimeError(f"{method} diverged (test)")
        return self.fit(method, problem, configs, **kwargs)


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    """The tiny objectworld-demos sweep for DeepIRL and MaxEnt, computed once: 2 kinds x 2 methods x 2 runs."""
    out = tmp_path_factory.mktemp("sweep")
    cells = preset_cells([PRESET], TINY, METHODS)
    store = ResultStore.open(out, TINY, [PRESET])
    outcome = run_sweep(cells, store, progress=False)
    return out, cells, outcome


# --- presets and cells -------------------------------------------------------------------------------


def test_cells_validate_at_construction():
    with pytest.raises(ValueError, match="unknown method 'svm'"):
        Cell("svm", "objectworld", "continuous", 8, 1)
    with pytest.raises(ValueError, match="unknown benchmark 'gridworld'"):
        Cell("deepirl", "gridworld", "continuous", 8, 1)
    with pytest.raises(ValueError, match="no feature kind 'pixels'"):
        Cell("deepirl", "objectworld", "pixels", 8, 1)
    with pytest.raises(ValueError, match="has no option 'colors'"):
        Cell("deepirl", "objectworld", "continuous", 8, 1, world=(("colors", 4),))
    with pytest.raises(ValueError, match="run must be a positive integer"):
        Cell("deepirl", "objectworld", "continuous", 8, 0)
    with pytest.raises(ValueError, match="npbfirl needs binary features"):
        Cell("npbfirl", "objectworld", "continuous", 8, 1)


def test_cell_ids_are_stable_and_defaults_do_not_change_them():
    plain = Cell("gpirl", "objectworld", "discrete", 32, 3)
    assert plain.id == "gpirl_objectworld_discrete_N32_run3" and plain.seed == 2
    assert Cell("gpirl", "objectworld", "discrete", 32, 3, world=(("colours", 2),)) == plain  # C = 2 is the default
    assert Cell("gpirl", "objectworld", "discrete", 32, 3, world=(("colours", 4),)).id == "gpirl_objectworld-colours4_discrete_N32_run3"
    with_options = Cell("deepirl", "binaryworld", "raw", 8, 1, options=(("model", "kind", "conv"), ("model", "hidden", [4, 4])))
    again = Cell.from_dict(json.loads(json.dumps(with_options.as_dict())))
    assert again == with_options and again.id == with_options.id and with_options.model_kind == "conv"
    assert with_options.id.startswith("deepirl_binaryworld_raw_N8_run1_")


def test_full_profile_is_the_papers_protocol():
    cells = get_preset("objectworld-demos").cells(FULL)
    # 4 methods on discrete, 3 on continuous (NPB-FIRL needs binary features), 6 N, 8 runs.
    assert len(cells) == (4 + 3) * 6 * 8
    assert {c.run for c in cells} == set(range(1, 9)) and {c.demos for c in cells} == {4, 8, 16, 32, 64, 128}
    assert all(c.world == () and c.options == () for c in cells)
    distractors = get_preset("distractors").cells(FULL)
    assert {c.world_config().colours for c in distractors} == {2, 4, 6, 8, 10, 12} and {c.demos for c in distractors} == {32}
    # No cell carries options: DeepIRL's warp follows the features' depth (the next test).
    assert all(c.options == () for c in distractors)
    assert {c for c in distractors if c.world_config().colours == 2} <= set(cells)
    # The reconstructions are cells of the demonstration sweeps: computed once in a shared directory.
    every = set(preset_cells(list(PRESETS), FULL))
    demos = set(preset_cells(["objectworld-demos", "binaryworld-demos"], FULL))
    assert set(get_preset("reconstructions").cells(FULL)) <= demos <= every
    spatial = get_preset("spatial").cells(FULL)
    assert {c.model_kind for c in spatial} == {"mlp", "conv"} and {c.features for c in spatial if c.model_kind == "conv"} == {"raw"}


def test_colour_sweep_warps_each_feature_once_by_the_features_depth():
    from deepirl.paper.reproduce.cells import cell_configs

    cells = [c for c in preset_cells(["distractors"], FULL) if c.method == "deepirl" and c.run == 1]
    warps = {(c.features, dict(c.world).get("colours", 2)): cell_configs(c)["model"].input_warp for c in cells}
    assert {k: v for k, v in warps.items() if k[0] == "continuous"} == {
        ("continuous", 2): 8, ("continuous", 4): 1, ("continuous", 6): 1, ("continuous", 8): 1,
        ("continuous", 10): 1, ("continuous", 12): 1}
    assert all(v == 0 for k, v in warps.items() if k[0] == "discrete")
    # Discrete indicators: 62C features, the stronger input penalty from 496 (C = 8).
    penalties = {dict(c.world).get("colours", 2): cell_configs(c)["optimiser"].input_penalty for c in cells if c.features == "discrete"}
    assert penalties == {2: 0.03, 4: 0.03, 6: 0.03, 8: 0.1, 10: 0.1, 12: 0.1}


def test_quick_profile_lists_what_it_changes():
    assert QUICK.runs < FULL.runs and set(QUICK.demos) < set(FULL.demos) and QUICK.changes
    assert all(cell.world_config().size == 16 for cell in preset_cells(list(PRESETS), QUICK))
    with pytest.raises(ValueError, match="say how in `changes`"):
        Profile("silent", runs=2, demos=(8,), colours=(2,), world=(("size", 8),))


def test_run_cell_follows_the_protocol(sweep):
    out, cells, _ = sweep
    cell = cells[0]
    record = json.loads((out / "cells" / f"{cell.id}.json").read_text())
    assert record["status"] == "done" and record["cell"] == cell.as_dict()
    assert [s["world_seed"] for s in record["scores"]] == [cell.seed, *transfer_seeds(cell.run)]
    assert [s["transfer"] for s in record["scores"]] == [0, 1, 2, 3, 4]
    assert record["configs"]["train"]["iterations"] == 20 and record["configs"]["train"]["seed"] == cell.seed
    assert all(s["evd"] >= -1e-4 for s in record["scores"]) and record["fit_seconds"] > 0
    with np.load(out / "cells" / f"{cell.id}.npz") as maps:
        assert maps["learned"].shape == maps["truth"].shape == (8, 8)


# --- the store: resume, failures, configuration changes ----------------------------------------------


def test_rerun_skips_finished_cells(sweep, monkeypatch):
    out, cells, outcome = sweep
    assert len(outcome.computed) == len(cells) == 8 and not outcome.failed
    counting = CountingFit(protocol_module.fit_method)
    monkeypatch.setattr(protocol_module, "fit_method", counting)
    again = run_sweep(cells, ResultStore.open(out, TINY, [PRESET]), progress=False)
    assert counting.calls == [] and len(again.skipped) == 8 and not again.computed


def test_a_failing_cell_is_recorded_and_retried(tmp_path, monkeypatch):
    cells = preset_cells([PRESET], TINY, METHODS)
    maxent = [c for c in cells if c.method == "maxent"]
    failing = next(c for c in cells if c.method == "deepirl")
    counting = CountingFit(protocol_module.fit_method, fail={"deepirl"})
    monkeypatch.setattr(protocol_module, "fit_method", counting)
    store = ResultStore.open(tmp_path, TINY, [PRESET])
    outcome = run_sweep([failing, *maxent], store, progress=False)
    assert [c for c, _ in outcome.failed] == [failing] and outcome.computed == maxent
    assert "RuntimeError: deepirl diverged (test)" in outcome.failed[0][1]
    record = store.record(failing)
    assert record["status"] == "failed" and "diverged" in record["traceback"] and not store.is_done(failing)

    # Resume after deleting one finished result: only that cell and the failed one run again.
    (tmp_path / "cells" / f"{maxent[0].id}.json").unlink()
    counting.calls.clear()
    again = run_sweep([failing, *maxent], store, progress=False)
    assert len(counting.calls) == 2 and {c.id for c in again.computed} == {maxent[0].id}
    assert [c for c, _ in again.failed] == [failing]


def test_changed_settings_are_refused(sweep, tmp_path):
    out, cells, _ = sweep
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    path = copy / "cells" / f"{cells[0].id}.json"
    record = json.loads(path.read_text())
    record["fingerprint"] = "0" * 64  # as if the method's defaults had changed since
    path.write_text(json.dumps(record))
    with pytest.raises(ValueError, match=f"{cells[0].id}.json was computed with other settings"):
        run_sweep(cells, ResultStore.open(copy, TINY, [PRESET]), progress=False)
    with pytest.raises(ValueError, match="holds a sweep of profile 'tiny' with other settings than the 'quick'"):
        ResultStore.open(copy, QUICK, [PRESET])
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "notes.txt").write_text("mine")
    with pytest.raises(ValueError, match="not empty and holds no sweep.json"):
        ResultStore.open(tmp_path / "other", TINY, [PRESET])


def test_command_errors_name_the_problem(tmp_path, capsys):
    assert main(["figure9", "--out", str(tmp_path / "a")]) == 1
    assert "unknown preset 'figure9'; presets: objectworld-demos" in capsys.readouterr().err
    assert main(["spatial", "--out", str(tmp_path / "a"), "--methods", "svm"]) == 1
    assert "unknown method 'svm'" in capsys.readouterr().err
    assert main(["spatial", "--out", str(tmp_path / "a"), "--address", "auto"]) == 1
    assert "--address applies to --executor ray only" in capsys.readouterr().err
    assert main(["spatial", "--out", str(tmp_path / "a"), "--workers", "0"]) == 1
    assert "--workers must be a positive integer" in capsys.readouterr().err
    assert not (tmp_path / "a").exists()  # nothing is written before the arguments are checked


def test_progress_line_counts_cells_and_estimates_the_rest():
    stream = io.StringIO()
    with Progress(4, already_done=1, stream=stream, bar=True) as bar:
        bar.advance(failed=False)
        bar.advance(failed=True)
    text = stream.getvalue()
    assert "1/4 cells" in text and "3/4 cells, 1 failed" in text and "remaining ~0:" in text
    silent = io.StringIO()
    with Progress(2, stream=silent, enabled=False) as bar:  # progress off: nothing at all
        bar.advance(failed=False)
    assert silent.getvalue() == ""


# --- the report ---------------------------------------------------------------------------------------


def test_report_has_the_table_figures_and_means(sweep):
    out, cells, _ = sweep
    store = ResultStore.open(out, TINY, [PRESET])
    report = write_report(store, TINY).read_text()
    with open(out / "results.csv", newline="") as file:
        rows = list(csv.DictReader(file))
    assert len(rows) == 8 * 5 and tuple(rows[0]) == COLUMNS  # training world + 4 transfer worlds per cell
    assert {(r["method"], r["features"], r["run"]) for r in rows} == {
        (m, k, r) for m in METHODS for k in ("continuous", "discrete") for r in ("1", "2")
    }
    import pyarrow.parquet as pq

    table = pq.read_table(out / "results.parquet")
    assert table.num_rows == 40 and table.column_names == list(COLUMNS)
    image = imread(out / f"{PRESET}.png")
    assert image.ndim == 3 and min(image.shape[:2]) > 200
    # The means in report.md are SPEC 2.6's, from the stored scores.
    chosen = [r for r in rows if r["method"] == "maxent" and r["features"] == "continuous"]
    expected = protocol_summary([float(r["evd"]) for r in chosen if r["split"] == "training"],
                                [float(r["evd"]) for r in chosen if r["split"] == "transfer"])
    line = f"| objectworld, continuous | MaxEnt | 8 | 2 | {expected['training_mean']:.2f} ± {expected['training_se']:.2f} "
    assert line in report
    assert "8x8 worlds, 20 iterations: a test profile" in report and "8 of 14 cells finished" in report


# --- Ray ------------------------------------------------------------------------------------------------


def _scores(record):
    return np.array([[np.nan if s[name] is None else s[name] for name in SCORE_NAMES] for s in record["scores"]], float)


def _assert_executor_gives_the_in_process_results(sweep, tmp_path, executor):
    out, cells, _ = sweep
    chosen = [next(c for c in cells if c.method == m and c.features == "continuous") for m in METHODS]
    store = ResultStore.open(tmp_path, TINY, [PRESET])
    outcome = run_sweep(chosen, store, executor, progress=False)
    assert not outcome.failed and {c.id for c in outcome.computed} == {c.id for c in chosen}
    local = ResultStore.open(out, TINY, [PRESET])
    for cell in chosen:
        remote, here = store.record(cell), local.record(cell)
        assert remote["fingerprint"] == here["fingerprint"]
        # Another process may split XLA's reductions over another number of threads: equal to rounding.
        assert [(s["split"], s["world_seed"]) for s in remote["scores"]] == [(s["split"], s["world_seed"]) for s in here["scores"]]
        np.testing.assert_allclose(_scores(remote), _scores(here), rtol=1e-6, atol=1e-6)  # NaN (None) equals NaN
        np.testing.assert_allclose(store.arrays(cell)["learned"], local.arrays(cell)["learned"], rtol=1e-6, atol=1e-6)


def test_ray_executor_gives_the_local_results(sweep, tmp_path):
    pytest.importorskip("ray", reason="Ray is an optional extra: pip install 'deepirl[ray]'")
    # A local Ray instance of one CPU: the two cells are tasks run one after the other (the second
    # waits in the executor's queue), in a worker process of Ray's.
    _assert_executor_gives_the_in_process_results(sweep, tmp_path, RayExecutor(workers=1))


def test_local_workers_give_the_in_process_results(sweep, tmp_path):
    # Two spawned worker processes (pinned to a core each where there are two) compute the cells.
    _assert_executor_gives_the_in_process_results(sweep, tmp_path, LocalExecutor(workers=2))


def test_local_executor_refuses_a_bad_worker_count():
    for workers in (0, -2, 1.5, True):
        with pytest.raises(ValueError, match="workers must be a positive integer"):
            LocalExecutor(workers=workers)


def test_means_table_orders_colours_numerically():
    from deepirl.paper.reproduce.report import means_table

    def rows(colours):
        common = {"env": "objectworld", "colours": colours, "features": "continuous", "method": "deepirl", "model": "mlp",
                  "demos": 32, "seconds": 1.0}
        return [{**common, "split": "training", "evd": 1.0, "run": run} for run in (1, 2)] + [
            {**common, "split": "transfer", "evd": 2.0, "run": run} for run in (1, 2)]

    table = means_table(rows(10) + rows(4) + rows(2))
    settings = [line.split("|")[1].strip() for line in table[2:]]
    assert settings == ["objectworld, continuous", "objectworld C = 4, continuous", "objectworld C = 10, continuous"]
