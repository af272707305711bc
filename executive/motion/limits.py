"""The motion limits a plan keeps: a robot's published figures scaled by a margin.

The figures come from the robot model (:class:`executive.robot_model.RobotModel`; the Panda's
are Franka Emika's published table). A trajectory that exceeds any of them is rejected by the
robot's controller (on the Panda the "joint_motion_generator_*" reflexes), so the planner keeps
every trajectory below ``margin`` times the published limits.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from handloop.executive.robot_model import PANDA, RobotModel


def _arr(a: np.ndarray) -> np.ndarray:
    return np.array(a, dtype=float)


@dataclass(frozen=True)
class Limits:
    """Limits the planner must respect: published figures scaled by ``margin``.

    ``margin`` (0 < margin <= 1) scales velocity, acceleration and jerk, joint and Cartesian
    alike; ``position_margin`` (rad) keeps joint positions that far inside the position limits,
    so that tracking error near a limit does not trip the robot's position reflex.
    """

    margin: float = 0.6
    position_margin: float = 0.05
    q_min: np.ndarray = field(default_factory=lambda: _arr(PANDA.q_min))
    q_max: np.ndarray = field(default_factory=lambda: _arr(PANDA.q_max))
    dq_max_published: np.ndarray = field(default_factory=lambda: _arr(PANDA.dq_max))
    ddq_max_published: np.ndarray = field(default_factory=lambda: _arr(PANDA.ddq_max))
    dddq_max_published: np.ndarray = field(default_factory=lambda: _arr(PANDA.dddq_max))
    cart_v_published: float = PANDA.cartesian.v
    cart_a_published: float = PANDA.cartesian.a
    cart_j_published: float = PANDA.cartesian.j
    rot_v_published: float = PANDA.cartesian.rot_v

    @classmethod
    def of(cls, robot: RobotModel, margin: float = 0.6, position_margin: float = 0.05) -> "Limits":
        """The limits of ``robot`` (the defaults are the Panda's, :data:`~executive.robot_model.PANDA`)."""
        c = robot.cartesian
        return cls(margin, position_margin, _arr(robot.q_min), _arr(robot.q_max), _arr(robot.dq_max),
                   _arr(robot.ddq_max), _arr(robot.dddq_max), c.v, c.a, c.j, c.rot_v)

    @property
    def n_joints(self) -> int:
        return len(self.q_min)

    def __post_init__(self) -> None:
        if not 0.0 < self.margin <= 1.0:
            raise ValueError(f"Limits.margin must be in (0, 1], got {self.margin}")
        if self.position_margin < 0.0:
            raise ValueError(f"Limits.position_margin must be >= 0, got {self.position_margin}")

    @property
    def dq(self) -> np.ndarray:
        return self.margin * self.dq_max_published

    @property
    def ddq(self) -> np.ndarray:
        return self.margin * self.ddq_max_published

    @property
    def dddq(self) -> np.ndarray:
        return self.margin * self.dddq_max_published

    @property
    def cart_v(self) -> float:
        return self.margin * self.cart_v_published

    @property
    def cart_a(self) -> float:
        return self.margin * self.cart_a_published

    @property
    def rot_v(self) -> float:
        return self.margin * self.rot_v_published

    @property
    def q_lo(self) -> np.ndarray:
        """Lowest joint position a plan may use (position limit plus ``position_margin``)."""
        return self.q_min + self.position_margin

    @property
    def q_hi(self) -> np.ndarray:
        return self.q_max - self.position_margin
