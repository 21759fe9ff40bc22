"""One run directory for both kinds of deepirl train run (cli/run_directory.py): the own-data run's
layout, prepared by the same rules as the benchmark run's (tests/cli/test_cli_inputs.py has those)."""

from __future__ import annotations

import json

import pytest

from deepirl.cli.own_data import DATA_RUN, prepare_data_run
from deepirl.cli.run_directory import TRAIN_RUN, scan_run_directory
from deepirl.errors import InputError

CONFIG = {"data": "DATA", "val": None, "navigation": {"epochs": 2}, "digests": {"data": {"maps": "m" * 64, "paths": "p" * 64}}}


def _run(out, config=CONFIG, *, complete=False, description="model.json"):
    out.mkdir()
    (out / "run.json").write_text(json.dumps(config))
    for name in (f"model/{description}", "model/weights.eqx", "pictures/town000.png", "checkpoint/checkpoint.json"):
        (out / name).parent.mkdir(exist_ok=True)
        (out / name).write_text("x")
    if complete:
        (out / "metrics.json").write_text("{}")
    return out


def test_an_own_data_run_resumes_completes_or_is_refused_as_another(tmp_path):
    assert prepare_data_run(tmp_path / "missing", CONFIG, False) == "new"
    assert prepare_data_run(_run(tmp_path / "a"), CONFIG, False) == "unfinished"
    assert prepare_data_run(_run(tmp_path / "b", complete=True), CONFIG, False) == "complete"
    other = {**CONFIG, "navigation": {"epochs": 3}}
    with pytest.raises(InputError, match=r"holds a different run \(navigation.epochs: 2 there, 3 here; from .*run.json\)"):
        prepare_data_run(tmp_path / "b", other, False)
    edited = {**CONFIG, "digests": {"data": {"maps": "m" * 64, "paths": "q" * 64}}}
    with pytest.raises(InputError, match="--data DATA's paths changed since"):
        prepare_data_run(tmp_path / "b", edited, False)
    (tmp_path / "c").write_text("a file")
    with pytest.raises(InputError, match="exists and is not a directory"):
        prepare_data_run(tmp_path / "c", CONFIG, False)


def test_a_run_of_an_older_deepirl_is_this_runs_files(tmp_path):
    """An older deepirl wrote model/spec.json where model.json is now: the run's own file, so the run
    resumes, is complete, or is replaced by --overwrite, as a run of this version is."""
    assert prepare_data_run(_run(tmp_path / "a", description="spec.json"), CONFIG, False) == "unfinished"
    out = _run(tmp_path / "b", complete=True, description="spec.json")
    assert prepare_data_run(out, CONFIG, False) == "complete"
    ours, others = scan_run_directory(out, DATA_RUN)
    assert "model/spec.json" in {p.relative_to(out).as_posix() for p in ours} and others == []
    assert prepare_data_run(out, CONFIG, True) == "new" and not (out / "model").exists()


def test_files_the_run_does_not_write_are_refused_and_kept_by_overwrite(tmp_path, capsys):
    out = _run(tmp_path / "run", complete=True)
    (out / "notes.txt").write_text("mine")
    (out / "pictures" / "drafts").mkdir()
    ours, others = scan_run_directory(out, DATA_RUN)
    assert sorted(p.relative_to(out).as_posix() for p in others) == ["notes.txt", "pictures/drafts"]
    assert "pictures/town000.png" in {p.relative_to(out).as_posix() for p in ours}
    assert not any(p.name == "town000.png" for p in scan_run_directory(out, TRAIN_RUN)[0])  # another layout, not its file
    with pytest.raises(InputError, match=r"holds files deepirl train does not write \(notes.txt, pictures/drafts\)"):
        prepare_data_run(out, CONFIG, False)
    assert prepare_data_run(out, CONFIG, True) == "new"
    assert "--overwrite kept files deepirl train does not write: notes.txt, pictures/drafts" in capsys.readouterr().err
    assert sorted(p.relative_to(out).as_posix() for p in out.rglob("*")) == ["notes.txt", "pictures", "pictures/drafts"]
    (out / "pictures" / "drafts").rmdir()
    (out / "pictures").rmdir()
    (out / "model").write_text("a file where the run writes a directory")
    with pytest.raises(InputError, match="model is not the directory deepirl train writes there"):
        prepare_data_run(out, CONFIG, True)
