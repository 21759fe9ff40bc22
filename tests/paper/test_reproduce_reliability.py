"""`deepirl reproduce` under bad input and interruption: progress off a terminal, damaged cell files,
damaged manifests and --out, failing cells, interrupts. Cells are stubs (a result of the right
shape, no fit) except where a test says otherwise, so the whole file runs in seconds."""

from __future__ import annotations

import io
import json
import os
import re
import shutil

import numpy as np
import pytest

import deepirl.paper.reproduce.cells as cells_module
import deepirl.paper.reproduce.executors as executors_module
from deepirl.errors import InputError
from deepirl.paper.protocol import transfer_seeds
from deepirl.paper.reproduce import QUICK, Cell, Profile, ResultStore, main, preset_cells, run_sweep, write_report
from deepirl.paper.reproduce.cells import SCORE_NAMES, cell_fingerprint, run_cell_safely
from deepirl.paper.reproduce.executors import LocalExecutor, Progress, SweepInterrupted
from deepirl.paper.reproduce.store import MANIFEST

TINY = Profile(
    "tiny", runs=2, demos=(8,), colours=(2,), world=(("size", 8),), changes=("8x8 worlds: a test profile",),
)
PRESET = "objectworld-demos"


def tiny_cells(methods=("maxent",)):
    """4 cells: MaxEnt on continuous and discrete features, runs 1 and 2."""
    return preset_cells([PRESET], TINY, methods)


def fake_result(cell, evd=0.5):
    """What run_cell returns, without the fit: every key the store checks and the report reads."""
    size = cell.world_config().size
    seeds = [cell.seed, *transfer_seeds(cell.run)]
    rows = [{"split": "training" if t == 0 else "transfer", "transfer": t, "world_seed": seed,
             **{name: evd + t for name in SCORE_NAMES}} for t, seed in enumerate(seeds)]
    record = {"id": cell.id, "status": "done", "cell": cell.as_dict(), "fingerprint": cell_fingerprint(cell),
              "configs": {}, "fit": {}, "log_likelihood": -1.5, "fit_seconds": 0.1, "seconds": 0.2, "scores": rows}
    return {"record": record, "arrays": {"learned": np.full((size, size), evd), "truth": np.eye(size)}}


def failed_result(cell, error="RuntimeError: diverged (test)"):
    record = {"id": cell.id, "status": "failed", "cell": cell.as_dict(), "error": error, "traceback": "", "seconds": 0.0}
    return {"record": record, "arrays": {}}


class StubExecutor:
    """Hands each cell a stub result (failed for ids in ``fail``), calling ``before(cell)`` first."""

    def __init__(self, fail=(), before=None):
        self.fail, self.before, self.ran = set(fail), before, []

    def run(self, cells, on_result):
        for cell in cells:
            if self.before is not None:
                self.before(cell)
            self.ran.append(cell.id)
            on_result(cell, failed_result(cell) if cell.id in self.fail else fake_result(cell))


class Warnings(list):
    """Collects a store's one-line warnings."""

    def __call__(self, message):
        self.append(message)


def lines(stream):
    return stream.getvalue().splitlines()


# --- A: progress off a terminal -------------------------------------------------------------------------


class FlushRecorder(io.StringIO):
    """A non-terminal stream that records what had been written at each flush."""

    def __init__(self):
        super().__init__()
        self.flushed = []

    def flush(self):
        self.flushed.append(self.getvalue())
        super().flush()


def test_lines_appear_as_cells_finish_off_a_terminal(tmp_path):
    cells = tiny_cells()
    stream = FlushRecorder()
    assert not stream.isatty()
    seen = []
    # Before each cell runs, the line of the cell before it must already be written and flushed.
    executor = StubExecutor(fail={cells[2].id}, before=lambda cell: seen.append(stream.flushed[-1] if stream.flushed else ""))
    store = ResultStore.open(tmp_path, TINY, [PRESET])
    run_sweep(cells, store, executor, stream=stream, interval=0)
    out = lines(stream)
    assert len(out) == 1 + len(cells)  # the start line, then one per cell
    assert out[0] == "deepirl reproduce: 0/4 cells already done, 4 to compute"
    for index, cell in enumerate(cells, start=1):
        assert out[index].startswith(f"deepirl reproduce: {index}/4 cells")
        assert cell.id in out[index]
        assert seen[index - 1].splitlines() == out[:index]  # written and flushed before the next cell began
    # The elapsed time is the wall clock's (0:00 on a quiet machine): its form, not its value.
    assert "finished" in out[1] and "remaining ~" in out[1] and re.search(r"elapsed \d+:\d\d\b", out[1])
    assert f"FAILED {cells[2].id}: RuntimeError: diverged (test)" in out[3] and "1 failed" in out[3]
    assert "4/4 cells, 1 failed" in out[4] and "all 4 cells run, the sweep is done" in out[4]
    assert "remaining" not in out[4]
    assert all(snapshot.endswith("\n") for snapshot in stream.flushed)  # each flush ends a whole line


def test_log_lines_are_at_most_one_per_interval_but_failures_and_the_end_always_show(tmp_path):
    cells = preset_cells([PRESET], TINY, ("maxent", "deepirl"))  # 8 cells
    stream = io.StringIO()
    store = ResultStore.open(tmp_path, TINY, [PRESET])
    run_sweep(cells, store, StubExecutor(fail={cells[3].id}), stream=stream, interval=3600)
    out = lines(stream)
    assert len(out) == 3, out  # start, the failure, the last cell: the 6 others fall inside the interval
    assert "4/8 cells, 1 failed" in out[1] and cells[3].id in out[1]
    assert "8/8 cells, 1 failed" in out[2] and "the sweep is done" in out[2] and cells[-1].id in out[2]


def test_a_rerun_with_nothing_to_compute_says_so(tmp_path):
    cells = tiny_cells()
    store = ResultStore.open(tmp_path, TINY, [PRESET])
    run_sweep(cells, store, StubExecutor(), progress=False)
    stream = io.StringIO()
    outcome = run_sweep(cells, store, StubExecutor(), stream=stream, interval=0)
    assert len(outcome.skipped) == 4 and lines(stream) == ["deepirl reproduce: all 4 cells already done, none to compute"]


class Terminal(io.StringIO):
    def isatty(self):
        return True


def test_a_terminal_keeps_the_one_line_bar_and_progress_false_is_silent(tmp_path):
    cells = tiny_cells()
    store = ResultStore.open(tmp_path, TINY, [PRESET])
    terminal = Terminal()
    run_sweep(cells, store, StubExecutor(), stream=terminal, interval=0)
    text = terminal.getvalue()
    assert text.count("\r[") == 1 + len(cells)
    assert re.search(r"4/4 cells  elapsed \d+:\d\d  remaining ~0:00\n$", text)  # the elapsed time is the wall clock's
    assert "deepirl reproduce:" not in text and text.count("\n") == 1  # redrawn in place, one line
    quiet = io.StringIO()
    run_sweep(tiny_cells(("deepirl",)), store, StubExecutor(), progress=False, stream=quiet)
    assert quiet.getvalue() == ""


def test_progress_counts_cells_already_done():
    stream = io.StringIO()
    with Progress(4, already_done=1, stream=stream, interval=0) as bar:
        bar.advance(False)
        bar.advance(True, error="ValueError: bad\nsecond line")
    out = lines(stream)
    assert out[0] == "deepirl reproduce: 1/4 cells already done, 3 to compute"
    assert out[1].startswith("deepirl reproduce: 2/4 cells, elapsed")
    assert out[2].startswith("deepirl reproduce: 3/4 cells, 1 failed, elapsed") and "second line" not in out[2]


@pytest.fixture
def stub_cells(monkeypatch):
    """The command's local executor computes stub results; ``fail`` holds ids that raise."""
    fail = set()

    def run_cell(cell):
        if cell.id in fail:
            raise RuntimeError(f"cell {cell.id} diverged (test)")
        return fake_result(cell)

    # The real run_cell_safely wraps the stub, so a raising cell goes through the real failure path.
    monkeypatch.setattr(cells_module, "run_cell", run_cell)
    return fail


def test_the_command_prints_a_line_per_cell_off_a_terminal(tmp_path, capsys, stub_cells, monkeypatch):
    args = [PRESET, "--quick", "--methods", "maxent", "--out"]
    # At the default interval, stub cells (milliseconds each) give the start line and the last one.
    assert main([*args, str(tmp_path / "default")]) == 0
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 2 and err[0] == "deepirl reproduce: 0/8 cells already done, 8 to compute"
    assert err[1].startswith("deepirl reproduce: 8/8 cells, elapsed") and "the sweep is done" in err[1]

    def run_sweep(*args, **kwargs):
        return executors_module.run_sweep(*args, **{**kwargs, "interval": 0})

    monkeypatch.setattr("deepirl.paper.reproduce.command.run_sweep", run_sweep)
    assert main([*args, str(tmp_path / "every")]) == 0
    captured = capsys.readouterr()
    err = captured.err.splitlines()
    assert [line.split(" cells")[0] for line in err[1:]] == [f"deepirl reproduce: {k}/8" for k in range(1, 9)]
    assert "the sweep is done" in err[-1] and "8 computed, 0 failed" in captured.out


# --- B: damaged cell files --------------------------------------------------------------------------------


def _truncate(path):
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


def _edit(change):
    def damage(path):
        record = json.loads(path.read_text())
        change(record)
        path.write_text(json.dumps(record))
    return damage


def _npz(**arrays):
    def damage(path):
        with open(path, "wb") as file:
            np.savez(file, **arrays)
    return damage


def _make_directory(path):
    path.unlink()
    path.mkdir()
    (path / "inside").write_text("x")


# (which file, how it is damaged, what the warning must say)
DAMAGE = {
    "json truncated": ("json", _truncate, "is not valid JSON"),
    "json empty": ("json", lambda p: p.write_bytes(b""), "is not valid JSON"),
    "json binary": ("json", lambda p: p.write_bytes(b"\xff\xfe\x00garbage"), "is not text"),
    "json a list": ("json", lambda p: p.write_text("[1, 2]"), "holds a JSON list, not a cell record"),
    "json of another cell": ("json", _edit(lambda r: r.update(id="maxent_elsewhere")), "is the record of cell 'maxent_elsewhere'"),
    "json without scores": ("json", _edit(lambda r: r.pop("scores")), "is missing scores"),
    "json without fingerprint": ("json", _edit(lambda r: r.pop("fingerprint")), "is missing fingerprint"),
    "json without seconds": ("json", _edit(lambda r: r.pop("seconds")), "is missing seconds"),
    "json unknown status": ("json", _edit(lambda r: r.update(status="running")), "has status 'running'"),
    "json a score row lost": ("json", _edit(lambda r: r["scores"].pop()), "has 4 score rows, expected 5"),
    "json a row of another world": ("json", _edit(lambda r: r["scores"][2].update(world_seed=7)), "has score row 2 for"),
    "json a score not a number": ("json", _edit(lambda r: r["scores"][0].update(evd="0.5")), "evd '0.5', not a number"),
    "json a score missing": ("json", _edit(lambda r: r["scores"][1].pop("correlation")), "without correlation"),
    "json seconds not a number": ("json", _edit(lambda r: r.update(fit_seconds=None)), "fit_seconds None"),
    "json failed without error": ("json", _edit(lambda r: r.update(status="failed")), "failed record without its error"),
    "json a directory": ("json", _make_directory, "cannot be read"),
    "npz missing": ("npz", lambda p: p.unlink(), "is missing"),
    "npz truncated": ("npz", _truncate, "is unreadable"),
    "npz not a zip": ("npz", lambda p: p.write_bytes(b"not an archive at all"), "is not a zip file, not an .npz archive"),
    "npz empty": ("npz", lambda p: p.write_bytes(b""), "is empty, not an .npz archive"),
    "npz a plain npy": ("npz", lambda p: np.save(p.with_suffix(".npy"), np.zeros(3)) or p.with_suffix(".npy").replace(p), "is a single .npy array, not an .npz archive"),
    "npz without learned": ("npz", _npz(truth=np.zeros((8, 8))), "has no learned map"),
    "npz of pickled objects": ("npz", _npz(learned=np.array([{}], dtype=object), truth=np.zeros((8, 8))), "is unreadable"),
    "npz maps of other shapes": ("npz", _npz(learned=np.zeros(64), truth=np.zeros((8, 8))), "holds maps of shapes (64,) and (8, 8)"),
    "npz maps of strings": ("npz", _npz(learned=np.full((8, 8), "x"), truth=np.zeros((8, 8))), "dtypes <U1 and float64"),
}


def _flip_a_byte_inside(path):
    data = bytearray(path.read_bytes())
    data[len(data) // 3] ^= 0xFF  # inside the first array's bytes: the member's CRC no longer matches
    path.write_bytes(bytes(data))


DAMAGE["npz a flipped byte"] = ("npz", _flip_a_byte_inside, "is unreadable")


@pytest.fixture
def finished(tmp_path):
    """A store with the 4 tiny cells finished (stub results)."""
    cells = tiny_cells()
    store = ResultStore.open(tmp_path, TINY, [PRESET], warn=Warnings())
    run_sweep(cells, store, StubExecutor(), progress=False)
    return tmp_path, cells


@pytest.mark.parametrize("kind", list(DAMAGE))
def test_a_damaged_cell_is_reported_set_aside_and_computed_again(finished, kind):
    out, cells = finished
    which, damage, message = DAMAGE[kind]
    victim = cells[1]
    path = out / "cells" / f"{victim.id}.{which}"
    damage(path)
    damaged = path.read_bytes() if path.is_file() else None
    warnings = Warnings()
    store = ResultStore.open(out, TINY, [PRESET], warn=warnings)
    executor = StubExecutor()
    outcome = run_sweep(cells, store, executor, progress=False)

    assert executor.ran == [victim.id]  # only the damaged cell is computed again; the others are kept
    assert {c.id for c in outcome.skipped} == {c.id for c in cells} - {victim.id}
    assert len(warnings) == 1 and str(path) in warnings[0] and message in warnings[0], warnings
    assert "counts as not finished and is computed again" in warnings[0]
    aside = path.with_name(path.name + ".corrupt")
    if which == "npz" and kind == "npz missing":
        assert not aside.exists()
    elif damaged is not None:
        assert aside.read_bytes() == damaged  # moved aside byte for byte, never deleted
    else:
        assert aside.is_dir()
    # The record and the maps go together: the JSON beside bad maps is moved aside too.
    assert (out / "cells" / f"{victim.id}.json.corrupt").exists()
    assert store.is_done(victim) and store.arrays(victim)["learned"].shape == (8, 8)
    assert [entry.cell for entry in store.set_aside] == [victim]


def test_the_report_reads_only_checked_records(finished):
    out, cells = finished
    (out / "cells" / f"{cells[0].id}.json").write_text('{"id": "%s", "status": "done"' % cells[0].id)  # truncated
    _edit(lambda r: r.pop("log_likelihood"))(out / "cells" / f"{cells[1].id}.json")
    _edit(lambda r: r.update(status="failed"))(out / "cells" / f"{cells[2].id}.json")  # no error message
    warnings = Warnings()
    store = ResultStore.open(out, TINY, [PRESET], warn=warnings)
    report = write_report(store, TINY).read_text()  # crashed on each of the three before the checks
    rows = (out / "results.csv").read_text().splitlines()
    assert len(rows) == 1 + 5 and cells[3].id in rows[1]  # only the intact cell's 5 worlds
    assert "1 of 14 cells finished" in report and "Failed cells" not in report
    assert len(warnings) == 3 and all("counts as not finished" in w for w in warnings)


def test_a_cell_damaged_twice_keeps_both_copies(finished):
    out, cells = finished
    path = out / "cells" / f"{cells[0].id}.json"
    for text in ("first damage", "second damage"):
        path.write_text(text)
        run_sweep(cells, ResultStore.open(out, TINY, [PRESET], warn=Warnings()), StubExecutor(), progress=False)
    assert path.with_name(path.name + ".corrupt").read_text() == "first damage"
    assert path.with_name(path.name + ".corrupt.2").read_text() == "second damage"


def test_a_result_of_other_settings_is_refused_even_when_its_layout_differs(finished):
    out, cells = finished
    path = out / "cells" / f"{cells[0].id}.json"
    _edit(lambda r: r.update(fingerprint="0" * 64, scores=[]))(path)
    before = path.read_bytes()
    with pytest.raises(InputError, match=f"{cells[0].id}.json was computed with other settings"):
        run_sweep(cells, ResultStore.open(out, TINY, [PRESET], warn=Warnings()), StubExecutor(), progress=False)
    assert path.read_bytes() == before  # neither moved nor overwritten: the user decides


def test_the_default_warning_is_one_line_on_stderr(finished, capsys):
    out, cells = finished
    (out / "cells" / f"{cells[0].id}.npz").write_bytes(b"")
    run_sweep(cells, ResultStore.open(out, TINY, [PRESET]), StubExecutor(), progress=False)
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith(f"deepirl reproduce: warning: {out / 'cells' / cells[0].id}.npz is empty, not an .npz archive")


def test_the_command_reports_damaged_cells_and_recomputes_them(tmp_path, capsys, stub_cells):
    args = [PRESET, "--quick", "--methods", "maxent", "--out", str(tmp_path)]
    assert main(args) == 0
    capsys.readouterr()
    cell = preset_cells([PRESET], QUICK, ("maxent",))[0]
    (tmp_path / "cells" / f"{cell.id}.json").write_text("{")
    assert main(args) == 0
    captured = capsys.readouterr()
    assert f"warning: {tmp_path / 'cells' / cell.id}.json is not valid JSON" in captured.err
    assert "7 already done, 1 computed, 0 failed, 1 damaged cell files set aside (*.corrupt)" in captured.out
    assert f"Damaged cell file: {tmp_path / 'cells' / cell.id}.json is not valid JSON" in (tmp_path / "report.md").read_text()


# --- B: damaged manifests and bad --out ---------------------------------------------------------------------


def _one_line_error(capsys, args):
    status = main(args)
    captured = capsys.readouterr()
    err = captured.err.splitlines()
    assert status == 1 and len(err) == 1 and err[0].startswith("deepirl reproduce: error: "), captured.err
    return err[0]


MANIFESTS = {
    "truncated": (lambda p: _truncate(p), "is not valid JSON"),
    "empty": (lambda p: p.write_bytes(b""), "is not valid JSON"),
    "binary": (lambda p: p.write_bytes(b"\x89PNG\r\n\x1a\n\xff"), "is not text"),
    "a list": (lambda p: p.write_text("[]"), "is not a deepirl sweep manifest"),
    "another tool's": (lambda p: p.write_text('{"name": "my sweep", "runs": 3}'), "is not a deepirl sweep manifest"),
    "a newer format": (_edit(lambda m: m.update(version=99)), "format version 99, written by a newer deepirl"),
    "version not a number": (_edit(lambda m: m.update(version="1")), "\"version\" must be a positive integer"),
    "no profile": (_edit(lambda m: m.pop("profile")), "records no profile"),
    "profile not an object": (_edit(lambda m: m.update(profile="quick")), "records no profile"),
    "presets not a list": (_edit(lambda m: m.update(presets="spatial")), "\"presets\" must be a list"),
    "an unknown preset": (_edit(lambda m: m.update(presets=["figure9"])), "lists unknown preset 'figure9'"),
    "a directory": (lambda p: (p.unlink(), p.mkdir()), "cannot read"),
}


@pytest.mark.parametrize("kind", list(MANIFESTS))
def test_a_damaged_or_foreign_manifest_is_one_line_naming_it(tmp_path, capsys, kind):
    out = tmp_path / "sweep"
    ResultStore.open(out, QUICK, [PRESET])
    damage, message = MANIFESTS[kind]
    manifest = out / MANIFEST
    damage(manifest)
    before = manifest.read_bytes() if manifest.is_file() else None
    line = _one_line_error(capsys, [PRESET, "--quick", "--methods", "maxent", "--out", str(out)])
    assert str(manifest) in line and message in line, line
    assert (manifest.read_bytes() if manifest.is_file() else None) == before  # refused, not rewritten
    assert not list((out / "cells").iterdir())  # nothing ran


def test_bad_out_directories_are_one_line_errors(tmp_path, capsys):
    args = [PRESET, "--quick", "--methods", "maxent", "--out"]
    a_file = tmp_path / "results.txt"
    a_file.write_text("mine")
    assert _one_line_error(capsys, [*args, str(a_file)]).endswith(f"--out {a_file} exists and is not a directory")
    line = _one_line_error(capsys, [*args, str(a_file / "sweep")])  # a file where a parent directory should be
    assert f"cannot create the sweep directory {a_file / 'sweep' / 'cells'}" in line
    other = tmp_path / "other-profile"
    ResultStore.open(other, TINY, [PRESET])
    line = _one_line_error(capsys, [*args, str(other)])
    assert "holds a sweep of profile 'tiny' with other settings than the 'quick' profile" in line and str(other / MANIFEST) in line
    notes = tmp_path / "notes"
    notes.mkdir()
    (notes / "todo.md").write_text("mine")
    assert "is not empty and holds no sweep.json" in _one_line_error(capsys, [*args, str(notes)])
    assert a_file.read_text() == "mine" and (notes / "todo.md").read_text() == "mine"


def test_an_unwritable_out_is_one_line_error(tmp_path, capsys):
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    try:
        if os.access(locked, os.W_OK):  # root writes anywhere: a place no one may create files in instead
            locked = "/proc/deepirl-sweep" if os.path.isdir("/proc") else pytest.skip("no unwritable place to test")
        line = _one_line_error(capsys, [PRESET, "--quick", "--methods", "maxent", "--out", str(locked)])
        assert f"cannot create the sweep directory {locked}" in line
    finally:
        (tmp_path / "locked").chmod(0o700)


def test_a_write_that_fails_mid_sweep_is_one_line_naming_the_file(finished, monkeypatch):
    out, cells = finished
    shutil.rmtree(out / "cells")
    (out / "cells").write_text("not a directory any more")
    store = ResultStore(out, json.loads((out / MANIFEST).read_text()), warn=Warnings())
    with pytest.raises(InputError, match=f"cannot write {out / 'cells' / cells[0].id}.npz"):
        store.write(cells[0], fake_result(cells[0]))


def test_writes_use_a_temporary_file_of_their_own(finished):
    out, cells = finished
    # What another process writing the same cell would have half-written under the shared name.
    other = out / "cells" / f"{cells[0].id}.json.tmp"
    other.write_text("another process's half-written record")
    store = ResultStore.open(out, TINY, [PRESET], warn=Warnings())
    store.write(cells[0], fake_result(cells[0], evd=0.25))
    assert other.read_text() == "another process's half-written record"  # neither truncated nor renamed
    assert store.record(cells[0])["scores"][0]["evd"] == 0.25 and not store.set_aside


def test_a_failure_never_overwrites_a_finished_cell(finished):
    out, cells = finished
    store = ResultStore.open(out, TINY, [PRESET], warn=Warnings())
    before = (out / "cells" / f"{cells[0].id}.json").read_bytes()
    store.write(cells[0], failed_result(cells[0]))  # as from a second sweep of the same cell
    assert (out / "cells" / f"{cells[0].id}.json").read_bytes() == before and store.is_done(cells[0])


# --- C: failing cells and interrupts ------------------------------------------------------------------------


def test_a_cell_that_raises_fails_alone_and_the_sweep_goes_on(tmp_path, capsys, stub_cells):
    cells = preset_cells([PRESET], QUICK, ("maxent",))
    stub_cells.add(cells[1].id)
    assert main([PRESET, "--quick", "--methods", "maxent", "--out", str(tmp_path)]) == 1
    captured = capsys.readouterr()
    assert f"FAILED {cells[1].id}: RuntimeError: cell {cells[1].id} diverged (test)" in captured.err
    assert f"deepirl reproduce: cell {cells[1].id} failed: RuntimeError: cell {cells[1].id} diverged" in captured.err
    assert "7 computed, 1 failed" in captured.out
    record = json.loads((tmp_path / "cells" / f"{cells[1].id}.json").read_text())
    assert record["status"] == "failed" and "diverged (test)" in record["traceback"]
    assert all((tmp_path / "cells" / f"{c.id}.npz").exists() for c in cells if c != cells[1])
    assert f"`{cells[1].id}`: RuntimeError" in (tmp_path / "report.md").read_text()
    stub_cells.clear()  # fixed: the next run retries only the failed cell
    assert main([PRESET, "--quick", "--methods", "maxent", "--out", str(tmp_path)]) == 0
    assert "7 already done, 1 computed, 0 failed" in capsys.readouterr().out


def test_a_cell_with_bad_settings_is_a_failed_cell_with_its_message(tmp_path):
    # The real computation: the option is checked when the cell runs, after its world is built.
    bad = Cell("maxent", "objectworld", "continuous", 8, 1, world=(("size", 8),), options=(("maxent", "no_such_field", 1),))
    good = tiny_cells()[0]
    store = ResultStore.open(tmp_path, TINY, [PRESET])

    class Mixed:
        def run(self, cells, on_result):
            for cell in cells:
                on_result(cell, run_cell_safely(cell) if cell == bad else fake_result(cell))

    outcome = run_sweep([bad, good], store, Mixed(), progress=False)
    assert [c for c, _ in outcome.failed] == [bad] and outcome.computed == [good]
    assert "InputError: cell" in outcome.failed[0][1] and "has no field 'no_such_field'" in outcome.failed[0][1]
    assert store.record(bad)["status"] == "failed" and not store.is_done(bad) and store.is_done(good)


def interrupt_after(n):
    """A ResultStore.write whose (n+1)-th call raises KeyboardInterrupt, as Ctrl-C between cells."""
    real, calls = ResultStore.write, []

    def write(store, cell, result):
        calls.append(cell)
        if len(calls) > n:
            raise KeyboardInterrupt
        return real(store, cell, result)

    return write


def test_an_interrupt_between_cells_loses_no_finished_cell(tmp_path, monkeypatch):
    cells = preset_cells([PRESET], TINY, ("maxent", "deepirl"))
    store = ResultStore.open(tmp_path, TINY, [PRESET], warn=Warnings())
    monkeypatch.setattr(ResultStore, "write", interrupt_after(3))
    executor = StubExecutor()
    with pytest.raises(SweepInterrupted) as stopped:
        run_sweep(cells, store, executor, progress=False)
    assert isinstance(stopped.value, KeyboardInterrupt)
    assert stopped.value.outcome.computed == cells[:3] and len(executor.ran) == 4
    monkeypatch.undo()
    files = sorted(p.name for p in (tmp_path / "cells").iterdir())
    assert files == sorted(f"{c.id}.{ext}" for c in cells[:3] for ext in ("json", "npz"))  # no .tmp left behind
    warnings = Warnings()
    store = ResultStore.open(tmp_path, TINY, [PRESET], warn=warnings)
    again = StubExecutor()
    outcome = run_sweep(cells, store, again, progress=False)
    assert again.ran == [c.id for c in cells[3:]] and len(outcome.skipped) == 3 and not warnings


def test_an_interrupt_inside_a_write_leaves_the_cell_pending_and_the_rest_intact(finished, monkeypatch):
    out, cells = finished
    victim = cells[2]
    (out / "cells" / f"{victim.id}.json").unlink()  # as if it had never finished
    real_replace = os.replace

    def interrupted_replace(source, target):
        if str(target).endswith(f"{victim.id}.json"):  # the maps are in place, the record is not
            raise KeyboardInterrupt
        return real_replace(source, target)

    monkeypatch.setattr(os, "replace", interrupted_replace)
    store = ResultStore.open(out, TINY, [PRESET], warn=Warnings())
    with pytest.raises(SweepInterrupted) as stopped:
        run_sweep(cells, store, StubExecutor(), progress=False)
    assert stopped.value.outcome.computed == [] and len(stopped.value.outcome.skipped) == 3
    monkeypatch.undo()
    assert not (out / "cells" / f"{victim.id}.json").exists() and not list((out / "cells").glob("*.tmp"))
    warnings = Warnings()
    store = ResultStore.open(out, TINY, [PRESET], warn=warnings)
    again = StubExecutor()
    run_sweep(cells, store, again, progress=False)
    assert again.ran == [victim.id] and not warnings and all(store.is_done(c) for c in cells)


def test_the_command_exits_130_on_an_interrupt_and_says_what_is_stored(tmp_path, capsys, stub_cells, monkeypatch):
    monkeypatch.setattr(ResultStore, "write", interrupt_after(2))
    assert main([PRESET, "--quick", "--methods", "maxent", "--out", str(tmp_path)]) == 130
    err = capsys.readouterr().err
    assert f"interrupted; 2 cells computed and 0 failed in this run are stored in {tmp_path / 'cells'}" in err
    assert len(list((tmp_path / "cells").glob("*.json"))) == 2 and not (tmp_path / "report.md").exists()


def test_an_interrupt_while_checking_the_store_is_one_line_too(tmp_path, capsys, stub_cells, monkeypatch):
    args = [PRESET, "--quick", "--methods", "maxent", "--out", str(tmp_path)]
    assert main(args) == 0
    capsys.readouterr()

    def interrupted(self, cells):
        raise KeyboardInterrupt

    monkeypatch.setattr(ResultStore, "pending", interrupted)
    assert main(args) == 130
    err = capsys.readouterr().err.splitlines()
    assert err == [f"deepirl reproduce: interrupted; {tmp_path / 'cells'} keeps every finished cell: rerun the same "
                   "command to compute the rest"]


def test_the_in_process_executor_hands_each_result_over_before_computing_the_next(tmp_path, stub_cells, monkeypatch):
    started = []
    stub = cells_module.run_cell
    monkeypatch.setattr(cells_module, "run_cell", lambda cell: started.append(cell) or stub(cell))
    store = ResultStore.open(tmp_path, TINY, [PRESET])
    stored = []

    def on_result(cell, result):
        assert started == [*stored, cell]  # nothing else computed while this result waited to be stored
        store.write(cell, result)
        stored.append(cell)

    LocalExecutor().run(tiny_cells(), on_result)
    assert stored == tiny_cells() and all(store.is_done(c) for c in stored)
