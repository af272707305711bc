"""Step safety against faulty robots: each step advances only on its own command's status, each
part has a watchdog, a failing step stops the robot, and an error while stopping is recorded."""

from __future__ import annotations

import numpy as np
import pytest
from py_trees.common import Status

from handloop.executive.loop import TickLoop
from handloop.executive.robot import NO_COMMAND, Action, JointTrajectory, RobotStatus
from handloop.executive.standin import KinematicRobot
from handloop.executive.segment import GripperAction
from handloop.executive.watchdog import WATCHDOG_FACTOR, WATCHDOG_MARGIN_S, time_limit
from tests.cell import Cell
from tests.test_steps import LOOP, advance_to, node, run_until_done, sequence

PATH_S = 0.4  # the test cell's paths last this long (tests/cell.py)
LIMIT_S = WATCHDOG_FACTOR * PATH_S + WATCHDOG_MARGIN_S


class Deaf(KinematicRobot):
    """Once ``deaf`` is set, takes commands (and hands out ids) but never acts on them: its status
    stays what the previous command left behind."""

    deaf = False

    def execute(self, trajectory):
        return next(self._command_ids) if self.deaf else super().execute(trajectory)


class NeverDone(KinematicRobot):
    """Takes up every command and reports it RUNNING, but the arm never gets anywhere."""

    def advance(self, t: float) -> None:
        self.time = t


class BrokenBrake(NeverDone):
    """A never-done robot whose stop() raises."""

    def stop(self) -> None:
        self.stops += 1
        raise RuntimeError("brake controller not answering")


def cell_with(robot_cls: type[KinematicRobot]) -> Cell:
    cell = Cell()
    robot = robot_cls(cell.robot.q, cell.robot.fk, grasp_stop=cell._grasp_stop)
    cell.robot = cell.ctx.robot = cell.clock.robot = robot
    return cell


def test_a_stale_status_from_the_previous_command_does_not_complete_the_next():
    cell = cell_with(Deaf)
    advance_to(cell, "move")  # pickup's path ended: the arm's status is SUCCEEDED, for that command
    before = cell.robot.status()
    assert before.arm is Action.SUCCEEDED and before.arm_command != NO_COMMAND
    cell.robot.deaf = True
    n = node(cell, "move")
    statuses = run_until_done(cell, n)
    assert statuses[-1] == Status.FAILURE and statuses.count(Status.RUNNING) > 10  # never "done" on the stale status
    assert f"move: robot did not finish part move in {LIMIT_S:.1f} s" == n.feedback_message
    assert cell.robot.stops == 1
    assert cell.ctx.records[-1].status == "FAILURE" and "did not finish part move" in cell.ctx.records[-1].reason


def test_a_robot_that_never_finishes_fails_the_step_on_its_watchdog_and_is_stopped():
    cell = cell_with(NeverDone)
    result = TickLoop(sequence(cell, LOOP), cell.ctx, rate_hz=100).run(timeout_s=30)  # the watchdog ends it first
    assert result.status == Status.FAILURE and not result.timed_out and result.stop_error == ""
    rec = cell.ctx.records[-1]
    assert (rec.name, rec.status) == ("approach", "FAILURE")
    assert rec.reason == f"approach: robot did not finish part approach in {LIMIT_S:.1f} s"
    assert rec.t_end - rec.t_start == pytest.approx(LIMIT_S, abs=0.02)
    assert cell.robot.stops == 1 and cell.robot.status().arm is Action.FAILED  # stopped, not left running


def test_stop_raising_is_recorded_and_the_loop_still_ends():
    cell = cell_with(BrokenBrake)
    result = TickLoop(sequence(cell, LOOP), cell.ctx, rate_hz=100).run(timeout_s=10)
    assert result.status == Status.FAILURE and not result.timed_out
    assert cell.robot.stops == 1
    rec = cell.ctx.records[-1]
    assert rec.status == "FAILURE"
    assert rec.reason == (f"approach: robot did not finish part approach in {LIMIT_S:.1f} s; "
                          "stopping the robot failed: RuntimeError: brake controller not answering")
    assert result.stop_error == "stopping the robot failed: RuntimeError: brake controller not answering"


def test_stop_raising_during_a_cancel_is_recorded_and_the_loop_still_ends():
    cell = cell_with(BrokenBrake)
    root = sequence(cell, LOOP)
    loop = TickLoop(root, cell.ctx, rate_hz=100, on_tick=lambda k: loop.cancel() if k == 30 else None)
    result = loop.run(timeout_s=10)
    assert result.cancelled and root.status == Status.INVALID
    assert "stopping the robot failed: RuntimeError: brake controller not answering" in result.stop_error
    rec = cell.ctx.records[-1]
    assert rec.status == "HALTED" and rec.reason == "approach: halted, stopping the robot failed: RuntimeError: brake controller not answering"


def test_a_step_that_fails_after_moving_stops_the_robot():
    cell = Cell(slip=True)  # the grasp closes but does not hold: pickup's end state fails
    advance_to(cell, "pickup")
    stops = cell.robot.stops
    n = node(cell, "pickup")
    assert run_until_done(cell, n)[-1] == Status.FAILURE
    assert "end state O(.) does not hold" in n.feedback_message
    assert cell.robot.stops == stops + 1


def test_a_step_that_fails_before_sending_anything_leaves_the_robot_alone():
    cell = Cell()
    n = node(cell, "placedown")  # R(block_1) does not hold at the start
    assert run_until_done(cell, n)[-1] == Status.FAILURE
    assert cell.robot.stops == 0 and cell.robot.sent == []


def test_a_robot_that_gives_no_command_id_fails_the_step():
    cell = Cell()
    real = cell.robot.execute

    def legacy(traj):
        real(traj)  # moves, but says nothing about which command it took

    cell.robot.execute = legacy
    n = node(cell, "approach")
    assert run_until_done(cell, n)[-1] == Status.FAILURE
    assert "the robot returned no command id (got None)" in n.feedback_message
    assert cell.robot.stops == 1


def test_command_ids_are_unique_and_the_status_names_them():
    cell = Cell()
    robot = cell.robot
    a = robot.gripper_move(0.05)
    b = robot.gripper_grasp(0.04, 20.0)
    st = robot.status()
    assert NO_COMMAND not in (a, b) and a != b
    assert st.of(b) is Action.RUNNING and st.of(a) is None and st.gripper_command == b
    assert RobotStatus().of(NO_COMMAND) is None


def test_the_watchdog_limit_follows_the_planned_duration():
    grasp = GripperAction("pickup.grasp", "grasp", 0.04)
    assert time_limit(grasp, 0.08) == pytest.approx(WATCHDOG_FACTOR * 0.08 / 0.1 + WATCHDOG_MARGIN_S)
    opened = GripperAction("leave.release", "release", 0.08)
    assert time_limit(opened, 0.08) == pytest.approx(WATCHDOG_MARGIN_S)
    # A slower hand (another robot model's gripper_speed) gets a longer limit for the same travel.
    assert time_limit(grasp, 0.08, gripper_speed=0.05) == pytest.approx(WATCHDOG_FACTOR * 0.08 / 0.05 + WATCHDOG_MARGIN_S)
    assert np.isclose(LIMIT_S, 1.6)


def test_the_sim_robot_names_the_command_each_status_is_about():
    from handloop.sim import configurations as cfg
    from handloop.sim.robot import SimRobot

    sim = SimRobot.from_scene(cfg.scene_for("crate_to_crate"))
    assert sim.status().arm_command == sim.status().gripper_command == NO_COMMAND
    q = sim.joint_positions()
    t = np.linspace(0.0, 0.2, 201)
    first = sim.execute(JointTrajectory(t, np.tile(q, (201, 1)), np.zeros((201, 7)), np.zeros((201, 7)), "hold"))
    grip = sim.gripper_move(0.05)
    sim.step(400)
    st = sim.status()
    assert st.of(first) is Action.SUCCEEDED and st.of(grip) is Action.SUCCEEDED
    second = sim.execute(JointTrajectory(t, np.tile(sim.joint_positions(), (201, 1)), np.zeros((201, 7)),
                                         np.zeros((201, 7)), "again"))
    st = sim.status()
    assert len({first, grip, second}) == 3 and st.of(second) is Action.RUNNING and st.of(first) is None
    sim.reset()  # a reset forgets the commands, never reuses their ids
    assert sim.status().of(second) is None and sim.gripper_move(0.08) > second


def test_ctrl_c_while_the_loop_waits_for_the_next_tick_halts_the_step_and_stops_the_robot():
    cell = cell_with(NeverDone)
    sleep_until, calls = cell.clock.sleep_until, []

    def interrupted_once(t: float) -> None:
        calls.append(t)
        if len(calls) == 5:  # approach has sent its path and is waiting for it
            raise KeyboardInterrupt
        sleep_until(t)

    cell.clock.sleep_until = interrupted_once
    with pytest.raises(KeyboardInterrupt):
        TickLoop(sequence(cell, LOOP), cell.ctx, rate_hz=100).run(timeout_s=30)
    assert cell.robot.stops >= 1
    assert cell.ctx.records[-1].name == "approach" and cell.ctx.records[-1].status != "RUNNING"
