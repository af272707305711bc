"""Plan one rule end to end: its parts (world-frame TCP paths and gripper actions) -> Plan.

For every :class:`~executive.segment.CartesianPath`: waypoints -> IK (pinocchio) -> ruckig
timing at 1 kHz -> collision check (python-fcl) of every waypoint and of the timed motion
between them (so what is checked is what the robot will execute) -> the smoothed trajectory's
deviation from the taught path, measured and reported.
:class:`~executive.segment.GripperAction` parts pass through and change the planning scene:
after a ``grasp`` the block nearest the TCP becomes the held object, after ``release``/``open``
it stays where the TCP put it.

Nothing is sent anywhere: the step nodes send a :class:`Plan`'s items to the robot, and send
nothing when :meth:`Planner.plan` raises :class:`PlanningError`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from executive.motion.allowed import AllowedContacts
from executive.motion.collision import CollisionChecker, Hit, Motion, PlanningScene
from executive.motion.ik import IKError, IKOptions, IKPath, PathIK, waypoints
from executive.motion.kinematics import Panda
from executive.motion.limits import Limits
from executive.motion.timing import TimedPath, TimeParametrizer, TimingError
from executive.robot import JointTrajectory
from executive.segment import CartesianPath, GripperAction, Part

FailureKind = Literal["unreachable", "collision", "limits"]
GRASP_REACH = 0.05  # m: a grasp holds the nearest block whose centre is this close to the TCP
TCP_CHECKS = 8  # intervals per path whose TCP deviation is measured by FK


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
class Plan:
    """What one rule sends to the robot, in order, and how planning went."""

    step: str
    items: list[JointTrajectory | GripperAction]
    scene: PlanningScene  # the planning scene after the rule (held object, finger opening)
    q_end: np.ndarray
    ms: dict[str, float] = field(default_factory=dict)  # per stage: waypoints, ik, collision, timing, deviation, total
    deviation: dict[str, float] = field(default_factory=dict)  # max_joint_rad, max_tcp_mm, bound_mm
    counts: dict[str, int] = field(default_factory=dict)  # waypoints, samples, fcl_queries

    @property
    def trajectories(self) -> list[JointTrajectory]:
        return [x for x in self.items if isinstance(x, JointTrajectory)]

    @property
    def duration(self) -> float:
        return sum(tr.duration for tr in self.trajectories)


class Planner:
    """Turns rule parts into time-stamped joint trajectories for one Panda."""

    def __init__(self, limits: Limits = Limits(), speed: float = 1.0, ik_options: IKOptions = IKOptions(),
                 clearance: float = 0.005, panda: Panda | None = None) -> None:
        self.panda = panda or Panda()
        self.limits = limits
        self.speed = speed
        self.ik = PathIK(self.panda, limits, ik_options)
        self.collision = CollisionChecker(self.panda, clearance=clearance)
        self.timing = TimeParametrizer(limits)

    def plan(self, step: str, parts: list[Part], q_start: np.ndarray, scene: PlanningScene,
             allowed: AllowedContacts) -> Plan:
        """Plan every part of ``step`` from joint state ``q_start``. Raises :class:`PlanningError`."""
        t_start = time.perf_counter()
        ms = dict.fromkeys(("waypoints", "ik", "collision", "timing", "deviation"), 0.0)
        dev = {"max_joint_rad": 0.0, "max_tcp_mm": 0.0, "bound_mm": 0.0}
        counts = {"waypoints": 0, "samples": 0, "fcl_queries": 0}
        q = np.asarray(q_start, float).copy()
        items: list[JointTrajectory | GripperAction] = []
        queries0 = self.collision.checks
        for part in parts:
            if isinstance(part, GripperAction):
                scene = self._gripper(step, part, q, scene)
                items.append(part)
                continue
            if not isinstance(part, CartesianPath):
                raise TypeError(f"{step}: part {part!r} is neither a CartesianPath nor a GripperAction")
            tr = self._path(step, part, q, scene, allowed, ms, dev, counts)
            if tr is not None:
                items.append(tr)
                q = tr.q[-1].copy()
        counts["fcl_queries"] = self.collision.checks - queries0
        ms["total"] = (time.perf_counter() - t_start) * 1e3
        return Plan(step, items, scene, q, ms, dev, counts)

    # --- one path -----------------------------------------------------------------------
    def _path(self, step: str, part: CartesianPath, q: np.ndarray, scene: PlanningScene, allowed: AllowedContacts,
              ms: dict, dev: dict, counts: dict) -> JointTrajectory | None:
        clock = time.perf_counter()
        t_wp, T_wp = waypoints(part.t, part.T, self.ik.opt)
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
            timed = self.timing.follow(ikp.t, ikp.q, ikp.T_tcp, speed=self.speed, name=part.name)
        except TimingError as e:
            raise self._error(step, part, "limits", e.sample, t_wp, T_wp[e.sample], e.reason) from None
        clock = _lap(ms, "timing", clock)
        traj = timed.trajectory
        counts["samples"] += len(traj.t)
        world = self.collision.compile(scene, allowed)
        motion = Motion.sampled(ikp.q, timed.tv, traj.t, traj.q, traj.dq, timed.waypoint_times, self.limits.ddq)
        hit = self.collision.check_path(motion, ikp.joints, world)
        clock = _lap(ms, "collision", clock)
        if hit is not None:
            raise self._collision(step, part, hit, t_wp, ikp)
        self._deviation(part, ikp, timed, world.rho, dev)
        _lap(ms, "deviation", clock)
        return traj

    def _deviation(self, part: CartesianPath, ikp: IKPath, timed: TimedPath, rho: np.ndarray, dev: dict) -> None:
        """How far the smoothed trajectory strays from the planned path (reported, not enforced).

        ``max_joint_rad``: from the straight joint segments between waypoints. ``bound_mm``: the
        same as a bound on any robot point (sum_j dev_j * rho_j). ``max_tcp_mm``: the TCP's
        distance from the taught Cartesian path at the same path time, by FK at the worst sample
        of the ``TCP_CHECKS`` intervals with the largest bound. Safety does not depend on these: the collision check runs on
        the timed trajectory itself.
        """
        if len(timed.deviation) == 0:
            return
        dev["max_joint_rad"] = max(dev["max_joint_rad"], float(timed.deviation.max()))
        dev["bound_mm"] = max(dev["bound_mm"], float((timed.deviation @ rho).max()) * 1e3)
        traj = timed.trajectory
        wt = timed.waypoint_times
        # FK at the worst sample of the intervals that stray most (by the bound): the TCP's
        # largest deviation is among them, and FK for every interval would cost more.
        bound = timed.deviation @ rho
        top = np.argsort(bound)[-TCP_CHECKS:]
        s = timed.worst_sample[top]
        seg = np.clip(np.searchsorted(wt, traj.t[s], side="right") - 1, 0, len(wt) - 2)
        f = (traj.t[s] - wt[seg]) / np.maximum(wt[seg + 1] - wt[seg], 1e-12)
        t_path = ikp.t[seg] + f * (ikp.t[seg + 1] - ikp.t[seg])
        want = np.stack([np.interp(t_path, part.t, part.T[:, k, 3]) for k in range(3)], axis=1)
        got = np.array([self.panda.fk(x)[:3, 3] for x in traj.q[s]])
        dev["max_tcp_mm"] = max(dev["max_tcp_mm"], float(np.linalg.norm(got - want, axis=1).max()) * 1e3)

    # --- gripper --------------------------------------------------------------------------
    def _gripper(self, step: str, action: GripperAction, q: np.ndarray, scene: PlanningScene) -> PlanningScene:
        T_tcp = self.panda.fk(q)
        if action.kind == "grasp":
            blocks = scene.blocks()
            if not blocks:
                return scene
            d = [np.linalg.norm(b.T[:3, 3] - T_tcp[:3, 3]) for b in blocks]
            k = int(np.argmin(d))
            if d[k] > GRASP_REACH:
                return scene  # closing on nothing: the grasp's own check will fail on the robot
            return scene.grasp(blocks[k].name, T_tcp, action.width)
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


def _path_sample(part: CartesianPath, t_wp: np.ndarray, i: int) -> int:
    """Index of the part's own path sample nearest in time to waypoint ``i``."""
    t = t_wp[min(max(i, 0), len(t_wp) - 1)]
    return int(np.argmin(np.abs(np.asarray(part.t) - t)))


def _lap(ms: dict, stage: str, since: float) -> float:
    now = time.perf_counter()
    ms[stage] += (now - since) * 1e3
    return now
