"""The progress of :func:`deepirl.navigation.fit.fit_navigation` on stderr, phase by phase.

Every phase that can take longer than a few seconds says so: the best-constant search (evaluation
k of n), the first step of each new bucket shape (which compiles), the epochs (step k of n, the
training and held-out NLL, elapsed time and an estimate of the time left). On a terminal the line
is redrawn in place; off one (a log, CI) a line is written and flushed at most every
:data:`~deepirl.progress.LOG_INTERVAL` seconds, plus the last line of each phase: the one progress
line of :class:`deepirl.progress.ProgressLine`, which DeepIRL's bar shares.
"""

from __future__ import annotations

import time

from ..progress import ProgressLine, duration, gauge

__all__ = ["TrainingProgress"]


class TrainingProgress:
    """The fit's progress. ``enabled``: True shows it (redrawn on a terminal, throttled lines off
    one), False hides it, None shows it on a terminal only."""

    def __init__(self, epochs: int, enabled: bool | None):
        self.epochs, self.line = epochs, ProgressLine(enabled)
        self.enabled = self.line.enabled
        self.start = time.perf_counter()
        self.epoch_seconds: list[float] = []

    def constant_search(self, evaluation: int, evaluations: int, cost: float | None) -> None:
        """Evaluation ``evaluation`` of ``evaluations`` of the best-constant search is done."""
        best = "" if cost is None else f", best so far c = {cost:.4g}"
        self.line.show(f"best constant cost: evaluation {evaluation}/{evaluations}{best}  "
                       f"{duration(time.perf_counter() - self.start)}", final=evaluation == evaluations)

    def compiling(self, epoch: int, what: str) -> None:
        """A step of a new shape is about to be compiled (it is shown before it starts)."""
        self.line.show(f"epoch {epoch}/{self.epochs}: compiling {what} ...  {duration(time.perf_counter() - self.start)}",
                       final=True)

    def step(self, epoch: int, step: int, steps: int, train_nll: float, val_nll: float | None,
             epoch_started: float) -> None:
        """Step ``step`` of ``steps`` of ``epoch`` is done."""
        now = time.perf_counter()
        held_out = "" if val_nll is None else f"  val NLL {val_nll:.4f}"
        per_step = (now - epoch_started) / max(step, 1)
        left = (steps - step) * per_step + self._epoch_estimate(per_step * steps) * (self.epochs - epoch)
        self.line.show(f"{gauge(epoch - 1, self.epochs)} epoch {epoch}/{self.epochs} step {step}/{steps}  "
                       f"train NLL {train_nll:.4f}{held_out}  {duration(now - self.start)}, "
                       f"at most {duration(left)} left")

    def epoch(self, epoch: int, train_nll: float, val_nll: float | None, seconds: float, best_epoch: int) -> None:
        """``epoch`` is done (one line in a log for every epoch that ends a :data:`~deepirl.progress.LOG_INTERVAL`)."""
        self.epoch_seconds.append(seconds)
        held_out = "" if val_nll is None else f"  val NLL {val_nll:.4f} (best: epoch {best_epoch})"
        left = self._epoch_estimate(seconds) * (self.epochs - epoch)
        self.line.show(f"{gauge(epoch, self.epochs)} epoch {epoch}/{self.epochs}  train NLL {train_nll:.4f}{held_out}  "
                       f"{duration(time.perf_counter() - self.start)}, at most {duration(left)} left",
                       final=epoch == self.epochs)

    def _epoch_estimate(self, fallback: float) -> float:
        """Seconds an epoch takes: the median of those done but the first (which compiles), else ``fallback``."""
        done = sorted(self.epoch_seconds[1:] or self.epoch_seconds)
        return done[len(done) // 2] if done else fallback

    def close(self, text: str | None = None) -> None:
        """The end: ``text`` (e.g. why training stopped) as a last line."""
        self.line.close(text)
