"""``handloop bench motion|perception|zenoh [--json]``: planning, perception and bridge speed (:mod:`handloop.bench`)."""

from __future__ import annotations

import argparse
import json

from handloop.cli import options
from handloop.cli.errors import UsageError
from handloop.sim.configurations import CONFIGURATIONS, TASKS

NAME = "bench"
HELP = "measure planning, perception and robot bridge speed"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    which = parser.add_subparsers(dest="bench", required=True, metavar="{motion,perception,zenoh}")
    motion = which.add_parser("motion", help="planning latency: rollout, IK, collision checks, ruckig, whole task")
    options.json_output(motion, "the figures")
    motion.add_argument("--repeat", type=int, default=30, help="whole-task repetitions (default 30)")
    perception = which.add_parser("perception", help="perception speed and accuracy over all configurations",
                                  description="Time per 640x480 frame (detection + pose) and the position / yaw error "
                                              "against ground truth over every task and configuration, median and max.")
    perception.add_argument("--tasks", nargs="+", choices=TASKS, default=list(TASKS), help="tasks to cover (default: all)")
    perception.add_argument("--repeat", type=int, default=5, metavar="N", help="timed runs per frame (default 5)")
    options.json_output(perception, '{"figures": [...]}')
    bridge = which.add_parser("zenoh", help="the robot bridge: request round trip, state stream rate and latency, decode cost",
                              description="Executive and a served stand-in robot in two processes on loopback (docs/protocol.md).")
    bridge.add_argument("--repeat", type=int, default=2000, metavar="N", help="request round trips (default 2000)")
    options.json_output(bridge, '{"figures": [...]}')


def run(args: argparse.Namespace) -> int:
    if args.repeat < 1:
        raise UsageError(f"--repeat must be at least 1, got {args.repeat}")
    if args.bench == "motion":
        from handloop.bench.motion import measure

        figures = measure(args.repeat)
    elif args.bench == "zenoh":
        from handloop.bench.zenoh import measure as measure_zenoh

        figures = measure_zenoh(args.repeat)
    else:
        from handloop.bench.perception import figures as perception_figures
        from handloop.sim.camera import configuration_camera

        figures = perception_figures(configuration_camera, args.tasks, tuple(sorted(CONFIGURATIONS)), args.repeat)
    if args.json:
        print(json.dumps({"figures": figures}, indent=1))
    for f in figures if not args.json else ():
        target = "" if f["target"] is None else f"  target {f['target']:g} {'met' if f['met'] else 'MISSED'}"
        print(f"{f['name']:<48} {f['value']:>12.4g} {f['unit']:<10} (spread {f['spread']:.3g}){target}")
    # perception's targets are accuracy (a missed one is a failure); motion's are speed on this machine (a report)
    return 1 if args.bench == "perception" and not all(f["met"] for f in figures) else 0
