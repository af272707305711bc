"""The paper's unsegmented baseline (section 4.4), run through the same executive and trees.

The baseline is one position DMP and one quaternion DMP over the whole demonstrated task in the
world frame, with the gripper events at their phase times; ``skills.learn`` fits it next to the
segmented skill and stores it as a skill of variant ``unsegmented`` (single rule ``task``).
:class:`UnsegmentedProvider` answers the 5+5 step nodes with slices of that one rollout, so a
comparison runs the same trees, checks and planner as the segmented skill. Semantics:
docs/skills.md.
"""

from __future__ import annotations

from typing import Iterable

import numpy as np

from handloop.executive.geometry import pose_to_transform, quat_angle, quat_conj, quat_exp, quat_log, quat_mul, transform_to_pose
from handloop.executive.rules import STEP_FRAME
from handloop.executive.segment import CartesianPath, Frames, GripperAction, NoSegment, Part

from .demonstration import GripperEvent
from .library import SkillLibrary
from .reproduce import DT_DEFAULT, SkillResolver, check_pose, frame_pose
from .rules import TASK_STEP, MotionPrimitive, Skill


class UnsegmentedProvider:
    """The paper's baseline through the same executive: one DMP pair over the whole task.

    The first step of the task (and any step the robot is not already placed for) rolls the
    whole-task primitive out once with the current frames: its start position is shifted by how
    far the frame of the task's first rule moved (the source for crate and shelf tasks, whose
    first rule is approach), its goal position by how far the sink moved; turns of source and
    sink are ignored;
    orientation is never adapted (the baseline cannot rotate). Each step then executes its slice
    of that one rollout, cut at the demonstration's rule times, with the gripper actions at their
    phase times. When the robot is not at a slice's start, a straight ``<step>.lead_in`` path
    (minimum-jerk timing) brings it there first.
    """

    LEAD_IN_SPEED = 0.1  # m/s
    LEAD_IN_TURN = 0.5  # rad/s
    AT_START_MM = 2.0
    AT_START_DEG = 1.0

    def __init__(self, library: SkillLibrary | None = None, skills: Iterable[Skill] = (), dt: float = DT_DEFAULT) -> None:
        self._skills = SkillResolver(library, skills)
        self.dt = float(dt)
        self._plans: dict[str, tuple[np.ndarray, np.ndarray]] = {}

    def skill(self, ref: str) -> Skill:
        return self._skills.get(ref, "unsegmented")

    def plan(self, sk: Skill, frames: Frames) -> tuple[np.ndarray, np.ndarray]:
        """The whole-task rollout ``(t, T_world_tcp)`` for the current frames."""
        motion: MotionPrimitive = sk.rules[0].motions[0]
        first = STEP_FRAME.get(sk.timeline[0].step, "source")
        taught = {"source": sk.T_world_source, "sink": sk.T_world_sink, "world": np.eye(4)}
        start = sk.start_pose.copy()
        goal = sk.goal_pose.copy()
        # Positions only: the baseline sees where source and sink are, not how they are turned.
        start[:3, 3] += frame_pose(first, frames)[:3, 3] - taught[first][:3, 3]
        goal[:3, 3] += frame_pose("sink", frames)[:3, 3] - sk.T_world_sink[:3, 3]
        return motion.rollout(start=start, goal=goal, dt=self.dt, orientation=False)

    def parts(self, skill: str, step: str, frames: Frames, tcp_now: np.ndarray) -> list[Part]:
        sk = self._skills.get(skill, "unsegmented")
        if sk.rules[0].step != TASK_STEP:
            raise NoSegment(f"{sk.describe()} is not an unsegmented skill")
        entry = next((s for s in sk.timeline if s.step == step), None)
        if entry is None:
            raise NoSegment(f"{sk.describe()} has no rule {step!r} (its rules: {', '.join(s.step for s in sk.timeline)})")
        tcp_now = check_pose(tcp_now, "tcp_now")
        ref = f"{sk.id}:{sk.key}"
        if step == sk.timeline[0].step or ref not in self._plans:
            self._plans[ref] = self.plan(sk, frames)
        t, T = self._plans[ref]
        dt = float(t[1] - t[0])
        a = int(np.clip(round(entry.t_start / dt), 0, len(t) - 1))
        b = int(np.clip(round(entry.t_end / dt), a, len(t) - 1))
        pieces: list[tuple[int, int] | GripperEvent] = []
        cursor = a
        for e in sorted(entry.events, key=lambda e: e.t):
            i = int(np.clip(round(e.t / dt), a, b))
            if i - cursor >= 1:
                pieces.append((cursor, i))
            pieces.append(e)
            cursor = i
        if b - cursor >= 1:
            pieces.append((cursor, b))
        if not any(isinstance(p, tuple) for p in pieces):  # a step shorter than one sample
            pieces.append((min(cursor, len(t) - 2), min(cursor, len(t) - 2) + 1))
        names = [step] if len(pieces) == 1 else [f"{step}.{k + 1}" for k in range(len(pieces))]
        out: list[Part] = []
        lead = self._lead_in(f"{step}.lead_in", tcp_now, T[a])
        if lead is not None:
            out.append(lead)
        for name, piece in zip(names, pieces):
            if isinstance(piece, GripperEvent):
                out.append(GripperAction(name, piece.kind, piece.width, piece.force))
            else:
                i, j = piece
                out.append(CartesianPath(name, t[i : j + 1] - t[i], T[i : j + 1]))
        return out

    def _lead_in(self, name: str, T0: np.ndarray, T1: np.ndarray) -> CartesianPath | None:
        """A straight path with minimum-jerk timing from ``T0`` to ``T1``, if they differ."""
        p0, q0 = transform_to_pose(T0)
        p1, q1 = transform_to_pose(T1)
        dist = float(np.linalg.norm(p1 - p0))
        turn = float(quat_angle(q0, q1))
        if dist * 1000.0 <= self.AT_START_MM and np.degrees(turn) <= self.AT_START_DEG:
            return None
        duration = max(1.0, dist / self.LEAD_IN_SPEED, turn / self.LEAD_IN_TURN)
        t = np.linspace(0.0, duration, max(2, int(round(duration / self.dt)) + 1))
        x = t / duration
        s = (10 * x**3 - 15 * x**4 + 6 * x**5)[:, None]
        rel = quat_log(quat_mul(quat_conj(q0), q1))
        q = quat_mul(q0, quat_exp(s * rel))
        return CartesianPath(name, t, pose_to_transform(p0 + s * (p1 - p0), q))
