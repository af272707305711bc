"""``handloop replay LOG``: a run's transition log printed as the tree's history."""

from __future__ import annotations

import argparse
import sys

from handloop.executive.log import replay


def add_arguments(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("replay", help="print a transition log as the tree's history")
    p.add_argument("log", help="a transition log (JSON lines) written by handloop run/demo --log")
    p.add_argument("--world", action="store_true", help="also print the world state at each step boundary")
    p.add_argument("--failures", action="store_true", help="only the transitions to FAILURE")


def run(args: argparse.Namespace) -> int:
    try:
        lines = replay(args.log, show_world=args.world)
    except (OSError, ValueError) as e:
        print(f"handloop replay: {e}", file=sys.stderr)
        return 1
    for line in lines:
        if not args.failures or "-> FAILURE" in line:
            print(line)
    return 0
