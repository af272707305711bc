"""The symmetric turns of pick and place, chosen by what plans (executive.transfer_choice).

On the kinematic stand-in (tests/cell.py) with a planner that models a teacher who came in at a
slant: the taught path comes down onto its goal from 6 cm along the hand's x axis (the TCP's, as
the frame turns it), and is refused when that side of the goal is within the clearance of a wall
of the container or over an object lying there.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from py_trees.common import Status

from handloop.executive import geometry as g
from handloop.executive.context import Context, StepPlan
from handloop.executive.motion.planner import PlanningError
from handloop.executive.object_frames import OBJECTS, Assignment, grasp_yaws, pick_turn, place_turn
from handloop.executive.object_loop import FreePlace, NextObject
from handloop.executive.place_check import PICK, PLACE
from handloop.executive.registry import NodeArgs
from handloop.executive.transfer_choice import SinkOffer, place_order, sink_offer
from handloop.executive.world import WorldState
from tests.cell import Literal, fk
from tests.test_free_place import HandPlanner
from tests.test_object_loop import TAUGHT, LoopCell

SLANT = 0.06  # m: how far along the hand's x axis the taught path comes from
CLEARANCE = 0.003


def _deg(a: float) -> float:
    return float(np.degrees(np.arctan2(np.sin(a), np.cos(a))))


class SlantPlanner(HandPlanner):
    """The hand planner (chained, the hand over the fingers), with approach and placedown coming
    in at a slant: refused (a predicted collision) when the point the path comes from, ``SLANT``
    along the goal's x axis, lies within the clearance of the container's walls or of an object
    lying in it. ``move_refused``: the hand's yaws at the grasp (deg, in the source frame) from
    which no move plans (a joint at its limit)."""

    def __init__(self, cell: LoopCell, move_refused: tuple[float, ...] = (),
                 refuse: dict[tuple[str, str], int] | None = None) -> None:
        super().__init__()
        self.cell = cell
        self.move_refused = move_refused
        self.refuse = dict(refuse or {})  # (step, object): how often the step itself is refused as it starts
        self.chaining = False

    def plan_step(self, step, parts, q_start, world, roles) -> StepPlan:
        if not self.chaining and self.refuse.get((step, roles.object), 0) > 0:
            self.refuse[(step, roles.object)] -= 1
            raise PlanningError(step, step, "unreachable", f"{step}: sample 3 of {step}: out of reach")
        return super().plan_step(step, parts, q_start, world, roles)

    def plan_from(self, step, parts, q_start, scene, roles) -> StepPlan:
        if step == "move":
            hand = _deg(g.planar_of(g.inverse(self.cell.source.T_world) @ fk(q_start))[2])
            if any(abs(_deg(np.radians(hand - y))) < 1.0 for y in self.move_refused):
                self.chained.append(step)
                raise PlanningError(step, step, "limits", f"move: sample 40 of move: joint 7 at its limit (hand at {hand:.0f} deg)")
        if step in ("approach", "placedown"):
            self._slant(step, parts[-1].T[-1], scene, roles)
        self.chaining = True
        try:
            return super().plan_from(step, parts, q_start, scene, roles)
        finally:
            self.chaining = False

    def _slant(self, step: str, T_goal: np.ndarray, scene, roles) -> None:
        c = self.cell.source if step == "approach" else self.cell.sink
        p = g.inverse(c.T_world) @ np.append(T_goal[:3, 3] + SLANT * T_goal[:3, 0], 1.0)
        half = np.asarray(c.inner[:2]) / 2 - CLEARANCE
        if np.any(np.abs(p[:2]) > half):
            wall = "wall_back" if p[0] > half[0] else "wall_front" if p[0] < -half[0] else "wall_side"
            self.chained.append(step)
            raise PlanningError(step, step, "collision", f"{step}: sample 5 of {step}: collision between "
                                f"panda_rightfinger and {c.id}/{wall} (2.8 mm apart, 3 mm required)")
        for b, T in scene.items():
            if b == roles.object:
                continue
            d = T[:3, 3] - (c.T_world @ p)[:3]
            if np.hypot(d[0], d[1]) < 0.02 * np.sqrt(2) + CLEARANCE and abs(d[2]) < 0.05:
                self.chained.append(step)
                raise PlanningError(step, step, "collision", f"{step}: sample 5 of {step}: collision between "
                                    f"{roles.object} and {b} (2.0 mm apart, 3 mm required)")


def _ctx(cell: LoopCell, planner) -> Context:
    world = WorldState(cell.scene, cell.robot.q)
    world.update(cell.observe())
    ctx = Context(world, cell.robot, cell.clock, cell.observe, planner, cell.segments)
    ctx.services[OBJECTS] = cell.loop
    return ctx


def _ports(obj: Literal) -> dict:
    return {"source": Literal("crate_a"), "sink": Literal("crate_b"), "object": obj, "skill": Literal("s1"),
            "stack": Literal("never")}


def _choose(cell: LoopCell, planner) -> tuple[NextObject, FreePlace, Literal, Context]:
    """NextObject then FreePlace ticked once each, as the loop's cycle runs them."""
    ctx = _ctx(cell, planner)
    out = Literal(None)
    nxt = NextObject(NodeArgs("", _ports(out), [], ctx))
    nxt.tick_once()
    free = FreePlace(NodeArgs("", _ports(out), [], ctx))
    if nxt.status == Status.SUCCESS:
        free.tick_once()
    return nxt, free, out, ctx


# --- the orders -------------------------------------------------------------------------
def test_every_symmetric_grasp_turn_is_offered_the_least_wrist_turn_first():
    assert [round(_deg(y)) for y in grasp_yaws(TAUGHT, np.radians(30.0))] == [30, -60, 120, -150]
    assert [round(_deg(y)) for y in grasp_yaws(TAUGHT, np.radians(-135.0))] == [-45, 45, -135, 135]
    oblong = replace(TAUGHT, size=(0.06, 0.04, 0.04))
    assert [round(_deg(y)) for y in grasp_yaws(oblong, np.radians(100.0))] == [-80, 100]
    turned = replace(TAUGHT, T_source_object=g.planar(0.0, 0.0, np.radians(20.0)))  # taught at 20 deg
    assert [round(_deg(pick_turn(turned, y))) for y in grasp_yaws(turned, np.radians(20.0))] == [0, 90, -90, 180]


def _offer(cell: LoopCell) -> SinkOffer:
    return sink_offer(_ctx(cell, HandPlanner()).world, cell.loop, "crate_b", "never")


def test_each_place_is_offered_at_its_turns_the_one_move_turns_least_first():
    cell = LoopCell({"block_1": (0.0, 0.0, 0.0)})
    offer = _offer(cell)
    order = place_order(offer, cell.loop, 0.0)
    assert order[0].index == order[1].index == 0  # place by place, in the sink's filling order
    assert [o.index for o in order] == sorted(o.index for o in order)
    # Place 0 stands at the back wall: turned by 90 deg its fingers would be over the wall.
    assert [round(_deg(p.turn)) for p in order if p.index == 0] == [0, 180]
    # Place 4, in the middle: every turn, the place as the grid has it first, the half turn last.
    assert [abs(round(_deg(p.turn))) for p in order if p.index == 4] == [0, 90, 90, 180]
    # Picked turned by a half turn, the place turned by a half turn comes first: move as taught.
    half = place_order(offer, cell.loop, np.pi)
    assert [abs(round(_deg(p.turn))) for p in half if p.index == 4] == [180, 90, 90, 0]
    assert all(abs(_deg(place_turn(TAUGHT, p.T_sink()) - p.turn)) < 1e-6 for p in half)


def test_a_turned_place_whose_fingers_would_meet_a_lying_block_is_not_offered():
    cell = LoopCell({"block_1": (0.0, 0.0, 0.0)})
    offer = _offer(cell)
    p4 = next(p for p in offer.free if p.index == 4)
    cell.poses["block_9"] = cell.sink.T_world @ g.planar(p4.x + 0.052, p4.y, 0.0, cell.sink.floor_z + 0.02)
    cell.scene = replace(cell.scene, blocks=[*cell.scene.blocks, replace(cell.scene.blocks[0], id="block_9", inside="crate_b")])
    offer = _offer(cell)
    turns = [abs(round(_deg(p.turn))) for p in place_order(offer, cell.loop, 0.0) if p.index == 4]
    assert turns == [0, 180]  # the fingers of the 90-deg turns reach over block_9, 5.2 cm behind it


# --- the choice -------------------------------------------------------------------------
def test_a_slanted_approach_next_to_a_wall_takes_the_other_turn():
    # 1.3 cm from the back wall: as taught the slant comes in over the wall; turned by 90 deg the
    # fingers would touch the wall; turned by a half turn it comes in from the middle of the crate.
    cell = LoopCell({"block_1": (0.13 - 0.02 - 0.013, 0.0, np.radians(5.0))})
    planner = SlantPlanner(cell)
    nxt, free, out, _ = _choose(cell, planner)
    assert nxt.status == Status.SUCCESS and out.value == "block_1", nxt.feedback_message
    a = cell.loop.assignment("block_1")
    assert round(_deg(pick_turn(TAUGHT, a.yaw))) == -175  # 5 deg - 180
    assert "at 5 deg not reachable: approach: sample 5 of approach: collision between panda_rightfinger and crate_a/wall_back" \
        in nxt.feedback_message
    assert "a finger would touch a wall" in nxt.feedback_message
    assert free.status == Status.SUCCESS and cell.loop.ended is None


def test_the_first_grasp_turn_stays_when_it_plans():
    cell = LoopCell({"block_1": (0.0, 0.0, np.radians(10.0))})
    planner = SlantPlanner(cell)
    nxt, free, _, _ = _choose(cell, planner)
    assert nxt.status == free.status == Status.SUCCESS
    assert round(_deg(cell.loop.assignment("block_1").yaw)) == 10
    assert "grasp turns passed over" not in nxt.feedback_message


def test_a_place_whose_taught_turn_placedown_is_refused_is_used_at_another_turn():
    # Place 0 is at the back wall of the sink: as taught the slanted placedown comes in over it.
    cell = LoopCell({"block_1": (0.0, 0.0, 0.0)})
    planner = SlantPlanner(cell)
    nxt, free, _, _ = _choose(cell, planner)
    assert free.status == Status.SUCCESS, free.feedback_message
    assert cell.loop.result("block_1").place == 0
    assert "block_1 goes to place 0 at (10.4, -4.6) cm on the floor, turned 180 deg" in free.feedback_message
    assert ("passed over place 0 at (10.4, -4.6) cm on the floor: placedown: sample 5 of placedown: collision between "
            "panda_rightfinger and crate_b/wall_back") in free.feedback_message
    T = cell.loop.assignment("block_1").T_sink_place
    assert round(_deg(g.planar_of(T)[2])) == 180 and np.allclose(T[:2, 3], [0.104, -0.046])  # the same footprint


def test_the_pick_is_planned_once_for_next_object_and_free_place():
    cell = LoopCell({"block_1": (0.0, 0.0, 0.0)})
    planner = SlantPlanner(cell)
    nxt, free, _, _ = _choose(cell, planner)
    assert nxt.status == free.status == Status.SUCCESS
    # NextObject planned the pick and the place chain (place 0 as taught refused, turned planned);
    # FreePlace gave what it chose without planning again.
    assert planner.chained == [*PICK, "move", "placedown", *PLACE]


def test_free_place_chooses_again_when_the_world_moved_since():
    cell = LoopCell({"block_1": (0.0, 0.0, 0.0)})
    planner = SlantPlanner(cell)
    ctx = _ctx(cell, planner)
    out = Literal(None)
    nxt = NextObject(NodeArgs("", _ports(out), [], ctx))
    nxt.tick_once()
    n = len(planner.chained)
    cell.poses["block_1"] = cell.poses["block_1"] @ g.planar(0.002, 0.0, 0.0)  # nudged
    ctx.refresh()
    free = FreePlace(NodeArgs("", _ports(out), [], ctx))
    free.tick_once()
    assert free.status == Status.SUCCESS
    assert planner.chained[n:][:2] == list(PICK)  # the pick planned again where the block lies now


def test_a_grasp_turn_no_place_can_be_joined_to_is_passed_over_not_a_full_sink():
    # From the grasp as taught no move plans (the wrist at its limit); turned by 90 deg it does.
    cell = LoopCell({"block_1": (0.0, 0.0, 0.0)})
    planner = SlantPlanner(cell, move_refused=(0.0,))
    nxt, free, _, _ = _choose(cell, planner)
    assert nxt.status == Status.SUCCESS and free.status == Status.SUCCESS, (nxt.feedback_message, free.feedback_message)
    assert abs(round(_deg(cell.loop.assignment("block_1").yaw))) == 90
    assert "grasp turns passed over: at 0 deg no free place can be reached from its pick (place 0 at" in nxt.feedback_message
    assert "move: sample 40 of move: joint 7 at its limit" in nxt.feedback_message
    assert cell.loop.ended is None


def test_an_object_no_grasp_turn_brings_to_any_place_is_passed_over_for_the_next():
    # block_1 (nearer the entry) can be picked at every turn, but no move from it plans; block_2 can.
    cell = LoopCell({"block_1": (-0.07, 0.0, 0.0), "block_2": (0.04, 0.0, np.radians(45.0))})
    planner = SlantPlanner(cell, move_refused=(0.0, 90.0, 180.0, -90.0))
    nxt, free, out, _ = _choose(cell, planner)
    assert nxt.status == Status.SUCCESS and out.value == "block_2", nxt.feedback_message
    assert "passed over block_1: at 0 deg no free place can be reached from its pick" in nxt.feedback_message
    assert cell.loop.result("block_1").status == "waiting"  # not given up on: its place may come


def test_when_no_object_can_be_brought_to_a_place_the_loop_ends_saying_so_not_sink_full():
    cell = LoopCell({"block_1": (0.0, 0.0, 0.0)})
    planner = SlantPlanner(cell, move_refused=(0.0, 90.0, 180.0, -90.0))
    nxt, _, _, _ = _choose(cell, planner)
    assert nxt.status == Status.FAILURE
    ended = cell.loop.ended
    assert ended.startswith("no object left in crate_a can be moved to a free place of crate_b (block_1: at 0 deg no "
                            "free place can be reached from its pick")
    assert "full(" not in ended and ended.count("joint 7 at its limit") >= 4 * 10
    assert cell.loop.result("block_1").status == "waiting"


def test_a_sink_whose_every_place_is_refused_by_what_is_there_ends_the_loop_as_full():
    # Every placedown meets something at its place: the sink is full, whichever grasp turn or
    # object; each place and turn is planned once, not again for the next turn or object.
    class Crowded(SlantPlanner):
        def plan_from(self, step, parts, q_start, scene, roles):
            if step == "placedown":
                self.chained.append(step)
                raise PlanningError(step, step, "collision", "placedown: collision between block_1 and block_7")
            return super().plan_from(step, parts, q_start, scene, roles)

    cell = LoopCell({"block_1": (-0.07, 0.0, 0.0), "block_2": (0.07, 0.0, 0.0)})
    planner = cell.planner = Crowded(cell)
    report = cell.run()
    assert report.success, report.reasons  # the loop ended as it should: nowhere left to put a block
    ended = cell.loop.ended
    assert ended.startswith("full(crate_b) holds for block_1: none of the 10 free places can be reached at any of its turns")
    offer = _offer(cell)
    candidates = place_order(offer, cell.loop, 0.0)
    assert planner.chained.count("placedown") == len(candidates)  # once per place and turn
    assert planner.chained.count("approach") == 1  # one grasp turn's pick: the rest could change nothing
    statuses = {r["object"]: r["status"] for r in cell.loop.summary()["results"]}
    assert statuses == {"block_1": "waiting", "block_2": "waiting"}


def test_a_retry_chooses_grasp_turn_and_place_again_where_the_object_lies():
    # The move is refused as it starts, with the block held: it is put back, and ObjectGone chooses
    # its grasp turn and place again where it lies (not the place move was just refused into),
    # and the retry moves it.
    cell = LoopCell({"block_1": (0.0, 0.0, 0.0)})
    cell.planner = SlantPlanner(cell, refuse={("move", "block_1"): 1})
    report = cell.run()
    assert report.success, report.reasons
    r = cell.loop.summary()["results"][0]
    assert r["status"] == "moved" and r["place"] == 1 and r["attempts"] == 2
    assert any("its grasp chosen again where it lies now" in x for x in r["recovery"])


@pytest.mark.parametrize("yaw_deg", [0.0, 8.0, -8.0])
def test_the_loop_moves_every_block_with_a_slanted_teacher(yaw_deg):
    yaw = np.radians(yaw_deg)
    cell = LoopCell({"block_1": (0.097, 0.02, yaw), "block_2": (0.0, -0.02, yaw), "block_3": (-0.097, 0.02, yaw)})
    cell.planner = SlantPlanner(cell)
    report = cell.run()
    assert report.success, report.reasons
    results = cell.loop.summary()["results"]
    assert [r["status"] for r in results] == ["moved"] * 3, results
    assert cell.loop.ended.startswith("empty(crate_a) holds")


def test_an_assignment_without_a_choice_is_placed_by_free_place_alone():
    cell = LoopCell({"block_1": (0.0, 0.0, 0.0)})
    planner = SlantPlanner(cell)
    ctx = _ctx(cell, planner)
    cell.loop.assignments["block_1"] = Assignment("block_1", 0.0)
    cell.loop.current = "block_1"
    free = FreePlace(NodeArgs("", _ports(Literal("block_1")), [], ctx))
    free.tick_once()
    assert free.status == Status.SUCCESS and cell.loop.result("block_1").place == 0
    assert "turned 180 deg" in free.feedback_message and cell.loop.choice is None


@pytest.mark.parametrize("step", ["placedown", "approach"])
def test_a_retry_does_not_choose_again_what_the_planner_just_refused(step):
    # The choice predicted its transfer; planned from where the robot really is, the step is
    # refused before it moves (as a held block a fraction of a millimetre off its predicted grasp
    # can be, at a clearance met by a tenth of one). The retry takes the next place (placedown:
    # place 0 at 180 deg refused, at 0 deg its slant is over the wall) or grasp turn (approach).
    cell = LoopCell({"block_1": (0.0, 0.0, 0.0)})
    cell.planner = SlantPlanner(cell, refuse={(step, "block_1"): 1})
    report = cell.run()
    assert report.success, report.reasons
    r = cell.loop.summary()["results"][0]
    assert r["status"] == "moved" and r["attempts"] == 2, r
    if step == "placedown":
        assert (r["place"], r["place_turn"], r["grasp_turn"]) == (1, 180.0, 0.0)
    else:
        assert (r["place"], abs(r["grasp_turn"])) == (0, 90.0)
