"""Blending: rules the paper chains without a stop, planned and checked together as one trajectory.

Pickup runs into move and move into placedown without the gripper acting in between, so there is
no reason for the arm to stop at their junctions. :func:`plan_blended` takes such a chain of
rules (``legs``: each rule's parts, rolled out from where the previous rule's path ends) and
plans it as one motion:

1. the gripper actions before the first path (pickup's grasp) change the scene as usual;
2. each rule's path is resampled and solved by IK on its own, from where the previous one ends,
   exactly as if it were planned alone (the same joint waypoints);
3. the joint waypoints of all legs, joined (a leg's first waypoint is the previous one's last),
   are timed as one path (:mod:`.pace`: the limits, care zones of the chain: the first path's start
   after the grasp, the last path's end at the release), at rest only at the chain's ends;
4. the timed motion is collision-checked leg by leg, each waypoint interval against the scene
   with the contacts of the rule it belongs to (pickup's held object may touch the source floor,
   move's touches nothing), so what is checked is what the robot will execute;
5. the result is one trajectory, plus the time at which it passes each junction.

Anything that does not fit (a gripper action after the first path, a path that fails IK,
timing or the check) raises :class:`PlanningError`; the caller then plans each rule on its own,
which reports or repairs the failure as it always does.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from handloop.executive.motion import care
from handloop.executive.motion.allowed import AllowedContacts
from handloop.executive.motion.collision import PlanningScene, SweptMotion
from handloop.executive.motion.ik import IKError, resample
from handloop.executive.motion.pace import paced_path
from handloop.executive.motion.planner import PlanningError, TrajectoryPlanner
from handloop.executive.motion.timing import TimingError
from handloop.executive.robot import JointTrajectory
from handloop.executive.segment import CartesianPath, GripperAction, Part


BLEND_RADIUS = 0.03
"""m of TCP path on each side of a junction within which the blended path may leave the taught
one to round the corner (outside care zones only; an industrial controller's zone of 10-50 mm)."""


@dataclass
class Leg:
    """One rule of a blended chain: its step, its parts, what it may touch."""

    step: str
    parts: list[Part]
    allowed: AllowedContacts


@dataclass
class BlendedMotion:
    """A chain of rules as one motion: the first rule's gripper actions, then one trajectory.

    ``junctions[k]``: the time into the trajectory at which leg ``k`` ends (the last one is its
    duration); ``q_junctions[k]`` the joints there.
    """

    items: list[JointTrajectory | GripperAction]
    junctions: list[float]
    q_junctions: list[np.ndarray]
    scene: PlanningScene  # after the chain (the held object still held)
    q_end: np.ndarray
    ms: dict[str, float] = field(default_factory=dict)


def plan_blended(planner: TrajectoryPlanner, legs: list[Leg], q_start: np.ndarray, scene: PlanningScene) -> BlendedMotion:
    """Plan ``legs`` as one motion from ``q_start`` in ``scene``. Raises :class:`PlanningError`."""
    t0 = time.perf_counter()
    if len(legs) < 2:
        raise ValueError("a blend needs at least two rules")
    first = legs[0]
    q = np.asarray(q_start, float).copy()
    items: list[JointTrajectory | GripperAction] = []
    paths: list[tuple[int, CartesianPath]] = []  # (leg, path)
    for k, leg in enumerate(legs):
        for part in leg.parts:
            if isinstance(part, GripperAction):
                if paths:
                    raise PlanningError(leg.step, part.name, "limits", f"{leg.step}: a gripper action inside the chain cannot be blended")
                scene = planner.plan(first.step, [part], q, scene, first.allowed).scene
                items.append(part)
            elif isinstance(part, CartesianPath):
                paths.append((k, part))
            else:
                raise TypeError(f"{leg.step}: part {part!r} is neither a CartesianPath nor a GripperAction")
    # The joint waypoints of every path, each solved from where the previous one ends.
    t_all, q_all, T_all, joints_all, owner = [], [], [], [], []
    hold0 = hold1 = 0.0
    for n, (k, part) in enumerate(paths):
        wp = resample(part.t, part.T, planner.ik.opt)
        try:
            ikp = planner.ik.solve(wp.t, wp.T, q)
        except IKError as e:
            raise PlanningError(legs[k].step, part.name, "unreachable", f"{legs[k].step}: {part.name}: {e.reason}") from None
        hold0 = wp.hold[0] if n == 0 else hold0
        hold1 = wp.hold[1]
        skip = 1 if t_all else 0  # waypoint 0 is where the previous path ends (IK starts there)
        t = ikp.t[skip:] - ikp.t[0] + (t_all[-1][-1] if t_all else ikp.t[0])
        t_all.append(t)
        q_all.append(ikp.q[skip:])
        T_all.append(ikp.T_target[skip:])
        joints_all.append(ikp.joints[skip:])
        owner += [k] * len(t)
        q = ikp.q[-1].copy()
    t, qw, T, joints = (np.concatenate(x) for x in (t_all, q_all, T_all, joints_all))
    if len(t) < 2:
        raise PlanningError(first.step, first.step, "limits", f"{first.step}: nothing to blend (the chain does not move)")
    # The last waypoint of each leg (a leg without a path ends where the one before it does).
    last_wp = [max(int(np.searchsorted(np.array(owner), k, side="right")) - 1, 0) for k in range(len(legs))]
    # Care zones of the chain: after the grasp at its start, at the release at its end.
    starts_at_contact = any(isinstance(p, GripperAction) for p in first.parts)
    contacts = care.Contacts(start=starts_at_contact, end=legs[-1].step in care.ENDS_AT_CONTACT)
    keep = corner_keep(T[:, :3, 3], last_wp[:-1], care.zone_mask(T[:, :3, 3], contacts, care.container_boxes(scene)))
    q_taught = [qw[j].copy() for j in last_wp[:-1]]  # the junctions as planned (the floor's via points)
    s_path = _path_length(T[:, :3, 3])
    new = np.cumsum(keep) - 1  # index among the kept waypoints of the last kept one at or before each
    before = [int(new[j]) for j in last_wp[:-1]]
    after = [int(new[j]) + (0 if keep[j] else 1) for j in last_wp[:-1]]
    frac = [_fraction(s_path, np.flatnonzero(keep), j) for j in last_wp[:-1]]
    t, qw, T, joints = t[keep], qw[keep], T[keep], joints[keep]
    speed = planner.speed
    name = "+".join(leg.step for leg in legs)
    try:
        tt = paced_path(t, qw, T, planner.timing, speed, scene, contacts)
        timed = planner.timing.follow(tt, qw, tcp=T, name=name, hold=(hold0 / speed, hold1 / speed))
    except TimingError as e:
        raise PlanningError(first.step, name, "limits", f"{name}: {e.reason}") from None
    # The check, leg by leg, with each rule's contacts; the interval that rounds a junction
    # belongs to both rules there and is checked with the contacts of each.
    wt = timed.waypoint_times
    peaks = timed.peaks
    for k, leg in enumerate(legs):
        lo = before[k - 1] if k > 0 else 0
        hi = after[k] if k < len(legs) - 1 else len(qw) - 1
        if hi <= lo:
            continue
        world = planner.collision.compile(scene, leg.allowed)

        def sub_peaks(lo: int = lo, hi: int = hi) -> tuple[np.ndarray, np.ndarray]:
            v, acc = peaks()
            return v[lo:hi], acc[lo:hi]

        motion = SweptMotion.timed(qw[lo:hi + 1], timed.tv[lo:hi], timed.motion, wt[lo:hi + 1], planner.timing.rate, sub_peaks)
        hit = planner.collision.check_path(motion, joints[lo:hi + 1], world)
        if hit is not None:
            raise PlanningError(leg.step, name, "collision",
                                f"{leg.step}: blended motion {name}: collision between {hit.body} and {hit.obstacle}",
                                bodies=(hit.body, hit.obstacle))
    # A junction is passed between the kept waypoints around it, in proportion to the path there.
    junctions = [float(wt[a] + f * (wt[b] - wt[a])) for a, b, f in zip(before, after, frac)] + [timed.trajectory.duration]
    q_junctions = q_taught + [timed.motion.end[0].copy()]
    items.append(timed.trajectory)
    ms = {"total": (time.perf_counter() - t0) * 1e3}
    return BlendedMotion(items, junctions, q_junctions, scene, q_junctions[-1].copy(), ms)


def corner_keep(p: np.ndarray, junctions: list[int], zone: np.ndarray, radius: float = BLEND_RADIUS) -> np.ndarray:
    """(N,) which waypoints (TCP positions ``p`` (N, 3)) the blended path keeps.

    Each rule's path comes to rest at its end, and the next one leaves in another direction: at
    a junction the joined path has a corner that no trajectory passes without nearly stopping.
    The waypoints within ``radius`` of TCP path of each junction (at most a third of the path on
    either side) are dropped, so the spline rounds the corner (as a robot controller's blend
    zone does), except where a care zone (``zone``, per interval) is: near a container or a
    contact the taught path is kept. The first and last waypoints always stay.
    """
    keep = np.ones(len(p), bool)
    s = _path_length(p)
    in_zone = np.zeros(len(p), bool)
    in_zone[:-1] |= zone
    in_zone[1:] |= zone
    bounds = [0] + list(junctions) + [len(p) - 1]
    for k, j in enumerate(junctions):
        r_before = min(radius, (s[j] - s[bounds[k]]) / 3.0)
        r_after = min(radius, (s[bounds[k + 2]] - s[j]) / 3.0)
        near = (s > s[j] - r_before) & (s < s[j] + r_after)
        keep &= ~(near & ~in_zone)
    keep[0] = keep[-1] = True
    return keep


def _path_length(p: np.ndarray) -> np.ndarray:
    """(N,) TCP path length from the first position to each."""
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])


def _fraction(s: np.ndarray, kept: np.ndarray, j: int) -> float:
    """Where waypoint ``j`` lies between the kept waypoints around it, by path length (0..1)."""
    a = kept[kept <= j].max()
    b = kept[kept >= j].min()
    return 0.0 if b == a else float((s[j] - s[a]) / (s[b] - s[a]))
