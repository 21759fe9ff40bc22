"""``deepirl reproduce``: the paper's experiments as a resumable sweep.

``deepirl reproduce PRESET|all --out DIR [--quick] [--executor local|ray]`` runs the paper's
experiments as a resumable sweep (:mod:`deepirl.paper.reproduce`, docs/reproduce.md); its parser and its
code live in :mod:`deepirl.paper.reproduce.command`.
"""

from __future__ import annotations

from typing import Any


def add_parser(subparsers: Any) -> None:
    from ..paper.reproduce import add_parser as add_reproduce_parser

    add_reproduce_parser(subparsers)
