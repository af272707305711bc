"""The bridge's messages: one schema per key, versioned, validated field by field on decode.

Every message is a MessagePack map (field names as keys) with a ``version`` field. A decoder
accepts exactly :data:`VERSION`, exactly the listed fields (no unknown ones), numbers inside
their bounds (which also rejects NaN and infinities), and payloads no larger than the message
kind allows; anything else raises :class:`MessageError` naming the message and the field, e.g.
``state: Expected `array` of length 7, got 6 - at `$.q```. docs/protocol.md is the reference.

The schemas are msgspec structs: the one decode both parses and validates, in 1-3 us for
a state message (measured by ``handloop bench zenoh``), so the 1 kHz state stream can afford it.
"""

from __future__ import annotations

from typing import Annotated, Literal, TypeVar

import msgspec
from msgspec import UNSET, Meta, Struct, UnsetType

VERSION = 1

MAX_CHUNK_SAMPLES = 1000  # samples per trajectory chunk (1 s at 1 kHz)
MAX_CHUNKS = 600  # chunks per trajectory (10 min at 1 kHz)
MAX_IMAGE_SIDE = 4096

# Bounds double as finiteness checks: NaN and +-inf fail every comparison.
Angle = Annotated[float, Meta(ge=-10.0, le=10.0)]  # rad, wider than any joint range
Speed = Annotated[float, Meta(ge=-100.0, le=100.0)]  # rad/s or rad/s^2 bounds are checked by the robot
Accel = Annotated[float, Meta(ge=-1e4, le=1e4)]
Joints = Annotated[list[Angle], Meta(min_length=7, max_length=7)]
JointRates = Annotated[list[Speed], Meta(min_length=7, max_length=7)]
JointAccels = Annotated[list[Accel], Meta(min_length=7, max_length=7)]
Seconds = Annotated[float, Meta(ge=0.0, le=1e7)]
Coordinate = Annotated[float, Meta(ge=-1e3, le=1e3)]
Pose = Annotated[list[Coordinate], Meta(min_length=16, max_length=16)]  # 4x4 T_world_x, row-major
CommandId = Annotated[str, Meta(min_length=1, max_length=64)]
Name = Annotated[str, Meta(max_length=128)]
Text = Annotated[str, Meta(max_length=2000)]
Count = Annotated[int, Meta(ge=0, le=2**63 - 1)]
Width = Annotated[float, Meta(ge=0.0, le=0.5)]  # m between the fingers
Phase = Literal["idle", "running", "succeeded", "failed"]  # executive.robot.Action values


class MessageError(ValueError):
    """A payload that is not a valid message of its kind; the text names the kind and field."""


class Message(Struct, forbid_unknown_fields=True, kw_only=True):
    """Base of every message: the protocol version it was written in."""

    version: int


class Heartbeat(Message, forbid_unknown_fields=True, kw_only=True):
    """Executive -> robot, every ``period_ms``: the executive is alive and in charge."""

    executive: CommandId  # who sends (a session id): one executive drives a robot at a time
    seq: Count
    period_ms: Annotated[float, Meta(gt=0.0, le=1000.0)]


class CommandStatus(Struct, forbid_unknown_fields=True, kw_only=True):
    """Where one command stands; ``command`` names it ("" before the first command)."""

    command: Annotated[str, Meta(max_length=64)]
    phase: Phase
    message: Text = ""  # why it failed
    tracking_error: Annotated[float, Meta(ge=0.0, le=100.0)] = 0.0  # max joint error so far (rad), arm only


class State(Message, forbid_unknown_fields=True, kw_only=True):
    """Robot -> executive, at >= 250 Hz: joints, gripper and the status of the current commands."""

    seq: Count
    stamp: Seconds  # robot clock (s since it started serving)
    sent_ns: Count  # wall clock (time.time_ns) when sent; latency on one host only
    q: Joints
    dq: JointRates
    gripper_width: Width
    arm: CommandStatus
    gripper: CommandStatus
    executive_ok: bool  # heartbeats arrive; False: motion is refused (see ``refusal``)
    heartbeat_age: Seconds = 0.0  # s since the newest heartbeat arrived (0 before the first)
    refusal: Text = ""  # why new motion would be refused now ("" when it would be taken)


class TrajectoryChunk(Message, forbid_unknown_fields=True, kw_only=True):
    """Executive -> robot (request ``execute``): part ``index`` of ``count`` of one trajectory.

    Times are seconds from the trajectory's start, strictly increasing across all chunks; the
    first sample of chunk 0 must be the robot's current joint positions.
    """

    command: CommandId
    name: Name = ""
    index: Annotated[int, Meta(ge=0, lt=MAX_CHUNKS)]
    count: Annotated[int, Meta(ge=1, le=MAX_CHUNKS)]
    t: Annotated[list[Seconds], Meta(min_length=1, max_length=MAX_CHUNK_SAMPLES)]
    q: Annotated[list[Joints], Meta(min_length=1, max_length=MAX_CHUNK_SAMPLES)]
    dq: Annotated[list[JointRates], Meta(min_length=1, max_length=MAX_CHUNK_SAMPLES)]
    ddq: Annotated[list[JointAccels], Meta(min_length=1, max_length=MAX_CHUNK_SAMPLES)]

    def __post_init__(self) -> None:
        if self.index >= self.count:
            raise ValueError(f"index {self.index} must be below count {self.count} - at `$.index`")
        n = len(self.t)
        for field in ("q", "dq", "ddq"):
            if len(getattr(self, field)) != n:
                raise ValueError(f"{len(getattr(self, field))} samples but {n} times - at `$.{field}`")
        t = self.t
        for i in range(1, n):
            if not t[i] > t[i - 1]:
                raise ValueError(f"times must increase strictly: t[{i}] = {t[i]} after {t[i - 1]} - at `$.t[{i}]`")


class GripperMove(Message, forbid_unknown_fields=True, kw_only=True):
    """Executive -> robot (request ``gripper_move``): open or close to ``width`` (m)."""

    command: CommandId
    width: Width
    speed: Annotated[float, Meta(gt=0.0, le=1.0)] = 0.1  # m/s


class GripperGrasp(Message, forbid_unknown_fields=True, kw_only=True):
    """Executive -> robot (request ``gripper_grasp``): close on an object of ``width`` (m)."""

    command: CommandId
    width: Width
    force: Annotated[float, Meta(ge=0.0, le=200.0)]  # N
    epsilon: Annotated[float, Meta(ge=0.0, le=0.1)] = 0.01  # m: success if the fingers stop this close


class Stop(Message, forbid_unknown_fields=True, kw_only=True):
    """Executive -> robot (request ``stop``): decelerate the arm to rest; the running command fails."""

    command: CommandId


class Ping(Message, forbid_unknown_fields=True, kw_only=True):
    """Executive -> robot (request ``ping``): answered at once; for round trips and clock offsets."""

    command: CommandId
    sent_ns: Count


class Reply(Message, forbid_unknown_fields=True, kw_only=True):
    """Robot -> executive, the answer to every request: taken or refused, and why."""

    command: Annotated[str, Meta(max_length=64)]  # the request's command id ("" if it could not be read)
    accepted: bool
    reason: Text = ""  # why it was refused, e.g. "starts 0.153 rad away from the robot at panda_joint4"
    stamp: Seconds = 0.0  # robot clock when answered


class CameraImage(Message, forbid_unknown_fields=True, kw_only=True):
    """Robot -> executive: one camera frame, RGB, 8 bits per channel, rows top to bottom."""

    camera: Name
    seq: Count
    stamp: Seconds
    width: Annotated[int, Meta(ge=1, le=MAX_IMAGE_SIDE)]
    height: Annotated[int, Meta(ge=1, le=MAX_IMAGE_SIDE)]
    encoding: Literal["rgb8"] = "rgb8"
    data: bytes

    def __post_init__(self) -> None:
        want = self.width * self.height * 3
        if len(self.data) != want:
            raise ValueError(f"{len(self.data)} bytes for a {self.width}x{self.height} rgb8 image (needs {want}) - at `$.data`")


class CameraInfo(Message, forbid_unknown_fields=True, kw_only=True):
    """Robot -> executive (queryable ``camera/<name>/info``): intrinsics and where the camera is."""

    camera: Name
    width: Annotated[int, Meta(ge=1, le=MAX_IMAGE_SIDE)]
    height: Annotated[int, Meta(ge=1, le=MAX_IMAGE_SIDE)]
    K: Annotated[list[Annotated[float, Meta(ge=-1e5, le=1e5)]], Meta(min_length=9, max_length=9)]  # row-major 3x3
    dist: Annotated[list[Annotated[float, Meta(ge=-1e3, le=1e3)]], Meta(max_length=14)] = []  # OpenCV order
    T_world: Pose  # camera frame (OpenCV axes: z forward, x right, y down) in the world


class Truth(Message, forbid_unknown_fields=True, kw_only=True):
    """Sim -> executive (``sim/truth``, used only with ``--perception truth``): what the sim knows."""

    stamp: Seconds
    containers: Annotated[dict[Name, Pose], Meta(max_length=64)]
    lid_angles: Annotated[dict[Name, Annotated[float, Meta(ge=-10.0, le=10.0)]], Meta(max_length=64)]
    blocks: Annotated[dict[Name, Pose], Meta(max_length=64)]
    finger_contacts: Annotated[dict[Name, Annotated[int, Meta(ge=0, le=2)]], Meta(max_length=64)]


class StepSpan(Struct, forbid_unknown_fields=True, kw_only=True):
    """One step of the run in the robot's clock, so the judge can name the step of a collision."""

    name: Name
    t_start: Seconds
    t_end: Seconds


class JudgeRequest(Message, forbid_unknown_fields=True, kw_only=True):
    """Executive -> sim (queryable ``sim/judge``): the task has ended; judge it now."""

    command: CommandId
    steps: Annotated[list[StepSpan], Meta(max_length=1000)] = []
    settle_s: Annotated[float, Meta(ge=0.0, le=10.0)] = 0.3  # let the block come to rest first
    # A loop task that stacked: each block it set on another, and the block under it (judged
    # standing on it). Left out of every other request, whose encoding stays what it was.
    stacked: Annotated[dict[Name, Name], Meta(max_length=64)] | UnsetType = UNSET


class Collision(Struct, forbid_unknown_fields=True, kw_only=True):
    """A contact the task did not allow."""

    bodies: Annotated[list[Name], Meta(min_length=2, max_length=2)]
    step: Annotated[str, Meta(max_length=128)] | None = None
    t: Seconds
    force_n: Annotated[float, Meta(ge=0.0, le=1e9)]


class Verdict(Message, forbid_unknown_fields=True, kw_only=True):
    """Sim -> anyone (``sim/verdict``, and the reply to ``sim/judge``): the physics judge's verdict."""

    task: Name
    success: bool
    reasons: Annotated[list[Text], Meta(max_length=100)] = []
    collisions: Annotated[list[Collision], Meta(max_length=1000)] = []
    block_pose: Annotated[list[Coordinate], Meta(max_length=16)] = []  # x, y, z (m), yaw (deg)
    stamp: Seconds = 0.0


def _rotation_error(pose: list[float]) -> float:
    """How far the 3x3 block of a row-major 4x4 pose is from a rotation (max |R R^T - I|, and det)."""
    r = [pose[0:3], pose[4:7], pose[8:11]]
    err = max(abs(sum(r[i][k] * r[j][k] for k in range(3)) - (1.0 if i == j else 0.0)) for i in range(3) for j in range(3))
    det = (r[0][0] * (r[1][1] * r[2][2] - r[1][2] * r[2][1]) - r[0][1] * (r[1][0] * r[2][2] - r[1][2] * r[2][0])
           + r[0][2] * (r[1][0] * r[2][1] - r[1][1] * r[2][0]))
    return max(err, abs(det - 1.0), *(abs(v) for v in pose[12:15]), abs(pose[15] - 1.0))


ROTATION_TOLERANCE = 1e-3


def _check_pose(pose: list[float], field: str) -> None:
    if _rotation_error(pose) > ROTATION_TOLERANCE:
        raise ValueError(f"not a rigid transform (rotation block not orthonormal, or last row not 0 0 0 1) - at `$.{field}`")


class ServoTarget(Message, forbid_unknown_fields=True, kw_only=True):
    """Executive -> robot (stream ``servo``): follow this TCP pose now (teleoperation during a teach-in).

    One ``command`` id covers a whole stream, from its first target to ``end`` (or until no
    target came for the robot's servo timeout); the robot's own servo turns poses into joint
    motion and refuses a target that jumps.
    """

    command: CommandId
    seq: Count
    T: Pose  # T_world_tcp, row-major
    end: bool = False  # the stream ends here: hold where you are

    def __post_init__(self) -> None:
        _check_pose(self.T, "T")


TeleopButton = Literal["grasp", "release", "mark", "done", "abort"]


class TeleopTarget(Message, forbid_unknown_fields=True, kw_only=True):
    """Teacher -> executive (stream ``teleop/target``, >= 100 Hz): where the teacher's hand is, the TCP target."""

    seq: Count
    t: Seconds  # the teacher's clock (the scripted teacher keeps the robot's)
    T: Pose  # T_world_tcp, row-major

    def __post_init__(self) -> None:
        _check_pose(self.T, "T")


class TeleopEvent(Message, forbid_unknown_fields=True, kw_only=True):
    """Teacher -> executive (``teleop/button``): a button press of the teacher's controller."""

    seq: Count
    t: Seconds
    button: TeleopButton
    step: Name = ""  # mark: the rule that starts now (executive.rules.STEPS)
    width: Width = 0.0  # grasp: the object's width between the fingers; release: the opening (m)
    force: Annotated[float, Meta(ge=0.0, le=200.0)] = 0.0  # grasp: N
    message: Text = ""  # abort: why

    def __post_init__(self) -> None:
        if self.button == "mark" and not self.step:
            raise ValueError("a mark names the rule that starts - at `$.step`")


TeachPhase = Literal["waiting", "recording", "learning", "stored", "failed"]


class TeleopStatus(Message, forbid_unknown_fields=True, kw_only=True):
    """Executive -> teacher (``teleop/status``, on every change and every 200 ms): where the teach-in stands."""

    phase: TeachPhase
    message: Text = ""  # failed: why; stored: what was stored
    samples: Count = 0  # samples recorded so far
    skill: Annotated[str, Meta(max_length=64)] = ""  # stored: the new skill's id


MAX_SKILL_BYTES = 4 << 20  # one skill's JSON (a few hundred kB for a long demonstration's DMPs)
Sha256 = Annotated[str, Meta(pattern="^[0-9a-f]{64}$")]


class SkillEntry(Struct, forbid_unknown_fields=True, kw_only=True):
    """One skill of a served library: what it is for, and the hash its content must have."""

    id: Annotated[int, Meta(ge=1, le=2**62)]
    task_kind: Name
    source_kind: Name
    sink_kind: Name
    object: Name
    variant: Literal["segmented", "unsegmented"]
    steps: Annotated[list[Name], Meta(max_length=32)] = []
    sha256: Sha256  # of the skill's canonical JSON bytes (the ``skill`` of its SkillBlob)
    size: Annotated[int, Meta(ge=1, le=MAX_SKILL_BYTES)]
    learned_at: Name = ""
    demo_path: Text = ""
    segmentation: Name = ""


class LibraryIndex(Message, forbid_unknown_fields=True, kw_only=True):
    """Executive -> anyone (queryable ``library/index``): the skills a library serves, read-only."""

    library: Name  # who serves it (the serving executive's robot name)
    skills: Annotated[list[SkillEntry], Meta(max_length=4096)]


class SkillBlob(Message, forbid_unknown_fields=True, kw_only=True):
    """Executive -> anyone (queryable ``library/skill/<id>``): one skill as canonical JSON bytes."""

    id: Annotated[int, Meta(ge=1, le=2**62)]
    sha256: Sha256
    skill: Annotated[bytes, Meta(max_length=MAX_SKILL_BYTES)]


# Largest payload each kind accepts (bytes), checked before anything is parsed.
MAX_BYTES: dict[type, int] = {
    Heartbeat: 256, State: 4096, TrajectoryChunk: 1 << 20, GripperMove: 256, GripperGrasp: 256,
    Stop: 256, Ping: 256, Reply: 4096, CameraImage: MAX_IMAGE_SIDE * MAX_IMAGE_SIDE * 3 + 1024,
    CameraInfo: 4096, Truth: 64 * 1024, JudgeRequest: 256 * 1024, Verdict: 512 * 1024,
    ServoTarget: 512, TeleopTarget: 512, TeleopEvent: 4096, TeleopStatus: 4096,
    LibraryIndex: 4 << 20, SkillBlob: MAX_SKILL_BYTES + 1024,
}
KIND: dict[type, str] = {
    Heartbeat: "heartbeat", State: "state", TrajectoryChunk: "execute", GripperMove: "gripper_move",
    GripperGrasp: "gripper_grasp", Stop: "stop", Ping: "ping", Reply: "reply", CameraImage: "camera image",
    CameraInfo: "camera info", Truth: "sim truth", JudgeRequest: "sim judge", Verdict: "sim verdict",
    ServoTarget: "servo", TeleopTarget: "teleop target", TeleopEvent: "teleop button", TeleopStatus: "teleop status",
    LibraryIndex: "library index", SkillBlob: "library skill",
}

M = TypeVar("M", bound=Message)


class _Header(Struct):
    version: int


_encoder = msgspec.msgpack.Encoder()
_decoders: dict[type, msgspec.msgpack.Decoder] = {cls: msgspec.msgpack.Decoder(cls) for cls in MAX_BYTES}
_header = msgspec.msgpack.Decoder(_Header)


def register(cls: type[Message], kind: str, max_bytes: int) -> None:
    """Make :func:`decode` read ``cls`` too: a protocol built on the bridge's (the supervisor's task
    protocol, ``handloop.service.messages``) shares its versioning, limits and error texts."""
    KIND[cls], MAX_BYTES[cls] = kind, max_bytes
    _decoders[cls] = msgspec.msgpack.Decoder(cls)


def encode(message: Message) -> bytes:
    """The MessagePack bytes of ``message``."""
    return _encoder.encode(message)


def decode(cls: type[M], payload: bytes | bytearray | memoryview) -> M:
    """Parse and validate ``payload`` as a ``cls``; :class:`MessageError` says what is wrong."""
    kind = KIND[cls]
    if len(payload) > MAX_BYTES[cls]:
        raise MessageError(f"{kind}: {len(payload)} bytes, more than the {MAX_BYTES[cls]} a {kind} message may have")
    try:
        msg = _decoders[cls].decode(payload)
    except (msgspec.ValidationError, msgspec.DecodeError) as e:
        # An unknown version explains any field mismatch that follows from it: say that first.
        version = _version(payload)
        if version is not None and version != VERSION:
            raise MessageError(_version_text(kind, version)) from None
        raise MessageError(f"{kind}: {e}") from None
    if msg.version != VERSION:
        raise MessageError(_version_text(kind, msg.version))
    return msg


def _version(payload: bytes | bytearray | memoryview) -> int | None:
    try:
        return _header.decode(payload).version
    except (msgspec.ValidationError, msgspec.DecodeError):
        return None


def _version_text(kind: str, version: int) -> str:
    return f"{kind}: protocol version {version} is not supported (this side speaks version {VERSION}) - at `$.version`"
