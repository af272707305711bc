"""A kinematic robot stand-in: follows commanded trajectories exactly, over (manual) time.

It implements :class:`executive.robot.Robot` without physics, for tick-by-tick unit tests of
the tree layer and for dry runs of a tree. The TCP pose comes from an injected forward
kinematics function; a grasp closes until an injected ``grasp_stop`` says the fingers met an
object (or closes fully and fails, as a Franka gripper does on an empty grasp).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import Callable, ClassVar

import numpy as np

from handloop.executive.robot import Action, CommandId, JointTrajectory, RobotError, RobotStatus

GRIPPER_MAX = 0.08


class KinematicRobot:
    """A robot whose joints are exactly where the trajectory says."""

    def __init__(
        self,
        q0: np.ndarray,
        fk: Callable[[np.ndarray], np.ndarray],
        grasp_stop: Callable[[], float | None] = lambda: None,
        gripper_speed: float = 0.1,
    ) -> None:
        self.q = np.asarray(q0, float).copy()
        self.dq = np.zeros_like(self.q)
        self.fk = fk
        self.grasp_stop = grasp_stop
        self.gripper_speed = gripper_speed
        self.width = GRIPPER_MAX
        self.time = 0.0
        self._traj: JointTrajectory | None = None
        self._t_start = 0.0
        self._grip_target: float | None = None
        self._grip_grasp: tuple[float, float] | None = None  # (width, epsilon)
        self._status = RobotStatus()
        self._command_ids = itertools.count(1)
        self.sent: list[JointTrajectory] = []  # every trajectory ever accepted, for tests
        self.stops = 0

    # --- Robot interface -----------------------------------------------------------------
    def joint_positions(self) -> np.ndarray:
        return self.q.copy()

    def joint_velocities(self) -> np.ndarray:
        return self.dq.copy()

    def gripper_width(self) -> float:
        return self.width

    def tcp_pose(self) -> np.ndarray:
        return self.fk(self.q)

    def execute(self, trajectory: JointTrajectory) -> CommandId:
        if np.max(np.abs(trajectory.q[0] - self.q)) > 1e-3:
            raise RobotError(f"trajectory {trajectory.name!r} starts {np.max(np.abs(trajectory.q[0] - self.q)):.4f} rad away from the current joints")
        self._traj, self._t_start = trajectory, self.time
        self.sent.append(trajectory)
        self._status.arm, self._status.message = Action.RUNNING, ""
        self._status.arm_command = next(self._command_ids)
        return self._status.arm_command

    def gripper_move(self, width: float, speed: float = 0.1) -> CommandId:
        self._grip_target, self._grip_grasp = float(np.clip(width, 0.0, GRIPPER_MAX)), None
        return self._gripper_started()

    def gripper_grasp(self, width: float, force: float, epsilon: float = 0.01) -> CommandId:
        self._grip_target, self._grip_grasp = 0.0, (width, epsilon)
        return self._gripper_started()

    def _gripper_started(self) -> CommandId:
        self._status.gripper = Action.RUNNING
        self._status.gripper_command = next(self._command_ids)
        return self._status.gripper_command

    def stop(self) -> None:
        self.stops += 1
        if self._traj is not None:
            self._traj = None
            self.dq[:] = 0.0
            self._status.arm, self._status.message = Action.FAILED, "stopped"

    def status(self) -> RobotStatus:
        st = self._status
        return RobotStatus(st.arm, st.gripper, st.message, 0.0, st.arm_command, st.gripper_command)

    # --- time ------------------------------------------------------------------------------
    def advance(self, t: float) -> None:
        """Move everything to time ``t``."""
        dt = t - self.time
        self.time = t
        if self._traj is not None:
            self.q, self.dq = self._traj.sample(t - self._t_start)
            if t - self._t_start >= self._traj.duration:
                self._traj = None
                self._status.arm = Action.SUCCEEDED
        if self._grip_target is not None:
            step = self.gripper_speed * dt
            stop_at = self.grasp_stop() if self._grip_grasp else None
            target = max(self._grip_target, stop_at) if stop_at is not None else self._grip_target
            self.width += np.clip(target - self.width, -step, step)
            if abs(self.width - target) < 1e-9:
                self._grip_target = None
                if self._grip_grasp:
                    w, eps = self._grip_grasp
                    ok = abs(self.width - w) <= eps
                    self._status.gripper = Action.SUCCEEDED if ok else Action.FAILED
                    if not ok:
                        self._status.message = f"grasp closed to {self.width * 1000:.1f} mm, expected {w * 1000:.1f} mm"
                else:
                    self._status.gripper = Action.SUCCEEDED


@dataclass
class StandInClock:
    """Time that moves only when waited on; advances the stand-in robot as it goes."""

    robot: KinematicRobot
    dt: float = 0.001
    t: float = 0.0
    lock_step: ClassVar[bool] = True

    def now(self) -> float:
        return self.t

    def sleep_until(self, t: float) -> None:
        while self.t < t - 1e-12:
            self.t = min(t, self.t + self.dt)
            self.robot.advance(self.t)
