"""Validation of tree files: every problem, located, without running anything.

``validate`` is what ``handloop tree validate`` runs: it reads the file, runs the static checks
and then builds the main tree with no runtime context (factories must not need one to build),
so that a file that validates is a file that loads.
"""

from __future__ import annotations

from pathlib import Path

from handloop.executive.registry import Registry
from handloop.executive.trees.problems import Problem, TreeError
from handloop.executive.trees.xml_loader import load_tree


def validate(path: str | Path, registry: Registry) -> list[Problem]:
    """All problems of the tree file at ``path`` (empty when it builds), sorted by line."""
    try:
        built = load_tree(path, registry, context=None)
    except TreeError as e:
        return e.problems
    built.release()
    return []
