"""The object loop on the kinematic stand-in: next-object choice, free places, full sink, slips."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from handloop import trees
from handloop.executive import geometry as g
from handloop.executive.context import Context
from handloop.executive.grasp_footprint import MARGIN, GraspFootprint, grasp_blocked
from handloop.executive.motion.planner import PlanningError
from handloop.executive.object_frames import OBJECTS, Assignment, TaughtObject, grasp_yaws, step_frames
from handloop.executive.object_loop import FreePlace, NextObject, ObjectLoop, LoopSegments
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
                 slips: frozenset[str] = frozenset(), sink_inner: tuple[float, float, float] = INNER,
                 in_transit: dict[str, list[float]] | None = None, refuse: dict[tuple[str, str], int] | None = None) -> None:
        """``slips``: blocks a grasp closes on but does not hold; ``in_transit``: per block, the
        fractions of move at which it slips out of the hand, one per transfer (it falls straight
        down: onto the floor of the container below it, or onto the table); ``refuse``: per (step,
        block), how many times the planner refuses that step before it plans it."""
        self.source = ContainerSpec("crate_a", "crate", (0.5, -0.28, 0.0), inner=INNER, capacity=len(offsets))
        self.sink = ContainerSpec("crate_b", "crate", (0.5, 0.28, 0.0), inner=sink_inner, capacity=sink_capacity)
        blocks = [BlockSpec(b, inside=self.source.id, offset=o) for b, o in offsets.items()]
        self.scene = Scene([self.source, self.sink], blocks)
        self.poses = {b.id: self.source.T_world @ b.T_container(self.source) for b in blocks}
        self.slips = slips
        self.in_transit = {b: list(f) for b, f in (in_transit or {}).items()}
        self.held: tuple[str, np.ndarray] | None = None
        self.robot = KinematicRobot(q_of(HOME), fk, grasp_stop=self._grasp_stop)
        self.clock = StandInClock(self.robot)
        self.planner = RefusingPlanner(dict(refuse or {}))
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
            self._slip_in_transit()
        contacts = {b: 2 if self.held and self.held[0] == b else 0 for b in self.poses}
        return Observation(self.clock.now(), self.robot.q, w, T_tcp, blocks=dict(self.poses), finger_contacts=contacts)

    def _slip_in_transit(self) -> None:
        """The held block falls out of the hand at its next fraction of move, straight down."""
        b = self.held[0]
        traj, fractions = self.robot._traj, self.in_transit.get(b)
        if not fractions or traj is None or traj.name != "move":
            return
        if (self.robot.time - self.robot._t_start) / traj.duration < fractions[0]:
            return
        fractions.pop(0)
        self.held = None
        x, y = self.poses[b][:2, 3]
        below = [c for c in (self.source, self.sink) if c.contains_point(c.T_world, np.array([x, y, c.floor_z + 0.02]))]
        z = below[0].floor_z if below else 0.0
        self.poses[b] = g.transform(np.eye(3), [x, y, z + 0.02])
        self.dropped = getattr(self, "dropped", []) + [(b, below[0].id if below else "table")]

    def run(self, **inputs: str):
        return run_task(trees.path("empty_crate"), self.robot, self.clock, self.observe,
                        LoopSegments(self.segments, self.loop), self.planner,
                        scene=self.scene, inputs={"source": "crate_a", "sink": "crate_b", "skill": "s1", **inputs},
                        services={OBJECTS: self.loop}, rate_hz=50.0, timeout_s=600.0)


class RefusingPlanner(LinePlanner):
    """The stand-in's planner, refusing a step for a block as many times as ``refuse`` says."""

    def __init__(self, refuse: dict[tuple[str, str], int]) -> None:
        super().__init__()
        self.refuse = refuse

    def plan_step(self, step, parts, q_start, world, roles):
        key = (step, roles.object)
        if self.refuse.get(key, 0) > 0:
            self.refuse[key] -= 1
            raise PlanningError(step, step, "unreachable", f"{step}: sample 3 of {step}: out of reach")
        return super().plan_step(step, parts, q_start, world, roles)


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
    # Far to near from the robot's base (place 1 is the grid's farthest); stack places are numbered after the floor's 10.
    assert [r["place"] for r in results][:2] == [1, 10] and results[2]["place"] < 10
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
    assert results["block_1"]["failures"] == [f"attempt {k}: {results['block_1']['reason']}" for k in (1, 2)]
    assert results["block_1"]["recovery"][0] == "hand opened"
    names = [s["name"] for s in report.steps]
    # The fingers opened and the hand at the safe pose before the second attempt; then given up.
    assert names[:8] == ["approach", "pickup", "retreat", "safemove", "approach", "pickup", "retreat", "safemove"]


TWO = {"block_1": (-0.07, 0.02, 0.0), "block_2": (0.07, -0.02, 0.0)}


def _results(cell: LoopCell) -> dict[str, dict]:
    return {r["object"]: r for r in cell.loop.summary()["results"]}


def _sent(cell: LoopCell) -> list[str]:
    return [t.name for t in cell.robot.sent]


def test_a_move_refused_with_the_block_held_puts_it_back_where_it_was_picked_and_retries():
    cell = LoopCell(TWO, refuse={("move", "block_1"): 1})
    picked = cell.poses["block_1"].copy()
    back_at: list[np.ndarray] = []
    original = cell.observe

    def watch():  # where block_1 stands when put_back's last path (approach backwards) starts
        obs = original()
        if cell.robot._traj is not None and cell.robot._traj.name == "put_back.out" and not back_at:
            back_at.append(cell.poses["block_1"].copy())
        return obs

    cell.observe = watch
    report = cell.run()
    assert report.success, report.reasons
    r = _results(cell)["block_1"]
    assert r["status"] == "moved" and r["attempts"] == 2 and r["lies"] == "crate_b"
    assert r["failures"] == ["attempt 1: move: not planned: move: sample 3 of move: out of reach"]
    assert r["recovery"][0].startswith("put back into crate_a where it was picked")
    assert r["recovery"][1].startswith("still in crate_a: its grasp chosen again")
    assert np.allclose(back_at[0], picked, atol=1e-6)  # set down exactly where it stood, then let go
    names = [s["name"] for s in report.steps]
    assert names[:6] == ["approach", "pickup", "move", "put_back", "retreat", "safemove"]
    # pickup backwards (move never started), released, approach backwards; nothing else was sent.
    assert _sent(cell)[:5] == ["approach", "pickup", "put_back.back", "put_back.out", "safemove"]
    assert _results(cell)["block_2"]["status"] == "moved"


def test_a_placedown_refused_over_the_sink_carries_the_block_back_along_move_and_pickup():
    cell = LoopCell(TWO, refuse={("placedown", "block_1"): 1})
    report = cell.run()
    assert report.success, report.reasons
    back = next(t for t in cell.robot.sent if t.name == "put_back.back")
    move = next(t for t in cell.robot.sent if t.name == "move")
    pickup = next(t for t in cell.robot.sent if t.name == "pickup")
    # From above the sink, back along move and then pickup, to the grasp pose.
    assert np.allclose(back.q[0][:3], move.q[-1][:3], atol=1e-6) and np.allclose(back.q[-1][:3], pickup.q[0][:3], atol=1e-6)
    assert back.duration == pytest.approx(move.duration + pickup.duration, abs=0.01)
    assert all(r["status"] == "moved" for r in _results(cell).values())


def test_a_block_that_slips_in_transit_back_into_the_source_is_retried_and_moved():
    cell = LoopCell(TWO, in_transit={"block_1": [0.02]})
    report = cell.run()
    assert report.success, report.reasons
    assert cell.dropped == [("block_1", "crate_a")]
    r = _results(cell)["block_1"]
    assert r["status"] == "moved" and r["attempts"] == 2
    assert r["failures"][0].startswith("attempt 1: move: end state R(block_1) does not hold: the gripper is empty")
    assert r["recovery"][0] == "hand opened"


def test_an_object_that_slips_in_transit_twice_is_retried_then_reported_and_the_loop_goes_on():
    cell = LoopCell(TWO, in_transit={"block_1": [0.02, 0.02]})
    report = cell.run()
    assert report.success, report.reasons
    r = _results(cell)["block_1"]
    assert r["status"] == "skipped" and r["attempts"] == 2 and r["lies"] == "crate_a"
    assert r["reason"].startswith("move: end state R(block_1) does not hold: the gripper is empty")
    assert [f.split(":")[0] for f in r["failures"]] == ["attempt 1", "attempt 2"]
    assert _results(cell)["block_2"]["status"] == "moved"
    assert cell.loop.ended.startswith("empty(crate_a) holds (given up on: block_1)")


def test_a_block_dropped_on_the_table_is_reported_and_the_loop_goes_on():
    cell = LoopCell(TWO, in_transit={"block_1": [0.5]})
    report = cell.run()
    assert report.success, report.reasons
    assert cell.dropped == [("block_1", "table")]
    r = _results(cell)["block_1"]
    assert r["status"] == "dropped" and r["attempts"] == 1 and r["lies"] == "table" and r["cause"] == "grasp lost"
    assert "it fell onto the table, at (" in r["reason"] and r["reason"].startswith("move: end state R(block_1)")
    assert _results(cell)["block_2"]["status"] == "moved"
    assert cell.loop.ended == "empty(crate_a) holds (given up on: block_1)"


def test_a_block_dropped_into_the_sink_is_reported_and_counted_there():
    cell = LoopCell(TWO, in_transit={"block_1": [0.85]}, sink_capacity=2)
    report = cell.run()
    assert report.success, report.reasons
    assert cell.dropped == [("block_1", "crate_b")]
    results = _results(cell)
    assert results["block_1"]["status"] == "dropped" and "it fell into crate_b" in results["block_1"]["reason"]
    assert results["block_2"]["status"] == "moved"
    # The dropped block takes its room in the sink: the next one is not placed on or against it.
    sink = _in_sink(cell)
    assert np.hypot(*(sink["block_1"][:2, 3] - sink["block_2"][:2, 3])) > 0.045
    assert cell.loop.ended.startswith("empty(crate_a) holds")


def test_a_pickup_refused_at_the_grasp_pose_takes_the_empty_hand_out_of_the_source_the_way_it_came_in():
    cell = LoopCell(TWO, refuse={("pickup", "block_1"): 1})
    report = cell.run()
    assert report.success, report.reasons
    r = _results(cell)["block_1"]
    assert r["status"] == "moved" and r["attempts"] == 2 and r["recovery"][0] == "out of crate_a the way it came in"
    out = next(t for t in cell.robot.sent if t.name == "retreat.out")
    approach = next(t for t in cell.robot.sent if t.name == "approach")
    assert np.allclose(out.q[0], approach.q[-1], atol=1e-6)  # from the grasp pose, back along approach
    # It stops at the first sample of the way in 3 cm clear of the source (the one before is not).
    end, before = fk(out.q[-1])[:3, 3], fk(out.q[-2])[:3, 3]
    source = cell.source
    assert not source.contains_point(source.T_world, end, 0.03) and source.contains_point(source.T_world, before, 0.03)
    names = [s["name"] for s in report.steps]
    assert names[:6] == ["approach", "pickup", "retreat", "safemove", "approach", "pickup"]


def test_a_way_back_that_does_not_plan_sends_nothing_and_the_block_stays_in_the_hand():
    cell = LoopCell(TWO, refuse={("move", "block_1"): 5, ("put_back", "block_1"): 5})
    report = cell.run()
    assert not report.success
    assert cell.held is not None and cell.held[0] == "block_1"  # never released in mid air
    assert cell.robot.width == pytest.approx(0.04)
    assert not any(n.startswith("put_back") for n in _sent(cell))
    r = _results(cell)["block_1"]
    assert r["status"] == "skipped" and r["lies"] == "gripper" and r["cause"] == "unreachable"
    assert r["reason"] == "put_back: not planned: put_back: sample 3 of put_back: out of reach"
    # Nothing may start with the block in the hand: the loop breaks off, the robot at rest.
    assert report.reasons == ["tree ended FAILURE: safemove: R(.) does not hold: the gripper holds block_1"]


def test_the_demo_table_names_what_became_of_each_object_that_did_not_go_straight_in():
    from handloop.cli.objects_demo import fate

    cell = LoopCell(TWO, refuse={("move", "block_1"): 1}, in_transit={"block_2": [0.5]})
    assert cell.run().success
    objects = [r | {"placed": r["status"] == "moved"} for r in cell.loop.summary()["results"]]
    assert [fate(o) for o in objects] == [
        "block_1: moved at attempt 2 (move: not planned: move: sample 3 of move: out of reach; put back into crate_a "
        "where it was picked (the way since the grasp backwards, released on the floor, approach backwards))",
        "block_2: dropped, " + objects[1]["reason"]]
    assert objects[1]["reason"].startswith("move: end state R(block_2) does not hold")


def test_the_demo_table_says_why_an_object_left_waiting_was_never_tried():
    from types import SimpleNamespace

    from handloop.cli.objects_demo import row

    moved = {"object": "block_1", "status": "moved", "placed": True, "failures": [], "attempts": 1}
    waiting = {"object": "block_2", "status": "waiting", "placed": False, "failures": [], "attempts": 0,
               "reason": "", "judged": "block_2 is not inside sink"}
    full = "full(sink) holds: no free place of 1 (0 by block_1)"
    r = SimpleNamespace(config=1, objects=[moved, waiting], duration_s=20.0, moved=1, reasons=[], ended=full)
    line = row(r)
    assert "block_2: waiting" in line and line.endswith(f"loop ended: {full}")
    r.objects = [moved]
    assert row(r).endswith(full) and "loop ended" not in row(r)  # nothing waiting: the reason alone, as before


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
    # Every turn of the symmetry, the half turn too (a slanted approach turned comes in from the
    # other side); the planner judges each (tests/test_object_turns.py).
    assert np.degrees(grasp_yaws(TAUGHT, np.radians(80.0))) == pytest.approx([-10.0, 80.0, -100.0, 170.0])
    oblong = replace(TAUGHT, size=(0.06, 0.04, 0.04))
    assert np.degrees(grasp_yaws(oblong, np.radians(170.0))) == pytest.approx([-10.0, 170.0])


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
