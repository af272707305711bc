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
the planning clearance from everything but the block. So must the motions the container itself
dictates, whatever a method does elsewhere: a box lid's handle arcs (the pre_ and the post_ rule's
motion from grasping the handle to letting it go, opening and closing; the lid turns about its
hinge, so the hand must follow those arcs) and a shelf's pull-out (pickup's motion until the TCP is out of the shelf's outer box: the
block leaves under the board). Each is solved
along its taught poses with one continuous IK branch (the path IK's bound on joint steps), from
the arm's home and from fixed other postures (:data:`ARC_SEEDS`), keeping the clearance at every
waypoint (the arc from everything but its own lid, which moves with the hand; the pull-out with
the block held). A block looks the same turned by its symmetry, so reproduction may grasp it with
the hand turned by a symmetric alternative when the taught grasp yaw is refused
(:mod:`executive.symmetric_grasp`); the check therefore accepts a placement when the taught grasp
yaw or one of those alternatives passes it: the source's poses and pull-out turned about the
block's vertical axis, the sink's about the axis where the taught transfer let it go, one turn for
both (the lid arcs are not turned). A study counts success only over the placements this check
classes reachable, and reports how many it did not.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from handloop.executive.motion.allowed import GRIPPER, HELD, AllowedContacts
from handloop.executive.motion.collision import PlanningScene
from handloop.executive.motion.ik import IKError, resample
from handloop.executive.motion.planner import TrajectoryPlanner
from handloop.executive.object_frames import symmetry_of
from handloop.executive.placement import placement_problems
from handloop.executive.symmetric_grasp import GraspTurn, grasp_turn, symmetric_turns
from handloop.executive.scene import ContainerSpec, Scene
from handloop.sim.configurations import BLOCK, SINK, SOURCE, TASK_KINDS, Pose, container, scene_for

YAW_DEG = 60.0  # placements turn source and sink within +-this
REACH = (0.30, 0.72)  # m: container centres within this distance band from the robot's base axis
X_MIN = 0.30  # m: container centres in front of the robot, not beside it
GAP = 0.03  # m: footprints (tabs included) at least this far apart
ENTRY_MARGIN = 0.02  # m: the entry pose is where the taught segment comes within this of the container
ARC_SEEDS = 16  # postures besides home a lid arc or pull-out is solved from (fixed draws within the limits)
Inner = tuple[float, float, float]  # a container's inner size (m)


@dataclass(frozen=True)
class Placement:
    """Where source and sink stand in one run of a study: (x, y, yaw_deg) each."""

    index: int
    source: Pose
    sink: Pose


def draw(task: str, seed: int, index: int, inner: tuple[Inner | None, Inner | None] = (None, None)) -> Placement:
    """Placement ``index`` of a study with ``seed``: uniform over the allowed region, rejection-sampled.

    ``inner``: the source's and the sink's inner sizes where they are not their kind's standard
    ones (None), e.g. a loop task's larger crates (:data:`sim.configurations.LOOPS`): the
    footprints that must stand apart are theirs.
    """
    rng = np.random.default_rng([seed, list(TASK_KINDS).index(task), index])
    src_kind, snk_kind = TASK_KINDS[task]
    while True:
        src, snk = _pose(rng), _pose(rng)
        if src[1] > snk[1]:  # the source on the robot's right, as taught, so "turn" and "shift" mean the same
            src, snk = snk, src
        # A valid placement (on the table, within reach), footprints GAP apart.
        containers = [container(SOURCE, src_kind, src, 0, inner[0]), container(SINK, snk_kind, snk, 2, inner[1])]
        if not placement_problems(containers, gap=GAP):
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


def key_poses(skill, frame: str, container_spec: ContainerSpec, turn: np.ndarray = np.eye(4)) -> dict[str, np.ndarray]:
    """Entry and grasp poses ``T_frame_tcp`` of ``frame`` (source or sink) from a segmented skill,
    the taught segment turned by ``turn`` (in the frame: a symmetric grasp turn).

    The container geometry is the same at every placement, so these poses are too.
    """
    rule = skill.rule("approach" if frame == "source" else "placedown")
    motion = rule.motions[0] if frame == "source" else rule.motions[-1]
    _, T = motion.rollout()
    T = turn @ T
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


def dictated_paths(skill, frame: str, c: ContainerSpec, turn: np.ndarray = np.eye(4)
                   ) -> dict[str, tuple[np.ndarray, np.ndarray, float]]:
    """The motions container ``c`` dictates (see the module doc): name -> (t, T_frame_tcp, grasp width).

    A lid's arc for a box, the pull-out for a shelf (a container with a board over its opening)
    up to where the TCP leaves the shelf's outer box; the pull-out turned by ``turn`` (the block's
    symmetric grasp turn; the lid's arc is the lid's own).
    """
    out = {}
    for step, name in (("pre", "lid arc"), ("post", "closing lid arc")):  # opening and closing: the lid's own motions
        rule = skill.rule(f"{step}_{frame}") if c.has_lid else None
        parts = rule.parts if rule is not None else []
        for before, part, after in zip(parts, parts[1:], parts[2:]):
            if getattr(before, "kind", "") == "grasp" and getattr(after, "kind", "") in ("release", "open"):
                out[name] = (*part.rollout(), float(before.width))
    if frame == "source" and any(p.role == "board" for p in c.parts()):
        rule = skill.rule("pickup")
        grasp = next((p for p in rule.parts if getattr(p, "kind", "") == "grasp"), None) if rule is not None else None
        if grasp is not None:  # dictated only until the TCP is out of the shelf's outer box (then free space)
            t, T = rule.motions[0].rollout()
            T = turn @ T
            lo, hi = _outer_box(c)
            p = T[:, :3, 3]
            out_of = np.flatnonzero(~np.all((p >= lo - ENTRY_MARGIN) & (p <= hi + ENTRY_MARGIN), axis=1))
            k = int(out_of[0]) + 1 if len(out_of) else len(T)
            out["pull-out"] = (t[:k], T[:k], float(grasp.width))
    return out


def grasp_turns(skill, scene: Scene) -> list[GraspTurn | None]:
    """The grasp yaws the check tries: as taught (None), then the block's symmetric alternatives whose
    block ends where the taught transfer set it down (:func:`executive.symmetric_grasp.grasp_turn`)."""
    block = scene.block(BLOCK)
    T_source_block = block.T_container(scene.container(SOURCE))
    grasp, release = skill.rule("approach").motions[-1].goal, skill.rule("placedown").motions[-1].goal
    symmetry = symmetry_of(block.size)
    turns = [grasp_turn(t, symmetry, T_source_block, grasp, release) for t in symmetric_turns(symmetry)]
    return [None] + [t for t in turns if t is not None]


def reachable(task: str, placement: Placement, skill, planner: TrajectoryPlanner, scene: Scene | None = None) -> Reach:
    """Whether the placement's entry and grasp poses and the motions its containers dictate are
    reachable with clearance, at the taught grasp yaw or a symmetric alternative (see the module doc).

    ``scene``: the task kind's scene at the placement (default), or another with the taught block
    where the kind has it, e.g. in a loop task's larger containers (:func:`sim.loop_study.reach_scene`).
    """
    scene = scene if scene is not None else scene_for(task, None, placement.source, placement.sink)
    lids = open_lids(scene, skill)
    obstacles = PlanningScene.from_scene(scene, lid_angles=lids)
    world = planner.collision.compile(obstacles, AllowedContacts(frozenset({(GRIPPER, BLOCK)})))
    first = ""
    for turn in grasp_turns(skill, scene):
        why = _grasps(planner, scene, world, skill, turn)
        if not why:
            return Reach(True)
        if "lid arc" in why:  # opening or closing
            return Reach(False, why)  # the lid's own motion: no grasp yaw changes it
        first = first or why
    return Reach(False, first)


def _grasps(planner: TrajectoryPlanner, scene: Scene, world, skill, turn: GraspTurn | None) -> str:
    """"" when the entry and grasp poses of source and sink and the dictated motions are reachable with
    clearance, the block's grasp turned by ``turn`` (None: as taught), else why not."""
    turns = {"source": turn.T_source if turn else np.eye(4), "sink": turn.T_sink if turn else np.eye(4)}
    grasped = {}
    for frame, cid in (("source", SOURCE), ("sink", SINK)):
        c = scene.container(cid)
        q = None
        for name, T in key_poses(skill, frame, c, turns[frame]).items():  # entry first: the grasp is seeded from it
            try:
                q = planner.ik.solve_pose(c.T_world @ T) if q is None else planner.ik.solve_pose(c.T_world @ T, q)
            except IKError as e:
                return f"{frame} {name} pose unreachable: {e.reason}"
            hits = planner.collision.check_config(q, world)
            if hits:
                return f"{frame} {name} pose: {hits[0].body} within clearance of {hits[0].obstacle}"
        grasped[frame] = q
    for frame, cid in (("source", SOURCE), ("sink", SINK)):
        c = scene.container(cid)
        for name, (t, T, width) in dictated_paths(skill, frame, c, turns[frame]).items():
            why = _follow(planner, scene, cid, name, t, c.T_world @ T, width, grasped[frame])
            if why:
                return f"{frame} {name} {why}"
    return ""


def _follow(planner: TrajectoryPlanner, scene: Scene, cid: str, name: str, t: np.ndarray, T: np.ndarray,
            width: float, q_grasp: np.ndarray) -> str:
    """"" when some continuous IK branch follows world poses ``T`` with clearance, else why not."""
    if name.endswith("lid arc"):  # the lid moves with the hand: only its pose at the start matters
        obstacles = PlanningScene.from_scene(scene)
        obstacles = PlanningScene([o for o in obstacles.obstacles if o.name not in (f"{cid}/lid", f"{cid}/handle")],
                                  finger_opening=width)
        allowed = AllowedContacts(frozenset({(GRIPPER, BLOCK)}))
    else:  # the block held from the grasp on, touching the shelf's floor as it slides out
        obstacles = PlanningScene.from_scene(scene).grasp(BLOCK, T[0], width)
        allowed = AllowedContacts(frozenset({(GRIPPER, BLOCK), (HELD, f"{cid}/floor")}))
    world = planner.collision.compile(obstacles, allowed)
    wp = resample(t, T, planner.ik.opt)
    rng = np.random.default_rng(0)
    lo, hi = planner.ik.lo, planner.ik.hi
    why = ""
    for seed in [q_grasp, planner.ik.home] + [lo + rng.uniform(size=7) * (hi - lo) for _ in range(ARC_SEEDS)]:
        try:
            path = planner.ik.solve(wp.t, wp.T, planner.ik.solve_pose(wp.T[0], seed))
        except IKError as e:
            why = why or f"has no continuous IK branch within the joint limits ({e.reason})"
            continue
        hits = [h for q in path.q for h in planner.collision.check_config(q, world)]
        if not hits:
            return ""
        why = why or f"passes {hits[0].body} within clearance of {hits[0].obstacle}"
    return why


def scene_of(task: str, placement: Placement) -> Scene:
    return scene_for(task, None, placement.source, placement.sink)

