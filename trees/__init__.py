"""Task trees shipped with handloop, as BehaviorTree.CPP v4 XML files.

This directory is installed as a package so that the trees are found from any working
directory: ``trees.path("crate_to_crate")`` gives the file of a task kind.
"""

from importlib import resources
from pathlib import Path


def directory() -> Path:
    """The folder holding the shipped ``*.xml`` task trees."""
    return Path(str(resources.files(__name__)))


def path(task: str) -> Path:
    """The tree file of a task kind, e.g. ``path("crate_to_crate")``."""
    p = directory() / f"{task}.xml"
    if not p.is_file():
        known = ", ".join(sorted(f.stem for f in directory().glob("*.xml")))
        raise FileNotFoundError(f"no task tree for task kind {task!r} (known: {known})")
    return p
