"""The bridge across processes, on loopback: a served stand-in robot (or a lying one) in its own
process, the executive side here. Scouting is off, every test has its own port, and every process
is bounded in time and stopped by the test."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest

from handloop.executive.bridge import messages as m
from handloop.executive.bridge.client import RobotLost, ZenohRobot
from handloop.executive.bridge.keys import REQUESTS, Keys
from handloop.executive.bridge.link import open_session
from handloop.executive.robot import NO_COMMAND, Action, JointTrajectory, RobotError
from tests.bridge_procs import endpoint, free_port, process, wait_for

HERE = Path(__file__).parent


def _ramp(q0: np.ndarray, seconds: float, speed: float = 0.2, name: str = "ramp") -> JointTrajectory:
    """Every joint moves by ``speed * seconds`` along a cosine: at rest at both ends."""
    t = np.arange(int(round(seconds * 1000)) + 1) / 1000.0
    s = (1 - np.cos(np.pi * t / seconds)) / 2
    ds = np.pi / seconds * np.sin(np.pi * t / seconds) / 2
    dds = (np.pi / seconds) ** 2 * np.cos(np.pi * t / seconds) / 2
    d = np.full(7, speed * seconds)
    return JointTrajectory(t, q0 + np.outer(s, d), np.outer(ds, d), np.outer(dds, d), name=name)


@pytest.fixture
def standin():
    """(endpoint, robot name) of a stand-in served in its own process for at most 60 s."""
    port = free_port()
    with process(["-m", "handloop.executive.bridge.standin", "--robot", "r1", "--listen", endpoint(port), "--duration", "60"]) as p:
        yield endpoint(port), "r1", p


@pytest.fixture
def client(standin):
    ep, name, _ = standin
    session = open_session(connect=[ep])
    robot = ZenohRobot(session, name)
    try:
        robot.wait_ready(20.0)
        yield robot
    finally:
        robot.close()
        session.close()


def test_a_trajectory_runs_to_success_and_the_next_command_starts_fresh(client):
    q0 = client.joint_positions()
    first = client.execute(_ramp(q0, 0.3, name="first"))
    wait_for(lambda: client.status().of(first) is Action.SUCCEEDED, 10.0, "the first trajectory to succeed")
    second = client.execute(_ramp(client.joint_positions(), 0.3, name="second"))
    assert second != first and client.status().of(second) is not Action.SUCCEEDED
    wait_for(lambda: client.status().of(second) is Action.SUCCEEDED, 10.0, "the second trajectory to succeed")
    assert client.status().arm_command == second
    np.testing.assert_allclose(client.joint_positions(), q0 + 0.12, atol=1e-6)


def test_a_trajectory_away_from_the_current_state_is_refused_with_the_difference(client):
    q0 = client.joint_positions()
    with pytest.raises(RobotError, match=r"away: first sample is 0\.1000 rad away from the robot's current state at panda_joint\d \(tolerance 0\.02 rad\)"):
        client.execute(_ramp(q0 + 0.1, 0.2, name="away"))
    assert client.status().arm_command == NO_COMMAND  # a refused trajectory is no command
    time.sleep(0.1)
    np.testing.assert_array_equal(client.joint_positions(), q0)


def test_stale_success_of_an_old_command_never_completes_a_new_one():
    port = free_port()
    with process([str(HERE / "bridge_fake_robot.py"), "liar", endpoint(port), "30"]):
        session = open_session(connect=[endpoint(port)])
        robot = ZenohRobot(session, "liar")
        try:
            robot.wait_ready(20.0)
            arm = robot.execute(_ramp(np.zeros(7), 0.1))
            grip = robot.gripper_move(0.02)
            seen = set()
            t_end = time.monotonic() + 0.5
            while time.monotonic() < t_end:
                st = robot.status()
                seen |= {st.of(arm), st.of(grip)}
                time.sleep(0.005)
            assert robot.state.arm.phase == "succeeded" and robot.state.arm.command == "old-1"
            assert seen == {None}  # never the old command's success
        finally:
            robot.close()
            session.close()


def test_malformed_requests_are_refused_with_a_reason_and_the_robot_keeps_serving(standin):
    ep, name, proc = standin
    keys = Keys(name)
    session = open_session(connect=[ep])
    try:
        robot = ZenohRobot(session, name)
        robot.wait_ready(20.0)
        for kind in REQUESTS:
            for payload in (b"", b"\xc1", m.encode(m.Heartbeat(version=1, executive="x", seq=1, period_ms=50.0)), b"\x00" * (1 << 21)):
                replies = [r for r in session.get(keys.request(kind), payload=payload, timeout=5.0)]
                assert len(replies) == 1 and replies[0].ok is not None, (kind, payload[:8])
                reply = m.decode(m.Reply, replies[0].ok.payload.to_bytes())
                assert not reply.accepted and reply.reason.startswith(m.KIND[{
                    "execute": m.TrajectoryChunk, "gripper_move": m.GripperMove, "gripper_grasp": m.GripperGrasp,
                    "stop": m.Stop, "ping": m.Ping}[kind]] + ":"), reply.reason
        session.put(keys.heartbeat, b"garbage")
        assert robot.ping() > 0 and proc.poll() is None
        # A bad state message is noted and skipped; the newest good one stays (the next good one
        # would overwrite a bad one in the slot of one before it is read, so it is put there here).
        for _ in range(50):  # a good state may land in the slot first, now and then
            good = robot.state
            robot._latest.replace(b"garbage")
            if robot.state is good and robot.bad_messages:
                break
        assert robot.bad_messages[-1].startswith("state:")
        robot.close()
    finally:
        session.close()


def test_without_heartbeats_the_robot_stops_and_refuses_motion_until_they_are_back(standin, client):
    client.execute(_ramp(client.joint_positions(), 5.0, speed=0.05))
    client._closed.set()  # the heartbeat thread ends; the state subscription stays
    t_last = time.monotonic()
    wait_for(lambda: not client.state.executive_ok, 5.0, "the watchdog to trip")
    tripped_after = time.monotonic() - t_last
    assert client.state.arm.phase == "failed" and client.state.arm.message.endswith("stopped")
    assert "no heartbeat from the executive" in client.state.refusal
    q = client.joint_positions()
    time.sleep(0.1)
    np.testing.assert_array_equal(client.joint_positions(), q)  # at rest
    with pytest.raises(RobotError, match="refused: no heartbeat from the executive"):
        client.execute(_ramp(q, 0.2))
    assert tripped_after >= 0.15  # not before the 200 ms are over (on this process's clock)
    again = ZenohRobot(client._session, standin[1])  # a new executive: heartbeats are back
    try:
        again.wait_ready(10.0)
        cid = again.execute(_ramp(again.joint_positions(), 0.1))
        wait_for(lambda: again.status().of(cid) is Action.SUCCEEDED, 10.0, "motion after the heartbeat is back")
    finally:
        again.close()


def test_a_killed_robot_is_lost_and_nothing_more_is_sent(standin, client):
    cid = client.execute(_ramp(client.joint_positions(), 5.0, speed=0.05))
    standin[2].kill()
    t_kill = time.monotonic()
    wait_for(lambda: client.status().of(cid) is Action.FAILED, 5.0, "the running command to fail")
    assert client.status().message.startswith("robot lost")
    assert client.lost_at - t_kill < 1.0  # bounded; the benchmark and the e2e test report the figure
    sent, beats = len(client.sent), client.heartbeats
    with pytest.raises(RobotLost, match="not sent: robot lost"):
        client.gripper_move(0.0)
    client.stop()
    time.sleep(0.2)
    assert len(client.sent) == sent and client.heartbeats == beats
