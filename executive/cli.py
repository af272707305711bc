"""``handloop``: the command line, and the composition root of the executive.

This is the one module of ``executive`` that reaches into ``skills`` and ``sim``: each command
lives in the package it belongs to and is imported only when it is called, so ``handloop tree
validate`` never loads MuJoCo and the layers below stay free of upward imports.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from typing import Sequence

# command -> (module, function adding its parser(s), function running it, one-line help)
COMMANDS: dict[str, tuple[str, str, str, str]] = {
    "demo": ("handloop.sim.commands", "add_demo_arguments", "run_demo", "teach, learn and reproduce a task in the sim (the main job)"),
    "teach": ("handloop.sim.commands", "add_teach_arguments", "run_teach", "record a demonstration with the scripted teacher"),
    "run": ("handloop.sim.commands", "add_run_arguments", "run_run", "reproduce a learned task in the sim"),
    "learn": ("handloop.skills.commands", "add_arguments", "run", "segment demonstrations, fit DMPs, store skills"),
    "skills": ("handloop.skills.commands", "add_arguments", "run", "list, show, export or remove learned skills"),
    "plot": ("handloop.skills.commands", "add_arguments", "run", "plot demonstrations (paper Figure 2)"),
    "tree": ("handloop.executive.commands.tree", "add_arguments", "run", "validate, show and export task trees"),
    "replay": ("handloop.executive.commands.replay", "add_arguments", "run", "print a run's transition log as the tree's history"),
    "perceive": ("handloop.sim.perceive_command", "add_perceive_arguments", "run_perceive", "locate sources and sinks from camera images"),
    "bench": ("handloop.executive.commands.bench", "add_arguments", "run", "measure planning and perception speed"),
}


def _overview() -> str:
    width = max(map(len, COMMANDS))
    lines = ["usage: handloop COMMAND [options]   (handloop COMMAND --help for more)", "", "commands:"]
    lines += [f"  {name:<{width}}  {spec[3]}" for name, spec in COMMANDS.items()]
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        print(_overview())
        return 0
    if argv[0] not in COMMANDS:
        import difflib

        close = difflib.get_close_matches(argv[0], COMMANDS, n=3)
        hint = f" (did you mean {', '.join(close)}?)" if close else ""
        print(f"handloop: unknown command {argv[0]!r}{hint}\n\n{_overview()}", file=sys.stderr)
        return 2
    module_name, add_name, run_name, _ = COMMANDS[argv[0]]
    module = importlib.import_module(module_name)
    parser = argparse.ArgumentParser(prog="handloop")
    sub = parser.add_subparsers(dest="command", required=True)
    getattr(module, add_name)(sub)
    args = parser.parse_args(argv)
    try:
        return int(getattr(module, run_name)(args) or 0)
    except KeyboardInterrupt:
        print("handloop: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
