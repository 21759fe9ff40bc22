"""The host loop both trainers run (deepirl.host_loop): rounds, the checkpoint cadence, early stopping."""

import math

import numpy as np
import pytest

from deepirl.host_loop import run_rounds, stalled


class _Counting:
    """Rounds of ``work`` units each until ``total`` units are done; records when it saves."""

    def __init__(self, total, work, done=0):
        self.total, self.work, self.done, self.saves = total, work, done, []

    def finished(self):
        return self.done >= self.total

    def run_round(self):
        step = min(self.work, self.total - self.done)
        self.done += step
        return step

    def save(self):
        self.saves.append(self.done)


@pytest.mark.parametrize(("total", "work", "every", "saves"), [
    (10, 3, 5, [6, 10]),     # after the round that reaches 5 unsaved units, then the rest at the end
    (10, 5, 5, [5, 10]),     # the last round's save is the end's: not written twice
    (10, 2, 1, [2, 4, 6, 8, 10]),
    (7, 7, 200, [7]),        # fewer units than the cadence: once, at the end
])
def test_run_rounds_saves_on_the_cadence_and_once_at_the_end(total, work, every, saves):
    run = _Counting(total, work)
    run_rounds(run, save_every=every)
    assert run.done == total
    assert run.saves == saves


def test_run_rounds_runs_nothing_and_saves_nothing_for_a_finished_run():
    run = _Counting(10, 3, done=10)  # e.g. resumed from the checkpoint of a run that had finished
    run_rounds(run, save_every=1)
    assert run.saves == []


def test_run_rounds_without_a_cadence_never_saves():
    run = _Counting(10, 3)
    run_rounds(run)
    assert run.done == 10 and run.saves == []


def _rounds_since_best(scores):
    """Reference: the rounds since the first occurrence of the best score (strictly better only)."""
    best, at = -math.inf, 0
    for index, score in enumerate(scores):
        if score > best:
            best, at = score, index
    return len(scores) - 1 - at


@pytest.mark.parametrize("seed", range(20))
def test_stalled_without_a_margin_is_patience_rounds_since_the_best(seed):
    rng = np.random.default_rng(seed)
    scores = rng.integers(0, 6, size=rng.integers(1, 15)).astype(float).tolist()  # ties are common
    for patience in range(1, 6):
        assert stalled(scores, patience) == (len(scores) > patience and _rounds_since_best(scores) >= patience)


def test_stalled_needs_more_than_patience_rounds():
    assert not stalled([3.0, 2.0, 1.0], 3)
    assert stalled([3.0, 2.0, 1.0, 0.0], 3)


def test_stalled_counts_an_improvement_only_above_the_margin():
    assert stalled([1.0, 1.05, 1.09], 2, min_improvement=0.1)
    assert not stalled([1.0, 1.05, 1.11], 2, min_improvement=0.1)


def test_stalled_with_members_stops_when_every_member_has_stalled():
    one_improves = np.array([[1.0, 1.0], [0.5, 1.0], [0.5, 2.0]])  # [rounds, members]
    assert not stalled(one_improves, 2)
    assert stalled(np.array([[1.0, 1.0], [0.5, 1.0], [0.5, 0.9]]), 2)


def test_a_nan_score_is_never_an_improvement_and_is_passed_over_before():
    assert stalled([1.0, math.nan, math.nan], 2)
    assert not stalled([1.0, math.nan, 2.0], 1)     # NaN among the earlier scores: the best before is 1
    assert stalled([1.0, math.nan, 0.5], 1)
