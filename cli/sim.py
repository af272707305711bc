"""``handloop sim serve``: the MuJoCo sim of one scene served as a robot over zenoh (:mod:`handloop.sim.serve`).

Drive it from another process with ``handloop run --robot NAME``. Ctrl-C or SIGTERM stop it
cleanly (the zenoh session is closed explicitly). docs/protocol.md is the protocol.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading

from handloop.cli import options
from handloop.cli.errors import UsageError
from handloop.sim.configurations import CONFIGURATIONS, LOOP_TASKS, TASKS

NAME = "sim"
HELP = "serve the sim as a robot over zenoh (sim serve)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    which = parser.add_subparsers(dest="sim_command", required=True, metavar="{serve}")
    p = which.add_parser("serve", help="serve one scene of the sim as robot NAME, in real time",
                         description="The sim of a task's scene as a robot over zenoh (docs/protocol.md), paced by the wall clock.")
    p.add_argument("--robot", required=True, metavar="NAME", help="the robot's name: its keys are handloop/NAME/...")
    p.add_argument("--task", required=True, choices=TASKS + tuple(LOOP_TASKS),
                   help="the task whose scene to serve; a loop task (empty_crate, ...) has several blocks in its source")
    p.add_argument("--config", type=int, choices=sorted(CONFIGURATIONS), help="one of the paper's configurations (default 1)")
    p.add_argument("--source-pose", metavar="X,Y,YAW_DEG", help="place the source here instead (metres, degrees, world frame)")
    p.add_argument("--sink-pose", metavar="X,Y,YAW_DEG", help="place the sink here instead")
    options.loop_scene(p)
    zenoh_options(p, listen=True)
    p.add_argument("--state-rate", type=float, default=500.0, metavar="HZ", help="state messages per second (default 500, at least 250)")
    p.add_argument("--camera-rate", type=float, default=10.0, metavar="HZ", help="camera frames per second while subscribed (default 10, 0: none)")
    p.add_argument("--heartbeat-timeout", type=float, default=0.2, metavar="S", help="stop the arm after this long without a heartbeat (default 0.2)")
    p.add_argument("--duration", type=float, metavar="S", help="stop serving after this many seconds (default: until Ctrl-C or SIGTERM)")


def zenoh_options(p: argparse.ArgumentParser, listen: bool) -> None:
    """``--zenoh-config``, and the endpoints to listen on (robot side) or connect to (executive)."""
    from handloop.executive.bridge.link import DEFAULT_ENDPOINT

    p.add_argument("--zenoh-config", metavar="FILE", help="a zenoh configuration file (json5); replaces the defaults below")
    if listen:
        p.add_argument("--listen", action="append", default=[], metavar="ENDPOINT",
                       help=f"zenoh endpoint to listen on (repeatable; default {DEFAULT_ENDPOINT}, no multicast scouting)")
    p.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                   help="zenoh endpoint to connect to (repeatable)" + ("" if listen else f"; default {DEFAULT_ENDPOINT}"))


def run(args: argparse.Namespace) -> int:
    from handloop.executive.bridge.keys import check_name
    from handloop.executive.bridge.link import DEFAULT_ENDPOINT, open_session
    from handloop.sim.configurations import parse_pose, scene_for
    from handloop.sim.serve import SimServer

    if args.config is not None and (args.source_pose is not None or args.sink_pose is not None):
        raise UsageError("give either --config or --source-pose/--sink-pose, not both")
    if args.state_rate < 250:
        raise UsageError(f"--state-rate must be at least 250 Hz, got {args.state_rate:g}")
    try:
        check_name(args.robot)
    except ValueError as e:
        raise UsageError(f"--robot: {e}") from None
    src = parse_pose(args.source_pose, "--source-pose") if args.source_pose is not None else None
    snk = parse_pose(args.sink_pose, "--sink-pose") if args.sink_pose is not None else None
    if args.task in LOOP_TASKS and (src is not None or snk is not None):
        raise UsageError(f"{args.task}: its containers stand in one of the configurations (--config), not at --source-pose/--sink-pose")
    scene = options.loop_scene_of(args.task, args.config, args) or scene_for(args.task, args.config, src, snk)
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())
    if args.duration is not None:
        timer = threading.Timer(args.duration, stop.set)
        timer.daemon = True
        timer.start()
    listen = args.listen or ([] if args.zenoh_config else [DEFAULT_ENDPOINT])
    session = open_session(listen, args.connect, args.zenoh_config)
    try:
        server = SimServer(session, args.robot, args.task, scene, state_hz=args.state_rate,
                           camera_hz=args.camera_rate, heartbeat_timeout=args.heartbeat_timeout)
        blocks = f", {len(scene.blocks)} blocks" if args.task in LOOP_TASKS else ""
        print(f"handloop sim serve: robot {args.robot!r} ({args.task}, configuration {args.config or '-'}{blocks}) on "
              f"{', '.join(listen + args.connect) or args.zenoh_config}", file=sys.stderr, flush=True)
        try:
            server.run(stop)
        finally:
            server.close()
        if server.server.bad_messages:
            print(f"handloop sim serve: refused messages, newest last: {'; '.join(server.server.bad_messages[-3:])}",
                  file=sys.stderr, flush=True)
        if server.lag_resets:
            print(f"handloop sim serve: fell behind the wall clock {server.lag_resets} times", file=sys.stderr, flush=True)
    finally:
        session.close()
    return 0
