"""A kinematic test cell for tick-by-tick tests of the tree layer.

The stand-in robot's "joints" are the TCP pose itself (q[:3] position, q[3:7] quaternion), the
planner draws straight lines, and the block sticks to closed fingers. It is a test double of
the layers below the tree (motion, physics), never used outside tests.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from handloop.executive import geometry as g
from handloop.executive.context import Context, StepPlan
from handloop.executive.registry import NodeArgs
from handloop.executive.robot import JointTrajectory
from handloop.executive.scene import BlockSpec, ContainerSpec, Scene
from handloop.executive.segment import CartesianPath, GripperAction, Part
from handloop.executive.standin import KinematicRobot, StandInClock
from handloop.executive.world import Observation, WorldState

DOWN = g.transform(np.diag([1.0, -1.0, -1.0]))  # TCP z pointing down
HOME = g.transform(DOWN[:3, :3], [0.3, 0.0, 0.45])


def q_of(T: np.ndarray) -> np.ndarray:
    p, q = g.transform_to_pose(T)
    return np.concatenate([p, q])


def fk(q: np.ndarray) -> np.ndarray:
    return g.pose_to_transform(q[:3], q[3:7] / np.linalg.norm(q[3:7]))


@dataclass
class Literal:
    """A port value fixed in the tree (test stand-in for the XML layer's port values)."""

    value: object

    def get(self) -> object:
        return self.value

    def set(self, value: object) -> None:
        self.value = value


def line(name: str, T0: np.ndarray, T1: np.ndarray, n: int = 20, duration: float = 0.4) -> CartesianPath:
    p0, q0 = g.transform_to_pose(T0)
    p1, q1 = g.transform_to_pose(T1)
    if np.dot(q0, q1) < 0:
        q1 = -q1
    s = np.linspace(0, 1, n)[:, None]
    q = (1 - s) * q0 + s * q1
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return CartesianPath(name, np.linspace(0, duration, n), g.pose_to_transform((1 - s) * p0 + s * p1, q))


class LinePlanner:
    """Plans each path as the joint trajectory of the stand-in (joints = TCP pose)."""

    def __init__(self) -> None:
        self.calls: list[str] = []

    def plan_step(self, step, parts: list[Part], q_start, world, roles) -> StepPlan:
        self.calls.append(step)
        items: list = []
        q_from = np.asarray(q_start, float)
        for p in parts:
            if isinstance(p, GripperAction):
                items.append(p)
                continue
            q = np.array([q_of(T) for T in p.T])
            q[0] = q_from  # the path starts where the robot is (where the path before it ended)
            q_from = q[-1]
            dq = np.gradient(q, p.t, axis=0)
            items.append(JointTrajectory(p.t - p.t[0] + np.arange(len(p.t)) * 1e-9, q, dq, np.zeros_like(q), p.name))
        return StepPlan(items, plan_ms=0.1)


class GoalSegments:
    """Straight-line segments to per-step goals given in the step's frame."""

    def __init__(self, cell: "Cell") -> None:
        self.cell = cell
        self.goal_offset: dict[str, np.ndarray] = {}

    def parts(self, skill, step, frames, tcp_now) -> list[Part]:
        c = self.cell
        above = g.transform(DOWN[:3, :3], [0, 0, 0.18])
        at_block = g.transform(DOWN[:3, :3], [0, 0, c.source.floor_z + 0.02])
        goals = {
            "approach": ("source", at_block), "pickup": ("source", above), "move": ("sink", above),
            "placedown": ("sink", at_block), "leave": ("sink", above), "safemove": ("world", HOME),
            "pre_source": ("source", above), "post_source": ("source", above),
            "pre_sink": ("sink", above), "post_sink": ("sink", above),
        }
        frame, goal = goals[step]
        T_frame = {"source": frames.T_world_source, "sink": frames.T_world_sink, "world": np.eye(4)}[frame]
        goal = T_frame @ goal
        if step in self.goal_offset:
            goal = g.transform(goal[:3, :3], goal[:3, 3] + self.goal_offset[step])
        parts: list[Part] = []
        if step == "pickup":
            parts.append(GripperAction("pickup.grasp", "grasp", 0.04, 20.0))
        if step == "leave":
            parts.append(GripperAction("leave.release", "release", 0.08))
        parts.append(line(step, tcp_now, goal))
        return parts


@dataclass
class Cell:
    """Two containers, one block, the stand-in robot, and the context a tree runs in."""

    source_kind: str = "crate"
    sink_kind: str = "crate"
    slip: bool = False  # a grasp that closes on the block but does not hold it
    on_done: dict[str, Callable[["Cell"], None]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.source = ContainerSpec(f"{self.source_kind}_a", self.source_kind, (0.5, -0.25, 0.0))
        self.sink = ContainerSpec(f"{self.sink_kind}_b", self.sink_kind, (0.5, 0.25, 0.0))
        self.scene = Scene([self.source, self.sink], [BlockSpec("block_1", inside=self.source.id)])
        self.block_T = self.source.T_world @ self.scene.blocks[0].T_container(self.source)
        self.attached: np.ndarray | None = None
        self.lids = {c.id: 0.0 for c in (self.source, self.sink) if c.has_lid}
        self.robot = KinematicRobot(q_of(HOME), fk, grasp_stop=self._grasp_stop)
        self.clock = StandInClock(self.robot)
        self.world = WorldState(self.scene, self.robot.q)
        self.planner = LinePlanner()
        self.segments = GoalSegments(self)
        self.ctx = Context(self.world, self.robot, self.clock, self.observe, self.planner, self.segments)
        self._sent = 0

    def _grasp_stop(self) -> float | None:
        near = np.linalg.norm(self.block_T[:3, 3] - self.robot.tcp_pose()[:3, 3]) < 0.02
        return 0.04 if near else None

    def observe(self) -> Observation:
        T_tcp = self.robot.tcp_pose()
        w = self.robot.width
        if self.attached is None and not self.slip and w <= 0.0405 and self._grasp_stop() is not None:
            self.attached = g.inverse(T_tcp) @ self.block_T
        if self.attached is not None and w > 0.045:
            self.attached = None
        if self.attached is not None:
            self.block_T = T_tcp @ self.attached
        # Hooks that play the world's part at the end of a step's trajectory.
        if len(self.robot.sent) > self._sent and self.robot.status().arm.value == "succeeded":
            self._sent = len(self.robot.sent)
            hook = self.on_done.get(self.robot.sent[-1].name)
            if hook:
                hook(self)
        return Observation(self.clock.now(), self.robot.q, w, T_tcp, lid_angles=dict(self.lids),
                           blocks={"block_1": self.block_T}, finger_contacts={"block_1": 2 if self.attached is not None else 0})

    def args(self, name: str = "", **ports: object) -> NodeArgs:
        return NodeArgs(name, {k: Literal(v) for k, v in ports.items()}, [], self.ctx)
