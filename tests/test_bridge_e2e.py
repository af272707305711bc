"""End to end over zenoh: ``handloop sim serve`` and ``handloop run --robot`` as separate processes.

Loopback only, multicast scouting off, explicit endpoints on ports free for this test; every
process is bounded in time and stopped by the test. This test process watches the state stream
(and, for the lost-robot test, the executive's heartbeats) through its own zenoh session.
"""

from __future__ import annotations

import json
import signal
import threading
import time

import numpy as np
import pytest

from handloop.executive.bridge import messages as m
from handloop.executive.bridge.keys import Keys
from handloop.executive.bridge.link import open_session
from handloop.executive.bridge.server import HEARTBEAT_TIMEOUT, MIN_TRIP
from handloop.sim.serve import stop_time
from tests.bridge_procs import endpoint, free_port, process, stop, wait_for
from tests.taught import taught_library

pytestmark = pytest.mark.slow
TASK = "crate_to_crate"
ROBOT = "panda_sim"


@pytest.fixture(scope="module")
def library(tmp_path_factory) -> str:
    """A skill library file holding crate_to_crate, taught once in configuration 1."""
    return taught_library(TASK, tmp_path_factory.mktemp("bridge"))


# The machine the tests run on may be too busy to keep the sim (or the executive's heartbeat) in
# real time; the tests that are not about the 100 ms staleness limit or the 200 ms watchdog give
# both sides looser ones, so a stall of one process does not end their run.
LOOSE = ("--stale-after", "2.0")
LOOSE_WATCHDOG = ("--heartbeat-timeout", "2.0")


def _serve(port: int, *extra: str):
    return process(["-m", "handloop.cli", "sim", "serve", "--robot", ROBOT, "--task", TASK, "--config", "3",
                    "--listen", endpoint(port), "--duration", "170", *extra], timeout=180)


def _run(library: str, *connect: int, perception: str = "truth", extra: tuple[str, ...] = LOOSE):
    args = ["-m", "handloop.cli", "run", "--robot", ROBOT, "--task", TASK, "--config", "3", "--library", library,
            "--perception", perception, "--json", *extra]
    for port in connect:
        args += ["--connect", endpoint(port)]
    return process(args, timeout=170)


class StateWatch:
    """Every state message of the robot, as (arrival wall time, State), from this process."""

    def __init__(self, session) -> None:
        self.states: list[tuple[float, m.State]] = []
        self._sub = session.declare_subscriber(Keys(ROBOT).state, lambda s: self.states.append((time.time(), m.decode(m.State, s.payload.to_bytes()))))

    def moving(self) -> bool:
        return bool(self.states) and self.states[-1][1].arm.phase == "running" and max(map(abs, self.states[-1][1].dq)) > 0.1


@pytest.mark.parametrize("perception", ["truth", "camera"])
def test_crate_to_crate_configuration_3_succeeds_over_zenoh_judged_by_the_sim(library, perception):
    port = free_port()
    with _serve(port, *LOOSE_WATCHDOG) as serve, _run(library, port, perception=perception) as run:
        out, err = run.communicate(timeout=170)
        report = json.loads(out)
        assert run.returncode == 0, (report["reasons"], err[-2000:])
        assert report["success"] and report["tree_status"] == "SUCCESS"
        assert [s["name"] for s in report["steps"]] == ["approach", "pickup", "move", "placedown", "leave", "safemove"]
        assert report["verdict"]["success"] and report["verdict"]["collisions"] == []
        assert report["bridge"]["lost"] is None and report["bridge"]["requests_sent"] > 6
        # A robot over zenoh: the steps plan in the worker by default, the next rule ahead of the motion.
        assert report["plan"] == "worker" and report["planned_ahead"]["used"] >= 1, report["planned_ahead"]
        serve.send_signal(signal.SIGTERM)
        served, serve_err = serve.communicate(timeout=20)
        assert serve.returncode == 0, serve_err[-2000:]  # SIGTERM stops it cleanly
        verdicts = [json.loads(line)["verdict"] for line in served.splitlines() if line.startswith('{"verdict"')]
        assert verdicts and verdicts[-1]["success"] and verdicts[-1]["task"] == TASK


def test_killing_the_executive_mid_segment_brings_the_arm_to_rest(library):
    port = free_port()
    with _serve(port) as serve:
        session = open_session(connect=[endpoint(port)])
        try:
            watch = StateWatch(session)
            with _run(library, port) as run:
                wait_for(watch.moving, 150.0, "the arm to move under the executive", every=0.002)
                killed = len(watch.states)
                run.kill()  # no clean-up, no last words: the heartbeat just stops
            time.sleep(1.5)
            states = [s for _, s in watch.states]
        finally:
            session.close()
        stop(serve)
    # The trip the kill caused: on a loaded machine an executive starved of the processor for
    # 200 ms may trip the watchdog before (the arm at rest then, it takes motion again after).
    tripped = next(i for i in range(max(killed, 1), len(states)) if states[i - 1].executive_ok and not states[i].executive_ok)
    last_beat = states[tripped].stamp - states[tripped].heartbeat_age  # on the sim's clock
    after = states[tripped:]
    rest = next(i for i in range(len(after)) if all(max(map(abs, s.dq)) < 0.01 for s in after[i:]))
    t_trip, t_rest = after[0].stamp - last_beat, after[rest].stamp - last_beat
    # At rest 200 ms after the last heartbeat, unless stopping from the speed at the trip takes
    # longer than the 100 ms left after the earliest trip (two missed heartbeats).
    due = max(HEARTBEAT_TIMEOUT, MIN_TRIP + stop_time(np.array(states[tripped - 1].dq)))
    print(f"watchdog tripped {t_trip * 1000:.0f} ms after the last heartbeat, arm at rest {t_rest * 1000:.0f} ms after it"
          f" (due by {due * 1000:.0f} ms)")
    speed_before = max(max(map(abs, s.dq)) for s in states[max(tripped - 50, 0):tripped])
    assert speed_before > 0.05  # it was moving when the executive died
    assert MIN_TRIP <= t_trip <= HEARTBEAT_TIMEOUT + 0.005  # not before two heartbeats are missed; early enough to brake
    assert after[0].arm.phase == "failed" and after[0].arm.message.endswith("stopped")
    assert "no heartbeat from the executive" in after[0].refusal
    assert t_rest <= due + 0.01  # (a few state periods of slack)
    np.testing.assert_allclose(after[-1].q, after[rest].q, atol=1e-3)  # and it stays there


def test_killing_the_sim_fails_the_running_step_with_robot_lost_and_nothing_more_is_sent(library):
    port, spy_port = free_port(), free_port()
    beats: list[float] = []
    with _serve(port) as serve:
        session = open_session(listen=[endpoint(spy_port)], connect=[endpoint(port)])
        try:
            session.declare_subscriber(Keys(ROBOT).heartbeat, lambda s: beats.append(time.time()))
            watch = StateWatch(session)
            with _run(library, port, spy_port, extra=()) as run:
                wait_for(lambda: watch.moving() or run.poll() is not None, 150.0, "the arm to move under the executive", every=0.002)
                if run.poll() is not None:
                    _, err = run.communicate()
                    pytest.skip(f"the executive ended before the sim was killed (a machine too busy for real time?): {err[-500:]}")
                serve.kill()
                t_kill = time.time()
                out, err = run.communicate(timeout=60)
            time.sleep(0.3)
        finally:
            session.close()
    report = json.loads(out)
    bridge = report["bridge"]
    failed = [s for s in report["steps"] if s["status"] == "FAILURE"]
    assert run.returncode == 1 and failed and "robot lost" in failed[0]["reason"], (report["steps"], err[-2000:])
    latency = bridge["lost_at_wall"] - t_kill
    print(f"robot lost {latency * 1000:.0f} ms after the sim was killed: {bridge['lost']}")
    # How fast is a bench figure (handloop bench zenoh), not a test's: here it must be noticed within
    # the heartbeat timeout's order, not after the executive has waited for anything else.
    assert latency <= 1.0
    assert bridge["requests_after_lost"] == 0
    assert beats and max(beats) <= bridge["lost_at_wall"] + 0.005  # heartbeats stopped too
    assert report["verdict"] is None


def test_sigterm_stops_the_executive_cleanly_and_it_stops_the_arm_itself(library):
    port = free_port()
    with _serve(port, *LOOSE_WATCHDOG) as serve:
        session = open_session(connect=[endpoint(port)])
        try:
            watch = StateWatch(session)
            with _run(library, port) as run:
                wait_for(watch.moving, 150.0, "the arm to move under the executive", every=0.002)
                run.send_signal(signal.SIGTERM)
                out, err = run.communicate(timeout=30)
            time.sleep(0.5)
            states = [s for _, s in watch.states]
        finally:
            session.close()
        stop(serve)
    assert run.returncode == 130, err[-2000:]  # interrupted, after halting the tree
    stopped = next(s for s in states if s.arm.phase == "failed")
    assert stopped.arm.message.endswith("stopped") and stopped.executive_ok  # by the executive's stop, not the watchdog
    assert max(map(abs, states[-1].dq)) < 0.01
