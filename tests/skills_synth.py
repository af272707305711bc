"""Synthetic demonstrations for the skills tests (a stand-in for the sim's scripted teacher).

A demonstration is a chain of legs: smooth TCP motions (Bezier paths with minimum-jerk timing,
or a lid's arc about its hinge) separated by pauses, with the teacher's marks at the rule starts
and gripper events during the pauses. Options add hand tremor and uneven speed. The true rule
start times are returned in ``metadata["true_starts"]``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from handloop.executive.geometry import (
    continuous_quats, matrix_to_quat, planar, quat_conj, quat_exp, quat_log, quat_mul, quat_to_matrix,
    rot_z,
)
from handloop.skills.demonstration import Demonstration, GripperEvent, SegmentMark, TaskDescription

R_DOWN = np.diag([1.0, -1.0, -1.0])  # gripper z pointing down
HOME = np.array([0.35, 0.0, 0.45])
OPEN = 0.08
BLOCK = 0.04


def rot_y(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


Path = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]  # s (M,) in [0, 1] -> p (M, 3), R (M, 3, 3)


@dataclass
class Leg:
    path: Path
    duration: float
    pause: float = 0.4
    mark: str | None = None  # rule that starts with this leg
    event: tuple[str, float, float] | None = None  # (kind, width, force) during the pause after
    start_rule_after_event: str | None = None  # rule that starts at the event (pickup, leave)


def min_jerk(s: np.ndarray | float) -> np.ndarray | float:
    return 10 * s**3 - 15 * s**4 + 6 * s**5


def bezier(points: list[np.ndarray], R0: np.ndarray, R1: np.ndarray) -> Path:
    q0, q1 = matrix_to_quat(R0), matrix_to_quat(R1)
    if np.dot(q0, q1) < 0:
        q1 = -q1
    rel = quat_log(quat_mul(quat_conj(q0), q1))
    P = np.array(points)

    def f(s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        s = np.atleast_1d(s)[:, None, None]
        pts = np.broadcast_to(P, (s.shape[0],) + P.shape)
        while pts.shape[1] > 1:  # de Casteljau
            pts = (1 - s) * pts[:, :-1] + s * pts[:, 1:]
        return pts[:, 0], quat_to_matrix(quat_mul(q0, quat_exp(s[:, 0] * rel)))

    return f


def hinge_arc(T_box: np.ndarray, handle: np.ndarray, hinge: np.ndarray, a0: float, a1: float) -> Path:
    """The TCP holding a lid handle while the lid turns about its hinge (box y axis)."""

    def f(s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        R = np.stack([rot_y(-(a0 + (a1 - a0) * x)) for x in np.atleast_1d(s)])
        p_box = hinge + R @ (handle - hinge)
        return p_box @ T_box[:3, :3].T + T_box[:3, 3], T_box[:3, :3] @ R @ R_DOWN

    return f


@dataclass
class _Scene:
    T_source: np.ndarray
    T_sink: np.ndarray
    source_kind: str
    legs: list[Leg] = field(default_factory=list)
    p: np.ndarray = field(default_factory=lambda: HOME.copy())
    R: np.ndarray = field(default_factory=lambda: R_DOWN.copy())

    def world(self, T: np.ndarray, p_local: np.ndarray) -> np.ndarray:
        return T[:3, :3] @ p_local + T[:3, 3]

    def down(self, T: np.ndarray) -> np.ndarray:
        return T[:3, :3] @ R_DOWN

    def go(self, via_local: list[np.ndarray], T: np.ndarray | None, end: np.ndarray, R1: np.ndarray,
           duration: float, **kw: object) -> None:
        pts = [self.p] + [self.world(T, v) if T is not None else v for v in via_local] + [end]
        self.legs.append(Leg(bezier(pts, self.R, R1), duration, **kw))  # type: ignore[arg-type]
        self.p, self.R = end, R1

    def to(self, T: np.ndarray, local: np.ndarray, via: list[np.ndarray], duration: float, **kw: object) -> None:
        self.go(via, T, self.world(T, local), self.down(T), duration, **kw)

    def lid(self, T: np.ndarray, opening: bool, mark: str) -> None:
        """Reach the handle, grasp, turn the lid about its hinge, release, retreat."""
        hinge = np.array([-0.10, 0.0, 0.15])
        handle = np.array([0.08, 0.0, 0.17])
        a0, a1 = (0.0, 1.4) if opening else (1.4, 0.0)
        start_p, start_R = (v[0] for v in hinge_arc(T, handle, hinge, a0, a1)(np.zeros(1)))
        above = (start_p - T[:3, 3]) @ T[:3, :3] + np.array([0, 0, 0.12])
        self.go([above + [0, 0, 0.1]], T, start_p, start_R, 2.2, pause=0.6, mark=mark,
                event=("grasp", 0.02, 30.0))
        arc = hinge_arc(T, handle, hinge, a0, a1)
        self.legs.append(Leg(arc, 2.0, pause=0.6, event=("release", OPEN, 0.0)))
        self.p, self.R = (v[0] for v in arc(np.ones(1)))
        retreat = self.p + T[:3, :3] @ np.array([0, 0, 0.10])
        self.go([], None, retreat, self.R, 1.0, pause=0.5)


def _plan(kind: str, T_source: np.ndarray, T_sink: np.ndarray) -> _Scene:
    source_kind = {"crate_to_crate": "crate", "shelf_to_crate": "shelf", "box_to_box": "box"}[kind]
    sc = _Scene(T_source, T_sink, source_kind)
    if kind == "box_to_box":
        sc.lid(T_sink, True, "pre_sink")
        sc.lid(T_source, True, "pre_source")
    grasp = np.array([0.0, 0.0, 0.03])
    if kind == "shelf_to_crate":
        front = np.array([-0.20, 0.0, 0.05])
        sc.to(T_source, grasp, [front + [0, 0, 0.15], front], 3.0, pause=0.6, mark="approach",
              event=("grasp", BLOCK, 20.0), start_rule_after_event="pickup")
        sc.to(T_source, front + [0.0, 0, 0.05], [grasp + [0, 0, 0.02], front + [0.05, 0, 0.02]], 2.0, pause=0.5)
        lift_end = front + [0.0, 0, 0.05]
    else:
        sc.to(T_source, grasp, [grasp + [0, 0, 0.30]], 3.0, pause=0.6, mark="approach",
              event=("grasp", BLOCK, 20.0), start_rule_after_event="pickup")
        lift_end = grasp + [0, 0, 0.22]
        sc.to(T_source, lift_end, [], 1.5, pause=0.5)
    above_sink = np.array([0.0, 0.0, 0.25])
    mid = 0.5 * (sc.p + sc.world(T_sink, above_sink)) + [0, 0, 0.12]
    sc.go([mid], None, sc.world(T_sink, above_sink), sc.down(T_sink), 3.0, pause=0.5, mark="move")
    sc.to(T_sink, np.array([0.0, 0.0, 0.05]), [], 1.8, pause=0.6, mark="placedown",
          event=("release", OPEN, 0.0), start_rule_after_event="leave")
    sc.to(T_sink, above_sink, [], 1.4, pause=0.5)
    if kind == "box_to_box":
        sc.lid(T_sink, False, "post_sink")
        sc.lid(T_source, False, "post_source")
    sc.go([0.5 * (sc.p + HOME) + [0, 0, 0.10]], None, HOME.copy(), R_DOWN.copy(), 2.5, pause=0.8, mark="safemove")
    return sc


def make_demo(kind: str = "crate_to_crate", T_source: np.ndarray | None = None,
              T_sink: np.ndarray | None = None, rate: float = 100.0, tremor_mm: float = 0.0,
              uneven: float = 0.0, marks: bool = True, mark_delay: float = 0.05, seed: int = 0,
              tremor_hz: tuple[float, float] = (7.0, 11.0)) -> Demonstration:
    """A demonstration of ``kind`` at the given container poses (defaults: the teaching layout).

    ``tremor_mm`` adds a hand tremor (``tremor_hz``, default 7-11 Hz) of that amplitude; ``uneven`` (0..0.4) warps each
    leg's timing so the speed profile is lopsided; ``mark_delay`` is how long before a motion's
    onset the teacher presses the rule's button.
    """
    rng = np.random.default_rng(seed)
    T_source = planar(0.55, -0.25, 0.0) if T_source is None else T_source
    T_sink = planar(0.55, 0.25, 0.0) if T_sink is None else T_sink
    sc = _plan(kind, T_source, T_sink)
    lead = 0.6
    times: list[float] = [0.0]
    poses: list[tuple[np.ndarray, np.ndarray]] = [(HOME.copy(), R_DOWN.copy())]
    events: list[GripperEvent] = []
    mark_list: list[SegmentMark] = []
    true_starts: dict[str, float] = {}
    t = lead
    segments: list[tuple[float, float, Path, float]] = []  # (t0, t1, path, warp)
    for leg in sc.legs:
        if leg.mark:
            true_starts[leg.mark] = t
            mark_list.append(SegmentMark(max(0.0, t - mark_delay), leg.mark))
        warp = uneven * rng.uniform(-1, 1)
        segments.append((t, t + leg.duration, leg.path, warp))
        t += leg.duration
        if leg.event:
            kind_e, width, force = leg.event
            te = t + 0.5 * leg.pause
            events.append(GripperEvent(te, kind_e, width, force))  # type: ignore[arg-type]
            if leg.start_rule_after_event:
                true_starts[leg.start_rule_after_event] = te
        t += leg.pause
    total = t + 0.5
    ts = np.arange(0.0, total, 1.0 / rate)
    P = np.empty((len(ts), 3))
    R = np.empty((len(ts), 3, 3))
    P[:], R[:] = HOME, R_DOWN
    for k, (t0, t1, path, warp) in enumerate(segments):
        during = (ts >= t0) & (ts <= t1)
        s = (ts[during] - t0) / (t1 - t0)
        s = s + warp * s * (1 - s)  # lopsided but monotone for |warp| < 1
        P[during], R[during] = path(min_jerk(s))
        until = segments[k + 1][0] if k + 1 < len(segments) else np.inf
        after = (ts > t1) & (ts < until)  # the pause: hold the leg's end pose
        end_p, end_R = path(np.ones(1))
        P[after], R[after] = end_p[0], end_R[0]
    Q = matrix_to_quat(R)
    if tremor_mm > 0:
        for _ in range(3):
            f = rng.uniform(*tremor_hz)
            P += tremor_mm / 1000.0 / np.sqrt(3) * np.sin(2 * np.pi * f * ts[:, None] + rng.uniform(0, 6.3, 3))
    Q = continuous_quats(Q)  # matrix_to_quat keeps w >= 0, which flips sign near w = 0
    width = np.full(len(ts), OPEN)
    for e in events:
        width[ts >= e.t] = e.width if e.kind == "grasp" else OPEN
    joints = np.zeros((len(ts), 7)) + np.linspace(0, 1, len(ts))[:, None] * 0.1
    task = TaskDescription(kind, "block_1", (BLOCK, BLOCK, BLOCK), "src_1", sc.source_kind, "snk_1",
                           "box" if kind == "box_to_box" else "crate")
    return Demonstration(
        task=task, t=ts, position=P, quaternion=Q, joints=joints, gripper_width=width,
        gripper_command=width.copy(), T_world_source=T_source, T_world_sink=T_sink, events=events,
        marks=mark_list if marks else [],
        metadata={"recorded_by": "tests/skills_synth.py", "true_starts": true_starts},
    )


def rotated(T: np.ndarray, yaw: float) -> np.ndarray:
    """``T`` turned by ``yaw`` about its own z axis (the paper's rotated configurations)."""
    out = T.copy()
    out[:3, :3] = rot_z(yaw) @ T[:3, :3]
    return out
