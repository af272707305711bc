"""From a demonstration to a skill: segment into rules, express each in its frame, fit DMPs.

``learn(demo)`` returns the segmented skill of the 5+5 steps and the unsegmented baseline (one DMP
pair over the whole task in the world frame, paper 4.4), both ready for the skill library.
"""

from __future__ import annotations

import hashlib
import math
import os
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from handloop.executive.geometry import inverse, pose_to_transform, quat_angle, quat_conj, quat_mul, transform_to_pose

from .demonstration import Demonstration, GripperEvent
from .dmp import PositionDMP, QuaternionDMP
from .rules import TASK_STEP, MotionPrimitive, Part, Provenance, LearnedSegment, Skill, TaughtPose, TimelineStep
from .segmentation import RuleSpan, Segmentation, SegmentationError, segment
from .shape import smooth_motion

BASIS_PER_SECOND = 12.0
"""Kernels per second of motion to start with: features of ~0.15 s (a human's quickest turns)."""

MAX_BASIS = 800
TOLERANCE_MM = 1.0
TOLERANCE_DEG = 0.5
FIT_METHOD = "trajectory"
"""Human recordings carry hand tremor; the trajectory fit takes no derivatives of it and builds the
start at rest into the fit (skills.dmp.FIT_METHODS)."""

REFINEMENTS = 3
"""How often the kernel count may be doubled while a motion's reproduction misses the tolerance
(measured against the motion's shape, :mod:`skills.shape`: quick stops deserve kernels, tremor
has been filtered out before)."""

USEFUL_GAIN = 0.7
"""A doubling is kept only if it cuts the error to this fraction or less."""


@dataclass
class LearnResult:
    """What one demonstration taught: the skill, its baseline, and how it was cut."""

    skill: Skill
    baseline: Skill
    segmentation: Segmentation


def _reproduce(m_pos: PositionDMP, m_ori: QuaternionDMP, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The primitives rolled out with their own start, goal and duration, at the times ``t``."""
    step = np.diff(t)
    uniform = float(step.max() - step.min()) <= 1e-6 * float(step.mean())
    dt = float(step.mean()) if uniform else float(step.min()) / 2.0
    tr, pr = m_pos.rollout(dt=dt)
    _, qr = m_ori.rollout(dt=dt)
    if not (uniform and len(tr) == len(t)):
        pr = np.stack([np.interp(t, tr, pr[:, k]) for k in range(3)], axis=1)
        qr = np.stack([np.interp(t, tr, qr[:, k]) for k in range(4)], axis=1)
        qr /= np.linalg.norm(qr, axis=1, keepdims=True)
    return pr, qr


def _errors(pr: np.ndarray, qr: np.ndarray, p: np.ndarray, q: np.ndarray) -> tuple[float, float]:
    """Largest position (mm) and angle (deg) deviation."""
    return float(np.linalg.norm(pr - p, axis=1).max() * 1000.0), float(np.degrees(quat_angle(qr, q)).max())


def fit_motion(name: str, t: np.ndarray, p: np.ndarray, q: np.ndarray) -> MotionPrimitive:
    """Fit a position and a quaternion DMP to one sub-segment (times from 0, poses in its frame).

    What is fitted is the motion's shape, :func:`skills.shape.smooth_motion` of the samples
    (low-passed at :data:`skills.shape.CUTOFF_HZ`): the tremor above the cut-off is not learned.
    The kernel count starts at :data:`BASIS_PER_SECOND` and is doubled (at most
    :data:`REFINEMENTS` times) while the reproduction misses the shape by more than
    :data:`TOLERANCE_MM` / :data:`TOLERANCE_DEG` and doubling still helps (a quick stop of the
    teacher's hand). The recorded errors are against the shape.
    """
    p, q = smooth_motion(t, p, q)
    duration = float(t[-1] - t[0])
    limit = min(MAX_BASIS, max(8, len(t) // 2))
    n = int(min(limit, max(8, math.ceil(duration * BASIS_PER_SECOND) + 3)))
    best: MotionPrimitive | None = None
    for _ in range(REFINEMENTS + 1):
        pos = PositionDMP.fit(t, p, n_basis=n, method=FIT_METHOD)
        ori = QuaternionDMP.fit(t, q, n_basis=n, method=FIT_METHOD)
        err_mm, err_deg = _errors(*_reproduce(pos, ori, t), p, q)
        motion = MotionPrimitive(name, pos, ori, len(t), err_mm, err_deg)
        miss = max(err_mm / TOLERANCE_MM, err_deg / TOLERANCE_DEG)
        if best is not None and miss > USEFUL_GAIN * max(best.error_mm / TOLERANCE_MM, best.error_deg / TOLERANCE_DEG):
            break  # twice the kernels, hardly better: what is left is noise
        best = motion
        if miss <= 1.0 or 2 * n > limit:
            break
        n *= 2
    assert best is not None
    return best


def _in_frame(T_world_frame: np.ndarray, p: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Positions and quaternions of the TCP expressed in a frame: ``inv(T_world_frame) @ T_world_tcp``."""
    T = inverse(T_world_frame)
    q_frame = quat_mul(quat_conj(transform_to_pose(T_world_frame)[1]), q)
    return p @ T[:3, :3].T + T[:3, 3], q_frame


def _frame_pose(demo: Demonstration, frame: str) -> np.ndarray:
    return {"source": demo.T_world_source, "sink": demo.T_world_sink}.get(frame, np.eye(4))


def _rule(demo: Demonstration, span: RuleSpan, t0: float) -> LearnedSegment:
    p, q = _in_frame(_frame_pose(demo, span.frame), demo.position, demo.quaternion)
    pieces = span.pieces()
    names = [span.step] if len(pieces) == 1 else [f"{span.step}.{i + 1}" for i in range(len(pieces))]
    parts: list[Part] = []
    for name, piece in zip(names, pieces):
        if isinstance(piece, GripperEvent):
            parts.append(GripperEvent(piece.t - t0, piece.kind, piece.width, piece.force))
        else:
            a, b = piece
            sl = slice(a, b + 1)
            parts.append(fit_motion(name, demo.t[sl] - demo.t[a], p[sl], q[sl]))
    return LearnedSegment(span.step, span.frame, parts, float(demo.t[span.start] - t0), float(demo.t[span.end] - t0))


def _timeline(rules: list[LearnedSegment]) -> list[TimelineStep]:
    return [
        TimelineStep(r.step, r.t_start, r.t_end, tuple(p for p in r.parts if isinstance(p, GripperEvent)))
        for r in rules
    ]


def learn(demo: Demonstration, *, auto_segment: bool = False, demo_path: str = "",
          demo_sha256: str = "") -> LearnResult:
    """Segment ``demo``, fit every rule's motions in its frame, and build both skill variants."""
    seg = segment(demo, auto=auto_segment)
    first, last = seg.rules[0].start, seg.rules[-1].end
    t0 = float(demo.t[first])
    rules = [_rule(demo, span, t0) for span in seg.rules]
    timeline = _timeline(rules)
    tcp = pose_to_transform(demo.position[[first, last]], demo.quaternion[[first, last]])
    provenance = Provenance(demo_path, demo_sha256, datetime.now(timezone.utc).isoformat(timespec="seconds"), seg.method)
    taught = None if demo.object_poses is None else TaughtPose.of(demo.object_poses, demo.T_world_source, demo.T_world_sink)
    common = dict(task=demo.task, T_world_source=demo.T_world_source.copy(), T_world_sink=demo.T_world_sink.copy(),
                  start_pose=tcp[0], goal_pose=tcp[1], timeline=timeline, provenance=provenance, taught_pose=taught)
    skill = Skill(variant="segmented", rules=rules, **common)
    sl = slice(first, last + 1)
    whole = fit_motion(TASK_STEP, demo.t[sl] - t0, demo.position[sl], demo.quaternion[sl])
    baseline = Skill(variant="unsegmented", rules=[LearnedSegment(TASK_STEP, "world", [whole], 0.0, whole.duration)], **common)
    return LearnResult(skill, baseline, seg)


def file_sha256(path: str | os.PathLike[str]) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def learn_file(path: str | os.PathLike[str], *, auto_segment: bool = False) -> LearnResult:
    """Load, hash and learn one demonstration file (errors name the file)."""
    path = Path(path)
    demo = Demonstration.load(path)
    try:
        return learn(demo, auto_segment=auto_segment, demo_path=str(path.resolve()), demo_sha256=file_sha256(path))
    except SegmentationError as e:
        raise SegmentationError(f"{path}: {e}") from None
