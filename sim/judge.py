"""Success of a task, judged by physics: where the block lies, what the robot touched, the lids.

A task succeeded when, at the end:
- the block is at rest (linear speed < :data:`REST_SPEED`, angular < :data:`REST_SPIN`) with all
  its corners inside the sink's inner volume (grown by :data:`VOLUME_MARGIN`);
- the gripper is empty: no finger touches the block;
- nothing collided: every contact episode of a robot body or a block with anything is allowed
  by the step during which it happened (:func:`allowed`);
- the lids are closed again (angle < :data:`LID_CLOSED`) where the task closes them
  (box_to_box: both).

Allowed contacts (everything else involving the robot or a block is a collision):
- a finger with a block, in any step (grasping, holding, releasing);
- a block with the floor or walls of the source while it rests there or is picked (no step,
  pre_sink, pre_source, approach, pickup), and of the sink while it is placed or rests there
  (no step, placedown, leave, post_sink, post_source, safemove);
- a finger with the lid or handle of the source in pre_source / post_source, of the sink in
  pre_sink / post_sink (opening and closing the lids).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np

from handloop.executive import causes
from handloop.executive.scene import Scene
from handloop.sim import panda
from handloop.sim.configurations import BLOCK, SINK, SOURCE
from handloop.sim.observe import observe
from handloop.sim.robot import ContactEvent

REST_SPEED = 0.005  # m/s
REST_SPIN = 0.05  # rad/s
VOLUME_MARGIN = 0.003  # m: a block lying on the floor sinks a fraction of a millimetre into it
LID_CLOSED = np.radians(3.0)
BOUNDARY_TOLERANCE = 0.002  # s
TASK_CLOSES_LIDS: dict[str, tuple[str, ...]] = {"box_to_box": (SOURCE, SINK)}

SOURCE_BLOCK_STEPS = frozenset({None, "pre_sink", "pre_source", "approach", "pickup"})
SINK_BLOCK_STEPS = frozenset({None, "placedown", "leave", "post_sink", "post_source", "safemove"})
LID_STEPS = {SOURCE: frozenset({"pre_source", "post_source"}), SINK: frozenset({"pre_sink", "post_sink"})}
BLOCK_REST_ROLES = frozenset({"floor", "wall"})
LID_ROLES = frozenset({"lid", "handle"})

StepOfTime = Callable[[float], "str | None"] | Sequence[tuple[float, float, str]]


@dataclass
class Collision:
    """A contact the step did not allow: the two bodies, the step, when, and its peak force (N)."""

    a: str
    b: str
    step: str | None
    t_start: float
    t_end: float
    force: float

    def describe(self) -> str:
        """The contact as a verdict's reason."""
        return f"collision {self.a} - {self.b} during {self.step or 'no step'} at t={self.t_start:.3f} s ({self.force:.1f} N)"


@dataclass
class Verdict:
    """The judgement of one run: ``success`` and, if not, every reason; the block's final pose."""

    success: bool
    reasons: list[str]
    block_pose: np.ndarray  # T_world_block at the end
    collisions: list[Collision] = field(default_factory=list)
    cause: str = ""  # the failure's cause (executive.causes): a collision first, then a lid left open, else the end state


class _Parts:
    """Which container and role each part name of a scene belongs to."""

    def __init__(self, scene: Scene) -> None:
        self.of: dict[str, tuple[str, str]] = {}
        for c in scene.containers:
            for p in c.parts() + c.lid_parts():
                self.of[p.name] = (c.id, p.role)
        self.blocks = {b.id for b in scene.blocks}


def _steps_during(step_of_time: StepOfTime | None, t0: float, t1: float) -> list[str | None]:
    """The steps that ran while a contact lasted (None: no step was running).

    A contact overlapping a step by at most :data:`BOUNDARY_TOLERANCE` is not counted in it: the
    contact log and the step boundaries are sampled at different moments.
    """
    if step_of_time is None:
        return [None]
    if callable(step_of_time):
        mid = 0.5 * (t0 + t1)
        times = (min(t0 + BOUNDARY_TOLERANCE, mid), mid, max(t1 - BOUNDARY_TOLERANCE, mid))
        return list(dict.fromkeys(step_of_time(t) for t in times))
    if t1 - t0 <= BOUNDARY_TOLERANCE:
        mid = 0.5 * (t0 + t1)
        return [next((s for a, b, s in step_of_time if a <= mid < b), None)]
    steps, covered = [], 0.0
    for a, b, s in step_of_time:
        overlap = min(b, t1) - max(a, t0)
        if overlap > BOUNDARY_TOLERANCE:
            steps.append(s)
        covered += max(overlap, 0.0)
    if covered < (t1 - t0) - BOUNDARY_TOLERANCE:
        steps.append(None)
    return list(dict.fromkeys(steps))


def allowed(a: str, b: str, step: str | None, parts: _Parts, source: str = SOURCE, sink: str = SINK) -> bool:
    """Whether contact ``a``-``b`` (``a`` the robot body or block) is allowed during ``step``."""
    finger = a in panda.FINGER_BODIES
    if b in parts.blocks:
        return finger
    container, role = parts.of.get(b, (None, None))
    if a in parts.blocks:
        if role not in BLOCK_REST_ROLES:
            return False
        return (container == source and step in SOURCE_BLOCK_STEPS) or (container == sink and step in SINK_BLOCK_STEPS)
    if finger and role in LID_ROLES and container in LID_STEPS:
        return step in LID_STEPS[container]
    return False


def collisions(contacts_log: Iterable[ContactEvent], scene: Scene, step_of_time: StepOfTime | None = None, source: str = SOURCE, sink: str = SINK) -> list[Collision]:
    """Every contact episode not allowed by a step it overlapped, attributed to that step."""
    parts = _Parts(scene)
    out = []
    for ev in contacts_log:
        for step in _steps_during(step_of_time, ev.t_start, ev.t_end):
            if not allowed(ev.a, ev.b, step, parts, source, sink):
                out.append(Collision(ev.a, ev.b, step, ev.t_start, ev.t_end, ev.force))
                break
    return out


def judge(
    sim,
    task: str,
    scene: Scene,
    contacts_log: Iterable[ContactEvent] | None = None,
    step_of_time: StepOfTime | None = None,
    block: str = BLOCK,
    source: str = SOURCE,
    sink: str = SINK,
) -> Verdict:
    """Judge the run that left ``sim`` (a ``SimRobot``) in its current state.

    ``contacts_log`` defaults to every contact episode the sim recorded; ``step_of_time`` maps
    a sim time to the step running then, or lists ``(t_start, t_end, step)`` intervals.
    """
    obs = observe(sim)
    log = sim.contact_log.events if contacts_log is None else contacts_log
    reasons: list[str] = []
    if block not in obs.blocks:
        raise ValueError(f"judge: no block {block!r} in the sim (have: {', '.join(obs.blocks) or 'none'})")
    T = obs.blocks[block]
    lin, ang = obs.block_speeds[block]
    if lin > REST_SPEED or ang > REST_SPIN:
        reasons.append(f"{block} is not at rest ({lin * 1000:.1f} mm/s, {ang:.2f} rad/s)")
    size = np.asarray(scene.block(block).size)
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * size / 2
    corners_world = corners @ T[:3, :3].T + T[:3, 3]
    snk = scene.container(sink)
    outside = [c for c in corners_world if not snk.contains_point(obs.containers[sink], c, VOLUME_MARGIN)]
    if outside:
        x, y, z = T[:3, 3]
        reasons.append(f"{block} is not inside {sink}: centre at ({x:.3f}, {y:.3f}, {z:.3f}), {len(outside)} of 8 corners outside")
    fingers = obs.finger_contacts.get(block, ())
    if fingers:
        reasons.append(f"gripper not empty: {', '.join(fingers)} still touch {block}")
    found = collisions(log, scene, step_of_time, source, sink)
    for c in found:
        reasons.append(c.describe())
    open_lids = []
    for cid in TASK_CLOSES_LIDS.get(task, ()):
        angle = obs.lid_angles.get(cid)
        if angle is not None and angle > LID_CLOSED:
            open_lids.append(cid)
            reasons.append(f"lid of {cid} is open ({np.degrees(angle):.1f} deg)")
    cause = ("" if not reasons else causes.COLLISION_IN_SIM if found else causes.LID_NOT_CLOSED if open_lids
             else causes.END_STATE_FAILED)
    return Verdict(not reasons, reasons, T, found, cause)
