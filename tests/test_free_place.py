"""FreePlace gives only a place the object's transfer into plans (executive.place_check).

On the kinematic stand-in (tests/cell.py) with a planner that models the hand over the fingers:
a box 20.4 cm long across the fingers' axis, 5 cm deep, from 5.8 cm above the TCP up, which must
keep 3 mm from every block lying in the scene. Beside a stack two high it comes down on the
stacked block; beside one block it passes above it.
"""

from __future__ import annotations

import threading

import numpy as np
import pytest
from py_trees.common import Status

from handloop.executive import geometry as g
from handloop.executive.context import Context, StepPlan
from handloop.executive.motion.planner import PlanningError
from handloop.executive.object_frames import OBJECTS, Assignment
from handloop.executive.object_loop import FreePlace
from handloop.executive.place_check import PICK, PLACE, chains
from handloop.executive.plan_worker import PlanWorker
from handloop.executive.registry import NodeArgs
from handloop.executive.sink_places import far_to_near, places
from handloop.executive.world import WorldState
from tests.cell import LinePlanner, Literal, fk, q_of
from tests.test_object_loop import FP, INNER, LoopCell

HAND_HALF = (0.025, 0.102)  # m: across and along the fingers' closing axis (the TCP's x and y)
HAND_ABOVE_TCP = 0.058  # m: the hand's underside above the TCP (the fingers' length)
CLEARANCE = 0.003


class HandPlanner(LinePlanner):
    """Plans like the line planner, chained (plan_from, scene_of, fk), and refuses any rule whose
    end puts the hand within the clearance of a block lying in the scene (the scene: block id ->
    pose; the held object leaves it at the grasp)."""

    def __init__(self) -> None:
        super().__init__()
        self.threads: set[str] = set()
        self.chained: list[str] = []

    def scene_of(self, world: WorldState) -> dict[str, np.ndarray]:
        return {b: s.T_world for b, s in world.blocks.items()}

    def fk(self, q: np.ndarray) -> np.ndarray:
        return fk(q)

    def plan_from(self, step, parts, q_start, scene, roles) -> StepPlan:
        self.threads.add(threading.current_thread().name)
        self.chained.append(step)
        plan = self.plan_step(step, parts, q_start, None, roles)
        T_end = fk(plan.items[-1].q[-1])
        if step == "pickup":
            scene = {b: T for b, T in scene.items() if b != roles.object}
        for b, T in scene.items():
            d = T[:3, 3] - T_end[:3, 3]
            across, along = abs(d @ T_end[:3, 0]), abs(d @ T_end[:3, 1])
            top_above_hand = T[2, 3] + 0.02 - (T_end[2, 3] + HAND_ABOVE_TCP)
            if top_above_hand > -CLEARANCE and across < HAND_HALF[0] + 0.02 + CLEARANCE and along < HAND_HALF[1] + 0.02 + CLEARANCE:
                raise PlanningError(step, step, "collision", f"{step}: collision between panda_hand and {b} at the end of {step}")
        plan.q_end, plan.scene = q_of(T_end), scene
        return plan


class Refusing(HandPlanner):
    """A hand planner that refuses every plan of one step, with a reason (of a planning error of
    ``kind`` when given: "collision", "unreachable", ...)."""

    def __init__(self, step: str, why: str, kind: str | None = None) -> None:
        super().__init__()
        self.step, self.why, self.kind = step, why, kind

    def plan_from(self, step, parts, q_start, scene, roles) -> StepPlan:
        if step == self.step:
            self.chained.append(step)
            raise RuntimeError(self.why) if self.kind is None else PlanningError(step, step, self.kind, self.why)
        return super().plan_from(step, parts, q_start, scene, roles)


def _node(cell: LoopCell, planner, stack: str = "always", worker: PlanWorker | None = None) -> tuple[FreePlace, Context]:
    world = WorldState(cell.scene, cell.robot.q)
    world.update(cell.observe())
    ctx = Context(world, cell.robot, cell.clock, cell.observe, planner, cell.segments)
    ctx.worker = worker
    ctx.services[OBJECTS] = cell.loop
    cell.loop.assignments["block_1"] = Assignment("block_1", 0.0)
    cell.loop.current = "block_1"
    ports = {"source": Literal("crate_a"), "sink": Literal("crate_b"), "object": Literal("block_1"),
             "skill": Literal("s1"), "stack": Literal(stack)}
    return FreePlace(NodeArgs("", ports, [], ctx)), ctx


def _stack_at(cell: LoopCell, index: int, blocks: tuple[str, ...]) -> None:
    """Stand ``blocks`` one on another at the sink's place ``index`` (as the loop would have)."""
    p = places(INNER, FP, 0.0, 0.0)[index]
    for level, b in enumerate(blocks):
        cell.poses[b] = cell.sink.T_world @ g.planar(p.x, p.y, 0.0, cell.sink.floor_z + 0.02 + level * 0.044)


def _cell() -> LoopCell:
    return LoopCell({"block_1": (-0.08, 0.02, 0.0), "block_2": (0.0, -0.03, 0.0), "block_3": (0.08, 0.02, 0.0)})


def test_a_place_beside_a_stack_the_hand_cannot_reach_is_passed_over_with_its_reason():
    cell = _cell()
    _stack_at(cell, 1, ("block_2", "block_3"))  # two high at the grid's farthest place from the base
    planner = HandPlanner()
    node, ctx = _node(cell, planner)
    node.tick_once()
    assert node.status == Status.SUCCESS, node.feedback_message
    result = cell.loop.result("block_1")
    # Far to near: place 0, beside the stack along the fingers' axis, would be next; the hand
    # would come down on block_3 there. Place 3, beside it across that axis, is clear.
    assert result.place == 3 and result.on is None
    assert ("passed over place 0 at (10.4, -4.6) cm on the floor: placedown: collision between panda_hand and block_3"
            in node.feedback_message)
    a = cell.loop.assignment("block_1")
    assert np.allclose(a.T_sink_place, places(INNER, FP, 0.0, 0.0)[3].T_sink())
    # The pick is planned once, then move, placedown and leave per place tried: place 0 as the
    # grid has it and turned by a half turn (turned by 90 deg its fingers would be over the wall).
    assert planner.chained == [*PICK, "move", "placedown", "move", "placedown", *PLACE]
    assert "place 0 at (10.4, -4.6) cm on the floor, turned 180 deg: placedown: collision" in node.feedback_message


def test_a_place_beside_a_single_block_is_given_as_before():
    cell = _cell()
    _stack_at(cell, 1, ("block_2",))
    node, _ = _node(cell, HandPlanner(), stack="never")
    node.tick_once()
    assert node.status == Status.SUCCESS
    assert cell.loop.result("block_1").place == 0  # back to front, left to right: unchanged without stacking
    assert "passed over" not in node.feedback_message


def test_when_no_place_can_be_reached_the_sink_is_full_for_the_object_with_the_reasons():
    cell = _cell()
    why = "placedown: sample 3 of placedown: collision between block_1 and crate_b/wall_back"
    node, _ = _node(cell, Refusing("placedown", why, "collision"), stack="never")
    node.tick_once()
    assert node.status == Status.FAILURE
    ended = cell.loop.ended
    # Refused by a collision at the place, at every turn of every place: the sink is full, whatever the grasp.
    assert ended.startswith("full(crate_b) holds for block_1: none of the 10 free places can be reached at any of "
                            "its turns (place 0 at")
    assert all(f"place {i} at" in ended for i in range(10)) and ended.count(why) >= 20  # each place at 2 turns or more
    assert node.feedback_message == f"FreePlace: {ended}"
    assert cell.loop.result("block_1").status == "waiting" and cell.loop.current is None
    assert cell.loop.assignment("block_1").T_sink_place is None  # no place was given


def test_a_pick_that_does_not_plan_leaves_the_place_unchecked_for_the_steps_to_fail():
    cell = _cell()
    planner = Refusing("pickup", "pickup: collision between panda_leftfinger and crate_a/wall_left")
    node, _ = _node(cell, planner)
    node.tick_once()
    assert node.status == Status.SUCCESS
    assert "(places not checked: at 0 deg not reachable: pickup: collision between panda_leftfinger and crate_a/wall_left" in node.feedback_message
    assert "move" not in planner.chained and cell.loop.ended is None


def test_with_the_planning_worker_every_check_plans_on_the_worker():
    cell = _cell()
    _stack_at(cell, 1, ("block_2", "block_3"))
    planner = HandPlanner()
    worker = PlanWorker()
    try:
        node, _ = _node(cell, planner, worker=worker)
        node.tick_once()
    finally:
        worker.close()
    assert node.status == Status.SUCCESS and cell.loop.result("block_1").place == 3
    assert len(planner.threads) == 1 and planner.threads.pop().startswith("handloop-plan")


def test_a_planner_that_cannot_chain_checks_nothing():
    assert chains(HandPlanner()) and not chains(LinePlanner())
    cell = _cell()
    _stack_at(cell, 1, ("block_2", "block_3"))
    node, _ = _node(cell, LinePlanner())
    node.tick_once()
    assert node.status == Status.SUCCESS and cell.loop.result("block_1").place == 0


@pytest.mark.parametrize("yaw_deg", [0.0, 45.0, -45.0, 180.0])
def test_stacking_fills_far_to_near_from_the_robots_base(yaw_deg):
    grid = places(INNER, FP, 0.0, 0.0)
    T_world_sink = g.planar(0.55, 0.28, np.radians(yaw_deg))
    ordered = far_to_near(grid, T_world_sink)
    reach = [np.hypot(*(T_world_sink @ [p.x, p.y, 0.0, 1.0])[:2]) for p in ordered]
    assert sorted(p.index for p in ordered) == list(range(len(grid)))
    assert all(a >= b - 1e-6 for a, b in zip(reach, reach[1:]))
    if yaw_deg == 180.0:  # the sink's back now faces the robot: its front row goes first
        assert ordered[0].x < 0


@pytest.mark.slow
def test_stacking_always_in_the_sim_sets_the_third_block_where_the_hand_reaches(tmp_path):
    """The case that broke off before the check: a stack two high, then a floor place beside it."""
    from handloop.sim.configurations import objects_scene
    from handloop.sim.object_session import empty_source
    from handloop.skills.reproduce import LibraryProvider
    from tests.test_object_loop_sim import _taught

    skill, taught = _taught("crate_to_crate", tmp_path)
    scene = objects_scene(1, 3, seed=0, stack=True)
    r = empty_source(scene, LibraryProvider(skills=[skill]), "crate_to_crate/crate/crate/block_1", taught,
                     stack="always", config=1)
    assert r.success, (r.reasons, r.objects)
    assert r.moved == 3 and r.collisions == []
    first, second, third = sorted(r.objects, key=lambda o: o["t_chosen"])
    assert second["on"] == first["object"] and second["judged"] == f"on {first['object']}"
    assert third["on"] is None and third["judged"] == "in sink"
    grid = {p.index: p for p in places(scene.container("sink").inner, FP, 0.0, 0.0)}
    a, b = grid[first["place"]], grid[third["place"]]
    assert not (abs(a.x - b.x) < 0.01 and abs(a.y - b.y) < 0.1)  # not beside the stack along the fingers' axis
