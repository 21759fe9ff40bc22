"""The host loop both trainers run: rounds of compiled steps, the checkpoint cadence, early stopping.

Both trainers step their objective in compiled *rounds* and decide on the host between two rounds.
For DeepIRL (:mod:`deepirl.train.loop`) a round is a jitted chunk of whole-MDP iterations of one or
several problems (the tabular MaxEnt or the finite-horizon MCE objective); for the own-data fit
(:mod:`deepirl.navigation.fit`) it is an epoch over goal batches of the goal-conditioned objective and
its held-out evaluation. What a round computes, records and checks is the trainer's (a
:class:`Rounds`); what happens between rounds is written once, here:

* :func:`run_rounds` runs rounds until the run is finished, and writes the run's checkpoint every
  ``save_every`` units of work (iterations, epochs) and once at the end if anything is unsaved;
* :func:`stalled` is the one early-stopping rule: no better score for ``patience`` rounds.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol

import numpy as np

__all__ = ["Rounds", "run_rounds", "stalled"]


class Rounds(Protocol):
    """A training run as the host loop sees it."""

    def finished(self) -> bool:
        """True when nothing is left to run: every iteration or epoch done, or the run stopped early."""
        ...

    def run_round(self) -> int:
        """Run one round of compiled steps and record it; returns the units of work it did."""
        ...

    def save(self) -> None:
        """Write the run's checkpoint (its state and record) as it is now."""
        ...


def run_rounds(run: Rounds, *, save_every: int | None = None) -> None:
    """Run ``run``'s rounds until it is finished (none if it already is, e.g. a resumed finished run).

    Args:
        run: the trainer's :class:`Rounds`.
        save_every: write the checkpoint (``run.save()``) after the round that brings the work done since
            the last one to at least this many units, and at the end if work is unsaved; None: never.
    """
    unsaved = 0
    while not run.finished():
        unsaved += run.run_round()
        if save_every is not None and unsaved >= save_every:
            run.save()
            unsaved = 0
    if save_every is not None and unsaved:
        run.save()


def stalled(scores: Sequence | np.ndarray, patience: int, min_improvement: float = 0.0) -> bool:
    """True when the best of the last ``patience`` scores is no more than ``min_improvement`` above the
    best before them, for every member (higher is better).

    Args:
        scores: one score per round ``[T]``, or per round and member ``[T, M]`` (restarts trained side by
            side: the run stalls when all of them do). A NaN score is never an improvement; a NaN
            among the earlier scores is passed over (``fmax``).
        patience: how many rounds without improvement stop the run; with ``T <= patience`` it has not stalled.
        min_improvement: how much higher a score must be to count as better.

    Returns:
        Whether the run has stalled.
    """
    if len(scores) <= patience:
        return False
    values = np.asarray(scores, dtype=np.float64)
    if values.ndim == 1:
        values = values[:, None]
    before = np.fmax.reduce(values[:-patience], axis=0)
    recent = np.fmax.reduce(values[-patience:], axis=0)
    return not bool(np.any(recent > before + min_improvement))
