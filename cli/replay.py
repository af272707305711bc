"""``handloop replay LOG``: a run's transition log printed as the tree's history."""

from __future__ import annotations

import argparse

from handloop.cli.errors import CommandError
from handloop.executive.log import replay

NAME = "replay"
HELP = "print a run's transition log as the tree's history"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("log", help="a transition log (JSON lines) written by handloop run/demo --log")
    parser.add_argument("--world", action="store_true", help="also print the world state at each step boundary")
    parser.add_argument("--failures", action="store_true", help="only the transitions to FAILURE")


def run(args: argparse.Namespace) -> int:
    try:
        lines = replay(args.log, show_world=args.world)
    except ValueError as e:  # the log's own decoder names the file and line
        raise CommandError(str(e)) from e
    for line in lines:
        if not args.failures or "-> FAILURE" in line:
            print(line)
    return 0
