"""The robot interface: the one small contract between the executive and any robot.

The MuJoCo sim (``sim.robot``), the zenoh bridge client and the kinematic stand-in used by unit
tests all implement :class:`Robot`, so the executive cannot tell them apart. Commands return at
once; progress is read with :meth:`Robot.status`, which the step nodes poll once per tick.

Time is the robot's: :class:`Clock` says what time it is and lets the tick loop wait. On a real
robot that is the wall clock; in the sim, waiting steps the physics (lock-step simulation).
"""

from __future__ import annotations

import enum
import time
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

N_JOINTS = 7


@dataclass
class JointTrajectory:
    """A time-stamped joint trajectory: positions, velocities, accelerations at times ``t``.

    ``t`` starts at 0 (seconds from the start of execution) and is sampled at the planner's
    rate (1 kHz by default). ``name`` is the rule or part it realises, for messages and logs.
    """

    t: np.ndarray  # (N,)
    q: np.ndarray  # (N, 7)
    dq: np.ndarray  # (N, 7)
    ddq: np.ndarray  # (N, 7)
    name: str = ""

    def __post_init__(self) -> None:
        n = len(self.t)
        for field_name in ("q", "dq", "ddq"):
            a = getattr(self, field_name)
            if a.shape != (n, N_JOINTS):
                raise ValueError(f"JointTrajectory.{field_name}: expected shape ({n}, {N_JOINTS}), got {a.shape}")
        if n < 1 or np.any(np.diff(self.t) <= 0):
            raise ValueError("JointTrajectory.t: needs at least one sample and strictly increasing times")

    @property
    def duration(self) -> float:
        return float(self.t[-1])

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Position and velocity at time ``t`` (linear interpolation, held after the end)."""
        if t >= self.t[-1]:
            return self.q[-1].copy(), np.zeros(N_JOINTS)
        i = int(np.searchsorted(self.t, t, side="right")) - 1
        i = max(i, 0)
        a = (t - self.t[i]) / (self.t[i + 1] - self.t[i])
        return (1 - a) * self.q[i] + a * self.q[i + 1], (1 - a) * self.dq[i] + a * self.dq[i + 1]


class Action(enum.Enum):
    """State of the arm's or the gripper's current command."""

    IDLE = "idle"
    RUNNING = "running"
    SUCCEEDED = "succeeded"
    FAILED = "failed"


@dataclass
class RobotStatus:
    """What the robot reports each tick."""

    arm: Action = Action.IDLE
    gripper: Action = Action.IDLE
    message: str = ""  # why the last command failed, e.g. "tracking error 12 mm at joint 4"
    tracking_error: float = 0.0  # max joint error of the running trajectory (rad)


class Robot(Protocol):
    """Joint state in, time-stamped joint trajectories and gripper commands out."""

    def joint_positions(self) -> np.ndarray: ...

    def joint_velocities(self) -> np.ndarray: ...

    def gripper_width(self) -> float:
        """Distance between the fingers (m)."""

    def execute(self, trajectory: JointTrajectory) -> None:
        """Start following ``trajectory``; its first sample must match the current state."""

    def gripper_move(self, width: float, speed: float = 0.1) -> None:
        """Open or close the fingers to ``width`` (m) without force control."""

    def gripper_grasp(self, width: float, force: float, epsilon: float = 0.01) -> None:
        """Close on an object of ``width``; succeeds if the fingers stop within ``epsilon`` of it."""

    def stop(self) -> None:
        """Decelerate the arm to rest now (halts, cancels); the running command fails."""

    def status(self) -> RobotStatus: ...


class Clock(Protocol):
    """The robot's time. ``sleep_until`` blocks (wall clock) or advances the simulation."""

    def now(self) -> float: ...

    def sleep_until(self, t: float) -> None: ...


@dataclass
class WallClock:
    """Real time, for real robots."""

    start: float = field(default_factory=time.monotonic)

    def now(self) -> float:
        return time.monotonic() - self.start

    def sleep_until(self, t: float) -> None:
        dt = t - self.now()
        if dt > 0:
            time.sleep(dt)


class RobotError(RuntimeError):
    """A robot rejected a command (e.g. a trajectory that does not start at the current state)."""
