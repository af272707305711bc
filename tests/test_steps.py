"""Tick-by-tick tests of the ten step nodes against the kinematic test cell."""

from __future__ import annotations

import numpy as np
import py_trees
import pytest
from py_trees.common import Status

from handloop.executive.loop import TickLoop
from handloop.executive.steps import STEP_CLASSES
from tests.cell import Cell

ROLES = {"source": "crate_a", "sink": "crate_b", "object": "block_1", "skill": "s1"}
LOOP = ["approach", "pickup", "move", "placedown", "leave", "safemove"]


def node(cell: Cell, step: str, **over):
    ports = {**ROLES, **over}
    return STEP_CLASSES[step](cell.args(step, **ports))


def tick(cell: Cell, root, n: int = 1) -> list[Status]:
    out = []
    for _ in range(n):
        cell.ctx.refresh()
        root.tick_once()
        out.append(root.status)
        cell.clock.sleep_until(cell.clock.now() + 0.01)
    return out


def run_until_done(cell: Cell, root, max_ticks: int = 2000) -> list[Status]:
    statuses = []
    for _ in range(max_ticks):
        statuses += tick(cell, root)
        if statuses[-1] in (Status.SUCCESS, Status.FAILURE):
            break
    return statuses


def sequence(cell: Cell, steps: list[str]) -> py_trees.composites.Sequence:
    return py_trees.composites.Sequence("task", memory=True, children=[node(cell, s) for s in steps])


def advance_to(cell: Cell, step: str) -> None:
    """Run the loop's steps before ``step`` so the world is in ``step``'s start state."""
    before = LOOP[: LOOP.index(step)]
    if before:
        assert run_until_done(cell, sequence(cell, before))[-1] == Status.SUCCESS


def test_full_loop_moves_the_block_and_reports_each_step():
    cell = Cell()
    statuses = run_until_done(cell, sequence(cell, LOOP))
    assert statuses[-1] == Status.SUCCESS
    assert Status.RUNNING in statuses
    assert cell.world.containers["crate_b"].contents == {"block_1"}
    assert cell.world.robot.holding is None
    assert [r.name for r in cell.ctx.records] == LOOP
    assert all(r.status == "SUCCESS" for r in cell.ctx.records)
    assert cell.planner.calls == LOOP


# The start state A of each step, broken on purpose: (how, expected text in the feedback).
A_UNMET = {
    "approach": (lambda c: setattr(c, "block_T", c.sink.T_world @ c.scene.blocks[0].T_container(c.sink)),
                 "approach: O(block_1) does not hold: crate crate_a is empty"),
    "pickup": (None, "pickup: O(block_1, R(.)) does not hold: the TCP is outside every container"),
    "move": (None, "move: R(block_1) does not hold: the gripper is empty"),
    "placedown": (None, "placedown: R(block_1) does not hold"),
    "leave": (None, "leave: I(R(block_1)) does not hold"),
}


@pytest.mark.parametrize("step", list(A_UNMET))
def test_unmet_start_state_fails_at_once_without_motion(step):
    cell = Cell()
    spoil, message = A_UNMET[step]
    if spoil:
        spoil(cell)
    n = node(cell, step)
    assert tick(cell, n) == [Status.FAILURE]
    assert message in n.feedback_message
    assert cell.robot.sent == [] and cell.planner.calls == []


def test_safemove_needs_an_empty_gripper():
    cell = Cell()
    advance_to(cell, "move")
    n = node(cell, "safemove")
    sent = len(cell.robot.sent)
    assert tick(cell, n) == [Status.FAILURE]
    assert "safemove: R(.) does not hold: the gripper holds block_1" in n.feedback_message
    assert len(cell.robot.sent) == sent


def test_pre_source_fails_when_the_lid_stays_shut():
    cell = Cell(source_kind="box")
    n = node(cell, "pre_source", source="box_a")
    statuses = run_until_done(cell, n)
    assert statuses[-1] == Status.FAILURE and Status.RUNNING in statuses
    assert "pre_source: end state open(box_a) does not hold: the lid of box box_a is at 0 deg" in n.feedback_message


@pytest.mark.parametrize("closes", [True, False])
def test_post_source_checks_the_lid_is_closed_again(closes):
    cell = Cell(source_kind="box")
    cell.lids["box_a"] = np.radians(100)
    if closes:
        cell.on_done["post_source"] = lambda c: c.lids.__setitem__("box_a", 0.0)
    n = node(cell, "post_source", source="box_a")
    statuses = run_until_done(cell, n)
    assert statuses[-1] == (Status.SUCCESS if closes else Status.FAILURE)
    if not closes:
        assert "post_source: end state closed(box_a) does not hold: the lid of box box_a is at 100 deg" in n.feedback_message


def test_pre_sink_refuses_a_loaded_gripper():
    cell = Cell(sink_kind="box")
    ROLES_BOX = {**ROLES, "sink": "box_b"}
    assert run_until_done(cell, py_trees.composites.Sequence("s", memory=True, children=[
        STEP_CLASSES[s](cell.args(s, **ROLES_BOX)) for s in ("approach", "pickup")]))[-1] == Status.SUCCESS
    n = node(cell, "pre_sink", sink="box_b")
    assert tick(cell, n) == [Status.FAILURE]
    assert "pre_sink: R(.) does not hold: the gripper holds block_1" in n.feedback_message


def test_pre_source_succeeds_when_the_lid_is_observed_open():
    cell = Cell(source_kind="box")
    cell.on_done["pre_source"] = lambda c: c.lids.__setitem__("box_a", np.radians(100))
    n = node(cell, "pre_source", source="box_a")
    assert run_until_done(cell, n)[-1] == Status.SUCCESS
    assert cell.world.is_open("box_a")


def _drop(cell: Cell) -> None:
    cell.attached = None
    cell.block_T = cell.source.T_world @ cell.scene.blocks[0].T_container(cell.source)


# End states B broken by the world during the step's segment.
B_UNMET = {
    "approach": (lambda c: c.segments.goal_offset.__setitem__("approach", np.array([0.0, 0.05, 0.0])), None,
                 "approach: end state O(block_1, R(.)) does not hold: block_1 is 50 mm from the TCP"),
    "pickup": (lambda c: setattr(c, "slip", True), None, "pickup: end state O(.) does not hold: block_1 is still in crate crate_a"),
    "move": (None, _drop, "move: end state R(block_1) does not hold: the gripper is empty"),
    "placedown": (None, _drop, "placedown: end state I(R(block_1)) does not hold: the gripper is empty"),
    "leave": (None, _drop, "leave: end state I(block_1) does not hold: crate crate_b is empty"),
    "safemove": (lambda c: c.segments.goal_offset.__setitem__("safemove", np.array([0.2, 0.25, -0.4])), None,
                 "safemove: end state TCP free does not hold: the TCP is still in crate_b"),
}


@pytest.mark.parametrize("step", list(B_UNMET))
def test_unmet_end_state_fails_after_the_segment(step):
    cell = Cell()
    before, hook, message = B_UNMET[step]
    advance_to(cell, step)
    if before:
        before(cell)
    if hook:
        cell.on_done[step] = hook
    n = node(cell, step)
    statuses = run_until_done(cell, n)
    assert Status.RUNNING in statuses  # it did run its segment
    assert statuses[-1] == Status.FAILURE
    assert message in n.feedback_message


@pytest.mark.parametrize("step", LOOP)
def test_halting_a_running_step_stops_the_robot(step):
    cell = Cell()
    advance_to(cell, step)
    n = node(cell, step)
    statuses = tick(cell, n, 3)
    assert statuses[-1] == Status.RUNNING
    stops = cell.robot.stops
    n.stop(Status.INVALID)
    assert cell.robot.stops == stops + 1
    assert cell.ctx.records[-1].status == "HALTED"
    assert "halted, robot stopped" in n.feedback_message


def test_planning_failure_sends_nothing():
    cell = Cell()

    class PlanningError(Exception):
        pass

    class Refuse:
        def plan_step(self, step, parts, q, world, roles):
            raise PlanningError("approach: sample 3 of approach: collision between panda_hand and crate_a/wall_left")

    cell.ctx.planner = Refuse()
    n = node(cell, "approach")
    assert tick(cell, n) == [Status.FAILURE]
    assert "approach: not planned: approach: sample 3" in n.feedback_message
    assert cell.robot.sent == []


def test_a_planner_bug_fails_the_step_and_says_so():
    cell = Cell()

    class Broken:
        def plan_step(self, step, parts, q, world, roles):
            return None.items

    cell.ctx.planner = Broken()
    n = node(cell, "approach")
    assert tick(cell, n) == [Status.FAILURE]
    assert "approach: not planned: internal error AttributeError" in n.feedback_message
    assert cell.robot.sent == []


def test_cancel_halts_the_tree_and_leaves_the_robot_at_rest():
    cell = Cell()
    root = sequence(cell, LOOP)
    loop = TickLoop(root, cell.ctx, rate_hz=100, on_tick=lambda k: loop.cancel() if k == 30 else None)
    result = loop.run(timeout_s=30)
    assert result.cancelled and result.ticks == 30
    assert cell.robot.stops == 1
    assert cell.robot.status().arm.value != "running"
    assert root.status == Status.INVALID
    assert cell.ctx.records[-1].status == "HALTED"


def test_loop_runs_to_success_at_its_rate():
    cell = Cell()
    result = TickLoop(sequence(cell, LOOP), cell.ctx, rate_hz=100).run(timeout_s=60)
    assert result.status == Status.SUCCESS
    assert result.duration_s == pytest.approx(result.ticks * 0.01, abs=0.011)


def test_a_robot_that_refuses_a_trajectory_fails_the_step_cleanly():
    cell = Cell()
    real = cell.robot.execute

    def refuse(traj):
        raise RuntimeError("trajectory starts 0.2 rad away from the current joints")

    cell.robot.execute = refuse
    n = node(cell, "approach")
    assert tick(cell, n) == [Status.FAILURE]
    assert "approach: trajectory approach refused by the robot: trajectory starts 0.2 rad away" in n.feedback_message
    cell.robot.execute = real


def test_an_unknown_container_fails_before_anything_is_planned():
    cell = Cell()
    advance_to(cell, "move")
    n = node(cell, "move", sink="crate_x")
    calls = len(cell.planner.calls)
    assert tick(cell, n) == [Status.FAILURE]
    assert "move: no container 'crate_x' in the world (have: crate_a, crate_b)" in n.feedback_message
    assert len(cell.planner.calls) == calls


def test_an_error_inside_a_tick_stops_the_robot_before_it_propagates():
    cell = Cell()
    root = sequence(cell, LOOP)
    loop = TickLoop(root, cell.ctx)
    ticks = {"n": 0}
    real = cell.observe

    def breaking():
        ticks["n"] += 1
        if ticks["n"] == 20:
            raise OSError("camera unplugged")
        return real()

    cell.ctx.observe = breaking
    with pytest.raises(OSError):
        loop.run(timeout_s=10)
    assert cell.robot.stops >= 1 and cell.robot.status().arm.value != "running"
