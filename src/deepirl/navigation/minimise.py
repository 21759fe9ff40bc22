"""The minimum of a smooth function of one variable on an interval, in few evaluations (Brent, 1973).

The best-constant search (:func:`deepirl.navigation.likelihood.best_constant_cost`) evaluates a
likelihood over every sampled path per candidate, seconds each on large maps, so evaluations are
what counts. Golden-section search shrinks the bracket by 0.618 per evaluation whatever the
function; Brent's method fits a parabola through the three best points and jumps to its vertex
when that step is safe (inside the bracket, and shorter than half the step before last), falling
back to a golden-section step otherwise. On a smooth function the parabolic steps converge
superlinearly, so a bracket of width 7.6 shrinks to 0.01 in about 10 evaluations instead of 16,
and it never needs many more than golden section does.
"""

from __future__ import annotations

import math
from collections.abc import Callable

__all__ = ["brent_minimum"]

#: The golden-section fraction ``(3 - sqrt 5) / 2``: where a golden step lands inside the larger part.
GOLDEN = (3.0 - math.sqrt(5.0)) / 2.0


def brent_minimum(f: Callable[[float], float], low: float, high: float, *, xtol: float,
                  max_evaluations: int) -> tuple[float, float, int]:
    """``(x, f(x), evaluations)``: a local minimum of ``f`` on ``[low, high]`` to within ``xtol``
    (the final bracket is at most ``2 xtol`` wide around ``x``) or the best point after
    ``max_evaluations`` evaluations. ``f`` may return ``inf`` (a point to move away from). Points
    are never closer than ``xtol / 2``, so no evaluation is spent on a difference below the
    tolerance."""
    if not low < high:
        raise ValueError(f"need low < high, got [{low}, {high}]")
    a, b = low, high
    x = w = v = a + GOLDEN * (b - a)
    fx = fw = fv = f(x)
    evaluations = 1
    step = before_last = 0.0  # the last step taken, and the one before it
    least = xtol / 2.0
    while evaluations < max_evaluations:
        middle = (a + b) / 2.0
        if abs(x - middle) <= 2.0 * least - (b - a) / 2.0:  # the bracket is within xtol of x
            break
        parabolic = False
        if abs(before_last) > least and all(map(math.isfinite, (fx, fw, fv))):
            # the vertex of the parabola through (x, fx), (w, fw), (v, fv), as x + p / q
            r = (x - w) * (fx - fv)
            q = (x - v) * (fx - fw)
            p = (x - v) * q - (x - w) * r
            q = 2.0 * (q - r)
            if q > 0.0:
                p = -p
            q = abs(q)
            if q > 0.0 and abs(p) < abs(0.5 * q * before_last) and q * (a - x) < p < q * (b - x):
                before_last, step = step, p / q
                parabolic = True
                if (x + step) - a < 2.0 * least or b - (x + step) < 2.0 * least:
                    step = least if middle > x else -least
        if not parabolic:
            before_last = (a - x) if x >= middle else (b - x)
            step = GOLDEN * before_last
        u = x + (step if abs(step) >= least else math.copysign(least, step))
        fu = f(u)
        evaluations += 1
        if fu <= fx:
            if u >= x:
                a = x
            else:
                b = x
            v, fv, w, fw, x, fx = w, fw, x, fx, u, fu
        else:
            if u < x:
                a = u
            else:
                b = u
            if fu <= fw or w == x:
                v, fv, w, fw = w, fw, u, fu
            elif fu <= fv or v == x or v == w:
                v, fv = u, fu
    return x, fx, evaluations
