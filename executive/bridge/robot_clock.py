"""The robot's own time, read from its state stream: the clock of a run against a robot over zenoh.

Every state message carries the robot's clock (``State.stamp``). A real arm's clock runs with the
wall clock; a sim served on a loaded machine falls behind it (``handloop sim serve`` slows its
physics down rather than jumping when it cannot keep up). A run that kept the executive's wall
clock would then time a trajectory on a clock the robot does not move by: a step's watchdog fires
although the robot is on its way (measured: at load 11-14 the sim lost 1-3.5 s over a 25-50 s run,
and a 1.4 s lift hit its 3.1 s watchdog), and the step spans sent to the sim's judge, mapped with
one offset taken at the end, fall seconds early, so the block's rest on the source floor during
the grasp was judged a collision "during move" (docs/speed.md). On the robot's own clock the
watchdogs, the ticks and the step records all follow the robot, and the judge gets the spans in
its own time.

Between two states the clock runs on at the wall clock's rate from the newest stamp; it never runs
backwards (a late state that says the robot is behind holds it until the robot catches up); and it
never runs slower than :data:`MIN_RATE` of the wall clock, so a robot whose clock stops while it
still streams states is timed all the same (its watchdogs and the run's time limit still fire).
"""

from __future__ import annotations

import time
from typing import Protocol


MIN_RATE = 0.25
"""The slowest the robot's clock may run against the wall clock before the wall clock takes over."""

POLL_S = 0.002  # s between looks at the robot's time while waiting for it (its state period)


class StateClock(Protocol):
    """What the clock reads of a robot: its newest state's stamp, and how old that state is."""

    @property
    def state(self): ...

    @property
    def state_age(self) -> float: ...


class RobotClock:
    """The robot's time (s on its clock) as its state stream tells it; see the module docstring."""

    lock_step = False  # the robot moves on while the executive computes

    def __init__(self, robot: StateClock) -> None:
        self.robot = robot
        self._wall0 = time.monotonic()
        self._t0 = self._estimate()
        self._last = self._t0

    def _estimate(self) -> float:
        """The newest stamp plus the wall time since it arrived (0 before the first state)."""
        st = self.robot.state
        return 0.0 if st is None else float(st.stamp) + self.robot.state_age

    def now(self) -> float:
        floor = self._t0 + MIN_RATE * (time.monotonic() - self._wall0)
        self._last = max(self._last, self._estimate(), floor)
        return self._last

    def sleep_until(self, t: float) -> None:
        """Wait until the robot's clock reads ``t``: on the wall clock for as long as that would take
        at the robot's normal pace, then in short steps while the robot is behind."""
        dt = t - self.now()
        if dt > 0:
            time.sleep(dt)
        while self.now() < t:
            time.sleep(min(POLL_S, max(t - self.now(), 0.0)))
