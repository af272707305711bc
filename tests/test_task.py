"""run_task is the executive's, not the sim's: a shipped tree run on a fake robot in wall time."""

from __future__ import annotations

import json

from handloop import trees
from handloop.executive.robot import WallClock
from handloop.executive.task import run_task
from tests.cell import Cell

SPEEDUP = 4.0  # the fake robot moves this many times faster than the wall clock runs


def test_crate_to_crate_runs_on_a_fake_robot_against_the_wall_clock(tmp_path):
    cell = Cell()
    wall = WallClock()
    cell.clock = wall  # the cell's observations are stamped with wall time

    def sensors():
        cell.robot.advance(SPEEDUP * wall.now())  # the robot moves on its own, in real time
        return cell.observe()

    log = tmp_path / "run.jsonl"
    report = run_task(trees.path("crate_to_crate"), cell.robot, wall, sensors, cell.segments, cell.planner,
                      scene=cell.scene, inputs={"source": "crate_a", "sink": "crate_b", "object": "block_1", "skill": "s1"},
                      rate_hz=50.0, timeout_s=30.0, log_path=log)
    assert report.success and report.tree_status == "SUCCESS" and report.reasons == []
    assert report.plan == "worker"  # the wall clock's default: steps plan while the tree ticks on
    assert [s["name"] for s in report.steps] == ["approach", "pickup", "move", "placedown", "leave", "safemove"]
    assert cell.planner.calls == ["approach", "pickup", "move", "placedown", "leave", "safemove"]
    # Time passed on the wall clock, not in a simulation: the loop waited for the robot.
    assert 0.5 < report.duration_s < 30.0 and report.wall_s >= report.duration_s - 0.05
    assert report.joint_travel_rad > 0.1 and report.ticks > 10
    assert cell.sink.contains_point(cell.sink.T_world, cell.block_T[:3, 3])  # the block was carried over
    doc = json.loads(json.dumps(report.as_dict()))  # the report is what ``handloop run --json`` prints
    assert doc["task"] == "crate_to_crate" and doc["log"] == str(log) and "records" not in doc
    assert log.read_text().count("\n") > 10


def test_a_failed_step_is_the_reason_of_the_report():
    cell = Cell()
    wall = WallClock()
    cell.clock = wall
    cell.block_T = cell.sink.T_world @ cell.scene.blocks[0].T_container(cell.sink)  # nothing to pick

    def sensors():
        cell.robot.advance(SPEEDUP * wall.now())
        return cell.observe()

    report = run_task(trees.path("crate_to_crate"), cell.robot, wall, sensors, cell.segments, cell.planner,
                      scene=cell.scene, inputs={"source": "crate_a", "sink": "crate_b", "object": "block_1", "skill": "s1"},
                      rate_hz=50.0, timeout_s=30.0)
    assert not report.success and report.tree_status == "FAILURE"
    assert report.reasons[0].startswith("tree ended FAILURE: approach: O(block_1) does not hold")
    assert report.cause == "end state failed" and report.steps[-1]["cause"] == "end state failed"  # set by the step
    assert cell.robot.sent == []  # no motion before the start state holds
