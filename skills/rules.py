"""What a learned skill is: rules made of motions (DMP pairs) and gripper events (paper 3.1, 3.3).

A :class:`Skill` is what one demonstration teaches for one task description: its rules in loop
order, each as the :class:`LearnedSegment` sigma of the rule in its reference frame (source, sink
or world), the Pi groups (Pi_pick = pre_source + approach + pickup, ...), the original start and
goal poses and where it came from. A segment's parts are :class:`MotionPrimitive` sub-segments (a
position DMP and a quaternion DMP over the TCP pose in the rule's frame) and
:class:`~skills.demonstration.GripperEvent` actions between them.

Everything serialises to plain JSON-compatible dicts (the skill library and ``skills export``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal, Union

import numpy as np

from handloop.executive.geometry import inverse, pose_to_transform, transform_to_pose
from handloop.executive.rules import PI_GROUPS, RULES, STEP_FRAME, STEPS, Frame

from .demonstration import GripperEvent, ObjectPoses, TaskDescription
from .dmp import DMPError, PositionDMP, QuaternionDMP

Variant = Literal["segmented", "unsegmented"]
VARIANTS: tuple[str, ...] = ("segmented", "unsegmented")

TASK_STEP = "task"
"""The single rule of an unsegmented skill (the paper's baseline: one DMP over the whole task)."""


class SkillError(ValueError):
    """Skill data that does not make sense (malformed library row or export file)."""


def pi_group(step: str) -> str:
    """The Pi group a rule belongs to (``task`` for the unsegmented baseline)."""
    r = RULES.get(step)
    return r.group if r is not None else TASK_STEP


@dataclass
class MotionPrimitive:
    """One continuous TCP motion of a rule, learned as DMPs in the rule's frame.

    ``samples`` is the number of demonstration samples it was fitted to; ``error_mm`` and
    ``error_deg`` the largest deviation of its reproduction (own start, goal, duration) from them.
    """

    name: str
    position: PositionDMP
    orientation: QuaternionDMP
    samples: int
    error_mm: float
    error_deg: float

    @property
    def duration(self) -> float:
        return self.position.duration

    @property
    def start(self) -> np.ndarray:
        """Taught start pose ``T_frame_tcp`` (4x4)."""
        return pose_to_transform(self.position.start, self.orientation.start)

    @property
    def goal(self) -> np.ndarray:
        """Taught goal pose ``T_frame_tcp`` (4x4)."""
        return pose_to_transform(self.position.goal, self.orientation.goal)

    def rollout(self, start: np.ndarray | None = None, goal: np.ndarray | None = None,
                duration: float | None = None, dt: float = 0.01,
                orientation: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """Times (N,) and poses ``T_frame_tcp`` (N, 4, 4) from ``start`` to ``goal`` (4x4 each).

        ``orientation=False`` keeps the taught orientation profile and adapts only positions.
        """
        p0, q0 = transform_to_pose(start) if start is not None else (None, None)
        p1, q1 = transform_to_pose(goal) if goal is not None else (None, None)
        t, p = self.position.rollout(p0, p1, duration, dt)
        if orientation:
            _, q = self.orientation.rollout(q0, q1, duration, dt)
        else:
            _, q = self.orientation.rollout(None, None, duration, dt)
        return t, pose_to_transform(p, q)

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name, "samples": self.samples, "error_mm": self.error_mm,
            "error_deg": self.error_deg, "position": self.position.to_dict(),
            "orientation": self.orientation.to_dict(),
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> MotionPrimitive:
        try:
            return cls(str(d["name"]), PositionDMP.from_dict(d["position"]),
                       QuaternionDMP.from_dict(d["orientation"]), int(d["samples"]),
                       float(d["error_mm"]), float(d["error_deg"]))
        except KeyError as e:
            raise SkillError(f"motion lacks {e.args[0]!r}") from None
        except DMPError as e:
            raise SkillError(f"motion {d.get('name')!r}: {e}") from None


Part = Union[MotionPrimitive, GripperEvent]


def part_to_dict(p: Part) -> dict[str, Any]:
    if isinstance(p, MotionPrimitive):
        return {"motion": p.to_dict()}
    return {"gripper": p.to_dict()}


def part_from_dict(d: dict[str, Any]) -> Part:
    if "motion" in d:
        return MotionPrimitive.from_dict(d["motion"])
    if "gripper" in d:
        g = d["gripper"]
        try:
            return GripperEvent(float(g["t"]), g["kind"], float(g["width"]), float(g.get("force", 0.0)))
        except KeyError as e:
            raise SkillError(f"gripper part lacks {e.args[0]!r}") from None
    raise SkillError(f"part is neither motion nor gripper: keys {sorted(d)}")


@dataclass
class LearnedSegment:
    """The segment sigma of a rule pi = A --sigma--> B as learned: its step, frame and parts in order.

    (The rule itself, A and B, is :class:`executive.rules.Rule`; this is what a demonstration
    taught for it.)

    ``t_start`` / ``t_end`` are the rule's times in the demonstration, relative to the task start;
    gripper events keep their times on the same clock.
    """

    step: str
    frame: Frame
    parts: list[Part]
    t_start: float
    t_end: float

    def __post_init__(self) -> None:
        if self.step != TASK_STEP and self.step not in STEPS:
            raise SkillError(f"unknown rule {self.step!r} (steps: {', '.join(STEPS)})")
        if self.frame not in ("source", "sink", "world"):
            raise SkillError(f"rule {self.step}: unknown frame {self.frame!r}")
        if self.step in STEP_FRAME and STEP_FRAME[self.step] != self.frame:
            raise SkillError(f"rule {self.step} must be in the {STEP_FRAME[self.step]} frame, not {self.frame}")
        if not any(isinstance(p, MotionPrimitive) for p in self.parts):
            raise SkillError(f"rule {self.step} has no motion")

    @property
    def motions(self) -> list[MotionPrimitive]:
        return [p for p in self.parts if isinstance(p, MotionPrimitive)]

    @property
    def start(self) -> np.ndarray:
        """Taught start pose of the rule in its frame (its first motion's start)."""
        return self.motions[0].start

    @property
    def goal(self) -> np.ndarray:
        """Taught goal pose of the rule in its frame (its last motion's goal)."""
        return self.motions[-1].goal

    @property
    def duration(self) -> float:
        return sum(m.duration for m in self.motions)

    @property
    def samples(self) -> int:
        return sum(m.samples for m in self.motions)

    @property
    def error_mm(self) -> float:
        return max(m.error_mm for m in self.motions)

    @property
    def error_deg(self) -> float:
        return max(m.error_deg for m in self.motions)

    def part_names(self) -> list[str]:
        """Names of the parts as the executive sees them: ``step`` alone, else ``step.1``..."""
        if len(self.parts) == 1:
            return [self.step]
        return [f"{self.step}.{i + 1}" for i in range(len(self.parts))]

    def to_dict(self) -> dict[str, Any]:
        return {"step": self.step, "frame": self.frame, "group": pi_group(self.step),
                "t_start": self.t_start, "t_end": self.t_end,
                "parts": [part_to_dict(p) for p in self.parts]}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> LearnedSegment:
        try:
            return cls(d["step"], d["frame"], [part_from_dict(p) for p in d["parts"]],
                       float(d["t_start"]), float(d["t_end"]))
        except KeyError as e:
            raise SkillError(f"rule lacks {e.args[0]!r}") from None


@dataclass(frozen=True)
class TaskKey:
    """What a skill is looked up by (paper 3.3: task, source, sink and object)."""

    task_kind: str
    source_kind: str
    sink_kind: str
    object: str

    def __str__(self) -> str:
        return f"{self.task_kind}/{self.source_kind}/{self.sink_kind}/{self.object}"

    def describe(self) -> str:
        return f"{self.task_kind} ({self.source_kind} -> {self.sink_kind}, object {self.object})"

    @classmethod
    def parse(cls, text: str) -> TaskKey:
        """``task_kind/source_kind/sink_kind/object`` (the form :meth:`__str__` prints)."""
        parts = text.split("/")
        if len(parts) != 4 or not all(parts):
            raise SkillError(f"skill key {text!r} is not task_kind/source_kind/sink_kind/object")
        return cls(*parts)

    @classmethod
    def of(cls, task: TaskDescription) -> TaskKey:
        return cls(task.kind, task.source_kind, task.sink_kind, task.object_id)


@dataclass(frozen=True)
class TimelineStep:
    """When a rule ran in the demonstration (relative to the task start) and its gripper events."""

    step: str
    t_start: float
    t_end: float
    events: tuple[GripperEvent, ...] = ()

    def to_dict(self) -> dict[str, Any]:
        return {"step": self.step, "t_start": self.t_start, "t_end": self.t_end,
                "events": [e.to_dict() for e in self.events]}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> TimelineStep:
        events = tuple(part_from_dict({"gripper": e}) for e in d.get("events", ()))
        return cls(d["step"], float(d["t_start"]), float(d["t_end"]), events)  # type: ignore[arg-type]


@dataclass(frozen=True)
class Provenance:
    """Where a skill came from: the demonstration file, its SHA-256, when and how it was cut."""

    demo_path: str
    demo_sha256: str
    learned_at: str  # ISO 8601, UTC
    segmentation: str  # marked | auto | mixed

    def to_dict(self) -> dict[str, Any]:
        return {"demo_path": self.demo_path, "demo_sha256": self.demo_sha256,
                "learned_at": self.learned_at, "segmentation": self.segmentation}


@dataclass(frozen=True)
class TaughtPose:
    """Where the demonstration's object stood, in the frames its rules are learned in:
    ``T_source_object`` when the hand grasped it, ``T_sink_object`` where it came to rest after the
    release (None: not seen), and what saw it (``seen_by``, as the demonstration says)."""

    T_source_object: np.ndarray
    T_sink_object: np.ndarray | None = None
    seen_by: str = ""

    @classmethod
    def of(cls, poses: ObjectPoses, T_world_source: np.ndarray, T_world_sink: np.ndarray) -> TaughtPose:
        """A demonstration's object poses (world) in its source and sink frames."""
        placed = None if poses.placed is None else inverse(T_world_sink) @ poses.placed
        return cls(inverse(T_world_source) @ poses.grasp, placed, poses.seen_by)

    def to_dict(self) -> dict[str, Any]:
        return {"T_source_object": self.T_source_object.tolist(),
                "T_sink_object": None if self.T_sink_object is None else self.T_sink_object.tolist(), "seen_by": self.seen_by}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> TaughtPose:
        try:
            placed = d.get("T_sink_object")
            return cls(_pose4(d["T_source_object"], "T_source_object"),
                       None if placed is None else _pose4(placed, "T_sink_object"), str(d.get("seen_by", "")))
        except KeyError as e:
            raise SkillError(f"taught_pose lacks {e.args[0]!r}") from None
        except AttributeError:
            raise SkillError(f"taught_pose is a JSON {type(d).__name__}, not an object") from None


def _pose4(value: Any, name: str) -> np.ndarray:
    T = np.asarray(value, float)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise SkillError(f"{name} is not a finite 4x4 pose")
    return T


@dataclass
class Skill:
    """A learned skill (see the module doc). ``id`` is assigned by the library.

    ``taught_pose``: where its demonstration's object stood (None: the demonstration did not
    record it; such a skill reproduces its one task, but an object loop cannot repeat it).
    """

    task: TaskDescription
    variant: Variant
    rules: list[LearnedSegment]
    T_world_source: np.ndarray
    T_world_sink: np.ndarray
    start_pose: np.ndarray  # T_world_tcp where the demonstrated task began
    goal_pose: np.ndarray  # T_world_tcp where it ended
    timeline: list[TimelineStep]
    provenance: Provenance
    id: int | None = None
    taught_pose: TaughtPose | None = None

    def __post_init__(self) -> None:
        if self.variant not in VARIANTS:
            raise SkillError(f"unknown skill variant {self.variant!r}")
        seen = [r.step for r in self.rules]
        if len(set(seen)) != len(seen):
            raise SkillError(f"skill has a rule twice: {seen}")
        if self.variant == "segmented":
            order = [s for s in STEPS if s in seen]
            if seen != order:
                raise SkillError(f"rules out of loop order: {seen} (expected {order})")
        elif seen != [TASK_STEP]:
            raise SkillError(f"an unsegmented skill has exactly one rule {TASK_STEP!r}, got {seen}")

    @property
    def key(self) -> TaskKey:
        return TaskKey.of(self.task)

    @property
    def steps(self) -> list[str]:
        return [r.step for r in self.rules]

    def rule(self, step: str) -> LearnedSegment | None:
        return next((r for r in self.rules if r.step == step), None)

    def groups(self) -> dict[str, list[str]]:
        """The Pi groups with the rules this skill has (segmented skills)."""
        return {g: [s for s in steps if s in self.steps] for g, steps in PI_GROUPS.items()}

    def describe(self) -> str:
        ident = f"skill {self.id}" if self.id is not None else "skill"
        return f"{ident} ({self.variant}) for {self.key.describe()}"

    def to_dict(self) -> dict[str, Any]:
        return {
            "id": self.id, "variant": self.variant, "key": str(self.key), "task": self.task.to_dict(),
            "groups": self.groups() if self.variant == "segmented" else {TASK_STEP: [TASK_STEP]},
            "T_world_source": self.T_world_source.tolist(), "T_world_sink": self.T_world_sink.tolist(),
            "start_pose": self.start_pose.tolist(), "goal_pose": self.goal_pose.tolist(),
            "timeline": [s.to_dict() for s in self.timeline],
            "provenance": self.provenance.to_dict(),
            "taught_pose": None if self.taught_pose is None else self.taught_pose.to_dict(),
            "rules": [r.to_dict() for r in self.rules],
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Skill:
        try:
            return cls(
                task=TaskDescription.from_dict(d["task"]),
                variant=d["variant"],
                rules=[LearnedSegment.from_dict(r) for r in d["rules"]],
                T_world_source=np.asarray(d["T_world_source"], float),
                T_world_sink=np.asarray(d["T_world_sink"], float),
                start_pose=np.asarray(d["start_pose"], float),
                goal_pose=np.asarray(d["goal_pose"], float),
                timeline=[TimelineStep.from_dict(s) for s in d["timeline"]],
                provenance=Provenance(**d["provenance"]),
                id=d.get("id"),
                taught_pose=TaughtPose.from_dict(d["taught_pose"]) if d.get("taught_pose") is not None else None,
            )
        except KeyError as e:
            raise SkillError(f"skill lacks {e.args[0]!r}") from None
        except (TypeError, ValueError) as e:
            if isinstance(e, SkillError):
                raise
            raise SkillError(f"skill malformed: {e}") from None
