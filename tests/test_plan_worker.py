"""Planning off the tick: while a step plans in the worker the tree keeps ticking, RUNNING, sending nothing;
the next rule is planned ahead from the current plan's end and used only if the world is as predicted."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
from py_trees.common import Status

from handloop.executive.context import StepPlan
from handloop.executive.motion.collision import HeldObject, PlanningScene
from handloop.executive.plan_ahead import PlanAhead, mismatch
from handloop.executive.plan_worker import PlanWorker, plans_in_worker
from handloop.executive.scene import BoxPart
from handloop.executive.segment import GripperAction
from handloop.executive.steps import step_nodes
from tests.cell import Cell, fk
from tests.test_steps import LOOP, node, sequence, tick


def run_until_done(cell: Cell, root, max_ticks: int = 20000) -> list[Status]:
    """Tick until the root ends; each tick yields the processor a little, so the worker thread runs
    between ticks even on a loaded machine (the stand-in's ticks take no wall time otherwise)."""
    statuses = []
    for _ in range(max_ticks):
        statuses += tick(cell, root)
        if statuses[-1] in (Status.SUCCESS, Status.FAILURE):
            break
        time.sleep(0.0005)
    return statuses


class BlockingPlanner:
    """The cell's planner, but each plan waits until the test releases it (a planner that takes as long as it likes)."""

    def __init__(self, inner) -> None:
        self.inner = inner
        self.release = threading.Event()
        self.started = threading.Event()
        self.threads: list[str] = []

    def plan_step(self, step, parts, q, world, roles):
        self.threads.append(threading.current_thread().name)
        self.started.set()
        if not self.release.wait(timeout=30.0):
            raise RuntimeError("never released")
        return self.inner.plan_step(step, parts, q, world, roles)


def test_the_tree_keeps_ticking_while_a_step_plans_and_sends_only_the_plan():
    cell = Cell()
    planner = BlockingPlanner(cell.planner)
    cell.ctx.planner = planner
    cell.ctx.worker = worker = PlanWorker()
    try:
        n = node(cell, "approach")
        first = tick(cell, n)
        assert planner.started.wait(timeout=10.0)
        # Every tick returns while the plan is held up: the tick does not wait for the planner.
        statuses = tick(cell, n, 50)
        assert first + statuses == [Status.RUNNING] * 51
        assert cell.robot.sent == []  # no motion before the segment is planned
        assert n.feedback_message == "approach: planning"
        planner.release.set()
        rest = run_until_done(cell, n)
        assert rest[-1] == Status.SUCCESS
        assert [t.name for t in cell.robot.sent] == ["approach"]
        assert planner.threads and all(name.startswith("handloop-plan") for name in planner.threads)
    finally:
        worker.close()


def test_a_whole_loop_plans_in_the_worker_and_a_halt_drops_a_pending_plan():
    cell = Cell()
    cell.ctx.worker = worker = PlanWorker()
    try:
        statuses = run_until_done(cell, sequence(cell, LOOP))
        assert statuses[-1] == Status.SUCCESS
        assert [r.name for r in cell.ctx.records] == LOOP and cell.planner.calls == LOOP
        assert cell.world.containers["crate_b"].contents == {"block_1"}

        blocked = Cell()
        planner = BlockingPlanner(blocked.planner)
        blocked.ctx.planner, blocked.ctx.worker = planner, worker
        n = node(blocked, "approach")
        assert tick(blocked, n) == [Status.RUNNING]
        assert planner.started.wait(timeout=10.0)
        n.stop(Status.INVALID)  # halted while planning: the plan must never be sent
        planner.release.set()
        assert tick(blocked, n, 0) == []
        assert blocked.robot.sent == []
        assert blocked.ctx.records[-1].status == "HALTED"
    finally:
        worker.close()


def test_a_planning_failure_in_the_worker_fails_the_step_and_sends_nothing():
    cell = Cell()

    class Refuse:
        def plan_step(self, step, parts, q, world, roles):
            raise ValueError("approach: sample 3 of approach: unreachable")

    cell.ctx.planner = Refuse()
    cell.ctx.worker = worker = PlanWorker()
    try:
        n = node(cell, "approach")
        statuses = run_until_done(cell, n)
        assert statuses[-1] == Status.FAILURE  # (RUNNING before it if the tick came first)
        assert "approach: not planned: internal error ValueError: approach: sample 3" in n.feedback_message
        assert cell.robot.sent == []
    finally:
        worker.close()


# --- planning ahead ----------------------------------------------------------------------------


class AheadPlanner:
    """The cell's line planner with what planning ahead needs: plans from a given scene, FK, the
    observed scene (one wall whose pose the test may move, the fingers)."""

    def __init__(self, cell: Cell) -> None:
        self.cell, self.line = cell, cell.planner
        self.calls: list[tuple[str, str]] = []
        self.wall = np.eye(4)

    def scene_of(self, world) -> PlanningScene:
        return PlanningScene([BoxPart("crate_b/wall", (0.1, 0.01, 0.1), self.wall.copy(), "wall")], None,
                             world.robot.gripper_width)

    def _plan(self, how, step, parts, q, scene):
        self.calls.append((how, step))
        p = self.line.plan_step(step, parts, q, None, None)
        width = scene.finger_opening
        for part in parts:
            if isinstance(part, GripperAction):
                width = part.width
        q_end = p.items[-1].q[-1] if not isinstance(p.items[-1], GripperAction) else q
        return StepPlan(p.items, p.plan_ms, q_end=q_end, scene=PlanningScene(scene.obstacles, None, width))

    def plan_step(self, step, parts, q, world, roles):
        return self._plan("observed", step, parts, q, self.scene_of(world))

    def plan_from(self, step, parts, q, scene, roles):
        return self._plan("ahead", step, parts, q, scene)

    def fk(self, q):
        return fk(q)


def ahead_cell() -> tuple[Cell, AheadPlanner, PlanWorker]:
    cell = Cell()
    planner = AheadPlanner(cell)
    cell.ctx.planner = planner
    cell.ctx.worker = worker = PlanWorker()
    return cell, planner, worker


def test_each_next_rule_is_planned_ahead_from_the_current_plans_end_and_used_on_arrival():
    cell, planner, worker = ahead_cell()
    try:
        root = sequence(cell, LOOP)
        cell.ctx.ahead = ahead = PlanAhead(step_nodes(root))
        assert run_until_done(cell, root)[-1] == Status.SUCCESS
        assert planner.calls == [("observed", "approach")] + [("ahead", s) for s in LOOP[1:]]
        assert ahead.used == len(LOOP) - 1 and ahead.refused == []
        assert cell.world.containers["crate_b"].contents == {"block_1"}
    finally:
        worker.close()


def test_a_prepared_plan_whose_world_changed_is_not_used_and_the_step_plans_afresh():
    cell, planner, worker = ahead_cell()

    def shift(c: Cell) -> None:  # the sink's wall moves while the block is carried
        planner.wall = planner.wall @ np.array([[1, 0, 0, 0.004], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])

    cell.on_done["move"] = shift
    try:
        root = sequence(cell, LOOP)
        cell.ctx.ahead = ahead = PlanAhead(step_nodes(root))
        assert run_until_done(cell, root)[-1] == Status.SUCCESS
        assert ("observed", "placedown") in planner.calls
        assert len(ahead.refused) == 1 and ahead.refused[0].startswith("placedown: crate_b/wall is 4.0 mm")
        assert ahead.used == len(LOOP) - 2
    finally:
        worker.close()


def test_the_prediction_check_names_what_differs():
    box = BoxPart("crate_a/floor", (0.1, 0.1, 0.01), np.eye(4), "floor")
    held = HeldObject("block_1", (0.02, 0.02, 0.02), np.eye(4))
    q = np.zeros(7)
    scene = PlanningScene([box], held, 0.04)
    assert mismatch(q, scene, q + 0.001, scene) is None
    assert "rad from where the plan starts" in mismatch(q, scene, q + 0.01, scene)
    assert "fingers are at 80.0 mm" in mismatch(q, scene, q, PlanningScene([box], held, 0.08))
    assert "holding nothing, planned with block_1" in mismatch(q, scene, q, PlanningScene([box], None, 0.04))
    slipped = HeldObject("block_1", held.half, np.array([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0.003], [0, 0, 0, 1.0]]))
    assert "block_1 sits in the grip 3.0 mm" in mismatch(q, scene, q, PlanningScene([box], slipped, 0.04))
    assert "obstacles changed: block_2" in mismatch(q, scene, q, PlanningScene([box, BoxPart("block_2", (0.02,) * 3, np.eye(4), "block")], held, 0.04))


# --- one thread plans ----------------------------------------------------------------------------

def test_the_tick_threads_forward_kinematics_does_not_race_the_workers():
    from handloop.executive.planning import WorldStepPlanner

    planner = WorldStepPlanner()
    rng = np.random.default_rng(3)
    qs = [rng.uniform(-1.0, 1.0, 7) for _ in range(2)]
    expected = [planner.planner.panda.fk(q) for q in qs]
    bad: list[int] = []

    def worker_side() -> None:  # what a planning job does with the planner's own kinematics
        for _ in range(3000):
            if not np.allclose(planner.planner.panda.fk(qs[0]), expected[0]):
                bad.append(0)

    t = threading.Thread(target=worker_side)
    t.start()
    for _ in range(3000):  # what the tick's thread asks while the job runs (plan_ahead)
        if not np.allclose(planner.fk(qs[1]), expected[1]):
            bad.append(1)
    t.join()
    assert bad == []


# --- where a run plans by default ---------------------------------------------------------------

def test_the_wall_clock_plans_in_the_worker_and_a_lock_step_clock_inline_unless_told():
    from handloop.executive.bridge.robot_clock import RobotClock
    from handloop.executive.robot import WallClock
    from handloop.executive.standin import KinematicRobot, StandInClock
    from handloop.sim.configurations import scene_for
    from handloop.sim.robot import SimClock, SimRobot

    wall_clocks = [WallClock(), RobotClock(robot=type("NoState", (), {"state": None, "state_age": 0.0})())]
    lock_step = [SimClock(SimRobot.from_scene(scene_for("crate_to_crate", 1))), StandInClock(KinematicRobot(np.zeros(7), fk))]
    assert [plans_in_worker(c) for c in wall_clocks] == [True, True]  # a robot over zenoh: run --robot, serve
    assert [plans_in_worker(c) for c in lock_step] == [False, False]  # the sim keeps planning inline
    assert plans_in_worker(WallClock(), "inline") is False and plans_in_worker(lock_step[0], "worker") is True
    with pytest.raises(ValueError, match="plan must be one of inline, worker, got 'thread'"):
        plans_in_worker(WallClock(), "thread")


def test_run_and_serve_choose_where_steps_plan(capsys):
    from handloop.cli import main

    for command in ("run", "serve"):
        with pytest.raises(SystemExit) as done:
            main([command, "--help"])
        assert done.value.code == 0
        text = " ".join(capsys.readouterr().out.split())
        assert "--plan {inline,worker}" in text and "default on the wall clock" in text
    assert main(["run", "--task", "crate_to_crate", "--plan", "thread"]) == 2
    assert "invalid choice: 'thread'" in capsys.readouterr().err


def test_the_first_pass_runs_a_fallbacks_first_child_only_so_a_recovery_is_nobodys_successor():
    from handloop import trees
    from handloop.executive.nodes import default_registry
    from handloop.executive.recovery import PutBack, Retreat
    from handloop.executive.trees import load_tree

    built = load_tree(trees.path("empty_crate"), default_registry(), None, inputs={"source": "a", "sink": "b", "skill": "s"})
    try:
        order = step_nodes(built.root)
        every = [n for n in built.root.iterate() if n in order or isinstance(n, (PutBack, Retreat))]
        assert [n.step for n in order] == ["approach", "pickup", "move", "placedown", "leave", "safemove"]
        assert {"put_back", "retreat"} <= {n.step for n in every}  # in the tree, after a failure only
        assert not PutBack.plans_ahead and not Retreat.plans_ahead
        # leave is followed by the cycle's own safemove, planned ahead from leave's end
        assert PlanAhead(order).successor(order[4]) is order[5]
    finally:
        built.release()
