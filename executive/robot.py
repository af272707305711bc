"""The robot interface: the one small contract between the executive and any robot.

The MuJoCo sim (``sim.robot``), the zenoh bridge client and the kinematic stand-in used by unit
tests all implement :class:`Robot`, so the executive cannot tell them apart. Commands return at
once with a command id; progress is read with :meth:`Robot.status`, which the step nodes poll
once per tick and which names the command each state is about.

Time is the robot's: :class:`Clock` says what time it is and lets the tick loop wait. On a real
robot that is the wall clock; in the sim, waiting steps the physics (lock-step simulation).
"""

from __future__ import annotations

import enum
import time
from dataclasses import dataclass, field
from typing import ClassVar, Protocol

import numpy as np

from handloop.executive.robot_model import PANDA


class TrajectorySource(Protocol):
    """A joint motion that can be evaluated at any times (e.g. the planner's constant-jerk pieces)."""

    @property
    def duration(self) -> float: ...

    def evaluate(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Positions, velocities, accelerations (M, joints) at ``times`` (M,) from the start."""


def sample_times(duration: float, rate: float) -> np.ndarray:
    """0, 1/rate, 2/rate, ... and ``duration`` itself as the last sample."""
    dt = 1.0 / rate
    n = int(np.floor(duration / dt + 1e-6))
    t = np.arange(n + 1) * dt
    if duration - t[-1] > 1e-6:  # ends between two grid points: the last sample is the end
        t = np.append(t, duration)
    t[-1] = duration
    return t


class JointTrajectory:
    """A time-stamped joint trajectory: positions, velocities, accelerations at times ``t``.

    ``t`` starts at 0 (seconds from the start of execution) and is sampled at the planner's
    rate (1 kHz by default). ``name`` is the rule or part it realises, for messages and logs.

    Built either from arrays, or with :meth:`lazy` from a :class:`TrajectorySource` that is
    sampled only when ``t``, ``q``, ``dq`` or ``ddq`` is first read: planning then does not pay
    for the 1 kHz arrays, the robot interface does when it executes the trajectory.
    """

    def __init__(self, t: np.ndarray, q: np.ndarray, dq: np.ndarray, ddq: np.ndarray, name: str = "") -> None:
        self.name = name
        self._source: TrajectorySource | None = None
        self._rate = 0.0
        self._set(np.asarray(t, float), np.asarray(q, float), np.asarray(dq, float), np.asarray(ddq, float))

    @classmethod
    def lazy(cls, source: TrajectorySource, rate: float = 1000.0, name: str = "") -> "JointTrajectory":
        """A trajectory sampled from ``source`` at ``rate`` (Hz) on first use."""
        if not source.duration >= 0.0:
            raise ValueError(f"JointTrajectory.lazy: duration must be >= 0, got {source.duration}")
        self = cls.__new__(cls)
        self.name = name
        self._source, self._rate = source, float(rate)
        self._arrays = None
        self._duration = float(source.duration)
        return self

    def _set(self, t: np.ndarray, q: np.ndarray, dq: np.ndarray, ddq: np.ndarray) -> None:
        n = len(t)
        if q.ndim != 2 or q.shape[0] != n or q.shape[1] < 1:
            raise ValueError(f"JointTrajectory.q: expected shape ({n}, joints), got {q.shape}")
        for field_name, a in (("dq", dq), ("ddq", ddq)):
            if a.shape != q.shape:
                raise ValueError(f"JointTrajectory.{field_name}: expected shape {q.shape} (as q), got {a.shape}")
        if n < 1 or np.any(np.diff(t) <= 0):
            raise ValueError("JointTrajectory.t: needs at least one sample and strictly increasing times")
        self._arrays = (t, q, dq, ddq)
        self._duration = float(t[-1])

    def _samples(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        if self._arrays is None:
            assert self._source is not None
            t = sample_times(self._duration, self._rate)
            self._set(t, *self._source.evaluate(t))
        return self._arrays

    @property
    def sampled(self) -> bool:
        """Whether the 1 kHz arrays exist yet (False for a lazy trajectory not read so far)."""
        return self._arrays is not None

    @property
    def source(self) -> TrajectorySource | None:
        """What a lazy trajectory is sampled from (None for one built from arrays)."""
        return self._source

    @property
    def t(self) -> np.ndarray:  # (N,)
        return self._samples()[0]

    @property
    def q(self) -> np.ndarray:  # (N, joints)
        return self._samples()[1]

    @property
    def dq(self) -> np.ndarray:  # (N, joints)
        return self._samples()[2]

    @property
    def ddq(self) -> np.ndarray:  # (N, joints)
        return self._samples()[3]

    @property
    def duration(self) -> float:
        return self._duration

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Position and velocity at time ``t`` (linear interpolation, held after the end)."""
        ts, q, dq, _ = self._samples()
        if t >= ts[-1]:
            return q[-1].copy(), np.zeros(q.shape[1])
        i = int(np.searchsorted(ts, t, side="right")) - 1
        i = max(i, 0)
        a = (t - ts[i]) / (ts[i + 1] - ts[i])
        return (1 - a) * q[i] + a * q[i + 1], (1 - a) * dq[i] + a * dq[i + 1]

    def __repr__(self) -> str:
        state = "sampled" if self.sampled else "lazy"
        return f"JointTrajectory(name={self.name!r}, duration={self._duration:.3f} s, {state})"


CommandId = int
"""Names one command a robot received: unique over the robot's lifetime (arm and gripper share
one count), never 0. The robot hands it out when it accepts the command, and its status names the
command each state is about, so a step cannot mistake a previous command's status for its own
(the zenoh bridge carries the same id on the wire)."""

NO_COMMAND: CommandId = 0


class Action(enum.Enum):
    """State of the arm's or the gripper's current command."""

    IDLE = "idle"
    RUNNING = "running"
    SUCCEEDED = "succeeded"
    FAILED = "failed"


@dataclass
class RobotStatus:
    """What the robot reports each tick.

    ``arm`` is the state of arm command ``arm_command``, ``gripper`` that of gripper command
    ``gripper_command`` (:data:`NO_COMMAND` before the first one).
    """

    arm: Action = Action.IDLE
    gripper: Action = Action.IDLE
    message: str = ""  # why the last command failed, e.g. "tracking error 12 mm at joint 4"
    tracking_error: float = 0.0  # max joint error of the running trajectory (rad)
    arm_command: CommandId = NO_COMMAND
    gripper_command: CommandId = NO_COMMAND

    def of(self, command: CommandId) -> Action | None:
        """The state of ``command``, or None when this status is about other commands (a previous
        one still reported, or this one not yet taken up)."""
        if command == NO_COMMAND:
            return None
        if command == self.arm_command:
            return self.arm
        if command == self.gripper_command:
            return self.gripper
        return None


class Robot(Protocol):
    """Joint state in, time-stamped joint trajectories and gripper commands out."""

    def joint_positions(self) -> np.ndarray: ...

    def joint_velocities(self) -> np.ndarray: ...

    def gripper_width(self) -> float:
        """Distance between the fingers (m)."""

    def execute(self, trajectory: JointTrajectory) -> CommandId:
        """Start following ``trajectory``; its first sample must match the current state.

        Returns the id the status will name this command by; raises :class:`RobotError` when the
        command is refused (nothing moves then).
        """

    def gripper_move(self, width: float, speed: float = PANDA.gripper_speed) -> CommandId:
        """Open or close the fingers to ``width`` (m) without force control; returns the command id."""

    def gripper_grasp(self, width: float, force: float, epsilon: float = 0.01) -> CommandId:
        """Close on an object of ``width``; succeeds if the fingers stop within ``epsilon`` of it.

        Returns the command id.
        """

    def stop(self) -> None:
        """Decelerate the arm to rest now (halts, cancels); the running command fails."""

    def status(self) -> RobotStatus:
        """The latest state of the arm's and the gripper's commands, each naming its command id."""


class Clock(Protocol):
    """The robot's time. ``sleep_until`` blocks (wall clock) or advances the simulation.

    ``lock_step`` says which: True when time moves only while the tick loop waits (the sim, the
    kinematic stand-in), so work inside a tick costs no robot time; False on the wall clock, where
    the robot moves on while the executive computes (a run then plans in a worker,
    :func:`handloop.executive.plan_worker.plans_in_worker`).
    """

    lock_step: bool

    def now(self) -> float: ...

    def sleep_until(self, t: float) -> None: ...


@dataclass
class WallClock:
    """Real time, for real robots."""

    start: float = field(default_factory=time.monotonic)
    lock_step: ClassVar[bool] = False

    def now(self) -> float:
        return time.monotonic() - self.start

    def sleep_until(self, t: float) -> None:
        dt = t - self.now()
        if dt > 0:
            time.sleep(dt)


class RobotError(RuntimeError):
    """A robot rejected a command (e.g. a trajectory that does not start at the current state)."""
