"""One recorded demonstration: what the robot did while a teacher guided it (docs/demonstration.md).

A :class:`Demonstration` holds the time-stamped TCP pose, joint positions, gripper width and
command, the grasp/release events, the teacher's segment marks (the button press that starts a
rule), the task description and the source/sink poses at demonstration time. It is written as one
versioned JSON file (``.json``, or gzip-compressed ``.json.gz``) and validated on construction and
on load: anything wrong raises :class:`DemonstrationError` naming the file, field and sample.

Recording code (the sim's scripted teacher, a teleoperation bridge) builds one either directly
or with :class:`DemonstrationRecorder`, one ``sample()`` per control tick.
"""

from __future__ import annotations

import copy
import gzip
import json
import math
import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from handloop.executive import input_limits
from handloop.executive.geometry import planar, pose_to_transform, transform_to_pose
from handloop.executive.robot_model import PANDA, RobotModel
from handloop.executive.rules import STEPS

FORMAT = "handloop.demonstration"
VERSION = 1
MIN_RATE_HZ = 100.0

EventKind = Literal["grasp", "release", "open"]
EVENT_KINDS: tuple[str, ...] = ("grasp", "release", "open")


class DemonstrationError(ValueError):
    """A demonstration that cannot be used; the message names the file, field and sample."""


@dataclass(frozen=True)
class TaskDescription:
    """What was demonstrated: the task kind, the object, and the source and sink containers.

    ``kind`` is a task kind such as ``crate_to_crate``, ``shelf_to_crate`` or ``box_to_box``;
    ``object_size`` is the object's extent (x, y, z) in metres; container kinds are ``crate``,
    ``shelf`` or ``box``.
    """

    kind: str
    object_id: str
    object_size: tuple[float, float, float]
    source_id: str
    source_kind: str
    sink_id: str
    sink_kind: str

    def __post_init__(self) -> None:
        for name in ("kind", "object_id", "source_id", "source_kind", "sink_id", "sink_kind"):
            _string(getattr(self, name), f"task.{name}")
        size = _floats(self.object_size, (3,), "task.object.size")
        if not np.all(size > 0):
            raise DemonstrationError(f"task.object.size must be positive, got {size.tolist()}")
        object.__setattr__(self, "object_size", tuple(float(v) for v in size))

    def to_dict(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "object": {"id": self.object_id, "size": list(self.object_size)},
            "source": {"id": self.source_id, "kind": self.source_kind},
            "sink": {"id": self.sink_id, "kind": self.sink_kind},
        }

    @classmethod
    def from_dict(cls, d: Any, where: str = "task") -> TaskDescription:
        obj = _field(d, "object", where)
        src = _field(d, "source", where)
        snk = _field(d, "sink", where)
        return cls(
            kind=_string(_field(d, "kind", where), f"{where}.kind"),
            object_id=_string(_field(obj, "id", f"{where}.object"), f"{where}.object.id"),
            object_size=tuple(_floats(_field(obj, "size", f"{where}.object"), (3,), f"{where}.object.size").tolist()),
            source_id=_string(_field(src, "id", f"{where}.source"), f"{where}.source.id"),
            source_kind=_string(_field(src, "kind", f"{where}.source"), f"{where}.source.kind"),
            sink_id=_string(_field(snk, "id", f"{where}.sink"), f"{where}.sink.id"),
            sink_kind=_string(_field(snk, "kind", f"{where}.sink"), f"{where}.sink.kind"),
        )


@dataclass(frozen=True)
class GripperEvent:
    """A gripper action at time ``t`` (s): ``grasp`` closed on something ``width`` m wide with
    ``force`` N; ``release`` opened and let go; ``open`` opened with nothing held."""

    t: float
    kind: EventKind
    width: float
    force: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        return {"t": self.t, "kind": self.kind, "width": self.width, "force": self.force}

    @classmethod
    def from_dict(cls, d: Any, where: str) -> GripperEvent:
        kind = _field(d, "kind", where)
        if kind not in EVENT_KINDS:
            raise DemonstrationError(f"{where}.kind is {_short(kind)}, expected one of {', '.join(EVENT_KINDS)}")
        return cls(
            t=_number(_field(d, "t", where), f"{where}.t"),
            kind=kind,
            width=_number(_field(d, "width", where), f"{where}.width"),
            force=_number(d.get("force", 0.0), f"{where}.force"),
        )


@dataclass(frozen=True)
class SegmentMark:
    """The teacher's button press at time ``t`` (s) that starts rule ``step`` (one of STEPS)."""

    t: float
    step: str

    def to_dict(self) -> dict[str, Any]:
        return {"t": self.t, "step": self.step}

    @classmethod
    def from_dict(cls, d: Any, where: str) -> SegmentMark:
        return cls(t=_number(_field(d, "t", where), f"{where}.t"), step=_string(_field(d, "step", where), f"{where}.step"))


@dataclass(frozen=True)
class ObjectPoses:
    """Where the demonstrated object was seen, in the world frame: ``grasp`` where it stood when
    the teacher's grasp closed on it (the pose an object loop maps to every other object), and
    ``placed`` where it came to rest after the release (None: not seen). ``seen_by`` says what saw
    it (``sim truth``: the sim's physics; ``scene layout``: the cell's layout, as the executive
    believed it; a perception's name)."""

    grasp: np.ndarray
    placed: np.ndarray | None = None
    seen_by: str = ""

    def __post_init__(self) -> None:
        object.__setattr__(self, "grasp", _rigid(self.grasp, "object_pose.grasp"))
        if self.placed is not None:
            object.__setattr__(self, "placed", _rigid(self.placed, "object_pose.placed"))
        if not isinstance(self.seen_by, str):
            raise DemonstrationError(f"object_pose.seen_by must be a string, got {_short(self.seen_by)}")

    def to_dict(self) -> dict[str, Any]:
        return {"grasp": self.grasp.tolist(), "placed": None if self.placed is None else self.placed.tolist(),
                "seen_by": self.seen_by}

    @classmethod
    def from_dict(cls, d: Any) -> ObjectPoses:
        grasp = _field(d, "grasp", "object_pose")  # (the constructor checks every pose)
        return cls(grasp, d.get("placed"), d.get("seen_by", ""))


@dataclass
class Demonstration:
    """A demonstration (constructor arguments are exactly the file's content; see the module doc).

    Sample arrays share the first axis N: ``t`` (N,) seconds, strictly increasing, at least
    100 Hz; ``position`` (N, 3) metres and ``quaternion`` (N, 4) ``[w, x, y, z]`` of the TCP in
    the world (robot base) frame; ``joints`` (N, joints of the robot) radians; ``gripper_width`` (N,) measured finger
    opening in metres; ``gripper_command`` (N,) the commanded opening in metres.
    ``T_world_source`` / ``T_world_sink`` are the containers' 4x4 poses during the demonstration
    (see :func:`executive.geometry.planar` for a pose from ``x, y, yaw``). ``object_poses``: where
    the object stood at the grasp and came to rest after the release (None: not recorded; a skill
    learned from it cannot be repeated for other objects, docs/skills.md).
    """

    task: TaskDescription
    t: np.ndarray
    position: np.ndarray
    quaternion: np.ndarray
    joints: np.ndarray
    gripper_width: np.ndarray
    gripper_command: np.ndarray
    T_world_source: np.ndarray
    T_world_sink: np.ndarray
    events: list[GripperEvent] = field(default_factory=list)
    marks: list[SegmentMark] = field(default_factory=list)
    metadata: dict[str, Any] = field(default_factory=dict)
    object_poses: ObjectPoses | None = None

    def __post_init__(self) -> None:
        self.t = _floats(self.t, (None,), "samples.t")
        n = len(self.t)
        if n > input_limits.MAX_DEMO_SAMPLES:
            raise DemonstrationError(f"samples.t: {input_limits.refusal(f'{n} samples', 'MAX_DEMO_SAMPLES')}")
        self.position = _floats(self.position, (n, 3), "samples.position")
        self.quaternion = _floats(self.quaternion, (n, 4), "samples.quaternion")
        self.joints = _floats(self.joints, (n, None), "samples.joints")  # as many as the robot has
        self.gripper_width = _floats(self.gripper_width, (n,), "samples.gripper_width")
        self.gripper_command = _floats(self.gripper_command, (n,), "samples.gripper_command")
        self.T_world_source = _rigid(self.T_world_source, "source_pose")
        self.T_world_sink = _rigid(self.T_world_sink, "sink_pose")
        self._check_samples()
        t0, t1 = self.t[0], self.t[-1]
        for i, e in enumerate(self.events):
            if e.kind not in EVENT_KINDS:
                raise DemonstrationError(f"events[{i}].kind is {_short(e.kind)}, expected one of {', '.join(EVENT_KINDS)}")
            if not t0 <= e.t <= t1:
                raise DemonstrationError(f"events[{i}] ({e.kind}) at t={e.t:.3f} s lies outside the recording [{t0:.3f}, {t1:.3f}] s")
            if not (e.width >= 0 and e.force >= 0):
                raise DemonstrationError(f"events[{i}] ({e.kind}) has negative width or force")
        marked: dict[str, int] = {}
        for i, m in enumerate(self.marks):
            if m.step not in STEPS:
                raise DemonstrationError(f"marks[{i}].step is {_short(m.step)}, expected one of {', '.join(STEPS)}")
            if not t0 <= m.t <= t1:
                raise DemonstrationError(f"marks[{i}] ({m.step}) at t={m.t:.3f} s lies outside the recording [{t0:.3f}, {t1:.3f}] s")
            if m.step in marked:
                # A demonstration is one pass of the loop: a second mark would silently be ignored.
                first = self.marks[marked[m.step]]
                raise DemonstrationError(f"marks[{i}] marks {m.step} again at t={m.t:.3f} s (first marked at "
                                         f"t={first.t:.3f} s by marks[{marked[m.step]}]); each rule starts once")
            marked[m.step] = i
        if not isinstance(self.metadata, dict):
            raise DemonstrationError("metadata must be an object")
        self.events = sorted(self.events, key=lambda e: e.t)
        self.marks = sorted(self.marks, key=lambda m: m.t)

    def _check_samples(self) -> None:
        n = len(self.t)
        if n < 4:
            raise DemonstrationError(f"samples.t has {n} samples, at least 4 needed")
        step = np.diff(self.t)
        bad = np.flatnonzero(~(step > 0))
        if len(bad):
            raise DemonstrationError(f"samples.t does not increase at sample {bad[0] + 1} (t={self.t[bad[0] + 1]!r})")
        rate = 1.0 / float(np.median(step))
        if rate < MIN_RATE_HZ * 0.99:
            raise DemonstrationError(f"samples.t: recorded at {rate:.1f} Hz, at least {MIN_RATE_HZ:.0f} Hz needed")
        norms = np.linalg.norm(self.quaternion, axis=1)
        bad = np.flatnonzero(np.abs(norms - 1.0) > 1e-3)
        if len(bad):
            raise DemonstrationError(f"samples.quaternion[{bad[0]}] has norm {norms[bad[0]]:.4f}, expected a unit quaternion")
        self.quaternion = self.quaternion / norms[:, None]

    # ------------------------------------------------------------ views

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0])

    @property
    def rate_hz(self) -> float:
        return 1.0 / float(np.median(np.diff(self.t)))

    def tcp(self) -> np.ndarray:
        """TCP poses ``T_world_tcp`` (N, 4, 4)."""
        return pose_to_transform(self.position, self.quaternion)

    def smoothed(self, sigma: float) -> Demonstration:
        """A copy with TCP position and orientation Gaussian-smoothed over ``sigma`` seconds.

        Removes hand tremor before measuring speed. Quaternions are smoothed per component on a
        sign-continuous sequence and renormalised (exact enough for windows of a few degrees).
        """
        width = sigma * self.rate_hz
        q = self.quaternion.copy()
        flip = np.cumsum(np.r_[0, np.einsum("ij,ij->i", q[1:], q[:-1]) < 0]) % 2 == 1
        q[flip] *= -1.0
        q = gaussian_smooth(q, width)
        out = copy.copy(self)
        out.position = gaussian_smooth(self.position, width)
        out.quaternion = q / np.linalg.norm(q, axis=1, keepdims=True)
        return out

    def index_at(self, t: float) -> int:
        """Index of the sample nearest to time ``t``."""
        i = int(np.searchsorted(self.t, t))
        if i <= 0:
            return 0
        if i >= len(self.t):
            return len(self.t) - 1
        return i if self.t[i] - t < t - self.t[i - 1] else i - 1

    # ------------------------------------------------------------ file format

    def to_dict(self) -> dict[str, Any]:
        return {
            "format": FORMAT,
            "version": VERSION,
            "task": self.task.to_dict(),
            "source_pose": self.T_world_source.tolist(),
            "sink_pose": self.T_world_sink.tolist(),
            "samples": {
                "t": self.t.tolist(),
                "position": self.position.tolist(),
                "quaternion": self.quaternion.tolist(),
                "joints": self.joints.tolist(),
                "gripper_width": self.gripper_width.tolist(),
                "gripper_command": self.gripper_command.tolist(),
            },
            "events": [e.to_dict() for e in self.events],
            "marks": [m.to_dict() for m in self.marks],
            "metadata": self.metadata,
            **({"object_pose": self.object_poses.to_dict()} if self.object_poses is not None else {}),
        }

    @classmethod
    def from_dict(cls, d: Any) -> Demonstration:
        if not isinstance(d, dict):
            raise DemonstrationError("top level is not a JSON object")
        fmt = d.get("format")
        if fmt != FORMAT:
            raise DemonstrationError(f"format is {_short(fmt)}, not a handloop demonstration ({FORMAT!r})")
        version = d.get("version")
        if version != VERSION:
            raise DemonstrationError(f"version {_short(version)} is not supported (this handloop reads version {VERSION})")
        samples = _field(d, "samples", "")
        events = _field(d, "events", "")
        marks = _field(d, "marks", "")
        if not isinstance(events, list) or not isinstance(marks, list):
            raise DemonstrationError("events and marks must be lists")
        return cls(
            task=TaskDescription.from_dict(_field(d, "task", "")),
            t=_field(samples, "t", "samples"),
            position=_field(samples, "position", "samples"),
            quaternion=_field(samples, "quaternion", "samples"),
            joints=_field(samples, "joints", "samples"),
            gripper_width=_field(samples, "gripper_width", "samples"),
            gripper_command=_field(samples, "gripper_command", "samples"),
            T_world_source=_pose(_field(d, "source_pose", ""), "source_pose"),
            T_world_sink=_pose(_field(d, "sink_pose", ""), "sink_pose"),
            events=[GripperEvent.from_dict(e, f"events[{i}]") for i, e in enumerate(events)],
            marks=[SegmentMark.from_dict(m, f"marks[{i}]") for i, m in enumerate(marks)],
            metadata=d.get("metadata", {}),
            object_poses=ObjectPoses.from_dict(d["object_pose"]) if d.get("object_pose") is not None else None,
        )

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write the file atomically (a crash leaves the old file or none); ``.gz`` compresses."""
        path = Path(path)
        data = json.dumps(self.to_dict(), separators=(",", ":")).encode()
        if path.name.endswith(".gz"):
            data = gzip.compress(data, compresslevel=6, mtime=0)
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
        try:
            with os.fdopen(fd, "wb") as f:
                f.write(data)
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
        return path

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> Demonstration:
        """Read and validate a file; every problem raises :class:`DemonstrationError` naming ``path``."""
        path = Path(path)
        raw = input_limits.read_limited(path, "MAX_DEMO_FILE_BYTES", DemonstrationError)
        if raw[:2] == b"\x1f\x8b":
            raw = input_limits.gunzip_limited(raw, "MAX_DEMO_JSON_BYTES", DemonstrationError, str(path))
        elif len(raw) > input_limits.MAX_DEMO_JSON_BYTES:
            raise DemonstrationError(f"{path}: {input_limits.refusal(f'JSON text of {len(raw)} bytes', 'MAX_DEMO_JSON_BYTES')}")
        d = input_limits.parse_json(raw, DemonstrationError, str(path))
        try:
            return cls.from_dict(d)
        except DemonstrationError as e:
            raise DemonstrationError(f"{path}: {e}") from None


class DemonstrationRecorder:
    """Collects a demonstration tick by tick, e.g. while a teacher teleoperates the robot.

    ::

        rec = DemonstrationRecorder()
        rec.sample(t, T_world_tcp, joints, gripper_width, gripper_command)   # every tick
        rec.mark(t, "approach")                                             # button press
        rec.event(t, "grasp", width=0.04, force=20.0)                       # gripper button
        demo = rec.finish(task, T_world_source, T_world_sink, metadata={"teacher": "scripted"})
    """

    def __init__(self, robot: RobotModel = PANDA) -> None:
        self._n_joints = robot.n_joints  # a robot's joint state may carry more (e.g. fingers)
        self._t: list[float] = []
        self._p: list[np.ndarray] = []
        self._q: list[np.ndarray] = []
        self._joints: list[np.ndarray] = []
        self._width: list[float] = []
        self._command: list[float] = []
        self._events: list[GripperEvent] = []
        self._marks: list[SegmentMark] = []

    def sample(self, t: float, T_world_tcp: np.ndarray, joints: Any, gripper_width: float,
               gripper_command: float) -> None:
        p, q = transform_to_pose(np.asarray(T_world_tcp, float))
        if self._q and float(np.dot(q, self._q[-1])) < 0:  # keep the sign continuous
            q = -q
        self._t.append(float(t))
        self._p.append(p)
        self._q.append(q)
        self._joints.append(np.asarray(joints, float).reshape(-1)[:self._n_joints])
        self._width.append(float(gripper_width))
        self._command.append(float(gripper_command))

    def event(self, t: float, kind: EventKind, width: float, force: float = 0.0) -> None:
        self._events.append(GripperEvent(float(t), kind, float(width), float(force)))

    def mark(self, t: float, step: str) -> None:
        self._marks.append(SegmentMark(float(t), step))

    def finish(self, task: TaskDescription, T_world_source: np.ndarray, T_world_sink: np.ndarray,
               metadata: dict[str, Any] | None = None, object_poses: ObjectPoses | None = None) -> Demonstration:
        return Demonstration(
            task=task, t=np.array(self._t), position=np.array(self._p), quaternion=np.array(self._q),
            joints=np.array(self._joints), gripper_width=np.array(self._width),
            gripper_command=np.array(self._command), T_world_source=T_world_source,
            T_world_sink=T_world_sink, events=list(self._events), marks=list(self._marks),
            metadata=dict(metadata or {}), object_poses=object_poses,
        )


def gaussian_smooth(y: np.ndarray, width: float) -> np.ndarray:
    """``y`` (N, d) smoothed along its first axis by a Gaussian of ``width`` samples (sigma).

    The ends are padded with the end values, so a recording that starts or ends at rest keeps
    starting and ending at rest.
    """
    if width < 0.5:
        return y
    half = int(np.ceil(3.0 * width))
    kernel = np.exp(-0.5 * (np.arange(-half, half + 1) / width) ** 2)
    kernel /= kernel.sum()
    padded = np.pad(y, ((half, half), (0, 0)), mode="edge")
    return np.stack([np.convolve(padded[:, k], kernel, mode="valid") for k in range(y.shape[1])], axis=1)



# ---------------------------------------------------------------- validation helpers


def _field(d: Any, key: str, where: str) -> Any:
    name = f"{where}.{key}" if where else key
    if not isinstance(d, dict):
        raise DemonstrationError(f"{where or 'top level'} is not an object (looking for {name!r})")
    if key not in d:
        raise DemonstrationError(f"missing field {name!r}")
    return d[key]


def _string(v: Any, name: str) -> str:
    if not isinstance(v, str) or not v:
        raise DemonstrationError(f"{name} must be a non-empty string, got {_short(v)}")
    return v


def _short(v: Any) -> str:
    """``repr(v)`` cut to a length that fits in one line of an error message."""
    if isinstance(v, int) and v.bit_length() > 64:  # repr of a 5000-digit int raises
        return f"an integer of about {int(v.bit_length() * 0.30103) + 1} digits"
    text = repr(v) if not isinstance(v, (list, dict)) else f"a JSON {'array' if isinstance(v, list) else 'object'}"
    return text if len(text) <= 60 else text[:57] + "..."


def _number(v: Any, name: str) -> float:
    try:
        if not isinstance(v, bool) and isinstance(v, (int, float)) and math.isfinite(v):
            return float(v)
    except OverflowError:  # an int beyond any float
        pass
    raise DemonstrationError(f"{name} must be a finite number, got {_short(v)}")


def _floats(v: Any, shape: tuple[int | None, ...], name: str) -> np.ndarray:
    """``v`` as a finite float array of ``shape`` (None: any length)."""
    try:
        a = np.asarray(v, dtype=float)
    except (TypeError, ValueError, OverflowError):
        raise DemonstrationError(f"{name} must be an array of numbers of shape {_shape(shape)} (ragged or non-numeric)") from None
    if a.ndim != len(shape) or any(s is not None and s != n for s, n in zip(shape, a.shape)):
        raise DemonstrationError(f"{name} has shape {a.shape}, expected {_shape(shape)}")
    bad = np.argwhere(~np.isfinite(a))
    if len(bad):
        raise DemonstrationError(f"{name}[{bad[0][0]}] is not a finite number")
    return a


def _shape(shape: tuple[int | None, ...]) -> str:
    return "(" + ", ".join("N" if s is None else str(s) for s in shape) + ("," if len(shape) == 1 else "") + ")"


def _rigid(T: Any, name: str) -> np.ndarray:
    T = _floats(T, (4, 4), name)
    R = T[:3, :3]
    if not np.allclose(R.T @ R, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0 or not np.allclose(T[3], [0, 0, 0, 1]):
        raise DemonstrationError(f"{name} is not a rigid transform")
    return T


def _pose(v: Any, name: str) -> np.ndarray:
    """A pose given as a 4x4 list or as ``{"x", "y", "yaw_deg"[, "z"]}`` on the table."""
    if isinstance(v, dict):
        x = _number(_field(v, "x", name), f"{name}.x")
        y = _number(_field(v, "y", name), f"{name}.y")
        yaw = _number(_field(v, "yaw_deg", name), f"{name}.yaw_deg")
        return planar(x, y, math.radians(yaw), _number(v.get("z", 0.0), f"{name}.z"))
    return _rigid(v, name)
