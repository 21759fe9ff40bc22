"""The one progress line (deepirl.progress.ProgressLine) behind DeepIRL's bar and the own-data fit's."""

import io
import sys

import pytest

from deepirl import progress as progress_module
from deepirl.progress import FitProgress, ProgressLine


class _Terminal(io.StringIO):
    def isatty(self):
        return True


@pytest.fixture
def stderr(monkeypatch):
    def use(stream):
        monkeypatch.setattr(sys, "stderr", stream)
        return stream
    return use


@pytest.fixture
def clock(monkeypatch):
    now = [0.0]
    monkeypatch.setattr(progress_module.time, "perf_counter", lambda: now[0])
    return now


def test_off_a_terminal_lines_are_whole_and_at_most_one_per_interval_but_final_ones(stderr, clock):
    log = stderr(io.StringIO())
    line = ProgressLine(True)
    for second, text in [(0.0, "a"), (1.0, "b"), (progress_module.LOG_INTERVAL + 0.5, "c"), (11.0, "d")]:
        clock[0] = second
        line.show(text)
    line.show("e", final=True)
    line.close("done")
    assert log.getvalue() == "a\nc\ne\ndone\n"


def test_on_a_terminal_the_line_is_redrawn_in_place_then_ended(stderr):
    terminal = stderr(_Terminal())
    line = ProgressLine(None)
    line.show("long line")
    line.show("short")
    line.close("why it stopped")
    width = progress_module.LINE_WIDTH  # padded, so "short" covers "long line"
    assert terminal.getvalue() == "\r" + "long line".ljust(width) + "\r" + "short".ljust(width) + "\nwhy it stopped\n"


@pytest.mark.parametrize("enabled", [None, False])
def test_off_a_terminal_it_is_silent_unless_asked(stderr, enabled):
    log = stderr(io.StringIO())
    line = ProgressLine(enabled)
    line.show("a", final=True)
    line.close("done")
    assert log.getvalue() == ""


def test_fit_progress_writes_its_last_update_to_a_log(stderr, clock):
    log = stderr(io.StringIO())
    bar = FitProgress(10, True)
    bar.update(5, 1.0, -2.0)
    clock[0] = 1.0
    bar.update(8, 1.5, -1.5)   # within the interval: not written
    bar.update(10, 2.0, -1.0)  # the last: written
    bar.close()
    lines = log.getvalue().splitlines()
    assert [line.split()[1] for line in lines] == ["5/10", "10/10"]
    assert "log-likelihood -1.000" in lines[-1] and "objective 2.0000" in lines[-1]
