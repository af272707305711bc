"""The watchdog on each part a step sends: how long the robot may take before the step gives up.

A step sends its parts (joint trajectories and gripper actions) one at a time and waits for the
robot's status of that very command (its :data:`~executive.robot.CommandId`). A robot that never
reports it done must not keep the step RUNNING forever, so each part gets a time limit from its
planned duration::

    limit = WATCHDOG_FACTOR * planned + WATCHDOG_MARGIN_S     (1.5 x planned + 1 s)

The planned duration of a trajectory is its own duration; that of a gripper action the time its
fingers need to travel at the hand's top speed (``RobotModel.gripper_speed``) from the width they
are at to the commanded width (a grasp closes towards zero until it meets the object, so the whole
current opening counts). The margin covers what a healthy robot adds on top: the sim settles a
trajectory's end for up to 0.5 s and needs 40 ms of still fingers to end a gripper command; a
real arm adds its controller's and the network's latency (tens of milliseconds). Past the limit
the step fails with "robot did not finish part X in T s" and stops the robot.
"""

from __future__ import annotations

from dataclasses import dataclass

from handloop.executive.robot import Action, CommandId, JointTrajectory, RobotStatus
from handloop.executive.robot_model import PANDA
from handloop.executive.segment import GripperAction

WATCHDOG_FACTOR = 1.5
"""How many times its planned duration a part may take."""

WATCHDOG_MARGIN_S = 1.0
"""s the robot may take on top of ``WATCHDOG_FACTOR`` times a part's planned duration."""


def planned_duration(part: JointTrajectory | GripperAction, gripper_width: float, gripper_speed: float = PANDA.gripper_speed) -> float:
    """How long ``part`` should take (s), with the fingers now ``gripper_width`` (m) apart and
    moving at ``gripper_speed`` (m/s of opening)."""
    if isinstance(part, JointTrajectory):
        return part.duration
    target = 0.0 if part.kind == "grasp" else part.width
    return abs(gripper_width - target) / gripper_speed


def time_limit(part: JointTrajectory | GripperAction, gripper_width: float, gripper_speed: float = PANDA.gripper_speed) -> float:
    """The watchdog's limit for ``part`` (s, from when it was sent)."""
    return WATCHDOG_FACTOR * planned_duration(part, gripper_width, gripper_speed) + WATCHDOG_MARGIN_S


@dataclass(frozen=True)
class SentPart:
    """One part in flight: the command id the robot gave it, when it was sent, its time limit."""

    name: str
    command: CommandId
    t_sent: float
    limit_s: float

    def state(self, status: RobotStatus) -> Action | None:
        """This command's state in ``status``; None while the status is about other commands."""
        return status.of(self.command)

    def overdue(self, now: float) -> bool:
        return now - self.t_sent > self.limit_s

    def overdue_message(self) -> str:
        return f"robot did not finish part {self.name} in {self.limit_s:.1f} s"
