"""The Franka Emika Panda's motion limits, and the margin handloop keeps below them.

Source: Franka Emika, FCI documentation, "Robot and interface specifications" (the limits table
for the Panda, https://frankaemika.github.io/docs/control_parameters.html). The joint position
limits there are the same numbers as the ``example-robot-data`` URDF. A trajectory that exceeds
any of these figures is rejected by the robot's controller ("joint_motion_generator_*" reflexes),
so the planner keeps every trajectory below ``margin`` times the published limits.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

# Published figures, one value per joint (rad, rad/s, rad/s^2, rad/s^3).
Q_MIN = np.array([-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973])
Q_MAX = np.array([2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973])
DQ_MAX = np.array([2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61])
DDQ_MAX = np.array([15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0])
DDDQ_MAX = np.array([7500.0, 3750.0, 5000.0, 6250.0, 7500.0, 10000.0, 10000.0])
# Cartesian limits of the flange: translation (m/s, m/s^2, m/s^3), rotation (rad/s, ...).
CART_V_MAX, CART_A_MAX, CART_J_MAX = 1.7, 13.0, 6500.0
ROT_V_MAX, ROT_A_MAX, ROT_J_MAX = 2.5, 25.0, 12500.0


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
    q_min: np.ndarray = field(default_factory=lambda: _arr(Q_MIN))
    q_max: np.ndarray = field(default_factory=lambda: _arr(Q_MAX))
    dq_max_published: np.ndarray = field(default_factory=lambda: _arr(DQ_MAX))
    ddq_max_published: np.ndarray = field(default_factory=lambda: _arr(DDQ_MAX))
    dddq_max_published: np.ndarray = field(default_factory=lambda: _arr(DDDQ_MAX))
    cart_v_published: float = CART_V_MAX
    cart_a_published: float = CART_A_MAX
    cart_j_published: float = CART_J_MAX
    rot_v_published: float = ROT_V_MAX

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
    def cart_j(self) -> float:
        return self.margin * self.cart_j_published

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

    def with_margin(self, margin: float) -> "Limits":
        return replace(self, margin=margin)
