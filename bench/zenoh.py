"""``handloop bench zenoh``: the bridge's speed, executive and robot in two processes on one host.

The robot side is the served kinematic stand-in (``python -m handloop.executive.bridge.standin``,
state at 1 kHz) on a free loopback port, scouting off; this process is the executive.

Figures (``{"name", "value", "unit", "spread", "target", "met"}``, spread = p99 - median):

- request round trip executive -> robot -> executive (a ``ping`` through the robot's control
  loop): median (target <= 250 us) and p99;
- state stream: messages per second sustained over the window (the robot sends at 1 kHz; target
  >= 995, i.e. 1 kHz within 0.5 %), the share of messages that never arrived, and latency from
  sending to arrival (same host clock): p99 (target <= 2 ms) and median;
- decoding one state message with its validation (what the executive pays per message).
"""

from __future__ import annotations

import socket
import subprocess
import sys
import time

import numpy as np
import zenoh

from handloop.executive.bridge import messages as m
from handloop.executive.bridge.client import ZenohRobot
from handloop.executive.bridge.link import on_zenoh_thread, open_session

ROBOT = "bench"


def _figure(name: str, values: list[float], unit: str, target: float | None, higher_is_better: bool = False, value: float | None = None) -> dict:
    v = np.asarray(values, float)
    med = float(np.median(v)) if value is None else value
    spread = float(np.percentile(v, 99) - np.median(v)) if len(v) else 0.0
    met = None if target is None else bool(med >= target if higher_is_better else med <= target)
    return {"name": name, "value": round(med, 4), "unit": unit, "spread": round(spread, 4), "target": target, "met": met}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _state_window(session: zenoh.Session, key: str, window_s: float) -> list[tuple[int, bytes]]:
    """Every state message of a ``window_s`` window with its arrival time (wall clock, ns).

    A second subscriber beside the client's, its arrival time taken on zenoh's receiving thread
    (no Python thread between); declared only after the pings so that it does not load them.
    """
    arrivals: list[tuple[int, bytes]] = []
    sub = session.declare_subscriber(key, on_zenoh_thread(lambda s: arrivals.append((time.time_ns(), s.payload.to_bytes()))))
    try:
        time.sleep(window_s)
    finally:
        sub.undeclare()
    return list(arrivals)


def measure(pings: int = 2000, window_s: float = 5.0) -> list[dict]:
    """Run the benchmark and return its figures."""
    endpoint = f"tcp/127.0.0.1:{_free_port()}"
    robot_side = subprocess.Popen([sys.executable, "-m", "handloop.executive.bridge.standin", "--robot", ROBOT, "--listen", endpoint,
                                   "--rate", "1000", "--duration", str(60 + window_s + pings * 0.01)],
                                  stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    session = open_session(connect=[endpoint])
    try:
        robot = ZenohRobot(session, ROBOT)
        try:
            robot.wait_ready(30.0)
            for _ in range(50):  # warm the path up
                robot.ping()
            rtt = [robot.ping() * 1e6 for _ in range(pings)]
            window = _state_window(session, robot.keys.state, window_s)
        finally:
            robot.close()
    finally:
        session.close()
        robot_side.terminate()
        robot_side.wait(10)
    states = [(t, m.decode(m.State, p)) for t, p in window]
    latency = [(t - s.sent_ns) / 1e6 for t, s in states]
    span = (states[-1][1].sent_ns - states[0][1].sent_ns) / 1e9 if len(states) > 1 else window_s
    rate = (len(states) - 1) / span if span > 0 else 0.0
    sent = states[-1][1].seq - states[0][1].seq + 1 if states else 0
    lost = 100.0 * (sent - len(states)) / sent if sent else 100.0
    payload = window[0][1] if window else m.encode(m.State(version=1, seq=0, stamp=0.0, sent_ns=0, q=[0.0] * 7, dq=[0.0] * 7, gripper_width=0.0,
                                                           arm=m.CommandStatus(command="", phase="idle"), gripper=m.CommandStatus(command="", phase="idle"),
                                                           executive_ok=True))
    decode_us = []
    for _ in range(200):
        t0 = time.perf_counter()
        for _ in range(50):
            m.decode(m.State, payload)
        decode_us.append((time.perf_counter() - t0) / 50 * 1e6)
    p99 = float(np.percentile(latency, 99)) if latency else float("inf")
    return [
        _figure("request round trip, median", rtt, "us", 250.0),
        _figure("request round trip, p99", rtt, "us", None, value=float(np.percentile(rtt, 99))),
        # The robot side sends at 1 kHz on its clock: met within 0.5 % (clock and window granularity).
        _figure("state stream rate, sustained", [rate], "Hz", 995.0, higher_is_better=True, value=rate),
        _figure("state messages lost", [lost], "%", None, value=lost),
        _figure("state latency, p99", latency, "ms", 2.0, value=p99),
        _figure("state latency, median", latency, "ms", None),
        _figure("state decode and validation", decode_us, "us", 50.0),
    ]
