"""The paper's test configurations (Figure 9) and the scenes of the three task kinds.

Configuration 1 is where the task is taught; 2-8 move the source or the sink as in the paper's
design of experiments (section 4.2): 2 and 3 turn the source by +45 / -45 degrees about z, 4
shifts it +10 cm in y; 5, 6, 7 do the same to the sink; 8 turns the source +45 and the sink -45
degrees. ``scene_for`` builds the scene of a task kind in one configuration or at any placement.

Container and object ids are the same in every scene: :data:`SOURCE`, :data:`SINK`,
:data:`BLOCK`. In the teaching poses both containers stand square to the table with their fronts
(-x) on the robot's side; these poses keep every grasp of every configuration reachable with
margin to the joint limits (a shelf turned to face the robot is not: the horizontal hand would
have to come out low and close to the base). Table of all poses: ``docs/scene.md``.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from handloop.executive import geometry as g
from handloop.executive.container_kinds import UnknownKind, container_kind
from handloop.executive.grasp_footprint import MARGIN, GraspFootprint, grasp_blocked
from handloop.executive.perception.layout import default_markers
from handloop.executive.placement import check_placement
from handloop.executive.robot_model import PANDA
from handloop.executive.scene import BlockSpec, ContainerSpec, Scene, SceneError
from handloop.executive.sink_places import FIT_TOLERANCE, STACK_LEVELS, Place, places

TASKS: tuple[str, ...] = ("crate_to_crate", "shelf_to_crate", "box_to_box")
SOURCE = "source"
SINK = "sink"
BLOCK = "block_1"
SOURCE_FIRST_MARKER = 0  # markers 0 and 1 on the source's tab
SINK_FIRST_MARKER = 2  # markers 2 and 3 on the sink's tab

Pose = tuple[float, float, float]  # x (m), y (m), yaw (degrees), world frame

TEACH_SOURCE: Pose = (0.55, -0.28, 0.0)
TEACH_SINK: Pose = (0.55, 0.28, 0.0)
# Boxes stand closer: an open lid's handle rises 0.17 m behind the box's centre, which at x = 0.55
# is within 2 cm of the Panda's reach (docs/teacher.md); at 0.48 it keeps a working margin.
TEACH_POSES: dict[str, tuple[Pose, Pose]] = {
    "box_to_box": ((0.48, -0.28, 0.0), (0.48, 0.28, 0.0)),
}
TURN_DEG = 45.0
SHIFT_Y = 0.10

# Task kind -> (source kind, sink kind).
TASK_KINDS: dict[str, tuple[str, str]] = {
    "crate_to_crate": ("crate", "crate"),
    "shelf_to_crate": ("shelf", "crate"),
    "box_to_box": ("box", "box"),
}



@dataclass(frozen=True)
class Configuration:
    """One of the paper's placements: offsets of source and sink from the teaching poses."""

    number: int
    description: str
    source: Pose = (0.0, 0.0, 0.0)  # dx, dy (m), dyaw (deg)
    sink: Pose = (0.0, 0.0, 0.0)

    def poses(self, task: str | None = None) -> tuple[Pose, Pose]:
        """Absolute (source, sink) poses of a task kind: (x, y, yaw_deg) each."""
        source, sink = TEACH_POSES.get(task or "", (TEACH_SOURCE, TEACH_SINK))
        return _offset(source, self.source), _offset(sink, self.sink)


CONFIGURATIONS: dict[int, Configuration] = {
    c.number: c
    for c in (
        Configuration(1, "teaching configuration"),
        Configuration(2, "source turned +45 deg", source=(0.0, 0.0, TURN_DEG)),
        Configuration(3, "source turned -45 deg", source=(0.0, 0.0, -TURN_DEG)),
        Configuration(4, "source shifted +10 cm in y", source=(0.0, SHIFT_Y, 0.0)),
        Configuration(5, "sink turned +45 deg", sink=(0.0, 0.0, TURN_DEG)),
        Configuration(6, "sink turned -45 deg", sink=(0.0, 0.0, -TURN_DEG)),
        Configuration(7, "sink shifted +10 cm in y", sink=(0.0, SHIFT_Y, 0.0)),
        Configuration(8, "source turned +45 deg, sink turned -45 deg", source=(0.0, 0.0, TURN_DEG), sink=(0.0, 0.0, -TURN_DEG)),
    )
}


def _offset(base: Pose, delta: Pose) -> Pose:
    return (round(base[0] + delta[0], 6), round(base[1] + delta[1], 6), round(base[2] + delta[2], 6))


def configuration(number: int) -> Configuration:
    try:
        return CONFIGURATIONS[int(number)]
    except (KeyError, ValueError):
        raise SceneError(f"configuration must be one of {sorted(CONFIGURATIONS)}, got {number!r}") from None


def container(cid: str, kind: str, pose: Pose, first_marker: int,
              inner: tuple[float, float, float] | None = None) -> ContainerSpec:
    """A source or sink of a kind at a pose (x, y, yaw_deg), with its kind's standard dimensions
    (:mod:`executive.container_kinds`; ``inner`` replaces its inner size) and its markers placed."""
    x, y, yaw_deg = pose
    try:
        k = container_kind(kind)
    except UnknownKind as e:
        raise SceneError(str(e)) from None
    c = ContainerSpec(cid, kind, (x, y, float(np.radians(yaw_deg))), inner=inner or k.inner, elevation=k.elevation, lip=k.lip)
    return replace(c, markers=default_markers(c, first_marker))


def scene_for(task: str, config: int | None = None, source_pose: Pose | None = None, sink_pose: Pose | None = None) -> Scene:
    """The scene of a task kind in configuration ``config`` (default 1).

    ``source_pose`` / ``sink_pose`` (x, y, yaw_deg) replace the configuration's placement of
    that container, as ``--source-pose`` / ``--sink-pose`` do on the command line. A placement a
    run cannot start from (off the table, out of reach, overlapping, not finite) raises
    :class:`~executive.placement.PlacementError` naming the container and the condition.
    """
    if task not in TASK_KINDS:
        raise SceneError(f"unknown task {task!r}; tasks are {', '.join(TASKS)}")
    src_pose, snk_pose = configuration(1 if config is None else config).poses(task)
    src_pose = tuple(map(float, source_pose)) if source_pose is not None else src_pose
    snk_pose = tuple(map(float, sink_pose)) if sink_pose is not None else snk_pose
    src_kind, snk_kind = TASK_KINDS[task]
    source = container(SOURCE, src_kind, src_pose, SOURCE_FIRST_MARKER)
    sink = container(SINK, snk_kind, snk_pose, SINK_FIRST_MARKER)
    block = BlockSpec(BLOCK, inside=SOURCE, offset=container_kind(src_kind).block_offset)
    scene = Scene([source, sink], [block])
    check_placement(scene)
    return scene


def parse_pose(text: str, option: str = "--source-pose") -> Pose:
    """``"x,y,yaw_deg"`` as given on the command line, with an error naming the option.

    Refuses an empty or malformed text and non-finite numbers; where the pose puts the container
    (table, reach, overlap) is checked by :func:`scene_for`.
    """
    if not text.strip():
        raise SceneError(f"{option}: empty; expected x,y,yaw_deg (metres, degrees)")
    try:
        x, y, yaw = (float(v) for v in text.split(","))
    except ValueError:
        raise SceneError(f"{option}: expected x,y,yaw_deg (metres, degrees), got {text!r}") from None
    if not all(np.isfinite((x, y, yaw))):
        raise SceneError(f"{option}: x, y and yaw must be finite numbers, got {text!r}")
    return (x, y, yaw)


# --- many objects (docs/objects.md) -----------------------------------------------------------

LOOP_INNER = (0.26, 0.24, 0.06)
"""Inner size of the loop's crates: 10 blocks of 4 cm stand side by side in it with room for the
open fingers around each (the standard 20 x 16 cm crate holds 3)."""
LOOP_SHELF_INNER = (0.20, 0.46, 0.14)
"""Inner size of the loop's shelf compartment: as deep and tall as the standard one, wide enough
for a row of 3 blocks across its front with room for the fingers and the hand (the standard 26 cm
holds 1: the horizontal hand is 20.4 cm wide)."""


@dataclass(frozen=True)
class LoopTask:
    """A loop task: the task kind whose one taught transfer it repeats, and its containers' inner
    sizes (None: the kind's standard size, the one the transfer is taught in)."""

    transfer: str
    source_inner: tuple[float, float, float] | None
    sink_inner: tuple[float, float, float] | None


LOOPS: dict[str, LoopTask] = {
    "empty_crate": LoopTask("crate_to_crate", LOOP_INNER, LOOP_INNER),
    # A box's lid motions are taught on its size, so the loop's boxes are the standard ones.
    "empty_box": LoopTask("box_to_box", None, None),
    "empty_shelf": LoopTask("shelf_to_crate", LOOP_SHELF_INNER, LOOP_INNER),
}
LOOP_TASKS: dict[str, str] = {name: t.transfer for name, t in LOOPS.items()}
"""Loop task -> the task kind whose one taught transfer it repeats."""
MAX_OBJECTS = 9
BLOCK_GAP = 0.005  # m: generated blocks stand at least this far apart (they never touch)
WALL_GAP = 0.003  # m: ... and this far from the walls
SCENE_TRIES = 200  # random poses tried per block before it stands at its slot
# The scene's fingers-fit checks keep this much more than the loop's margin: blocks settle a
# fraction of a millimetre off where they were set down, and must still be graspable then.
SCENE_SLACK = 0.001  # m
# Blocks in a shelf stand in a row across its front, where the hand reaching in horizontally gets
# them; they are drawn this far from the row and turned this much at most (the hand turns with them).
ROW_JITTER = 0.01  # m
ROW_YAW = np.radians(5.0)
HAND_HALF_WIDTH = 0.102  # m: half the Panda hand's length across its fingers' axis (20.4 cm)


def block_id(k: int) -> str:
    """The id of the k-th object (1-based): ``block_1`` is the taught object's id."""
    return f"block_{k}"


def objects_scene(config: int | None = None, n: int = 6, seed: int = 0, task: str = "empty_crate",
                  stack: bool = False, sink_inner: tuple[float, float, float] | None = None, *,
                  source_pose: Pose | None = None, sink_pose: Pose | None = None) -> Scene:
    """The containers of a loop task in configuration ``config`` with ``n`` blocks (1-9) in the source.

    The blocks stand at random positions and yaws (seeded by ``seed``), apart from each other and
    from the walls, and only in arrangements the open fingers can empty one block after another
    (:func:`random_offsets`); every seed gives an arrangement, up to the source's slots. The
    sink's capacity is the number of its places (:mod:`executive.sink_places`), times
    :data:`~executive.sink_places.STACK_LEVELS` when ``stack``ing is allowed. ``sink_inner``
    replaces the loop task's sink size (e.g. the standard crate's, to fill it by stacking).
    ``source_pose`` / ``sink_pose`` (x, y, yaw_deg) stand the containers elsewhere, as in
    :func:`scene_for` (a study's random placements, :mod:`sim.loop_study`).
    """
    if task not in LOOPS:
        raise SceneError(f"unknown loop task {task!r}; loop tasks are {', '.join(LOOPS)}")
    if not 1 <= int(n) <= MAX_OBJECTS:
        raise SceneError(f"--objects must be 1-{MAX_OBJECTS}, got {n}")
    loop = LOOPS[task]
    base = scene_for(loop.transfer, config, source_pose, sink_pose)
    size = base.blocks[0].size
    fp = GraspFootprint(size[:2], PANDA.max_opening)
    source, sink = base.container(SOURCE), base.container(SINK)
    source = replace(source, inner=loop.source_inner or source.inner, capacity=int(n))
    sink = replace(sink, inner=sink_inner or loop.sink_inner or sink.inner)
    sink = replace(sink, capacity=len(places(sink.inner, fp, 0.0, 0.0)) * (STACK_LEVELS if stack else 1))
    source, sink = (replace(c, markers=default_markers(c, first)) for c, first in ((source, SOURCE_FIRST_MARKER), (sink, SINK_FIRST_MARKER)))
    offsets = random_offsets(source, fp, int(n), np.random.default_rng(seed))
    blocks = [BlockSpec(block_id(k + 1), size=size, inside=SOURCE, offset=o) for k, o in enumerate(offsets)]
    scene = Scene([source, sink], blocks, base.table, base.camera)
    check_placement(scene)
    return scene


def slots(source: ContainerSpec, fp: GraspFootprint) -> list[Place]:
    """The source floor's grid of slots: blocks standing at all of them at once can each be grasped.

    It is the grid of places a sink of the source's size would have (:func:`executive.sink_places.places`,
    the hand square to the floor): neighbours one block plus two margins apart across the fingers'
    closing axis, the fingers' reach plus a margin and half a block apart along it. A kind entered
    from the front (a shelf) has one row of them, across its front where its block stands.
    """
    kind = container_kind(source.kind)
    if kind.entry == "above":
        return places(source.inner, fp, 0.0, 0.0, spread=True)
    row_depth = max(fp.size) + 2 * MARGIN + 2 * FIT_TOLERANCE  # one place deep
    # The hand reaching in horizontally is wider than the open fingers: it keeps its half width
    # (plus the margin) from the side walls, which a row that much narrower leaves it.
    narrower = 2 * max(0.0, HAND_HALF_WIDTH - fp.reach())
    row = places((row_depth, source.inner[1] - narrower, source.inner[2]), fp, 0.0, 0.0, spread=True)
    return [replace(p, x=p.x + kind.block_offset[0]) for p in row]


def random_offsets(source: ContainerSpec, fp: GraspFootprint, n: int, rng: np.random.Generator) -> list[tuple[float, float, float]]:
    """``n`` block poses (x, y, yaw rad) on the source's floor that do not touch and can be emptied.

    A jittered grid, filled as a person fills a crate: ``n`` of the floor's :func:`slots` are
    drawn (seeded), and one block after another is set down at a random pose anywhere on the
    floor (yaw within +-45 deg; in a shelf's row, +-5 deg and its outline 4 mm off the lip) that is
    apart from the blocks already there, where the open
    fingers fit around it at its own yaw or turned by 90 deg, and that leaves every slot still to
    be filled usable (the block at the slot apart from it, the fingers at the slot clear of it).
    When :data:`SCENE_TRIES` draws find no such pose, the block stands at its own slot, which the
    grid's spacing keeps usable: so every seed gives ``n`` blocks, up to the number of slots.
    Taken out in the reverse order each block finds its room again, and taking a block out never
    takes room from another, so any order that always takes a block the fingers fit around
    empties the crate. Only the fingers are checked: in a box the hand lying along it may meet
    the open lid where they fit (docs/objects.md, "Under an open lid").
    """
    grid = slots(source, fp)
    if n > len(grid):
        raise SceneError(f"{n} blocks do not fit in a {source.inner[0] * 100:.0f} x {source.inner[1] * 100:.0f} cm "
                         f"{source.kind} with room for the open fingers around each (at most {len(grid)})")
    half = np.array(source.inner[:2]) / 2
    keep = np.hypot(*fp.size) / 2 + WALL_GAP  # any yaw of a block drawn this far in stays off the walls
    kind = container_kind(source.kind)
    front = -np.inf  # how far forward (source x) a block's outline may reach
    if kind.entry == "above":  # anywhere, any yaw; the hand may come down turned by 90 deg
        lo, hi, max_yaw, hand_turns = -(half - keep), half - keep, np.pi / 4, (0.0, np.pi / 2)
    else:  # in the row across the front, turned a little; the hand comes in from the front
        row = kind.block_offset[0]
        side = half[1] - max(keep, HAND_HALF_WIDTH + MARGIN)  # the hand's half width off the side walls
        lo, hi = np.array([row - ROW_JITTER, -side]), np.array([row + ROW_JITTER, side])
        max_yaw, hand_turns = ROW_YAW, (0.0,)
        # The row's jitter reaches past the lip (a block 1 cm forward and turned 5 deg would stand
        # 3.7 mm in it): a block keeps the walls' gap from it, and the settling slack, because it is
        # lifted over it from where it stands (nearer than the planner's 3 mm it cannot be lifted).
        front = -half[0] + WALL_GAP + SCENE_SLACK
    todo = [grid[int(i)] for i in rng.permutation(len(grid))[:n]]
    poses: list[tuple[float, float, float]] = []
    margin = MARGIN + SCENE_SLACK

    def usable(pose: tuple[float, float, float], later: list[Place]) -> bool:
        mine = fp.block(*pose)
        if mine[:, 0].min() < front:
            return False
        outlines = {str(k): fp.block(*p) for k, p in enumerate(poses)}
        if not all(g.convex_apart(mine, o, BLOCK_GAP) for o in outlines.values()):
            return False
        if all(grasp_blocked(fp, (pose[0], pose[1], pose[2] + turn), tuple(half), outlines, margin) for turn in hand_turns):
            return False
        return all(g.convex_apart(fp.block(s.x, s.y, s.yaw), mine, BLOCK_GAP)
                   and grasp_blocked(fp, (s.x, s.y, s.grasp_yaw), tuple(half), {"new": mine}, margin) is None for s in later)

    for k, slot in enumerate(todo):
        later = todo[k + 1:]
        for _ in range(SCENE_TRIES):
            x, y = rng.uniform(lo, hi)
            pose = (float(x), float(y), float(rng.uniform(-max_yaw, max_yaw)))
            if usable(pose, later):
                break
        else:
            pose = (slot.x, slot.y, slot.yaw)
        poses.append(pose)
    return poses
