"""The warnings a command reports: each distinct deepirl warning once, as one line on stderr."""

from __future__ import annotations

import contextlib
import sys
import warnings
from collections import Counter
from collections.abc import Iterator

from ..errors import DeepIRLWarning


@contextlib.contextmanager
def reported_warnings() -> Iterator[list[str]]:
    """Collect warnings; on leaving, print each distinct deepirl warning once, as one line on stderr.

    A solve that does not converge can warn on every call (thousands in a fit); one line per distinct
    message, with its count, says it without drowning the output. The yielded list receives those
    lines (for metrics.json). Other warnings are shown as Python would have shown them.
    """
    lines: list[str] = []
    caught: list[warnings.WarningMessage] = []
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", DeepIRLWarning)
            yield lines
    finally:
        ours = Counter(str(w.message) for w in caught if issubclass(w.category, DeepIRLWarning))
        lines.extend(f"{text} ({count} times)" if count > 1 else text for text, count in ours.items())
        for line in lines:
            print(f"deepirl: warning: {line}", file=sys.stderr)
        for w in caught:
            if not issubclass(w.category, DeepIRLWarning):
                warnings.showwarning(w.message, w.category, w.filename, w.lineno)
