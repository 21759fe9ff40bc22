"""Progress on stderr: the one helper behind the trainer's bar, NPB-FIRL's and the sweep's.

* :class:`StatusLine` writes to a stream: a line redrawn in place (``\\r``) on a terminal, or whole
  lines, each flushed at once, for a log that is read while it grows.
* :func:`gauge` draws the ``[####----]`` gauge, :func:`duration` formats elapsed and remaining times,
  :func:`is_terminal` tells whether a stream is a terminal.
* :class:`ProgressLine` is the one progress bar's line: redrawn in place on a terminal; off one (a
  log, CI) a whole line at most every :data:`LOG_INTERVAL` seconds, plus the last line of each phase.
* :class:`FitProgress` is an iterative fit's bar on it — iterations done of all, log-likelihood,
  objective and seconds — shown on a terminal only unless told otherwise (``deepirl.fit``,
  ``deepirl.train.fit_many``, ``deepirl.fit_npbfirl``); the own-data fit's phases
  (:class:`deepirl.navigation.training_progress.TrainingProgress`) are written on the same line. The
  sweep's progress (:class:`deepirl.paper.reproduce.executors.Progress`) is built from the same pieces.
"""

from __future__ import annotations

import sys
import time
from typing import TextIO

__all__ = ["FitProgress", "ProgressLine", "StatusLine", "gauge", "duration", "is_terminal", "LOG_INTERVAL"]

GAUGE_WIDTH = 24
#: Seconds between two lines of progress written off a terminal.
LOG_INTERVAL = 10.0
#: A redrawn line is padded to this width, so that a shorter one covers a longer one before it.
LINE_WIDTH = 100


def is_terminal(stream: TextIO) -> bool:
    """True when ``stream`` is a terminal; False for a file, a pipe, a closed stream or no ``isatty``."""
    try:
        return stream.isatty()
    except (AttributeError, ValueError):  # no isatty, or a closed stream: not a terminal
        return False


def gauge(done: int, total: int, width: int = GAUGE_WIDTH) -> str:
    """``[####--------]``: ``done`` of ``total`` as a gauge of ``width`` characters."""
    filled = int(width * done / max(total, 1))
    return f"[{'#' * filled}{'-' * (width - filled)}]"


def duration(seconds: float) -> str:
    """``m:ss``, or ``h:mm:ss`` from an hour on (rounded to the second)."""
    seconds = int(round(seconds))
    hours, rest = divmod(seconds, 3600)
    return f"{hours}:{rest // 60:02d}:{rest % 60:02d}" if hours else f"{rest // 60}:{rest % 60:02d}"


class StatusLine:
    """Output on ``stream``; None means ``sys.stderr`` as it is at each write (so a redirect is followed).

    :meth:`redraw` replaces the current line (``\\r`` then the text, no newline), :meth:`end` finishes
    it with a newline, :meth:`print` writes a whole line. Every write is flushed at once.
    """

    def __init__(self, stream: TextIO | None = None):
        self._stream = stream

    @property
    def stream(self) -> TextIO:
        return sys.stderr if self._stream is None else self._stream

    def redraw(self, text: str) -> None:
        self._write("\r" + text)

    def end(self) -> None:
        self._write("\n")

    def print(self, text: str) -> None:
        self._write(text + "\n")

    def _write(self, text: str) -> None:
        stream = self.stream
        stream.write(text)
        stream.flush()  # a log read while it is written (tail -f, CI) shows each line at once


class ProgressLine:
    """A progress bar's one line on stderr, shown as :class:`StatusLine` allows on its stream.

    ``enabled``: True shows it, False hides it, None shows it on a terminal only. On a terminal
    :meth:`show` redraws the line in place; off one (a log, CI) it writes a whole line, flushed, at
    most every :data:`LOG_INTERVAL` seconds, and always when ``final`` (the last line of a phase), so
    a long job's log shows that it is alive without growing by a line per step.
    """

    def __init__(self, enabled: bool | None):
        self.line = StatusLine()
        self.terminal = is_terminal(self.line.stream)
        self.enabled = self.terminal if enabled is None else enabled
        self.last_logged = -float("inf")
        self.open = False  # a redrawn line waits for its newline

    def show(self, text: str, *, final: bool = False) -> None:
        """``text`` as the current state (see the class)."""
        if not self.enabled:
            return
        if self.terminal:
            self.line.redraw(text.ljust(LINE_WIDTH))
            self.open = True
            return
        now = time.perf_counter()
        if final or now - self.last_logged >= LOG_INTERVAL:
            self.line.print(text)
            self.last_logged = now

    def close(self, text: str | None = None) -> None:
        """The end: the redrawn line is finished, then ``text`` (e.g. why training stopped) as a last line."""
        if not self.enabled:
            return
        if self.terminal and self.open:
            self.line.end()
            self.open = False
        if text:
            self.line.print(text)


class FitProgress:
    """An iterative fit's bar: iterations done of all, log-likelihood, objective and seconds.

    ``enabled`` forces it on (True) or off (False); None shows it on a terminal only
    (:class:`ProgressLine`). Call :meth:`update` after each chunk of iterations and :meth:`close` at the end.
    """

    def __init__(self, total: int, enabled: bool | None):
        self.total = total
        self.start = time.perf_counter()
        self._line = ProgressLine(enabled)
        self.enabled = self._line.enabled

    def update(self, done: int, objective: float, log_likelihood: float) -> None:
        if not self.enabled:
            return
        seconds = time.perf_counter() - self.start
        self._line.show(
            f"{gauge(done, self.total)} {done}/{self.total}  log-likelihood {log_likelihood:.3f}  "
            f"objective {objective:.4f}  {seconds:.1f} s",
            final=done >= self.total,
        )

    def close(self) -> None:
        self._line.close()
