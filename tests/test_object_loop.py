"""The object loop on the kinematic stand-in: next-object choice, free places, full sink, slips."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from handloop import trees
from handloop.executive import geometry as g
from handloop.executive.context import Context
from handloop.executive.grasp_footprint import MARGIN, GraspFootprint, grasp_blocked
from handloop.executive.object_frames import OBJECTS, Assignment, TaughtObject, grasp_yaws, step_frames
from handloop.executive.object_loop import FreePlace, NextObject, ObjectLoop, OpenBeforeApproach
from py_trees.common import Status
from handloop.executive.registry import NodeArgs
from handloop.executive.rules import Roles
from handloop.executive.scene import BlockSpec, ContainerSpec, Scene
from handloop.executive.sink_places import free_places, places
from handloop.executive.standin import KinematicRobot, StandInClock
from handloop.executive.task import run_task
from handloop.executive.world import Observation, WorldState
from tests.cell import HOME, GoalSegments, LinePlanner, Literal, fk, q_of

INNER = (0.26, 0.24, 0.06)
TAUGHT = TaughtObject((0.04, 0.04, 0.04), np.eye(4), np.eye(4), 0.0, 0.0, 0.08)
FP = GraspFootprint((0.04, 0.04), 0.08)


class LoopCell:
    """A source with several blocks and a sink on the stand-in; blocks stick to closed fingers."""

    def __init__(self, offsets: dict[str, tuple[float, float, float]], sink_capacity: int = 10,
                 slips: frozenset[str] = frozenset(), sink_inner: tuple[float, float, float] = INNER) -> None:
        self.source = ContainerSpec("crate_a", "crate", (0.5, -0.28, 0.0), inner=INNER, capacity=len(offsets))
        self.sink = ContainerSpec("crate_b", "crate", (0.5, 0.28, 0.0), inner=sink_inner, capacity=sink_capacity)
        blocks = [BlockSpec(b, inside=self.source.id, offset=o) for b, o in offsets.items()]
        self.scene = Scene([self.source, self.sink], blocks)
        self.poses = {b.id: self.source.T_world @ b.T_container(self.source) for b in blocks}
        self.slips = slips
        self.held: tuple[str, np.ndarray] | None = None
        self.robot = KinematicRobot(q_of(HOME), fk, grasp_stop=self._grasp_stop)
        self.clock = StandInClock(self.robot)
        self.planner = LinePlanner()
        self.segments = GoalSegments(self)  # goals at the origin of the (object-relative) frames
        self.loop = ObjectLoop(TAUGHT)

    def _near(self) -> str | None:
        tcp = self.robot.tcp_pose()[:3, 3]
        return next((b for b, T in self.poses.items() if np.linalg.norm(T[:3, 3] - tcp) < 0.02), None)

    def _grasp_stop(self) -> float | None:
        return 0.04 if self._near() else None

    def observe(self) -> Observation:
        T_tcp, w = self.robot.tcp_pose(), self.robot.width
        near = self._near()
        if self.held is None and near and near not in self.slips and w <= 0.0405:
            self.held = (near, g.inverse(T_tcp) @ self.poses[near])
        if self.held is not None and w > 0.045:
            self.held = None
        if self.held is not None:
            self.poses[self.held[0]] = T_tcp @ self.held[1]
        contacts = {b: 2 if self.held and self.held[0] == b else 0 for b in self.poses}
        return Observation(self.clock.now(), self.robot.q, w, T_tcp, blocks=dict(self.poses), finger_contacts=contacts)

    def run(self, **inputs: str):
        return run_task(trees.path("empty_crate"), self.robot, self.clock, self.observe,
                        OpenBeforeApproach(self.segments, self.loop), self.planner,
                        scene=self.scene, inputs={"source": "crate_a", "sink": "crate_b", "skill": "s1", **inputs},
                        services={OBJECTS: self.loop}, rate_hz=50.0, timeout_s=600.0)


def test_the_loop_moves_every_block_side_by_side_and_ends_when_the_source_is_empty():
    cell = LoopCell({"block_1": (-0.08, 0.02, 0.0), "block_2": (0.0, -0.03, 0.3), "block_3": (0.08, 0.02, -0.2)})
    report = cell.run()
    assert report.success, report.reasons
    assert cell.loop.ended.startswith("empty(crate_a) holds")
    results = cell.loop.summary()["results"]
    assert [r["status"] for r in results] == ["moved"] * 3 and [r["attempts"] for r in results] == [1] * 3
    # Nearest the source's entry (its front edge, -x) first.
    assert min(results, key=lambda r: r["t_chosen"])["object"] == "block_1"
    # Each block in its own place of the sink: side by side, never on another.
    in_sink = {b: g.inverse(cell.sink.T_world) @ T for b, T in cell.poses.items()}
    xy = np.array([T[:2, 3] for T in in_sink.values()])
    assert all(np.linalg.norm(a - b) > 0.045 for i, a in enumerate(xy) for b in xy[i + 1:])
    assert all(cell.sink.contains_point(cell.sink.T_world, T[:3, 3]) for T in cell.poses.values())
    assert sorted(r["place"] for r in results) == [0, 1, 2]


def _in_sink(cell: LoopCell) -> dict[str, np.ndarray]:
    return {b: g.inverse(cell.sink.T_world) @ T for b, T in cell.poses.items()}


# Four blocks the fingers fit around in the loop's source (slots of its grid), for a sink of three places.
FOUR = {"block_1": (-0.104, 0.046, 0.0), "block_2": (0.0, 0.046, 0.0), "block_3": (0.104, 0.046, 0.0),
        "block_4": (0.0, -0.046, 0.0)}
STANDARD = (0.20, 0.16, 0.06)  # the standard crate: one row of three places


def test_nothing_is_stacked_unless_asked_even_when_the_floor_is_full():
    cell = LoopCell(FOUR, sink_capacity=6, sink_inner=STANDARD)
    report = cell.run()
    assert report.success, report.reasons
    assert cell.loop.ended.startswith("full(crate_b) holds: no free place of 3")
    results = cell.loop.summary()["results"]
    assert sorted(r["status"] for r in results) == ["moved", "moved", "moved", "waiting"]
    assert all(r["on"] is None for r in results)
    assert max(T[2, 3] for T in _in_sink(cell).values() if cell.sink.contains_point(np.eye(4), T[:3, 3])) < cell.sink.floor_z + 0.03


def test_stacking_when_full_puts_the_next_block_on_top_once_the_floor_is_full():
    cell = LoopCell(FOUR, sink_capacity=6, sink_inner=STANDARD)
    report = cell.run(stack="when_full")
    assert report.success, report.reasons
    assert cell.loop.ended.startswith("empty(crate_a) holds")
    results = {r["object"]: r for r in cell.loop.summary()["results"]}
    assert all(r["status"] == "moved" for r in results.values())
    last = max(results.values(), key=lambda r: r["t_chosen"])
    assert last["on"] is not None and sum(r["on"] is not None for r in results.values()) == 1
    poses = _in_sink(cell)
    top, base = poses[last["object"]], poses[last["on"]]
    assert np.hypot(*(top[:2, 3] - base[:2, 3])) < 0.005  # square on it
    assert top[2, 3] - base[2, 3] == pytest.approx(0.044, abs=0.002)  # one block (and the clearance) higher


def test_stacking_always_builds_stacks_two_high_then_uses_the_floor():
    cell = LoopCell({"block_1": (-0.08, 0.02, 0.0), "block_2": (0.0, -0.03, 0.3), "block_3": (0.08, 0.02, -0.2)})
    report = cell.run(stack="always")
    assert report.success, report.reasons
    results = sorted(cell.loop.summary()["results"], key=lambda r: r["t_chosen"])
    assert [r["on"] for r in results] == [None, results[0]["object"], None]
    assert [r["place"] for r in results] == [0, 10, 1]  # stack places are numbered after the floor's 10
    z = {b: T[2, 3] for b, T in _in_sink(cell).items()}
    assert z[results[1]["object"]] - z[results[0]["object"]] == pytest.approx(0.044, abs=0.002)


def test_an_unknown_stack_mode_fails_free_place_naming_the_modes():
    cell = LoopCell({"block_1": (-0.08, 0.02, 0.0)})
    world = WorldState(cell.scene, cell.robot.q)
    world.update(cell.observe())
    ctx = Context(world, cell.robot, cell.clock, cell.observe)
    ctx.services[OBJECTS] = cell.loop
    cell.loop.assignments["block_1"] = Assignment("block_1", 0.0)
    node = FreePlace(NodeArgs("", {"sink": Literal("crate_b"), "object": Literal("block_1"), "stack": Literal("sideways")}, [], ctx))
    node.tick_once()
    assert node.status == Status.FAILURE
    assert node.feedback_message == "FreePlace: port stack is 'sideways'; expected one of never, when_full, always"


def test_next_object_skips_an_object_that_cannot_be_reached():
    cell = LoopCell({"block_1": (-0.07, 0.0, 0.0), "block_2": (0.07, 0.0, 0.0)})
    world = WorldState(cell.scene, cell.robot.q)
    world.update(cell.observe())

    class Refusing(LinePlanner):
        def plan_step(self, step, parts, q_start, world, roles):
            if roles.object == "block_1":
                raise RuntimeError("IK: sample 12 of 20 out of reach")
            return super().plan_step(step, parts, q_start, world, roles)

    ctx = Context(world, cell.robot, cell.clock, cell.observe, Refusing(), cell.segments)
    ctx.services[OBJECTS] = cell.loop
    out = Literal(None)
    node = NextObject(NodeArgs("", {"source": Literal("crate_a"), "sink": Literal("crate_b"), "object": out, "skill": Literal("s1")}, [], ctx))
    node.tick_once()
    assert out.value == "block_2"  # block_1 is nearer the entry, but its approach does not plan
    assert "block_1: at 0 deg not reachable: IK: sample 12 of 20 out of reach" in node.feedback_message


def test_next_object_passes_over_a_block_the_fingers_do_not_fit_around():
    # block_2 stands 3 cm from block_1 along y and x: the open fingers fit around neither at 0 deg
    # across the pair, so each must be taken turned by 90 deg, or the free one first.
    fp = FP
    others = {"block_1": fp.block(0.0, 0.0, 0.0)}
    assert grasp_blocked(fp, (0.0, 0.07, 0.0), (0.13, 0.12), others) == "a finger would touch block_1"
    assert grasp_blocked(fp, (0.0, 0.07, np.pi / 2), (0.13, 0.12), others) is None
    assert grasp_blocked(fp, (0.0, 0.1, np.pi / 2), (0.13, 0.12), {}) is None
    assert grasp_blocked(fp, (0.0, 0.1, 0.0), (0.13, 0.12), {}) == "a finger would touch a wall"


def test_a_full_sink_ends_the_loop_with_the_reason():
    cell = LoopCell({"block_1": (-0.07, 0.02, 0.0), "block_2": (0.07, -0.02, 0.0)}, sink_capacity=1)
    report = cell.run()
    assert report.success, report.reasons  # the loop ended as it should: nowhere left to put a block
    assert cell.loop.ended == "full(crate_b) holds: crate crate_b holds 1 of 1"
    statuses = {r["object"]: r["status"] for r in cell.loop.summary()["results"]}
    assert sorted(statuses.values()) == ["moved", "waiting"]
    assert [s["name"] for s in report.steps].count("leave") == 1


def test_an_object_that_slips_is_retried_then_reported_and_the_loop_goes_on():
    cell = LoopCell({"block_1": (-0.07, 0.02, 0.0), "block_2": (0.07, -0.02, 0.0)}, slips=frozenset({"block_1"}))
    report = cell.run()
    assert report.success, report.reasons
    results = {r["object"]: r for r in cell.loop.summary()["results"]}
    assert results["block_1"]["status"] == "skipped" and results["block_1"]["attempts"] == 2
    assert results["block_1"]["reason"] == "pickup: end state O(.) does not hold: block_1 is still in crate crate_a"
    assert results["block_2"]["status"] == "moved"
    assert cell.loop.ended.startswith("empty(crate_a) holds (given up on: block_1)")
    names = [s["name"] for s in report.steps]
    assert names[:4] == ["approach", "pickup", "approach", "pickup"]  # the second attempt, then given up


def test_frames_map_the_taught_grasp_to_the_chosen_object_and_place():
    cell = LoopCell({"block_1": (0.05, -0.03, 0.4)})
    world = WorldState(cell.scene, cell.robot.q)
    world.update(cell.observe())
    ctx = Context(world, cell.robot, cell.clock, cell.observe)
    loop = ObjectLoop(TAUGHT)
    ctx.services[OBJECTS] = loop
    roles = Roles("crate_a", "crate_b", "block_1")
    assert np.allclose(step_frames(ctx, "approach", roles).T_world_source, cell.source.T_world)  # nothing chosen yet
    yaw = grasp_yaws(TAUGHT, 0.4)[0]
    assert yaw == pytest.approx(0.4)
    place = places(INNER, FP, 0.0, 0.0)[3]
    loop.assignments["block_1"] = Assignment("block_1", yaw, place.T_sink())
    f = step_frames(ctx, "approach", roles)
    assert np.allclose(f.T_world_source[:3, 3], cell.poses["block_1"][:3, 3] - [0, 0, cell.poses["block_1"][2, 3]])
    assert g.planar_of(f.T_world_source)[2] == pytest.approx(0.4)
    assert np.allclose(step_frames(ctx, "placedown", roles).T_world_sink, cell.sink.T_world @ place.T_sink())
    assert np.allclose(step_frames(ctx, "safemove", roles).T_world_sink, cell.sink.T_world)  # world steps unmapped


def test_symmetric_grasp_yaws_are_the_least_turn_first():
    assert np.degrees(grasp_yaws(TAUGHT, np.radians(80.0))) == pytest.approx([-10.0, 80.0])
    oblong = replace(TAUGHT, size=(0.06, 0.04, 0.04))
    assert np.degrees(grasp_yaws(oblong, np.radians(170.0))) == pytest.approx([-10.0])


def test_sink_places_fit_the_fingers_and_skip_taken_ones():
    grid = places(INNER, FP, 0.0, 0.0)
    assert len(grid) == 10
    assert len(places(INNER, FP, 0.001, -0.0003)) == 10  # taught a hair off square: still every row
    assert places((0.20, 0.16, 0.06), FP, 0.0, 0.0).__len__() == 3  # the standard crate: one row of three
    lying = {"stray": FP.block(grid[0].x, grid[0].y, 0.3)}
    free = free_places(grid, FP, lying)
    assert grid[0] not in free and len(free) < len(grid)


def test_the_shipped_loop_tree_validates_and_says_what_it_is_for():
    from handloop.executive.nodes import default_registry
    from handloop.executive.trees import validate

    path = trees.path("empty_crate")
    assert validate(path, default_registry()) == []
    assert "until the source is empty" in path.read_text()


def test_generated_scenes_are_seeded_apart_and_can_be_emptied():
    from handloop.sim.configurations import LOOP_INNER, objects_scene

    a, b = objects_scene(8, 6, seed=3), objects_scene(8, 6, seed=3)
    assert [x.offset for x in a.blocks] == [x.offset for x in b.blocks]
    assert [x.offset for x in objects_scene(8, 6, seed=4).blocks] != [x.offset for x in a.blocks]
    source = a.container("source")
    assert source.inner == LOOP_INNER and a.container("sink").capacity == 10
    _assert_emptiable(a)


@pytest.mark.parametrize("seed", range(8))
def test_nine_blocks_are_placed_for_every_seed(seed):
    from handloop.sim.configurations import objects_scene

    scene = objects_scene(1 + seed % 8, 9, seed=seed)
    assert len(scene.blocks) == 9
    assert len({x.offset for x in scene.blocks}) == 9
    _assert_emptiable(scene)


def test_more_blocks_than_the_floor_has_slots_are_refused_with_the_limit():
    from handloop.sim.configurations import SOURCE, objects_scene, random_offsets

    source = replace(objects_scene(1, 1).container(SOURCE), inner=(0.20, 0.16, 0.06))
    with pytest.raises(ValueError, match=r"4 blocks do not fit in a 20 x 16 cm crate .*at most 3"):
        random_offsets(source, FP, 4, np.random.default_rng(0))


def _assert_emptiable(scene: Scene) -> None:
    """Apart from each other and the walls, and some block the fingers fit around (at its yaw or
    turned 90 deg) is always there until the source is empty, with half a millimetre to spare
    beyond the loop's margin (blocks settle a hair off where they were set down)."""
    source = scene.container("source")
    outlines = {x.id: FP.block(*x.offset) for x in scene.blocks}
    half = (source.inner[0] / 2, source.inner[1] / 2)
    assert all(np.all(np.abs(o) <= half) for o in outlines.values())
    ids = list(outlines)
    assert all(g.convex_apart(outlines[i], outlines[j], 0.004) for k, i in enumerate(ids) for j in ids[k + 1:])
    left = dict(outlines)
    poses = {x.id: x.offset for x in scene.blocks}
    while left:
        free = [k for k, (x, y, yaw) in poses.items() if k in left
                and any(grasp_blocked(FP, (x, y, yaw + t), half, {o: v for o, v in left.items() if o != k}, MARGIN + 0.0005) is None
                        for t in (0.0, np.pi / 2))]
        assert free
        del left[free[0]]


def test_a_gripper_above_the_walls_counts_as_in_the_sink_only_as_high_as_the_loop_stacks():
    cell = LoopCell({"block_1": (-0.08, 0.02, 0.0)})
    world = WorldState(cell.scene, cell.robot.q)
    c = world.containers["crate_b"]
    rim = c.T_world @ np.array([0.0, 0.0, c.spec.floor_z + c.spec.inner[2] + 0.025, 1.0])
    assert not c.holds_tcp(rim[:3], 0.01)
    c.above = 0.024  # a stack two blocks high rises 2.4 cm above these walls
    assert c.holds_tcp(rim[:3], 0.01)
    assert not c.holds_tcp(rim[:3] + [0.0, 0.0, 0.02], 0.01)
