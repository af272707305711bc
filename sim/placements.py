"""Random placements of source and sink for a study, and the method-independent reachability class.

A placement puts source and sink anywhere on the table in front of the robot: x, y drawn over the
table within the arm's reach, yaw in [-60, 60] deg, footprints (with their marker tabs) apart by a
margin. It is drawn from its own seed, so placement ``i`` of a study is the same whatever else
runs.

Whether a placement can be reached at all is decided before any run, by a check that knows
nothing of how a method adapts its segments: the container's taught grasp pose (where approach
ends in the source frame, where placedown ends in the sink frame) and its entry pose (where the
taught segment crosses into the container's outer box) are mapped to the new placement at the
taught relative orientation, and each must have an IK solution within the joint limits that keeps
the planning clearance from everything but the block. A study counts success only over the
placements this check classes reachable, and reports how many it did not.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from handloop.executive.motion.allowed import GRIPPER, AllowedContacts
from handloop.executive.motion.collision import PlanningScene
from handloop.executive.motion.ik import IKError
from handloop.executive.motion.planner import TrajectoryPlanner
from handloop.executive.placement import placement_problems
from handloop.executive.scene import ContainerSpec, Scene
from handloop.sim.configurations import BLOCK, SINK, SOURCE, TASK_KINDS, Pose, container, scene_for

YAW_DEG = 60.0  # placements turn source and sink within +-this
REACH = (0.30, 0.72)  # m: container centres within this distance band from the robot's base axis
X_MIN = 0.30  # m: container centres in front of the robot, not beside it
GAP = 0.03  # m: footprints (tabs included) at least this far apart
ENTRY_MARGIN = 0.02  # m: the entry pose is where the taught segment comes within this of the container


@dataclass(frozen=True)
class Placement:
    """Where source and sink stand in one run of a study: (x, y, yaw_deg) each."""

    index: int
    source: Pose
    sink: Pose


def draw(task: str, seed: int, index: int) -> Placement:
    """Placement ``index`` of a study with ``seed``: uniform over the allowed region, rejection-sampled."""
    rng = np.random.default_rng([seed, list(TASK_KINDS).index(task), index])
    src_kind, snk_kind = TASK_KINDS[task]
    while True:
        src, snk = _pose(rng), _pose(rng)
        if src[1] > snk[1]:  # the source on the robot's right, as taught, so "turn" and "shift" mean the same
            src, snk = snk, src
        # A valid placement (on the table, within reach), footprints GAP apart.
        if not placement_problems([container(SOURCE, src_kind, src, 0), container(SINK, snk_kind, snk, 2)], gap=GAP):
            return Placement(index, src, snk)


def _pose(rng: np.random.Generator) -> Pose:
    while True:
        r = np.sqrt(rng.uniform(REACH[0] ** 2, REACH[1] ** 2))
        a = rng.uniform(-np.pi / 2, np.pi / 2)
        x, y = r * np.cos(a), r * np.sin(a)
        if x >= X_MIN:
            return (round(float(x), 4), round(float(y), 4), round(float(rng.uniform(-YAW_DEG, YAW_DEG)), 2))


# --- reachability ------------------------------------------------------------------------
@dataclass(frozen=True)
class Reach:
    """The verdict of the reachability check: ``ok``, else which pose failed and why."""

    ok: bool
    why: str = ""


def key_poses(skill, frame: str, container_spec: ContainerSpec) -> dict[str, np.ndarray]:
    """Entry and grasp poses ``T_frame_tcp`` of ``frame`` (source or sink) from a segmented skill.

    The container geometry is the same at every placement, so these poses are too.
    """
    rule = skill.rule("approach" if frame == "source" else "placedown")
    motion = rule.motions[0] if frame == "source" else rule.motions[-1]
    _, T = motion.rollout()
    lo, hi = _outer_box(container_spec)
    p = T[:, :3, 3]
    inside = np.all((p >= lo - ENTRY_MARGIN) & (p <= hi + ENTRY_MARGIN), axis=1)
    k = int(np.argmax(inside)) if inside.any() else len(T) - 1
    return {"entry": T[k], "grasp": T[-1]}


def open_lids(scene: Scene, skill) -> dict[str, float]:
    """Each box's lid at the angle the skill's pre_ rule leaves it (where its handle is let go)."""
    from handloop.executive.feasibility import lid_let_go

    out = {}
    for frame, cid in (("source", SOURCE), ("sink", SINK)):
        c = scene.container(cid)
        rule = skill.rule(f"pre_{frame}")
        if not c.has_lid or rule is None:
            continue
        let_go = [a for a, b in zip(rule.parts, rule.parts[1:]) if getattr(b, "kind", "") in ("release", "open")]
        if let_go:
            out[cid] = lid_let_go(c, c.T_world, c.T_world @ let_go[-1].goal)
    return out


def _outer_box(c: ContainerSpec) -> tuple[np.ndarray, np.ndarray]:
    ox, oy, h = c.outer
    return np.array([-ox, -oy, 0.0]), np.array([ox, oy, h])


def reachable(task: str, placement: Placement, skill, planner: TrajectoryPlanner) -> Reach:
    """Whether the placement's entry and grasp poses are reachable with clearance (see the module doc)."""
    scene = scene_for(task, None, placement.source, placement.sink)
    obstacles = PlanningScene.from_scene(scene, lid_angles=open_lids(scene, skill))
    world = planner.collision.compile(obstacles, AllowedContacts(frozenset({(GRIPPER, BLOCK)})))
    for frame, cid in (("source", SOURCE), ("sink", SINK)):
        c = scene.container(cid)
        q = None
        for name, T in key_poses(skill, frame, c).items():  # entry first: the grasp is seeded from it
            try:
                q = planner.ik.solve_pose(c.T_world @ T) if q is None else planner.ik.solve_pose(c.T_world @ T, q)
            except IKError as e:
                return Reach(False, f"{frame} {name} pose unreachable: {e.reason}")
            hits = planner.collision.check_config(q, world)
            if hits:
                return Reach(False, f"{frame} {name} pose: {hits[0].body} within clearance of {hits[0].obstacle}")
    return Reach(True)


def scene_of(task: str, placement: Placement) -> Scene:
    return scene_for(task, None, placement.source, placement.sink)

