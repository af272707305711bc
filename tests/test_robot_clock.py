"""The clock of a run over zenoh is the robot's own, from its state stream (executive/bridge/robot_clock.py)."""

from __future__ import annotations

import time
from types import SimpleNamespace

import pytest

from handloop.executive.bridge import robot_clock
from handloop.executive.bridge.robot_clock import MIN_RATE, RobotClock


class Stream:
    """A robot's state stream as the clock reads it: the newest stamp and when it arrived."""

    def __init__(self, stamp: float | None) -> None:
        self.stamp, self.at = stamp, time.monotonic()

    def send(self, stamp: float) -> None:
        self.stamp, self.at = stamp, time.monotonic()

    @property
    def state(self):
        return None if self.stamp is None else SimpleNamespace(stamp=self.stamp)

    @property
    def state_age(self) -> float:
        return time.monotonic() - self.at


def test_it_reads_the_robots_stamp_and_runs_on_at_the_wall_clocks_pace_between_states():
    stream = Stream(40.0)
    clock = RobotClock(stream)
    assert not clock.lock_step  # the robot moves on while the executive computes
    assert 40.0 <= clock.now() < 40.05
    time.sleep(0.05)
    assert 40.05 <= clock.now() < 40.5  # no new state: the newest one's stamp plus its age


def test_a_robot_that_falls_behind_holds_the_clock_and_it_never_runs_backwards():
    stream = Stream(10.0)
    clock = RobotClock(stream)
    time.sleep(0.1)
    ahead = clock.now()  # about 10.1
    stream.send(10.02)  # a sim on a loaded machine: 80 ms behind the wall clock
    held = clock.now()
    assert held == pytest.approx(ahead, abs=0.01)  # held, not set back
    stream.send(10.5)
    assert clock.now() >= 10.5  # and it follows the robot again


def test_sleep_until_waits_for_the_robots_time_not_the_wall_clocks(monkeypatch):
    monkeypatch.setattr(robot_clock, "MIN_RATE", 0.0)  # only the robot's stamps move the clock here
    stream = Stream(5.0)
    clock = RobotClock(stream)
    time.sleep(0.03)  # the clock estimates 5.03 now; the robot says it is only at 5.0
    stream.send(5.0)
    t0 = time.monotonic()
    import threading

    threading.Timer(0.15, lambda: stream.send(5.2)).start()  # the robot gets there 150 ms later
    clock.sleep_until(5.1)
    waited = time.monotonic() - t0
    assert clock.now() >= 5.1
    # The robot's 5.0 plus the wall time since that state reaches 5.1 after 100 ms (give or take the
    # timer's grain: 99.9 ms was seen); the estimate before the state, 5.03, would have given 70 ms.
    assert waited >= 0.09


def test_a_robot_whose_clock_stops_is_still_timed_at_the_slowest_rate():
    stream = Stream(3.0)
    clock = RobotClock(stream)
    t0 = clock.now()
    for _ in range(10):  # states keep coming, all with the same stamp
        time.sleep(0.02)
        stream.send(3.0)
    elapsed = clock.now() - t0
    assert elapsed >= MIN_RATE * 0.2 - 0.01  # the watchdogs and the run's time limit still see time pass
