"""The supervisor's task protocol: one schema per key, versioned and validated like the bridge's.

A supervisor (``handloop task``, a cell controller, a script) sends :class:`TaskRequest` and
:class:`InstantAction` queries and reads :class:`TaskState` and :class:`ExecutiveState` streams.
Every payload is a MessagePack map with ``version: 1``; :func:`decode` refuses other versions,
unknown or missing fields, wrong types, out-of-range numbers, names that are not one key chunk,
and payloads over the kind's size limit, naming the field (``task request: Expected `str` of
length <= 64 - at `$.sink```). Requests come from the network and are untrusted: nothing in one is
a path or XML; trees are named, and looked up among the installed and configured ones only.
docs/protocol.md ("The supervisor's task protocol") is the reference.
"""

from __future__ import annotations

import re
from typing import Annotated, Literal

from msgspec import UNSET, Meta, Struct, UnsetType

from handloop.executive.bridge import messages as bridge
from handloop.executive.bridge.messages import Message, MessageError, decode, encode  # noqa: F401  (one place to import from)

VERSION = bridge.VERSION

# A name that is one zenoh key chunk (task ids appear in keys: task/state/<task_id>).
_CHUNK = r"^[A-Za-z0-9_][A-Za-z0-9_.-]*$"
TaskId = Annotated[str, Meta(min_length=1, max_length=64, pattern=_CHUNK)]
Ident = Annotated[str, Meta(max_length=64, pattern=r"^([A-Za-z0-9_][A-Za-z0-9_.-]*)?$")]  # "" : not given
Text = Annotated[str, Meta(max_length=2000)]
Stamp = Annotated[float, Meta(ge=0.0, le=1e11)]  # wall clock, s since the epoch
Count = Annotated[int, Meta(ge=0, le=2**63 - 1)]
Priority = Annotated[int, Meta(ge=0, le=9)]

ALL = "all"  # a loop task's object: every object in the source
Stack = Literal["never", "when_full", "always"]  # a loop task's stacking (executive.sink_places.STACK_MODES)

Status = Literal["queued", "running", "paused", "succeeded", "failed", "cancelled", "teach_in_needed"]
FINAL: frozenset[str] = frozenset({"succeeded", "failed", "cancelled"})
Action = Literal["cancel", "pause", "resume", "teach"]
ExecutiveMode = Literal["idle", "busy", "paused", "teach_in", "robot_lost"]


class _Asked(Message, forbid_unknown_fields=True, kw_only=True):
    """What a task asks for: the request's content, repeated in every state of the task."""

    kind: Ident = ""
    tree: Ident = ""
    source: Ident = ""
    sink: Ident = ""
    object: Ident = ""
    priority: Priority = 0
    # A loop task's stacking in the sink (as ``handloop demo --stack``): never side by side only,
    # when_full on top of the objects there once no floor place is free, always on top first. Left
    # out (never) of every message that does not ask for it, whose encoding stays what it was.
    stack: Stack | UnsetType = UNSET


class TaskRequest(_Asked, forbid_unknown_fields=True, kw_only=True):
    """Supervisor -> executive (query ``task/request``): move an object from a source to a sink.

    ``task_id`` is the sender's: the same id with the same content again is acknowledged (not
    queued twice), with other content refused. ``kind`` names the task kind (its installed tree,
    and the task kind its skill is looked up under); ``tree`` names another installed or
    configured tree to run instead. ``source``, ``sink`` and ``object`` may be left empty when the
    cell holds exactly one candidate. Higher ``priority`` runs first; equal ones in arrival order.
    """

    task_id: TaskId

    def __post_init__(self) -> None:
        if not self.kind and not self.tree:
            raise ValueError("give the task kind (or a tree by name) - at `$.kind`")

    def content(self) -> dict:
        """What the request asks for (not how it was framed): compared for a repeated task id."""
        asked = {f: getattr(self, f) for f in _Asked.__struct_fields__ if f != "version"}
        return {**asked, "stack": self.stacking}

    @property
    def stacking(self) -> str:
        """The stacking asked for (never when left out)."""
        return "never" if self.stack is UNSET else self.stack


class TaskReply(Message, forbid_unknown_fields=True, kw_only=True):
    """Executive -> supervisor, the answer to a task request: accepted (and where it is) or rejected."""

    task_id: Annotated[str, Meta(max_length=64)]  # "" when the request could not be read
    accepted: bool
    duplicate: bool = False  # the same request was accepted before: this is its acknowledgement
    status: Status | None = None
    position: Count = 0  # place in the queue, 1 = next (0: not queued)
    reason: Text = ""  # why it was rejected
    field: Annotated[str, Meta(max_length=64)] = ""  # the request's field at fault
    source: Ident = ""  # the roles as the executive resolved them
    sink: Ident = ""
    object: Ident = ""


class InstantAction(Message, forbid_unknown_fields=True, kw_only=True):
    """Supervisor -> executive (query ``task/action``): act now, between ticks.

    ``cancel`` a task (queued: it leaves the queue; running: its step halts and the robot stops);
    ``pause`` the executive (the running task stops at the end of its current step, no queued task
    starts) and ``resume`` it; ``teach`` starts the teach-in a ``teach_in_needed`` task waits for.
    ``task_id`` is required for cancel and teach; with pause and resume it must name the running task.
    """

    action: Action
    task_id: Ident = ""


class ActionReply(Message, forbid_unknown_fields=True, kw_only=True):
    """Executive -> supervisor: the instant action was taken, or why not."""

    action: Annotated[str, Meta(max_length=16)]
    task_id: Ident = ""
    accepted: bool
    reason: Text = ""


class StepState(Struct, forbid_unknown_fields=True, kw_only=True):
    """One step of a finished run."""

    name: Annotated[str, Meta(max_length=128)]
    status: Annotated[str, Meta(max_length=16)]  # SUCCESS, FAILURE, HALTED
    duration_s: Annotated[float, Meta(ge=0.0, le=1e7)]
    reason: Text = ""


class RunSummary(Struct, forbid_unknown_fields=True, kw_only=True):
    """The run report at the end of a task: the tree's outcome and, from a sim, the judge's."""

    success: bool  # the tree succeeded and (if the robot judges) the judge agrees
    steps: Annotated[list[StepState], Meta(max_length=1000)] = []
    duration_s: Annotated[float, Meta(ge=0.0, le=1e7)] = 0.0
    plan_ms: Annotated[float, Meta(ge=0.0, le=1e9)] = 0.0
    reasons: Annotated[list[Text], Meta(max_length=100)] = []
    judged: bool = False  # the robot judged the run (a sim does)
    verdict_success: bool = False
    verdict_reasons: Annotated[list[Text], Meta(max_length=100)] = []


ObjectStatus = Literal["waiting", "moving", "moved", "skipped", "not pickable", "dropped"]
SETTLED: frozenset[str] = frozenset({"moved", "skipped", "not pickable", "dropped"})  # no longer changes
Note = Annotated[str, Meta(max_length=500)]
MAX_LOOP_OBJECTS = 64  # objects a loop task reports (and so may have in its source)


class ObjectState(Struct, forbid_unknown_fields=True, kw_only=True):
    """One object of a loop task: what became of it so far.

    ``status``: waiting (not chosen yet), moving (the current one), and once settled moved (in
    the sink), skipped (given up after its transfer failed twice), not pickable (the fingers do
    not fit around it or its approach does not plan) or dropped (it fell where no retry reaches).
    """

    object: TaskId
    status: ObjectStatus
    attempts: Annotated[int, Meta(ge=0, le=1000)] = 0  # transfers started for it
    place: Annotated[int, Meta(ge=0, le=100000)] | None = None  # its place in the sink (sink_places' index)
    reason: Note = ""  # skipped, not pickable, dropped: why
    cause: Annotated[str, Meta(max_length=32)] = ""  # the reason's cause (executive.causes), "" when nothing failed
    lies: Ident = ""  # where it was last found: a container's id, gripper, table, outside, unknown (lost); "": not settled
    failures: Annotated[list[Note], Meta(max_length=4)] = []  # per failed attempt: the step and its unmet condition
    cycle_s: Annotated[float, Meta(ge=0.0, le=1e7)] | None = None  # chosen to settled, s (robot clock)
    on: Ident | UnsetType = UNSET  # a stacking loop task: the object it was set on (left out when on the floor)


class LoopProgress(Struct, forbid_unknown_fields=True, kw_only=True):
    """A loop task's progress over its objects (``TaskState.loop``): the current one, the counts,
    each object's state, and at the end why the loop ended."""

    current: Ident = ""  # the object being moved now ("" between objects)
    moved: Annotated[int, Meta(ge=0, le=MAX_LOOP_OBJECTS)] = 0
    left: Annotated[int, Meta(ge=0, le=MAX_LOOP_OBJECTS)] = 0  # waiting or moving: still to settle
    objects: Annotated[list[ObjectState], Meta(max_length=MAX_LOOP_OBJECTS)] = []
    ended: Text = ""  # why the loop ended (empty(source) holds, the sink is full, nothing left can be picked)


class TaskState(_Asked, forbid_unknown_fields=True, kw_only=True):
    """Executive -> supervisor (``task/state/<task_id>``), on every change and at least every second
    while the task is not final: where the task stands."""

    task_id: TaskId
    seq: Count  # per task, increasing: an older state never overwrites a newer one
    stamp: Stamp
    status: Status  # (kind, tree, source, sink, object, priority: as asked, the roles resolved)
    position: Count = 0  # place in the queue while queued, 1 = next
    step: Annotated[str, Meta(max_length=128)] = ""  # the current step ("" between steps)
    step_status: Annotated[str, Meta(max_length=16)] = ""  # running, waiting (held by a pause)
    steps_done: Count = 0
    steps_total: Count = 0  # step nodes in the tree
    reason: Text = ""  # why it failed, was cancelled or waits
    failed_step: Annotated[str, Meta(max_length=128)] = ""
    report: RunSummary | None = None  # at the end of a run
    live_tree: Annotated[str, Meta(max_length=16384)] = ""  # the tree with its nodes' statuses while it runs
    accepted_at: Stamp = 0.0
    started_at: Stamp = 0.0
    ended_at: Stamp = 0.0
    # Only in a loop task's states (left out of the encoding otherwise, so a single-object task's
    # states are what they were before loop tasks): its progress object by object.
    loop: LoopProgress | UnsetType = UNSET


class ExecutiveState(Message, forbid_unknown_fields=True, kw_only=True):
    """Executive -> anyone (``executive/state``), on every change and every second."""

    executive: Annotated[str, Meta(min_length=1, max_length=64)]  # this service's session id
    seq: Count
    stamp: Stamp
    state: ExecutiveMode
    task_id: Ident = ""  # the task it is running (or that waits for a teach-in)
    queued: Count = 0
    reason: Text = ""  # e.g. why the robot counts as lost


class StatusQuery(Message, forbid_unknown_fields=True, kw_only=True):
    """Supervisor -> executive (query ``task/status``): one task's state, or the newest ``limit``."""

    task_id: Ident = ""
    limit: Annotated[int, Meta(ge=1, le=1000)] = 100


class TaskList(Message, forbid_unknown_fields=True, kw_only=True):
    """Executive -> supervisor, the answer to a status query (oldest first)."""

    tasks: Annotated[list[TaskState], Meta(max_length=1000)] = []
    executive: ExecutiveState | None = None
    reason: Text = ""  # why none: an unknown task id, an unreadable query


for _cls, _kind, _bytes in (
    (TaskRequest, "task request", 1024), (TaskReply, "task reply", 4096),
    (InstantAction, "instant action", 256), (ActionReply, "action reply", 4096),
    (TaskState, "task state", 256 * 1024), (ExecutiveState, "executive state", 4096),
    (StatusQuery, "status query", 256), (TaskList, "task list", 64 * 1024 * 1024),
):
    bridge.register(_cls, _kind, _bytes)

_AT = re.compile(r"at `\$\.([A-Za-z_]+)")
_FIELD = re.compile(r"field `([A-Za-z_]{1,64})`")


def field_of(error: MessageError | str) -> str:
    """The top-level field a decode error names (``sink`` for ``... - at `$.sink```, ``loop`` for
    anything wrong inside it, else an unknown or missing top-level field's name; "" if none)."""
    found = _AT.search(str(error)) or _FIELD.search(str(error))
    return found.group(1) if found else ""
