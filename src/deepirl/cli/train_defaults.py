"""The defaults ``deepirl train --help`` shows: read from the configs each method trains with, for every
feature kind and number of demonstrations, never written out here. A default that depends on N is
shown as its values over ranges of N, located by probing powers of two and bisecting between them.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any

from ..paper.benchmarks.world import GridWorld
from ..errors import InputError
from ..paper.recommended import study_configs

__all__ = ["defaults_text", "show_value"]


#: Demonstration counts probed exactly; between them a change is located by bisection. A default
#: that changed and changed back between two probes would be missed (none does: docs/deepirl.md).
_PROBES = (1, 2, 4, 8, 16, 32, 64, 128, 256, 512, 1024)


@functools.lru_cache(maxsize=None)
def _method_defaults(method: str, kind: str, demos: int) -> dict[str, Any] | None:
    """:func:`deepirl.paper.recommended.study_configs`, or None where the method refuses the feature kind."""
    try:
        return study_configs(method, kind, demos)
    except InputError:
        return None


def _feature_kinds() -> tuple[str, ...]:
    """Every feature kind of the benchmark world classes, in the order they name them."""
    kinds: dict[str, None] = {}
    classes = list(GridWorld.__subclasses__())
    while classes:
        cls = classes.pop(0)
        kinds.update(dict.fromkeys(cls.feature_kinds))
        classes.extend(cls.__subclasses__())
    return tuple(kinds)


def show_value(value: Any) -> str:
    """A config value as the command line spells it: ``64 64``, ``0.003``, ``None``."""
    if isinstance(value, (tuple, list)):
        return " ".join(show_value(v) for v in value)
    if isinstance(value, float):
        return f"{value:g}"
    return str(value)


def _first_change(value: Callable[[int], Any], low: int, high: int, values: dict[int, Any]) -> int:
    """The first N in (low, high] where ``value(N)`` differs from ``value(low)``; ``values`` caches."""
    while high - low > 1:
        middle = (low + high) // 2
        if middle not in values:
            values[middle] = value(middle)
        low, high = (middle, high) if values[middle] == values[low] else (low, middle)
    return high


def _over_demos(value: Callable[[int], Any]) -> str:
    """``0.003 (0.002 from N = 128)``: a default as a function of the number of demonstrations N."""
    values = {n: value(n) for n in _PROBES}
    changes = []
    for low, high in zip(_PROBES, _PROBES[1:]):
        while values[low] != values[high]:
            low = _first_change(value, low, high, values)
            changes.append(f"{show_value(values[low])} from N = {low}")
    first = show_value(values[_PROBES[0]])
    return f"{first} ({', '.join(changes)})" if changes else first


def defaults_text(method: str, field: Callable[[dict[str, Any]], Any]) -> str:
    """A method's default for one option per feature kind: ``3000 for continuous, 2000 for discrete,
    1000 otherwise``, computed from the configs it trains with (``field`` picks the value)."""
    def text(kind: str) -> str | None:
        if _method_defaults(method, kind, 1) is None:
            return None
        return _over_demos(lambda n: field(_method_defaults(method, kind, n)))

    otherwise = text("")  # a kind no method special-cases: the config classes' defaults
    groups: dict[str, list[str]] = {}
    for kind in _feature_kinds():
        described = text(kind)
        if described is not None and described != otherwise:
            groups.setdefault(described, []).append(kind)
    if not groups:
        return f"{otherwise}"
    return ", ".join([f"{value} for {' and '.join(kinds)}" for value, kinds in groups.items()] + [f"{otherwise} otherwise"])
