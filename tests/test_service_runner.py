"""The task service's runner on the kinematic stand-in: pause between steps, cancel, the teach-in seam.

The service runs the shipped crate_to_crate tree through ``run_task`` with its hooks, exactly as
over zenoh; only the robot cell is the stand-in of ``tests/cell.py`` moving in wall time (no
zenoh, no sim), so these tests are quick and see every tick.
"""

from __future__ import annotations

import itertools
import time

from handloop import trees
from handloop.executive.bridge.run import RemoteReport
from handloop.executive.robot import WallClock
from handloop.executive.task import run_task
from handloop.service import messages as m
from handloop.service.progress import Progress
from handloop.service.runner import TaskService
from handloop.service.tasklog import TaskLog
from handloop.service.teach import Taught
from handloop.skills.library import NoSkill
from tests.bridge_procs import wait_for
from tests.cell import Cell
from tests.published import Published

SPEEDUP = 4.0
INPUTS = {"source": "crate_a", "sink": "crate_b", "object": "block_1", "skill": "s1"}
STEPS = ["approach", "pickup", "move", "placedown", "leave", "safemove"]


def _sensors(cell: Cell, wall: WallClock):
    def sensors():
        cell.robot.advance(SPEEDUP * wall.now())
        return cell.observe()

    return sensors


def test_a_pause_holds_the_next_step_before_it_plans_or_sends_anything():
    cell, wall = Cell(), WallClock()
    cell.clock = wall
    progress = Progress()
    held = {"on": False, "done": False, "ticks": 0, "sent": set(), "planned": set()}

    def on_tick(_):
        progress.read()
        if not held["done"] and cell.robot.sent:  # approach has sent its first part: pause now
            held["on"] = held["done"] = True
        if progress.held:
            held["ticks"] += 1
            held["sent"].add(len(cell.robot.sent))
            held["planned"].add(tuple(cell.planner.calls))
            if held["ticks"] >= 40:  # 0.8 s held: resume
                held["on"] = False

    report = run_task(trees.path("crate_to_crate"), cell.robot, wall, _sensors(cell, wall), cell.segments, cell.planner,
                      scene=cell.scene, inputs=INPUTS, rate_hz=50.0, timeout_s=30.0, on_start=progress.attach,
                      on_tick=on_tick, hold=lambda: held["on"])
    assert report.success and [s["name"] for s in report.steps] == STEPS
    assert held["ticks"] >= 40
    assert held["planned"] == {("approach",)}  # while held, only approach had planned ...
    assert len(held["sent"]) == 1  # ... and nothing more was sent
    approach, pickup = report.steps[0], report.steps[1]
    assert pickup["t_start"] >= approach["t_start"] + approach["duration_s"] + 0.7  # pickup began after the hold


def test_cancel_halts_the_running_step_and_stops_the_robot():
    cell, wall = Cell(), WallClock()
    cell.clock = wall
    report = run_task(trees.path("crate_to_crate"), cell.robot, wall, _sensors(cell, wall), cell.segments, cell.planner,
                      scene=cell.scene, inputs=INPUTS, rate_hz=50.0, timeout_s=30.0,
                      cancel=lambda: len(cell.robot.sent) >= 3)
    assert report.cancelled and not report.success
    assert report.reasons[0].endswith(": cancelled")
    assert report.steps[-1]["status"] == "HALTED" and "robot stopped" in report.steps[-1]["reason"]
    assert cell.robot.status().arm.value != "running"


class StandInCell:
    """What the service drives (``RemoteCell``'s interface) on the stand-in, in wall time."""

    def __init__(self) -> None:
        self.cell, self.wall = Cell(), WallClock()
        self.cell.clock = self.wall
        self.robot = self.cell.robot
        self.robot.lost = None
        self.session = None
        self.runs = 0

    def wait_ready(self, timeout):
        pass

    def run(self, tree, segments, inputs, *, scene=None, stacked=None, **hooks) -> RemoteReport:
        self.runs += 1
        hooks.pop("log_path", None)
        report = run_task(tree, self.robot, self.wall, _sensors(self.cell, self.wall), self.cell.segments, self.cell.planner,
                          scene=scene or self.cell.scene, inputs={**inputs, "skill": "s1"}, rate_hz=50.0, **hooks)
        return RemoteReport("standin", report, None, {})

    def stop_if_moving(self):
        pass

    def close(self):
        pass


class Library:
    """Knows crate_to_crate once ``taught`` is set."""

    taught = True

    class _Skill:
        id = 1

    def lookup(self, task_kind, source_kind, sink_kind, object, variant="segmented"):
        if not Library.taught:
            raise NoSkill(f"no skill for {task_kind}: teach-in needed")
        return self._Skill()

    def get(self, skill_id):
        raise AssertionError("the stand-in cell brings its own segments")


def _service(tmp_path, teach_in=None):
    pub, stand_in = Published(), StandInCell()
    svc = TaskService("standin", stand_in.cell.scene, cell=lambda: stand_in, library=Library, log=TaskLog(tmp_path / "t.db"),
                      publish=pub, teach_in=teach_in)
    return svc, pub, stand_in


def _act(svc, action, task_id=""):
    return svc.act(m.InstantAction(version=m.VERSION, action=action, task_id=task_id))


def _status(pub, task_id):
    return pub.of(task_id)[-1].status if pub.of(task_id) else ""


def test_the_service_runs_pauses_resumes_and_reports_in_order(tmp_path):
    svc, pub, _ = _service(tmp_path)
    svc.start()
    try:
        assert svc.submit(m.TaskRequest(version=m.VERSION, task_id="a", kind="crate_to_crate")).accepted
        wait_for(lambda: (pub.of("a") or [None])[-1] is not None and pub.of("a")[-1].step == "pickup", 20, "a to reach pickup")
        assert _act(svc, "pause", "a").accepted
        wait_for(lambda: _status(pub, "a") == "paused", 20, "a to pause at the end of pickup")
        paused = pub.of("a")[-1]
        assert paused.step_status == "waiting" and paused.steps_done == 2 and paused.step == "move"
        assert pub.executives[-1].state == "paused"
        time.sleep(1.5)
        beat = [s for s in pub.of("a") if s.stamp > paused.stamp]
        assert beat and all(s.status == "paused" for s in beat)  # republished while nothing changed
        assert _act(svc, "resume").accepted
        wait_for(lambda: _status(pub, "a") == "succeeded", 30, "a to succeed")
    finally:
        svc.stop()
    states = pub.of("a")
    assert [s.seq for s in states] == sorted({s.seq for s in states})
    order = [status for status, _ in itertools.groupby(s.status for s in states)]
    assert order == ["queued", "running", "paused", "running", "succeeded"]
    final = states[-1]
    assert final.report.success and [s.name for s in final.report.steps] == STEPS and final.steps_done == 6
    assert svc.status(m.StatusQuery(version=m.VERSION, task_id="a")).tasks[0].status == "succeeded"


def test_a_task_without_a_skill_waits_for_its_teach_in_and_then_runs(tmp_path):
    jobs = []

    def teach_in(job):
        jobs.append(job)
        Library.taught = True
        return "1"

    Library.taught = False
    try:
        svc, pub, stand_in = _service(tmp_path, teach_in=teach_in)
        svc.start()
        try:
            reply = svc.submit(m.TaskRequest(version=m.VERSION, task_id="t", kind="crate_to_crate"))
            assert reply.accepted  # admitted: this executive can teach it in
            wait_for(lambda: _status(pub, "t") == "teach_in_needed", 20, "t to wait for its teach-in")
            assert "no skill for crate_to_crate (crate -> crate, object block_1)" in pub.of("t")[-1].reason
            assert pub.executives[-1].state == "teach_in" and stand_in.runs == 0
            assert _act(svc, "teach", "t").accepted
            wait_for(lambda: _status(pub, "t") == "succeeded", 30, "t to run after its teach-in")
        finally:
            svc.stop()
    finally:
        Library.taught = True
    assert len(jobs) == 1 and jobs[0].task_id == "t" and jobs[0].task.source_kind == "crate" and jobs[0].robot is stand_in.robot
    assert stand_in.runs == 1


def test_a_teach_in_whose_demonstration_carried_the_block_over_is_the_task_done(tmp_path):
    def teach_in(job):
        Library.taught = True
        return Taught("7", transported=True, judged=True)

    Library.taught = False
    try:
        svc, pub, stand_in = _service(tmp_path, teach_in=teach_in)
        svc.start()
        try:
            assert svc.submit(m.TaskRequest(version=m.VERSION, task_id="t", kind="crate_to_crate")).accepted
            wait_for(lambda: _status(pub, "t") == "teach_in_needed", 20, "t to wait for its teach-in")
            assert _act(svc, "teach", "t").accepted
            wait_for(lambda: _status(pub, "t") in m.FINAL, 30, "t to end")
        finally:
            svc.stop()
    finally:
        Library.taught = True
    final = pub.of("t")[-1]
    assert final.status == "succeeded", (final.status, final.reason)
    assert "done by the teach-in's demonstration (judged by the sim)" in final.reason and "skill 7" in final.reason
    assert final.report.success and final.report.judged and stand_in.runs == 0  # nothing ran the tree again


def test_a_running_task_is_cancelled_and_the_next_one_runs(tmp_path):
    svc, pub, stand_in = _service(tmp_path)
    svc.start()
    try:
        for tid in ("a", "b"):
            assert svc.submit(m.TaskRequest(version=m.VERSION, task_id=tid, kind="crate_to_crate")).accepted
        wait_for(lambda: (pub.of("a") or [None])[-1] is not None and pub.of("a")[-1].step == "move", 20, "a to move")
        assert _act(svc, "cancel", "a").accepted
        wait_for(lambda: _status(pub, "a") == "cancelled", 20, "a to be cancelled")
        wait_for(lambda: _status(pub, "b") in m.FINAL, 30, "b to end")
    finally:
        svc.stop()
    a = pub.of("a")[-1]
    assert a.failed_step == "move" and a.report.steps[-1].status == "HALTED" and a.reason == "cancelled"
    # b starts with the block in the gripper, where a left it: its approach's start state fails.
    b = pub.of("b")[-1]
    assert b.status == "failed" and b.failed_step == "approach" and "does not hold" in b.reason
