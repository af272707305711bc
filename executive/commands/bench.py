"""``handloop bench motion|perception``: speed measured as medians and ratios, never in tests."""

from __future__ import annotations

import argparse
import importlib

# benchmark -> (module, function adding its parser under "bench", function running it)
BENCHES = {
    "motion": ("handloop.executive.motion.bench", "add_arguments", "run"),
    "perception": ("handloop.sim.perceive_command", "add_bench_arguments", "run_bench"),
}


def add_arguments(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bench", help="run a benchmark")
    bench_sub = p.add_subparsers(dest="bench", required=True)
    for module_name, add_name, _ in BENCHES.values():
        getattr(importlib.import_module(module_name), add_name)(bench_sub)


def run(args: argparse.Namespace) -> int:
    module_name, _, run_name = BENCHES[args.bench]
    return int(getattr(importlib.import_module(module_name), run_name)(args) or 0)
