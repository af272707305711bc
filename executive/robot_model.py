"""The robot model: one description of the arm and its gripper that every layer is given.

Kinematics (:mod:`executive.motion.kinematics`), the collision check, the planner's limits, the
world state and the demonstration recorder all take a :class:`RobotModel` instead of knowing
an arm by name, so a second robot is one new entry here (its URDF must provide the frames the
entry names). :data:`PANDA` is the Franka Emika Panda every command uses today.

Numbers only: nothing here loads the URDF (kinematics does), so the world state and the
recorder can hold a model without pinocchio.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


class RobotModelError(ValueError):
    """A robot model whose parts do not fit together; the message names the field."""


@dataclass(frozen=True)
class CartesianLimits:
    """Published limits of the flange: translation (m/s, m/s^2, m/s^3) and rotation (rad/s)."""

    v: float
    a: float
    j: float
    rot_v: float


@dataclass(frozen=True, eq=False)
class RobotModel:
    """An arm with a parallel gripper: where its description is, what its parts are called,
    and the figures the planner and the world state need.

    ``urdf`` is a path inside example-robot-data's ``share/example-robot-data`` folder, or an
    absolute path. Joint limits are the manufacturer's published figures (the planner keeps a
    margin below them, :class:`executive.motion.limits.Limits`). ``reach`` is the radius (m) of
    the sphere around ``shoulder`` (a point in the base frame) within which the TCP can work:
    containers beyond it are refused (:mod:`executive.placement`).
    """

    name: str
    urdf: str
    arm_joints: tuple[str, ...]
    finger_joints: tuple[str, ...]
    tcp_frame: str
    finger_links: tuple[str, ...]
    hand_links: tuple[str, ...]  # gripper bodies that are not fingers
    base_link: str  # stands on the table: its contact with the table is never a collision
    home: np.ndarray
    gripper_range: tuple[float, float]  # m: finger opening fully closed, fully open
    gripper_speed: float  # m/s of finger opening: the hand's top speed (moves default to it)
    q_min: np.ndarray
    q_max: np.ndarray
    dq_max: np.ndarray
    ddq_max: np.ndarray
    dddq_max: np.ndarray
    cartesian: CartesianLimits
    reach: float
    shoulder: tuple[float, float, float]

    def __post_init__(self) -> None:
        n = len(self.arm_joints)
        if n < 1:
            raise RobotModelError(f"robot {self.name}: arm_joints is empty")
        for name in ("home", "q_min", "q_max", "dq_max", "ddq_max", "dddq_max"):
            a = np.array(getattr(self, name), dtype=float)
            if a.shape != (n,) or not np.all(np.isfinite(a)):
                raise RobotModelError(f"robot {self.name}: {name} must be {n} finite numbers, got {a.tolist()}")
            a.setflags(write=False)
            object.__setattr__(self, name, a)
        if np.any(self.q_min >= self.q_max):
            raise RobotModelError(f"robot {self.name}: q_min must lie below q_max for every joint")
        if np.any(self.home < self.q_min) or np.any(self.home > self.q_max):
            j = int(np.argmax((self.home < self.q_min) | (self.home > self.q_max)))
            raise RobotModelError(f"robot {self.name}: home puts {self.arm_joints[j]} at {self.home[j]} rad, outside its limits")
        lo, hi = self.gripper_range
        if not 0.0 <= lo < hi:
            raise RobotModelError(f"robot {self.name}: gripper_range must be 0 <= closed < open, got {self.gripper_range}")
        if not self.gripper_speed > 0.0:
            raise RobotModelError(f"robot {self.name}: gripper_speed must be > 0 m/s, got {self.gripper_speed}")
        if not self.reach > 0.0:
            raise RobotModelError(f"robot {self.name}: reach must be > 0, got {self.reach}")

    @property
    def n_joints(self) -> int:
        return len(self.arm_joints)

    @property
    def max_opening(self) -> float:
        """Finger opening (m) with the gripper fully open."""
        return float(self.gripper_range[1])

    @property
    def gripper_bodies(self) -> tuple[str, ...]:
        """Hand and fingers: the bodies a step may let touch what it grasps or opens."""
        return self.hand_links + self.finger_links

    def clip_opening(self, opening: float) -> float:
        """``opening`` limited to what the gripper can do."""
        return float(np.clip(opening, *self.gripper_range))


PANDA = RobotModel(
    name="panda",
    urdf="robots/panda_description/urdf/panda.urdf",
    arm_joints=tuple(f"panda_joint{i}" for i in range(1, 8)),
    finger_joints=("panda_finger_joint1", "panda_finger_joint2"),
    # 0.1034 m along the hand's z axis from the hand frame: the centre of the fingertip pads.
    tcp_frame="panda_hand_tcp",
    finger_links=("panda_leftfinger", "panda_rightfinger"),
    hand_links=("panda_hand",),
    base_link="panda_link0",
    # Elbow up, TCP pointing down about 0.3 m in front of the base: the IK's nullspace pulls
    # towards it, and the sim starts there.
    home=np.array([0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]),
    gripper_range=(0.0, 0.08),  # both finger joints between 0 and their 0.04 m upper limit
    gripper_speed=0.1,  # the Franka Hand's 50 mm/s per finger
    # Franka Emika, FCI documentation, "Robot and interface specifications"
    # (https://frankaemika.github.io/docs/control_parameters.html); the position limits are also
    # the example-robot-data URDF's.
    q_min=np.array([-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973]),
    q_max=np.array([2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973]),
    dq_max=np.array([2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61]),
    ddq_max=np.array([15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0]),
    dddq_max=np.array([7500.0, 3750.0, 5000.0, 6250.0, 7500.0, 10000.0, 10000.0]),
    cartesian=CartesianLimits(v=1.7, a=13.0, j=6500.0, rot_v=2.5),
    reach=0.855,  # the datasheet's maximum reach, measured from the shoulder (joint 2's axis)
    shoulder=(0.0, 0.0, 0.333),
)
