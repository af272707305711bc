"""The kinematic stand-in served as a robot: the bridge without physics, for tests and the benchmark.

``python -m handloop.executive.bridge.standin --robot NAME --listen tcp/127.0.0.1:PORT`` serves
:class:`~handloop.executive.standin.KinematicRobot` (joints exactly where the trajectory says,
wall-clock time) through :class:`~handloop.executive.bridge.server.RobotServer` at the state
rate, until SIGTERM or Ctrl-C. The robot side of ``handloop bench zenoh`` is this process.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
import time

import numpy as np

from handloop.executive.bridge.link import DEFAULT_ENDPOINT, open_session
from handloop.executive.bridge.server import RobotServer
from handloop.executive.robot import WallClock
from handloop.executive.robot_model import PANDA
from handloop.executive.standin import KinematicRobot

HOME = PANDA.home.copy()  # the stand-in starts where the robot model's arm rests


def serve(server: RobotServer, robot: KinematicRobot, clock: WallClock, rate_hz: float, stop: threading.Event) -> None:
    """The control loop: advance the stand-in to wall time, publish state, answer requests between."""
    period = 1.0 / rate_hz
    t0 = time.monotonic()
    k = 0
    while not stop.is_set():
        robot.advance(clock.now())
        server.publish_state()
        k += 1
        server.serve_until(t0 + k * period)


def install_stop_signals(stop: threading.Event) -> None:
    """SIGTERM and Ctrl-C end the serving loop, so sessions are closed explicitly."""
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m handloop.executive.bridge.standin", description=__doc__.splitlines()[0])
    p.add_argument("--robot", required=True)
    p.add_argument("--listen", action="append", default=[])
    p.add_argument("--connect", action="append", default=[])
    p.add_argument("--zenoh-config", metavar="FILE")
    p.add_argument("--rate", type=float, default=1000.0, help="state messages per second (default 1000)")
    p.add_argument("--heartbeat-timeout", type=float, default=0.2)
    p.add_argument("--duration", type=float, default=600.0, help="stop after this many seconds (a bound for tests)")
    args = p.parse_args(argv)
    stop = threading.Event()
    install_stop_signals(stop)
    timer = threading.Timer(args.duration, stop.set)
    timer.daemon = True
    timer.start()
    listen = args.listen or ([] if args.connect or args.zenoh_config else [DEFAULT_ENDPOINT])
    session = open_session(listen, args.connect, args.zenoh_config)
    try:
        clock = WallClock()
        robot = KinematicRobot(HOME, fk=lambda q: np.eye(4))
        server = RobotServer(session, args.robot, robot, clock.now, heartbeat_timeout=args.heartbeat_timeout)
        print(f"serving stand-in robot {args.robot!r}", file=sys.stderr, flush=True)
        try:
            serve(server, robot, clock, args.rate, stop)
        finally:
            server.close()
    finally:
        session.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
