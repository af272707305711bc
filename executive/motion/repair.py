"""Repair a segment that cannot be planned as adapted, keeping its shape where it matters.

A segment adapted to a new placement starts where the robot is, so the DMP spreads the start
offset over the whole segment (docs/architecture.md, "Every segment starts where the robot is").
Near and inside a container that shape is what the demonstration taught and must stay; in free
space it is only a way to get there, and bending it can run an arm joint into its limit or a hand
into an open lid. :class:`JoinRepair` keeps the parts of a path that run close to something (the
head, while the TCP is still near where the step started, e.g. a shelf it pulls out of; the tail,
from where it comes close to the container it enters) and replaces the free-space part between
them with a straight joint-space motion from the end of the head to an IK solution of the tail's
first pose, solved from where the arm is and from its home posture (two elbow and wrist postures
in the null space).
Every piece is timed and collision-checked like any planned path; the repair is used only when
all of them pass, and the plan says what was changed.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from handloop.executive.motion.collision import PlanningScene, SweptMotion
from handloop.executive.motion.ik import IKError, resample
from handloop.executive.motion.sampling import JointSampler
from handloop.executive.motion.timing import TimingError
from handloop.executive.robot import JointTrajectory
from handloop.executive.segment import CartesianPath

NEAR = 0.06  # m: the TCP this close to an obstacle other than the table is "near" (shape kept)
JOIN_RAD_S = 0.5  # rad/s: the join's pace on its largest joint move (well below the Panda's limits)
JOIN_STEP = 0.05  # rad: joint waypoints of the join at most this far apart
SAMPLED_TRIES = 2  # sampler queries per repair at most (the first two entries whose straight join is not free)
POSTURES = 8  # other postures the entry is solved from when neither where the arm is nor home serves
END_POSTURES = 16  # postures at a tail's end tried for what must follow it (as many as the reachability check's)


@dataclass
class Repaired:
    """A path planned as head + join + tail: the trajectories in order, the end state, what changed."""

    trajectories: list[JointTrajectory]
    q_end: np.ndarray
    note: str


def near_mask(T: np.ndarray, scene: PlanningScene, near: float = NEAR) -> np.ndarray:
    """Per path sample, whether the TCP is within ``near`` of any obstacle but the table."""
    p = T[:, :3, 3]
    d = np.full(len(p), np.inf)
    for o in scene.obstacles:
        if o.role == "table":
            continue
        local = (p - o.T[:3, 3]) @ o.T[:3, :3]  # TCP positions in the box's frame
        out = np.maximum(np.abs(local) - np.asarray(o.half), 0.0)
        d = np.minimum(d, np.linalg.norm(out, axis=1))
    return d < near


def free_span(part: CartesianPath, scene: PlanningScene) -> tuple[int, int] | None:
    """``(h, j)``: samples ``[0, h]`` are the kept head, ``[j, N)`` the kept tail; None if no free part.

    The head is measured on the path as adapted (it starts where the robot is), the tail on the
    path as taught when the part carries it (:attr:`CartesianPath.taught`): the adapted path
    still carries part of the start offset where it enters a container, so near a turned shelf
    it passes the board where the demonstration never went.
    """
    far = np.flatnonzero(~near_mask(part.T, scene))
    far_kept = far if part.taught is None else np.flatnonzero(~near_mask(part.taught, scene))
    if len(far) == 0 or len(far_kept) == 0:
        return None
    h = max(int(far[0]) - 1, 0)  # the head ends just before the TCP leaves the surroundings of the start
    j = min(int(far_kept[-1]) + 1, len(part.T) - 1)  # the tail starts where the TCP comes close for the last time
    return (h, j) if j - h >= 2 else None


class JoinRepair:
    """Replaces a failed path's free-space part by a joint-space join (see the module doc)."""

    def __init__(self) -> None:
        self._samplers: dict[int, JointSampler] = {}  # per planner (its arm, limits and clearance)

    def repair(self, planner, step: str, part: CartesianPath, q: np.ndarray, scene: PlanningScene, allowed,
               ms: dict, dev: list, counts: dict, why: str,
               accept: Callable[[np.ndarray], bool] | None = None) -> Repaired | None:
        """The repaired plan of ``part`` from joint state ``q``, or None when no candidate passes.

        ``accept``: whether the joint state a candidate ends in will do for what follows (the way
        to a lid's handle must end in a posture from which the lid's arc can be followed); a
        candidate it refuses is not taken.
        """
        from handloop.executive.motion.planner import PlanningError

        span = free_span(part, scene)
        if span is None:
            return None
        h, j = span
        kept = part.T if part.taught is None else part.taught
        # The join is free space: it may touch a handle it starts or ends at, never a lid's plate
        # (which a lid rule's own paths may brush: the hand swings the lid).
        join_allowed = allowed.without({o.name for o in scene.obstacles if o.role == "lid"})
        tail = CartesianPath(part.name, part.t[j:] - part.t[j], kept[j:])
        sampled = [SAMPLED_TRIES]  # sampler queries left for this repair (each costs up to ~1 s)
        for h in ((h, 0) if h > 0 else (0,)):  # the head as adapted, else none: the join starts where the arm is
            out: list[JointTrajectory] = []
            q_h = q
            if h > 0:
                try:
                    head = planner._path(step, _slice(part, 0, h + 1), q, scene, allowed, ms, dev, counts)
                except PlanningError:
                    continue
                if head is not None:
                    out.append(head[0])
                    q_h = head[1]
            for seed in self._seeds(planner, q_h):
                try:
                    q_j = planner.ik.solve_pose(kept[j], seed)
                    rest = planner._path(step, tail, q_j, scene, allowed, ms, dev, counts)
                except (IKError, PlanningError):
                    continue
                if accept is not None and not accept(rest[1] if rest is not None else q_j):
                    continue  # another elbow and wrist posture at the entry ends elsewhere in the null space
                for how, qs in self._joins(planner, q_h, q_j, scene, join_allowed, sampled):
                    join = self._timed(planner, f"{part.name}.join", qs, scene, join_allowed, part.t[j] - part.t[h])
                    if join is None:
                        continue
                    items = out + [join] + ([rest[0]] if rest is not None else [])
                    q_end = rest[1] if rest is not None else q_j
                    note = (f"{part.name}: taught free-space part (samples {h}-{j} of {len(part.t)}) replaced by a {how} "
                            f"to the taught entry, shape {'kept before and ' if h > 0 else ''}as taught from the entry on ({why})")
                    return Repaired(items, q_end, note)
            if accept is not None:
                found = self._to_posture(planner, part, tail, kept[-1], q_h, out, scene, allowed, join_allowed, accept,
                                         sampled, part.t[j] - part.t[h], f"{h}-{j} of {len(part.t)}", why)
                if found is not None:
                    return found
        return None

    def _to_posture(self, planner, part: CartesianPath, tail: CartesianPath, T_end: np.ndarray, q_h: np.ndarray,
                    out: list[JointTrajectory], scene: PlanningScene, allowed, join_allowed,
                    accept: Callable[[np.ndarray], bool], sampled: list[int], join_s: float, span: str,
                    why: str) -> Repaired | None:
        """Head + join + the tail solved backwards from a posture at its end that ``accept`` takes.

        Solved forwards, the tail ends wherever the null space carries the arm from its entry; a
        lid's arc may be followable only from another elbow and wrist posture at the handle. So
        postures at the tail's end are tried first (where the arm is, home, fixed others), the
        tail's IK runs from there back to its entry, and the join goes to that entry.
        """
        for seed in self._seeds(planner, q_h, END_POSTURES):
            try:
                q_end = planner.ik.solve_pose(T_end, seed)
            except IKError:
                continue
            if not accept(q_end):
                continue
            back = resample(tail.t[-1] - tail.t[::-1], tail.T[::-1], planner.ik.opt)
            try:
                qs = planner.ik.solve(back.t, back.T, q_end).q[::-1]
            except IKError:
                continue
            rest = self._timed(planner, part.name, qs, scene, allowed, float(tail.t[-1]))
            if rest is None:
                continue
            for how, corners in self._joins(planner, q_h, qs[0], scene, join_allowed, sampled):
                join = self._timed(planner, f"{part.name}.join", corners, scene, join_allowed, join_s)
                if join is None:
                    continue
                note = (f"{part.name}: taught free-space part (samples {span}) replaced by a {how} to the taught "
                        f"entry, the shape as taught from the entry on solved back from another posture at its end ({why})")
                return Repaired(out + [join, rest], q_end, note)
        return None

    @staticmethod
    def _seeds(planner, q_h: np.ndarray, n: int = POSTURES):
        """Postures the tail's entry (or end) is solved from: where the arm is, its home, then
        ``n`` other elbow and wrist postures (fixed draws within the limits, the same every time),
        for an entry whose tail reaches a joint limit from the first two."""
        yield q_h
        yield planner.ik.home
        rng = np.random.default_rng(0)
        lo, hi = planner.ik.lo, planner.ik.hi
        for _ in range(n):
            yield lo + rng.uniform(size=7) * (hi - lo)

    def _joins(self, planner, q_a: np.ndarray, q_b: np.ndarray, scene: PlanningScene, allowed, sampled: list[int]):
        """Candidate joint waypoints from ``q_a`` to ``q_b``, cheapest first: straight, then sampled
        (while ``sampled[0]`` queries are left)."""
        yield "joint-space join", np.array([q_a, q_b])
        if sampled[0] <= 0:
            return
        sampled[0] -= 1
        sampler = self._samplers.get(id(planner))
        if sampler is None:
            sampler = self._samplers[id(planner)] = JointSampler(planner.collision, planner.ik.lo, planner.ik.hi)
        qs = sampler.path(q_a, q_b, scene, allowed)
        if qs is not None:
            yield "sampled joint-space join (RRTConnect)", qs

    @staticmethod
    def _timed(planner, name: str, corners: np.ndarray, scene: PlanningScene, allowed,
               taught_s: float) -> JointTrajectory | None:
        """The joint polyline through ``corners``, timed and collision-checked; None if it is not free."""
        qs = [corners[0]]
        for a, b in zip(corners, corners[1:]):
            n = max(1, int(np.ceil(float(np.max(np.abs(b - a))) / JOIN_STEP)))
            qs += list(np.linspace(a, b, n + 1)[1:])
        qs = np.array(qs)
        arc = np.r_[0.0, np.cumsum(np.max(np.abs(np.diff(qs, axis=0)), axis=1))]
        total = max(float(taught_s), arc[-1] / JOIN_RAD_S, 0.2)
        t = arc * (total / max(arc[-1], 1e-9)) if arc[-1] > 0 else np.linspace(0.0, total, len(qs))
        tcp = np.array([planner.panda.fk(x) for x in qs])
        try:
            timed = planner.timing.follow(t, qs, tcp=tcp, speed=planner.speed, name=name)
        except TimingError:
            return None
        world = planner.collision.compile(scene, allowed)
        motion = SweptMotion.timed(qs, timed.tv, timed.motion, timed.waypoint_times, planner.timing.rate, timed.peaks)
        if planner.collision.check_path(motion, None, world) is not None:
            return None
        return timed.trajectory


def _slice(part: CartesianPath, a: int, b: int) -> CartesianPath:
    """Samples ``[a, b)`` of a path, its time starting at 0 again."""
    return CartesianPath(part.name, part.t[a:b] - part.t[a], part.T[a:b])
