"""``handloop tree``: validate task trees, show them, and export the Groot2 node models.

- ``handloop tree validate FILE...`` exits 0 when every file builds, else prints one
  ``FILE:LINE: message`` per problem (on stderr) and exits 1.
- ``handloop tree show FILE [--dot OUT.svg|png|dot]`` prints the built tree with its ports and
  optionally draws it.
- ``handloop tree models [--all]`` prints the Groot2 ``TreeNodesModel`` of every node handloop
  provides (``--all`` adds the BT.CPP built-ins Groot2 already knows).

FILE may also be the name of a shipped task kind (``crate_to_crate``), found in the installed
``handloop.trees`` package from any working directory.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from handloop import trees
from handloop.cli.errors import CommandError
from handloop.executive.registry import Registry

NAME = "tree"
HELP = "validate, show and export task trees"
DESCRIPTION = "Validate, show and export BehaviorTree.CPP v4 task trees."


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="tree_command", required=True, metavar="{validate,show,models}")
    v = sub.add_parser("validate", help="check tree files; FILE:LINE: message per problem")
    v.add_argument("files", nargs="+", metavar="FILE", help="tree XML file(s), or shipped task kinds")
    s = sub.add_parser("show", help="print the built tree with its ports")
    s.add_argument("file", metavar="FILE", help="tree XML file, or a shipped task kind")
    s.add_argument("--dot", metavar="OUT", help="also draw it to OUT (.svg, .png or .dot)")
    m = sub.add_parser("models", help="print the Groot2 TreeNodesModel of handloop's nodes")
    m.add_argument("--all", action="store_true", help="include the BT.CPP built-ins")


def default_registry() -> Registry:
    """The full registry (built-ins, steps, conditions) of :mod:`handloop.executive.nodes`."""
    from handloop.executive.nodes import default_registry as full

    return full()


def resolve(name: str) -> Path:
    """A tree file: the path itself, or the shipped tree of a task kind such as ``box_to_box``."""
    path = Path(name)
    if path.exists() or path.suffix:
        return path
    try:
        return trees.path(name)
    except FileNotFoundError:
        return path


def run(args: argparse.Namespace, registry: Registry | None = None) -> int:
    """Run ``handloop tree ...``; returns the exit code."""
    registry = registry if registry is not None else default_registry()
    if args.tree_command == "validate":
        return _validate(args.files, registry)
    if args.tree_command == "show":
        return _show(args.file, args.dot, registry)
    from handloop.executive.trees.groot import models_xml

    sys.stdout.write(models_xml(registry, include_builtins=args.all))
    return 0


def _validate(files: list[str], registry: Registry) -> int:
    from handloop.executive.trees.validate import validate

    failed = False
    for name in files:
        problems = validate(resolve(name), registry)
        for p in problems:
            print(p, file=sys.stderr)
        if problems:
            failed = True
        else:
            print(f"{name}: ok")
    return 1 if failed else 0


def _show(name: str, out: str | None, registry: Registry) -> int:
    from handloop.executive.trees.problems import TreeError
    from handloop.executive.trees.render import draw, unicode_tree
    from handloop.executive.trees.xml_loader import load_tree

    try:
        built = load_tree(resolve(name), registry, context=None)
    except TreeError as e:
        for p in e.problems:  # one FILE:LINE: message per problem, as validate prints them
            print(p, file=sys.stderr)
        return 1
    try:
        sys.stdout.write(f"{built.main_tree_id} ({built.file})\n")
        sys.stdout.write(unicode_tree(built))
        if out:
            try:
                written = draw(built, out)
            except ValueError as e:
                raise CommandError(f"--dot {out}: {e}") from e
            print(f"drawn to {written}")
    finally:
        built.release()
    return 0
