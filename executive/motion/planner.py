"""Plan one rule end to end: its parts (world-frame TCP paths and gripper actions) -> MotionPlan.

For every :class:`~executive.segment.CartesianPath`: waypoints -> IK (pinocchio) -> timing (a
jerk-limited spline within the Panda's limits, ruckig where a start is not at rest) -> collision
check (numpy bounds, python-fcl where they cannot decide) of every waypoint and of the timed
motion between them, so what is checked is what the robot will execute. The trajectory is
lazy: its 1 kHz samples are computed when it is executed. The smoothed trajectory's deviation
from the taught path is measured on request (:attr:`MotionPlan.deviation`).
:class:`~executive.segment.GripperAction` parts pass through and change the planning scene:
after a ``grasp`` the block nearest the TCP becomes the held object, after ``release``/``open``
it stays where the TCP put it.

A path that fails (unreachable, collision, limits) is handed to the planner's ``repair``, if it
has one, which may plan it differently where the taught shape does not matter
(:mod:`executive.motion.repair`); the plan lists what was changed in :attr:`MotionPlan.repairs`.

Nothing is sent anywhere: the step nodes send a :class:`MotionPlan`'s items to the robot, and send
nothing when :meth:`TrajectoryPlanner.plan` raises :class:`PlanningError`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Literal, Protocol

import numpy as np

from handloop.executive.motion import care
from handloop.executive.motion.allowed import AllowedContacts
from handloop.executive.motion.collision import CollisionChecker, Hit, SweptMotion, PlanningScene
from handloop.executive.motion.deviation import path_deviation, worst
from handloop.executive.motion.ik import IKError, IKOptions, IKPath, PathIK, resample
from handloop.executive.motion.kinematics import ArmKinematics
from handloop.executive.motion.limits import Limits
from handloop.executive.motion.pace import paced_path
from handloop.executive.motion.timing import TimeParametrizer, TimingError
from handloop.executive.robot import JointTrajectory, sample_times
from handloop.executive.segment import CartesianPath, GripperAction, Part

if TYPE_CHECKING:
    from handloop.executive.motion.repair import Repaired

FailureKind = Literal["unreachable", "collision", "limits"]
STAGES = ("waypoints", "ik", "timing", "collision")
GRASP_REACH = 0.05  # m: a grasp holds the nearest block whose centre is this close to the TCP
_NONE = care.Contacts()


class PlanningError(Exception):
    """A rule that cannot be executed as planned, with what a person needs to act on it.

    ``sample`` is the index in the part's own path (``CartesianPath.t``) nearest to where it
    failed; ``pose`` the wanted TCP pose there; ``bodies`` the two bodies of a collision.
    """

    def __init__(self, step: str, part: str, kind: FailureKind, message: str, sample: int | None = None,
                 bodies: tuple[str, str] | None = None, pose: np.ndarray | None = None) -> None:
        super().__init__(message)
        self.step = step
        self.part = part
        self.kind = kind
        self.sample = sample
        self.bodies = bodies
        self.pose = pose
        self.message = message


@dataclass
class MotionPlan:
    """What one rule sends to the robot, in order, and how planning went."""

    step: str
    items: list[JointTrajectory | GripperAction]
    scene: PlanningScene  # the planning scene after the rule (held object, finger opening)
    q_end: np.ndarray
    # Per stage (waypoints, ik, timing, collision, total): wall-clock ms, and "cpu/<stage>" this
    # thread's CPU ms (what other processes on the machine inflate less).
    ms: dict[str, float] = field(default_factory=dict)
    counts: dict[str, int] = field(default_factory=dict)  # waypoints, samples, fcl_queries, ruckig_calls
    # What the deviation report is computed from, when first asked for.
    _paths: list[tuple] = field(default_factory=list, repr=False)
    _deviation: dict[str, float] | None = field(default=None, repr=False)
    repairs: list[str] = field(default_factory=list)  # what a repair changed, per repaired path

    @property
    def deviation(self) -> dict[str, float]:
        """max_joint_rad, max_tcp_mm, bound_mm over the rule's paths (:mod:`executive.motion.deviation`).

        Computed on first access (about 0.3 ms per path): it is a report, not part of planning.
        """
        if self._deviation is None:
            self._deviation = worst([path_deviation(*p) for p in self._paths])
        return self._deviation

    @property
    def trajectories(self) -> list[JointTrajectory]:
        return [x for x in self.items if isinstance(x, JointTrajectory)]

    @property
    def duration(self) -> float:
        return sum(tr.duration for tr in self.trajectories)


class PathRepair(Protocol):
    """Another plan for a path that failed as adapted, or None (:mod:`executive.motion.repair`)."""

    def repair(self, planner: "TrajectoryPlanner", step: str, part: CartesianPath, q: np.ndarray, scene: PlanningScene,
               allowed: AllowedContacts, ms: dict, dev: list, counts: dict, why: str) -> "Repaired | None": ...


class TrajectoryPlanner:
    """Turns rule parts into time-stamped joint trajectories for one arm.

    ``panda``: the arm's kinematics (default the Panda); ``limits`` default to that arm's robot
    model's limits, so a planner for another robot model follows its limits and home.
    """

    def __init__(self, limits: Limits | None = None, speed: float = 1.0, ik_options: IKOptions = IKOptions(),
                 clearance: float = 0.005, panda: ArmKinematics | None = None, repair: "PathRepair | None" = None) -> None:
        self.panda = panda or ArmKinematics()
        self.repair = repair  # asked for another plan of a path that fails as adapted (None: refuse)
        limits = limits or Limits.of(self.panda.robot)
        self.limits = limits
        self.speed = speed
        self.ik = PathIK(self.panda, limits, ik_options)
        self.collision = CollisionChecker(self.panda, clearance=clearance)
        self.timing = TimeParametrizer(limits)

    def plan(self, step: str, parts: list[Part], q_start: np.ndarray, scene: PlanningScene,
             allowed: AllowedContacts) -> MotionPlan:
        """Plan every part of ``step`` from joint state ``q_start``. Raises :class:`PlanningError`."""
        t_start = (time.perf_counter(), time.thread_time())
        ms = dict.fromkeys(STAGES + tuple("cpu/" + s for s in STAGES), 0.0)
        dev: list[tuple] = []
        counts = {"waypoints": 0, "samples": 0, "fcl_queries": 0, "ruckig_calls": 0}
        q = np.asarray(q_start, float).copy()
        items: list[JointTrajectory | GripperAction] = []
        repairs: list[str] = []
        queries0 = self.collision.checks
        contacts = care.contacts_of(step, parts)  # where the rule touches things: care zones (pace)
        for i, part in enumerate(parts):
            if isinstance(part, GripperAction):
                scene = self._gripper(step, part, q, scene)
                items.append(part)
                continue
            if not isinstance(part, CartesianPath):
                raise TypeError(f"{step}: part {part!r} is neither a CartesianPath nor a GripperAction")
            arc = _arc_after(parts, i, contacts)
            followed = (lambda q_end, arc=arc, scene=scene: self._arc_error(step, parts, arc, q_end, scene, allowed) is None
                        ) if arc is not None else None
            try:
                done = self._path(step, part, q, scene, allowed, ms, dev, counts, contacts.get(i))
                if done is not None and arc is not None:
                    # The lid's arc after the grasp is dictated by its hinge and never repaired, so
                    # the way to the handle must end in a posture the arc can be followed from.
                    arc_error = self._arc_error(step, parts, arc, done[1], scene, allowed)
                    if arc_error is not None:
                        raise arc_error
            except PlanningError as e:
                if contacts.get(i, _NONE).lid or self.repair is None:
                    raise  # a path holding a lid's handle follows the lid's arc: nothing to repair
                why = e.kind if e.part == part.name else f"{e.part} {e.kind} from where it ended"
                fixed = self.repair.repair(self, step, part, q, scene, allowed, ms, dev, counts, why, accept=followed)
                if fixed is None:
                    raise
                items += fixed.trajectories
                q = fixed.q_end
                repairs.append(fixed.note)
                continue
            if done is not None:
                items.append(done[0])
                q = done[1]
        counts["fcl_queries"] = self.collision.checks - queries0
        ms["total"], ms["cpu/total"] = 0.0, 0.0
        _lap(ms, "total", t_start)
        return MotionPlan(step, items, scene, q, ms, counts, dev, repairs=repairs)

    # --- one path -----------------------------------------------------------------------
    def _path(self, step: str, part: CartesianPath, q: np.ndarray, scene: PlanningScene, allowed: AllowedContacts,
              ms: dict, dev: list, counts: dict, contacts: care.Contacts | None = None) -> tuple[JointTrajectory, np.ndarray] | None:
        clock = (time.perf_counter(), time.thread_time())
        wp = resample(part.t, part.T, self.ik.opt)
        t_wp, T_wp = wp.t, wp.T
        clock = _lap(ms, "waypoints", clock)
        try:
            ikp = self.ik.solve(t_wp, T_wp, q)
        except IKError as e:
            raise self._error(step, part, "unreachable", e.sample, t_wp, e.pose, e.reason) from None
        clock = _lap(ms, "ik", clock)
        counts["waypoints"] += len(t_wp)
        if len(t_wp) < 2:
            return None
        try:
            if self.speed == 1.0:  # the demonstration's own timing
                timed = self.timing.follow(ikp.t, ikp.q, speed=1.0, name=part.name, cart_peaks=wp.peaks, hold=wp.hold)
            else:  # re-timed along the path up to the limits, slower in care zones (executive.motion.pace)
                t = paced_path(ikp.t, ikp.q, ikp.T_target, self.timing, self.speed, scene, contacts)
                timed = self.timing.follow(t, ikp.q, tcp=ikp.T_target, name=part.name,
                                           hold=(wp.hold[0] / self.speed, wp.hold[1] / self.speed))
        except TimingError as e:
            raise self._error(step, part, "limits", e.sample, t_wp, T_wp[e.sample], e.reason) from None
        clock = _lap(ms, "timing", clock)
        traj = timed.trajectory  # lazy: its 1 kHz samples are computed when it is executed
        counts["ruckig_calls"] += timed.ruckig_calls
        counts["samples"] += len(sample_times(traj.duration, self.timing.rate))
        world = self.collision.compile(scene, allowed)
        motion = SweptMotion.timed(ikp.q, timed.tv, timed.motion, timed.waypoint_times, self.timing.rate, timed.peaks)
        hit = self.collision.check_path(motion, ikp.joints, world)
        _lap(ms, "collision", clock)
        if hit is not None:
            raise self._collision(step, part, hit, t_wp, ikp)
        dev.append((self.panda, part, ikp.t, timed, world.rho))
        return traj, timed.motion.end[0].copy()

    def _arc_error(self, step: str, parts: list[Part], arc: int, q: np.ndarray, scene: PlanningScene,
                   allowed: AllowedContacts) -> "PlanningError | None":
        """Why lid path ``parts[arc]`` cannot be followed after the gripper actions before it from
        joint state ``q`` (None when it can)."""
        k = arc - 1
        while k > 0 and isinstance(parts[k - 1], GripperAction):
            k -= 1
        for action in parts[k:arc]:
            scene = self._gripper(step, action, q, scene)
        try:
            self._path(step, parts[arc], q, scene, allowed, {s: 0.0 for s in STAGES + tuple("cpu/" + s for s in STAGES)},
                       [], dict.fromkeys(("waypoints", "samples", "ruckig_calls"), 0), care.Contacts(lid=True))
        except PlanningError as e:
            return e
        return None

    # --- gripper --------------------------------------------------------------------------
    def _gripper(self, step: str, action: GripperAction, q: np.ndarray, scene: PlanningScene) -> PlanningScene:
        T_tcp = self.panda.fk(q)
        if action.kind == "grasp":  # on the nearest block, or a lid's handle (the lid then moves with the hand)
            graspable = scene.blocks() + [o for o in scene.obstacles if o.role == "handle"]
            if not graspable:
                return scene
            d = [np.linalg.norm(b.T[:3, 3] - T_tcp[:3, 3]) for b in graspable]
            k = int(np.argmin(d))
            if d[k] > GRASP_REACH:
                return scene  # closing on nothing: the grasp's own check will fail on the robot
            if graspable[k].role == "handle":
                return scene.grasp_handle(graspable[k].name.split("/", 1)[0], action.width)
            return scene.grasp(graspable[k].name, T_tcp, action.width)
        return scene.release(T_tcp, action.width)

    # --- errors -------------------------------------------------------------------------
    def _error(self, step: str, part: CartesianPath, kind: FailureKind, i: int, t_wp: np.ndarray,
               pose: np.ndarray | None, reason: str, bodies: tuple[str, str] | None = None) -> PlanningError:
        sample = _path_sample(part, t_wp, i)
        msg = f"{step}: sample {sample} of {part.name}: {reason} (t = {t_wp[min(i, len(t_wp) - 1)]:.2f} s)"
        return PlanningError(step, part.name, kind, msg, sample, bodies, None if pose is None else np.array(pose))

    def _collision(self, step: str, part: CartesianPath, hit: Hit, t_wp: np.ndarray, ikp: IKPath) -> PlanningError:
        what = "on the way to the next waypoint" if hit.between else "at this waypoint"
        gap = "touching" if hit.distance <= 0 else f"{hit.distance * 1e3:.1f} mm apart"
        reason = (f"collision between {hit.body} and {hit.obstacle} {what} "
                  f"({gap}, {self.collision.clearance * 1e3:.0f} mm required)")
        return self._error(step, part, "collision", hit.sample, t_wp, ikp.T_target[hit.sample], reason, (hit.body, hit.obstacle))


def _arc_after(parts: list[Part], i: int, contacts: dict[int, care.Contacts]) -> int | None:
    """The index of the lid path that path ``parts[i]`` leads to through a grasp (None if none)."""
    j = i + 1
    while j < len(parts) and isinstance(parts[j], GripperAction):
        j += 1
    if j == i + 1 or j >= len(parts) or not contacts.get(i, _NONE).end:
        return None
    return j if contacts.get(j, _NONE).lid and not contacts.get(i, _NONE).lid else None


def _path_sample(part: CartesianPath, t_wp: np.ndarray, i: int) -> int:
    """Index of the part's own path sample nearest in time to waypoint ``i``."""
    t = t_wp[min(max(i, 0), len(t_wp) - 1)]
    return int(np.argmin(np.abs(np.asarray(part.t) - t)))


def _lap(ms: dict, stage: str, since: tuple[float, float]) -> tuple[float, float]:
    """Add the wall-clock and this thread's CPU time since ``since`` to ``ms[stage]`` and ``ms["cpu/" + stage]``."""
    now = (time.perf_counter(), time.thread_time())
    ms[stage] += (now[0] - since[0]) * 1e3
    ms["cpu/" + stage] += (now[1] - since[1]) * 1e3
    return now
