"""The tick on the wall clock over zenoh, planning inline against planning in the worker.

``python -m handloop.bench.remote_tick [--runs N] [--perception truth|camera] [--json]``: for each
of ``--plan inline`` and ``--plan worker``, N whole crate_to_crate runs (configuration 1, the skill
taught once by the sim's scripted teacher) of the executive in this process against ``handloop sim
serve`` in its own process over loopback zenoh (scouting off, a free port, the server stopped after
each run), the way ``handloop run --robot`` drives a robot (``--speed max``: at the robot's limits,
where each rule takes the longest to plan). A tick's work is measured as in
``handloop bench tick``: from the end of the wait for its period to the end of the tick (world-state
refresh, the tree, the transition log). Figures per mode: the longest tick, the 99th percentile,
the share of ticks over the 10 ms period, and how many runs succeeded (the sim's judge agreeing).

A benchmark, not a test: the figures depend on the machine's load (the study and other work share
its two cores), so it prints them with the load average and asserts nothing.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import time

import numpy as np

from handloop import trees
from handloop.bench.figure import figure
from handloop.bench.tick import MarkingClock

TASK = "crate_to_crate"
ROBOT = "bench_tick"
BUDGET_MS = 10.0  # one period of the 100 Hz tick


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def one_run(plan: str, perception: str, skill, scene, speed: float = 1.0) -> tuple[list[float], bool]:
    """Tick work (ms) of one run with ``plan`` against a freshly served sim, and its success."""
    from handloop.executive.bridge.link import open_session
    from handloop.executive.bridge.run import RemoteCell
    from handloop.sim.configurations import BLOCK, SINK, SOURCE
    from handloop.skills.reproduce import LibraryProvider

    endpoint = f"tcp/127.0.0.1:{_free_port()}"
    serve = subprocess.Popen([sys.executable, "-m", "handloop.cli", "sim", "serve", "--robot", ROBOT, "--task", TASK,
                              "--config", "1", "--listen", endpoint, "--heartbeat-timeout", "2.0", "--duration", "170",
                              *(["--camera-rate", "0"] if perception == "truth" else [])],
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    session = open_session(connect=[endpoint])
    work: list[float] = []
    try:
        cell = RemoteCell(session, ROBOT, scene, perception=perception, stale_after=2.0, speed=speed, plan=plan)
        try:
            cell.wait_ready(60.0)
            cell.clock = clock = MarkingClock(cell.clock)

            def ended(k: int) -> None:
                if k > 1:
                    work.append((time.perf_counter() - clock.woke) * 1e3)

            report = cell.run(trees.path(TASK), LibraryProvider(skills=[skill]),
                              {"source": SOURCE, "sink": SINK, "object": BLOCK, "skill": str(skill.id)}, on_tick=ended)
        finally:
            cell.stop_if_moving()
            cell.close()
    finally:
        session.close()
        serve.terminate()
        try:
            serve.wait(10)
        except subprocess.TimeoutExpired:
            serve.kill()
            serve.wait(5)
    return work, report.success


def measure(runs: int = 3, perception: str = "truth", speed: float = 1.0) -> list[dict]:
    from handloop.bench.motion import taught_skill

    scene, skill = taught_skill(TASK)
    work: dict[str, list[float]] = {"inline": [], "worker": []}
    ok = dict.fromkeys(work, 0)
    for _ in range(runs):
        for plan in work:  # alternately, so both modes see the same load
            w, success = one_run(plan, perception, skill, scene, speed)
            work[plan] += w
            ok[plan] += success
    out = []
    for plan in work:
        ms = np.asarray(work[plan])
        out += [
            figure(f"tick_ms_max/{TASK} over zenoh, plan {plan}", float(ms.max()), "ms", BUDGET_MS),
            figure(f"tick_ms_p99/{TASK} over zenoh, plan {plan}", float(np.percentile(ms, 99)), "ms", BUDGET_MS),
            figure(f"tick_over_budget_share/{TASK} over zenoh, plan {plan}", 100.0 * float(np.mean(ms > BUDGET_MS)), "%"),
            figure(f"tick_count/{TASK} over zenoh, plan {plan}", float(len(ms)), "ticks"),
            figure(f"runs_succeeded/{TASK} over zenoh, plan {plan}", 100.0 * ok[plan] / runs, "%", 100.0, higher_is_better=True),
        ]
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m handloop.bench.remote_tick", description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=3, help="whole runs per planning mode (default 3)")
    parser.add_argument("--perception", choices=("truth", "camera"), default="truth",
                        help="container poses from the sim's ground truth (default: no camera work in the tick) or its camera")
    parser.add_argument("--speed", default="1", metavar="FACTOR|max",
                        help="pace of the runs (default 1, as taught; at 'max' each rule's timing takes far longer to plan)")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    load0 = os.getloadavg()
    from handloop.executive.motion.pace import parse_speed

    figures = measure(args.runs, args.perception, parse_speed(args.speed))
    load = [round(a, 1) for a in (load0[0], os.getloadavg()[0])]
    if args.json:
        print(json.dumps({"figures": figures, "load_average": load}))
    else:
        for f in figures:
            print(f"{f['name']:<60} {f['value']:>9.2f} {f['unit']:<6} (target {f['target']})")
        print(f"load average {load[0]} -> {load[1]} (2 cores)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
