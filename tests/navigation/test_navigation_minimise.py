"""Brent's one-dimensional minimisation, which the best-constant search runs on."""

import math

import pytest

from deepirl.navigation.minimise import brent_minimum

LOW, HIGH = math.log(0.05), math.log(100.0)  # the best-constant search's interval of log c


@pytest.mark.parametrize("centre", [-2.9, -1.0, 0.0, 1.86, 4.0, 4.6])
@pytest.mark.parametrize("shape", ["cosh", "skewed"])
def test_finds_the_minimum_in_fewer_evaluations_than_golden_section(centre, shape):
    def f(x):
        d = x - centre
        value = math.cosh(d) if shape == "cosh" else d * d + 0.3 * d ** 3 * (d > 0) + abs(d) ** 1.5
        calls.append((x, value))
        return value

    calls = []
    x, fx, count = brent_minimum(f, LOW, HIGH, xtol=0.005, max_evaluations=40)
    assert abs(x - centre) <= 0.01 and (x, fx) == min(calls, key=lambda call: call[1])
    assert count == len(calls) <= 16  # golden section needs 16 for a bracket of 0.009
    points = [point for point, _ in calls]
    assert min(abs(a - b) for i, a in enumerate(points) for b in points[:i]) >= 0.0025 - 1e-12


def test_an_infinite_region_is_left_and_the_cap_is_kept():
    x, fx, count = brent_minimum(lambda x: math.inf if x < 0.7 else (x - 1.2) ** 2, LOW, HIGH, xtol=0.005,
                                 max_evaluations=16)
    assert abs(x - 1.2) <= 0.01 and count <= 16
    # a function decreasing all the way: the minimum is at the end of the interval
    x, _, count = brent_minimum(lambda x: -x, LOW, HIGH, xtol=0.005, max_evaluations=30)
    assert HIGH - x <= 0.01
    calls = []
    brent_minimum(lambda x: calls.append(x) or math.sin(5 * x), LOW, HIGH, xtol=1e-9, max_evaluations=5)
    assert len(calls) == 5
    with pytest.raises(ValueError, match="low < high"):
        brent_minimum(abs, 1.0, 1.0, xtol=0.01, max_evaluations=5)
