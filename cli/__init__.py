"""``handloop``: the command line, and the composition root that wires sim, skills and executive.

Nothing below this package imports it: ``executive`` knows neither ``skills`` nor ``sim``, and
each command here is where they meet (docs/architecture.md). A command is one module of this
package with four names::

    NAME = "replay"                       # the word after ``handloop``
    HELP = "print a run's transition log"  # one line for ``handloop --help``

    def add_arguments(parser: argparse.ArgumentParser) -> None: ...  # its options
    def run(args: argparse.Namespace) -> int: ...                    # the exit code

To add a command, write ``cli/NAME.py`` with those four names and add the module to
:data:`COMMANDS` below (one import, one entry). Import what the command uses plainly, but import
heavy modules (MuJoCo, the sim, the planner, OpenCV) inside ``run``, so that every command's
parser can be built, and ``handloop tree validate`` can run, without loading them.

Errors are not printed by the commands: ``run`` raises, and :func:`main` prints one line
``handloop COMMAND: what: why`` and returns 1 (2 for a usage error); an unexpected exception is
reported as a bug with a pointer to ``--debug``, which prints its traceback (:mod:`.errors`).
"""

from __future__ import annotations

import argparse
import difflib
import sys
import traceback
from types import ModuleType
from typing import Sequence

from handloop.cli import bench, demo, experiment, learn, perceive, plot, replay, run, serve, sim, skills, task, teach, tree
from handloop.cli.errors import REFUSED_EXIT, USAGE_EXIT, Parser, UsageError, is_refusal, one_line

COMMANDS: tuple[ModuleType, ...] = (demo, teach, learn, run, sim, serve, task, skills, plot, tree, replay, perceive, bench, experiment)
"""Every command, in the order ``handloop --help`` lists them."""

DEBUG = "--debug"


def _overview() -> str:
    width = max(len(c.NAME) for c in COMMANDS)
    lines = ["usage: handloop COMMAND [options] [--debug]   (handloop COMMAND --help for more)", "", "commands:"]
    lines += [f"  {c.NAME:<{width}}  {c.HELP}" for c in COMMANDS]
    lines += ["", f"  {DEBUG} anywhere on the line prints the traceback of an unexpected error"]
    return "\n".join(lines)


def parser(only: str | None = None) -> argparse.ArgumentParser:
    """The whole command line: one sub-parser per module of :data:`COMMANDS` (with ``only``, just
    that command's: a command's options may import what it needs, e.g. OpenCV for camera names,
    and a light command should not pay for another's)."""
    top = Parser(prog="handloop")
    sub = top.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for command in COMMANDS:
        if only is not None and command.NAME != only:
            continue
        p = sub.add_parser(command.NAME, help=command.HELP, description=getattr(command, "DESCRIPTION", command.HELP))
        command.add_arguments(p)
        p.set_defaults(run=command.run)
    return top


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``handloop ARGV``; returns the exit code."""
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = DEBUG in argv
    argv = [a for a in argv if a != DEBUG]
    if not argv or argv[0] in ("-h", "--help"):
        print(_overview())
        return 0
    names = [c.NAME for c in COMMANDS]
    if argv[0] not in names:
        close = difflib.get_close_matches(argv[0], names, n=3)
        hint = f" (did you mean {', '.join(close)}?)" if close else ""
        print(f"handloop: unknown command {argv[0]!r}{hint}\n\n{_overview()}", file=sys.stderr)
        return USAGE_EXIT
    name = argv[0]
    try:
        args = parser(only=name).parse_args(argv)
        return int(args.run(args) or 0)
    except KeyboardInterrupt:
        print(f"handloop {name}: interrupted", file=sys.stderr)
        return 130
    except UsageError as e:
        print(f"handloop {name}: {one_line(e)}", file=sys.stderr)
        return USAGE_EXIT
    except Exception as e:  # the one place that decides between a refusal and a bug
        if debug:
            traceback.print_exc()
        if is_refusal(e):
            print(f"handloop {name}: {one_line(e)}", file=sys.stderr)
        else:
            hint = "" if debug else f" (run again with {DEBUG} for the traceback)"
            print(f"handloop {name}: unexpected error {type(e).__name__}: {one_line(e)}{hint}", file=sys.stderr)
        return REFUSED_EXIT
