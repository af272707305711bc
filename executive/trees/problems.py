"""What goes wrong in a tree file, located by file and line.

Every check of the XML layer reports a :class:`Problem`; the CLI prints them one per line as
``FILE:LINE: message`` (the compiler convention editors jump to). Loading raises a
:class:`TreeError` that carries all problems found, not just the first.
"""

from __future__ import annotations

import difflib
from dataclasses import dataclass
from typing import Iterable


@dataclass(frozen=True, order=True)
class Problem:
    """One problem in a tree file."""

    file: str
    line: int
    message: str

    def __str__(self) -> str:
        return f"{self.file}:{self.line}: {self.message}"


class TreeError(Exception):
    """A tree file that cannot be loaded; ``problems`` lists every reason found."""

    def __init__(self, problems: Iterable[Problem]):
        self.problems: list[Problem] = sorted(problems)
        super().__init__("\n".join(str(p) for p in self.problems) or "tree error")


def suggest(name: str, known: list[str]) -> str:
    """`` (did you mean A, B?)`` for the known names closest to ``name`` (case-insensitive), or ''."""
    by_lower = {k.lower(): k for k in known}
    close = difflib.get_close_matches(name.lower(), list(by_lower), n=3, cutoff=0.6)
    return f" (did you mean {', '.join(by_lower[c] for c in close)}?)" if close else ""
