"""Teach-in over zenoh: the teacher's teleoperation stream in, a stored skill out (paper 3.3).

The executive records what the robot did while the teacher's hand drove it
(:class:`~handloop.executive.bridge.teleop.TeleopLink`), turns the recording into a
:class:`~handloop.skills.demonstration.Demonstration` (TCP poses by the executive's forward
kinematics of the measured joints; the task description, the source and sink poses and where
the object stood at the grasp from the world the executive knows), asks a sim to judge it when one serves the robot, learns it
and stores both skill variants in the library. docs/teach-in.md shows the data flow.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np
import zenoh

from handloop.executive.bridge import messages as m
from handloop.executive.bridge.client import ZenohRobot
from handloop.executive.bridge.run import ask_judge
from handloop.executive.bridge.teleop import Recording, TeachInError, TeleopLink
from handloop.executive.bridge.truth import poses as truth_poses
from handloop.executive.motion.kinematics import ArmKinematics
from handloop.executive.scene import Scene

from .demonstration import Demonstration, DemonstrationError, DemonstrationRecorder, ObjectPoses, TaskDescription
from .learn import LearnResult, learn
from .library import LibraryError
from .segmentation import SegmentationError


@dataclass
class Roles:
    """Which containers and object of the scene the teach-in is about."""

    task: str  # the task kind, e.g. crate_to_crate
    source: str
    sink: str
    object: str

    def describe(self, scene: Scene) -> TaskDescription:
        src, snk, obj = scene.container(self.source), scene.container(self.sink), scene.block(self.object)
        return TaskDescription(kind=self.task, object_id=obj.id, object_size=tuple(float(v) for v in obj.size),
                               source_id=src.id, source_kind=src.kind, sink_id=snk.id, sink_kind=snk.kind)


@dataclass
class TeachInResult:
    demo: Demonstration
    learned: LearnResult | None  # None when only recorded
    verdict: m.Verdict | None  # the sim's judgement (None: no sim judged)
    skill_ids: list[int]
    targets: int  # hand targets forwarded to the robot


MOVED_M = 0.005  # the object has left where it stood once it is this far from it (a lift, not the fingers centring it)
TRACK_S = 900.0  # the object's poses kept while recording (at the sim's 50 Hz of truth: 45 000)


class ObjectTrack:
    """The poses of one object in the sim's ground truth (``sim/truth``) while a teach-in records,
    stamped in the robot's clock: where it stood when the grasp that took it closed
    (:meth:`at_grasp`), and where it lies now (:meth:`newest`)."""

    def __init__(self, session: zenoh.Session, robot: str, obj: str, rate_hz: float = 50.0) -> None:
        from handloop.executive.bridge.keys import Keys

        self.object = obj
        self._poses: deque[tuple[float, np.ndarray]] = deque(maxlen=int(TRACK_S * rate_hz))
        self._lock = threading.Lock()
        self._sub = session.declare_subscriber(Keys(robot).sim_truth, self._put)

    def _put(self, sample: zenoh.Sample) -> None:
        try:
            t = m.decode(m.Truth, sample.payload.to_bytes())
        except m.MessageError:  # (the executive's own truth reader reports bad messages)
            return
        pose = t.blocks.get(self.object)
        if pose is not None:
            with self._lock:
                self._poses.append((t.stamp, np.reshape(pose, (4, 4))))

    def at_grasp(self, grasps: list[float]) -> np.ndarray | None:
        """Where the object stood when the grasp that took it closed (:func:`pose_at_grasp`)."""
        with self._lock:
            return pose_at_grasp(list(self._poses), grasps)

    def newest(self) -> np.ndarray | None:
        with self._lock:
            return self._poses[-1][1] if self._poses else None

    def close(self) -> None:
        try:
            self._sub.undeclare()
        except Exception:  # already gone with a closed session
            pass


def pose_at_grasp(poses: list[tuple[float, np.ndarray]], grasps: list[float]) -> np.ndarray | None:
    """Where an object seen at ``poses`` (stamp, T_world_object; oldest first) stood at the last of
    the ``grasps`` (times) before it left where it first stood: the grasp that took it (a lid's
    handle grasped before does not count). None: it was not seen before that grasp, or no grasp came
    before it left."""
    if not poses:
        return None
    start = poses[0][1][:3, 3]
    left = next((t for t, T in poses if np.linalg.norm(T[:3, 3] - start) > MOVED_M), np.inf)
    taken = [t for t in grasps if t <= left]
    before = [T for t, T in poses if taken and t <= taken[-1]]
    return before[-1] if before else None


def object_poses(roles: Roles, scene: Scene, T_world_source: np.ndarray, recording: Recording,
                 track: ObjectTrack | None) -> ObjectPoses:
    """Where the teach-in's object stood at the grasp and came to rest: from the sim's truth when
    it tracked the object, else where the executive's world has it (the scene's layout, in the
    source where it stands now), with nothing known of where it came to rest."""
    grasps = [recording.stamp0 + t for t, kind, *_ in recording.events if kind == "grasp"]
    seen = track.at_grasp(grasps) if track is not None else None
    if seen is not None:
        return ObjectPoses(seen, track.newest(), "sim truth")
    block = scene.block(roles.object)
    return ObjectPoses(T_world_source @ block.T_container(scene.container(roles.source)), None, "scene layout")


def demonstration(recording: Recording, task: TaskDescription, T_world_source: np.ndarray, T_world_sink: np.ndarray,
                  metadata: dict[str, Any] | None = None, kinematics: ArmKinematics | None = None,
                  object_poses: ObjectPoses | None = None) -> Demonstration:
    """The demonstration of a teach-in's recording (TCP poses by forward kinematics)."""
    arm = kinematics or ArmKinematics()
    rec = DemonstrationRecorder()
    for t, q, w, c in zip(recording.t, recording.q, recording.gripper_width, recording.gripper_command):
        q = np.asarray(q, float)
        rec.sample(t, arm.fk(q), q, w, c)
    for t, kind, width, force in recording.events:
        rec.event(t, kind, width, force)  # type: ignore[arg-type]  # grasp | release, checked by the link
    for t, step in recording.marks:
        rec.mark(t, step)
    try:
        return rec.finish(task, np.asarray(T_world_source, float), np.asarray(T_world_sink, float), metadata, object_poses)
    except DemonstrationError as e:
        raise TeachInError(f"teach-in: the recording is not a usable demonstration: {e}") from None


def teach_in(session: zenoh.Session, robot: ZenohRobot, roles: Roles, scene: Scene, *, truth: Any = None,
             library: Any = None, timeout: float = 600.0, judge: bool = True,
             cancelled: Callable[[], bool] | None = None) -> TeachInResult:
    """Record one demonstration from the teacher's stream on ``robot`` (ready), judge, learn, store.

    ``truth`` (a :class:`~handloop.executive.bridge.truth.ZenohTruth`) gives the source and sink
    poses as the sim has them, and the object's at the grasp (:class:`ObjectTrack`); without it
    the scene's are taken. ``library`` (a
    :class:`~handloop.skills.library.SkillLibrary`) receives both skill variants; without it
    the demonstration is only learned. The teacher hears the outcome on ``teleop/status``.
    Raises :class:`TeachInError` (the teacher is told why).
    """
    arm = ArmKinematics()
    link = TeleopLink(session, robot, tcp=arm.fk)
    track = ObjectTrack(session, robot.name, roles.object) if truth is not None else None
    try:
        wall0 = time.perf_counter()
        rec = link.record(timeout=timeout, cancelled=cancelled)
        T_src, T_snk = _poses(scene, roles, truth)
        verdict = None
        if judge:
            spans = [m.StepSpan(name=s[:128], t_start=a, t_end=b) for a, b, s in rec.intervals()]
            verdict = ask_judge(session, robot.name, f"{robot.executive_id}-teach-in", spans)
            if verdict is not None and not verdict.success:
                raise TeachInError("teach-in: the demonstration failed in the sim: " + "; ".join(verdict.reasons))
        metadata = {"teacher": "teleop stream", "robot": robot.name, "hand_targets": rec.targets,
                    "recorded_wall_s": round(time.perf_counter() - wall0, 2)}
        if verdict is not None:
            metadata["judged"] = {"success": verdict.success, "block_pose": list(verdict.block_pose)}
        poses = object_poses(roles, scene, T_src, rec, track)
        demo = demonstration(rec, roles.describe(scene), T_src, T_snk, metadata, arm, poses)
        link.announce("learning", f"{len(demo.t)} samples, {len(demo.marks)} marks, {len(demo.events)} gripper events")
        try:
            learned = learn(demo, demo_path=f"zenoh:{robot.name}/teleop")
        except (SegmentationError, DemonstrationError, ValueError) as e:
            raise TeachInError(f"teach-in: learning failed: {e}") from None
        ids = library.add(learned.skill, learned.baseline) if library is not None else []
        link.announce("stored", f"skill {ids[0]} ({len(learned.skill.rules)} rules)" if ids else "learned, not stored",
                      skill=str(ids[0]) if ids else "")
        return TeachInResult(demo, learned, verdict, ids, rec.targets)
    except Exception as e:  # whatever ended it, the teacher hears why
        link.announce("failed", str(e) or type(e).__name__)
        raise
    finally:
        link.close()
        if track is not None:
            track.close()


def _poses(scene: Scene, roles: Roles, truth: Any) -> tuple[np.ndarray, np.ndarray]:
    """Source and sink poses as the world has them now (the sim's truth, else the scene)."""
    newest = truth.newest() if truth is not None else None
    poses = {} if newest is None else truth_poses(newest.containers)
    return (poses.get(roles.source, scene.container(roles.source).T_world),
            poses.get(roles.sink, scene.container(roles.sink).T_world))


class StreamTeachIn:
    """The teach-in ``handloop serve`` runs for a task that waits for its skill.

    Called with the service's job (``task`` with ``task_kind``, ``source``, ``sink``,
    ``object``; the ready ``robot``; its zenoh ``session``; the cell's ``scene``; ``cancelled``),
    it records from the teleoperation stream, learns, stores both variants in the library that
    ``library()`` opens, and returns ``taught(skill id, transported, judged)`` (the service's
    :class:`~handloop.service.teach.Taught`): whether the demonstration itself carried the object
    over, so the waiting task is done by it. Failures raise ``error`` (the service's own teach-in
    error, so it fails the task with the reason).
    """

    def __init__(self, library: Callable[[], Any], timeout: float = 600.0, error: type[Exception] = TeachInError,
                 taught: Callable[[str, bool, bool], Any] = lambda skill, transported, judged: skill) -> None:
        # error and taught are the service's own types (skills does not import the service)
        self.library, self.timeout, self.error, self.taught = library, timeout, error, taught

    def __call__(self, job: Any) -> Any:
        from handloop.executive.bridge.truth import ZenohTruth

        t = job.task
        truth = ZenohTruth(job.session, job.robot.name)
        lib = self.library()
        try:
            result = teach_in(job.session, job.robot, Roles(t.task_kind, t.source, t.sink, t.object), job.scene,
                              truth=truth, library=lib, timeout=self.timeout, cancelled=job.cancelled)
        except (TeachInError, LibraryError) as e:
            raise self.error(str(e)) from None
        finally:
            truth.close()
            lib.close()
        return self.taught(str(result.skill_ids[0]), transported(result), result.verdict is not None)


def transported(result: TeachInResult) -> bool:
    """Whether the demonstration itself carried the object from source to sink.

    A sim's judge decides when there is one; a real robot has none, and there the teacher's grasp
    followed by a release is the transport (the object has left the source).
    """
    if result.verdict is not None:
        return result.verdict.success
    kinds = [e.kind for e in result.demo.events]
    return "grasp" in kinds and "release" in kinds[kinds.index("grasp"):]
