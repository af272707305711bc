"""End to end over zenoh: ``handloop sim serve``, ``handloop serve`` and ``handloop task`` as separate processes.

Loopback only, multicast scouting off, explicit endpoints on ports free for this test: the sim
listens on one port, the executive connects to it and listens on another for supervisors, and
``handloop task`` (and this test's own session, watching states) connect to that. Every process
is bounded in time and stopped by the test.
"""

from __future__ import annotations

import contextlib
import itertools
import json
import signal
import sqlite3
import time
from typing import Iterator

import msgspec
import pytest

from handloop.executive.bridge import messages as bm
from handloop.executive.bridge.keys import Keys
from handloop.executive.bridge.link import open_session
from handloop.service import messages as m
from handloop.service.client import Supervisor
from tests.bridge_procs import endpoint, free_port, process, stop, wait_for
from tests.taught import taught_library

pytestmark = pytest.mark.slow
TASK = "crate_to_crate"
ROBOT = "panda_sim"


@pytest.fixture(scope="module")
def library(tmp_path_factory) -> str:
    return taught_library(TASK, tmp_path_factory.mktemp("service"))


def _sim(port: int, config: int = 3, task: str = TASK, *extra: str):
    return process(["-m", "handloop.cli", "sim", "serve", "--robot", ROBOT, "--task", task, "--config", str(config),
                    "--listen", endpoint(port), "--heartbeat-timeout", "2.0", "--duration", "300", *extra], timeout=310)


def _serve(library: str, robot_port: int, port: int, task_log: str, *extra: str):
    # A machine too busy to keep the sim in real time must not count the robot lost (as in the bridge tests).
    return process(["-m", "handloop.cli", "serve", "--robot", ROBOT, "--library", library, "--scene", TASK,
                    "--connect", endpoint(robot_port), "--listen", endpoint(port), "--task-log", task_log,
                    "--stale-after", "2.0", "--duration", "300", *extra], timeout=310)


def _task(port: int, *args: str, timeout: float = 200):
    return process(["-m", "handloop.cli", "task", args[0], "--robot", ROBOT, "--connect", endpoint(port), *args[1:]], timeout=timeout)


class Watch:
    """This test's own view: every task state and the robot's joint speeds, as they arrive."""

    def __init__(self, session) -> None:
        self.states: list[m.TaskState] = []
        self.robot: list[bm.State] = []
        self.sup = Supervisor(session, ROBOT, timeout=10.0)
        self.executive: list[m.ExecutiveState] = []
        self._subs = [self.sup.follow(self.states.append), self.sup.follow_executive(self.executive.append),
                      session.declare_subscriber(Keys(ROBOT).state, lambda s: self.robot.append(bm.decode(bm.State, s.payload.to_bytes())))]

    def alive(self) -> bool:
        """Whether the executive's liveliness token is there."""
        return any(r.ok is not None for r in self.sup.session.liveliness().get(self.sup.keys.executive_alive, timeout=1.0))

    def of(self, task_id: str) -> list[m.TaskState]:
        return [s for s in self.states if s.task_id == task_id]

    def newest(self, task_id: str) -> m.TaskState | None:
        found = self.of(task_id)
        return max(found, key=lambda s: s.seq) if found else None

    def status(self, task_id: str) -> str:
        newest = self.newest(task_id)
        return newest.status if newest is not None else ""

    def moving(self) -> bool:
        return bool(self.robot) and max(map(abs, self.robot[-1].dq)) > 0.05


@contextlib.contextmanager
def watching(*ports: int) -> Iterator[Watch]:
    """A session of this test's own connected to ``ports``, watching, once the executive is there."""
    session = open_session(connect=[endpoint(p) for p in ports])
    try:
        watch = Watch(session)
        watch.sup.wait_for_executive(60)
        yield watch
    finally:
        session.close()


def test_crate_to_crate_submitted_by_a_supervisor_succeeds_judged_by_the_sim(library, tmp_path):
    robot_port, port = free_port(), free_port()
    # The executive starts first: it serves, and says it has no robot, until the robot is there.
    with _serve(library, robot_port, port, str(tmp_path / "tasks.db"), "--log-dir", str(tmp_path)) as serve, watching(port) as watch:
        wait_for(lambda: watch.executive and watch.executive[-1].state == "robot_lost", 30, "the executive to miss its robot")
        with _sim(robot_port), _task(port, "watch", "--tree", "--duration", "250") as follow:
            wait_for(lambda: watch.executive[-1].state == "idle", 120, "the executive to find its robot")
            with _task(port, "submit", "--task", TASK, "--id", "t1", "--wait", "--json") as submit:
                out, err = submit.communicate(timeout=200)
            time.sleep(1.5)
            follow.send_signal(signal.SIGINT)
            followed, _ = follow.communicate(timeout=20)
            stop(serve)
            wait_for(lambda: not watch.alive(), 10, "the executive's token to go")
    result = json.loads(out)
    assert submit.returncode == 0, (result, err[-3000:])
    assert result["task_id"] == "t1" and result["result"] == "success" and result["reason"] == ""
    assert result["judged"] and result["verdict_success"]  # the physics judge of the sim agrees
    assert [s["name"] for s in result["steps"]] == ["approach", "pickup", "move", "placedown", "leave", "safemove"]
    assert all(s["status"] == "SUCCESS" for s in result["steps"])
    # On the robot's (wall) clock the steps planned in the worker by default, each next rule ahead.
    feedback = [json.loads(line).get("feedback", "") for line in (tmp_path / "t1.jsonl").read_text().splitlines()]
    assert any("(prepared ahead)" in f for f in feedback), feedback
    # The states arrived in order: seq increasing, queued -> running -> succeeded, progress never back.
    mine = [{"seq": s.seq, "status": s.status, "steps_done": s.steps_done} for s in watch.of("t1")]
    for updates in (result["updates"], mine):  # as the client printed them, and as this test saw them
        seqs = [u["seq"] for u in updates]
        assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)
        statuses = [u["status"] for u in updates]
        assert statuses[-1] == "succeeded" and set(statuses) <= {"queued", "running", "succeeded"}
        assert statuses.index("running") < statuses.index("succeeded")
        assert "queued" not in statuses[statuses.index("running"):]
        done = [u["steps_done"] for u in updates]
        assert done == sorted(done) and done[-1] == 6
    steps_seen = [u["step"] for u in result["updates"] if u["step"]]
    assert list(dict.fromkeys(steps_seen)) == ["approach", "pickup", "move", "placedown", "leave", "safemove"]
    running = [s.stamp for s in watch.of("t1") if s.status == "running"]
    assert max(b - a for a, b in zip(running, running[1:])) <= 2.5  # at least every second (slack for a loaded machine)
    modes = [mode for mode, _ in itertools.groupby(e.state for e in watch.executive)]
    assert modes[:2] == ["robot_lost", "idle"] and "busy" in modes and modes[modes.index("busy") + 1] == "idle"
    stamped = [line for line in followed.splitlines() if line[:2].isdigit() and line[2:3] == ":"]
    lines = [line.split(" ", 1)[1] for line in stamped]  # (without the time)
    assert "t1 queued, position 1" in lines and "t1 succeeded, 6/6 steps" in lines
    # --tree: the live tree follows a running state, every rule of the task in it with its status.
    tree = followed[followed.index("t1 running"):]
    assert all(step in tree for step in ("Approach", "Pickup", "Move", "Placedown", "Leave", "SafeMove")), tree[:2000]
    assert "t1 running, placedown running, 3/6 steps" in lines and "executive busy t1" in lines


def test_cancel_stops_the_arm_and_bad_requests_are_rejected_with_a_reason(library, tmp_path):
    robot_port, port = free_port(), free_port()
    log = tmp_path / "tasks.db"
    with _sim(robot_port), _serve(library, robot_port, port, str(log)) as serve:
        with watching(robot_port, port) as watch:
            with _task(port, "submit", "--task", "no_such_kind", "--json") as bad:
                bad_out, _ = bad.communicate(timeout=60)
            rejected = json.loads(bad_out)
            sup = watch.sup
            wrong_sink = sup.submit(m.TaskRequest(version=m.VERSION, task_id="w", kind=TASK, sink="nowhere"))
            # t2 runs; t3 waits behind it and is cancelled while queued; t2 is cancelled mid-motion.
            assert sup.submit(m.TaskRequest(version=m.VERSION, task_id="t2", kind=TASK)).accepted
            again = sup.submit(m.TaskRequest(version=m.VERSION, task_id="t2", kind=TASK))
            other = sup.submit(m.TaskRequest(version=m.VERSION, task_id="t2", kind=TASK, priority=3))
            queued = sup.submit(m.TaskRequest(version=m.VERSION, task_id="t3", kind=TASK))
            wait_for(lambda: watch.moving() and watch.status("t2") == "running", 150, "the arm to move for t2", every=0.005)
            with _task(port, "cancel", "t3", "--json") as cancel:
                cancel_out, cancel_err = cancel.communicate(timeout=60)
            t_cancel = time.time()
            assert sup.act("cancel", "t2").accepted
            wait_for(lambda: watch.status("t2") == "cancelled", 30, "t2 to end cancelled")
            time.sleep(1.0)
            listed = sup.status().tasks
        stop(serve)
    assert rejected["result"] == "rejected" and rejected["field"] == "kind"
    assert "unknown task kind 'no_such_kind'" in rejected["reason"] and TASK in rejected["reason"]
    assert not wrong_sink.accepted and wrong_sink.field == "sink" and "unknown container 'nowhere'" in wrong_sink.reason
    assert again.accepted and again.duplicate  # the same request again: acknowledged, not queued twice
    assert not other.accepted and other.field == "priority"
    assert queued.accepted and queued.position in (1, 2)  # behind t2, which may or may not have left the queue yet
    assert json.loads(cancel_out)["accepted"], cancel_err
    t2, t3 = watch.newest("t2"), watch.newest("t3")
    assert t3.status == "cancelled" and t3.reason == "cancelled while queued" and t3.started_at == 0.0
    assert t2.status == "cancelled" and t2.failed_step in ("approach", "pickup", "move", "placedown", "leave", "safemove")
    assert [s.status for s in t2.report.steps][-1] == "HALTED"
    # The arm was stopped (by the executive's stop request) and was at rest when the task ended cancelled.
    after = [s for s in watch.robot if s.sent_ns / 1e9 > t_cancel]
    stopped = next(s for s in after if s.arm.phase == "failed")
    assert stopped.arm.message.endswith("stopped") and stopped.executive_ok
    ended = [s for s in after if s.sent_ns / 1e9 >= t2.ended_at]
    assert ended and all(max(map(abs, s.dq)) < 0.01 for s in ended)
    rest = next(s for s in after if max(map(abs, s.dq)) < 0.01 and s.sent_ns >= stopped.sent_ns)
    print(f"cancel sent -> arm stopped {(stopped.sent_ns / 1e9 - t_cancel) * 1000:.0f} ms, at rest"
          f" {(rest.sent_ns / 1e9 - t_cancel) * 1000:.0f} ms, task cancelled {(t2.ended_at - t_cancel) * 1000:.0f} ms")
    assert {t.task_id: t.status for t in listed} == {"t2": "cancelled", "t3": "cancelled"}
    with sqlite3.connect(log) as db:  # and the log holds what the states said
        assert dict(db.execute("SELECT task_id, status FROM tasks")) == {"t2": "cancelled", "t3": "cancelled"}


def test_a_restarted_executive_keeps_every_final_state_and_fails_the_task_it_was_running(library, tmp_path):
    robot_port, port = free_port(), free_port()
    log = str(tmp_path / "tasks.db")
    with _sim(robot_port):
        with _serve(library, robot_port, port, log) as first:
            with watching(robot_port, port) as watch:
                sup = watch.sup
                for tid in ("a", "b", "c"):
                    assert sup.submit(m.TaskRequest(version=m.VERSION, task_id=tid, kind=TASK)).accepted
                assert sup.act("cancel", "c").accepted
                wait_for(lambda: watch.moving() and watch.status("a") == "running", 150, "the arm to move for a", every=0.005)
                first.kill()  # no last words
                first.wait(10)
                wait_for(lambda: not watch.alive(), 5, "the killed executive's token to go")
                # The sim's watchdog brings the arm to rest before the next executive takes over.
                wait_for(lambda: not watch.moving(), 30, "the arm to come to rest")
        with _serve(library, robot_port, port, log) as second:
            with watching(port) as watch:
                sup = watch.sup
                after = {t.task_id: t for t in sup.status().tasks}
                wait_for(lambda: sup.status("b").tasks[0].status == "running", 60, "the queued task b to start after the restart")
                assert sup.act("cancel", "b").accepted
                wait_for(lambda: sup.status("b").tasks[0].status == "cancelled", 30, "b to end cancelled")
            stop(second)
        with _serve(library, robot_port, port, log) as third:
            with watching(port) as watch:
                final = {t.task_id: t for t in watch.sup.status().tasks}
            stop(third)
    assert after["a"].status == "failed" and after["a"].reason == "executive restarted"
    assert after["b"].status in ("queued", "running") and after["c"].status == "cancelled"
    assert {k: (v.status, v.reason) for k, v in final.items()} == {
        "a": ("failed", "executive restarted"), "b": ("cancelled", "cancelled"), "c": ("cancelled", "cancelled while queued")}


def test_a_lost_robot_fails_its_task_and_the_executive_finds_it_again(library, tmp_path):
    robot_port, port = free_port(), free_port()
    with _serve(library, robot_port, port, str(tmp_path / "tasks.db")) as serve:
        with watching(port) as watch:
            with _sim(robot_port) as sim:
                wait_for(lambda: watch.executive and watch.executive[-1].state == "idle", 120, "the executive to find its robot")
                assert watch.sup.submit(m.TaskRequest(version=m.VERSION, task_id="l1", kind=TASK)).accepted
                wait_for(lambda: watch.status("l1") == "running" and watch.newest("l1").step == "move", 150, "l1 to move")
                sim.kill()
                t_kill = time.time()
                wait_for(lambda: watch.status("l1") == "failed", 30, "l1 to fail")
                wait_for(lambda: watch.executive[-1].state == "robot_lost", 10, "the executive to say robot_lost")
            lost = watch.newest("l1")
            with _sim(robot_port):  # the robot is back (a fresh sim): the executive drives it again
                wait_for(lambda: watch.executive[-1].state == "idle", 120, "the executive to find its robot again")
                assert watch.sup.submit(m.TaskRequest(version=m.VERSION, task_id="l2", kind=TASK)).accepted
                wait_for(lambda: watch.status("l2") == "running" and watch.newest("l2").steps_done >= 1, 150, "l2 to get going")
                assert watch.sup.act("cancel", "l2").accepted
                wait_for(lambda: watch.status("l2") == "cancelled", 30, "l2 to end cancelled")
        stop(serve)
    print(f"sim killed -> task failed {(lost.ended_at - t_kill) * 1000:.0f} ms: {lost.reason}")
    assert lost.failed_step == "move" and "robot lost" in lost.reason
    assert lost.ended_at - t_kill < 5.0


def test_a_supervisor_empties_a_crate_block_by_block_following_each_one(library, tmp_path):
    """empty_crate with two blocks: one request, every block moved (judged by the sim), each
    block's progress and result streamed while the loop runs."""
    robot_port, port = free_port(), free_port()
    cell = ("--objects", "2", "--layout-seed", "0")
    with _sim(robot_port, 1, "empty_crate", *cell), \
            _serve(library, robot_port, port, str(tmp_path / "tasks.db"), "--scene", "empty_crate", "--config", "1", *cell) as serve, \
            watching(port) as watch:
        with _task(port, "submit", "--task", "empty_crate", "--id", "e1", "--wait", "--json", timeout=150) as submit:
            out, err = submit.communicate(timeout=150)
        stop(serve)
    result = json.loads(out)
    assert submit.returncode == 0, (result, err[-3000:])
    assert result["result"] == "success" and result["judged"] and result["verdict_success"], result["verdict_reasons"]
    loop = result["loop"]
    assert (loop["moved"], loop["left"], loop["current"], loop["ended"]) == (2, 0, "", "empty(source) holds")
    assert [(o["object"], o["status"], o["lies"]) for o in loop["objects"]] == [("block_1", "moved", "sink"), ("block_2", "moved", "sink")]
    assert all(o["attempts"] >= 1 and o["cycle_s"] > 0 and o["place"] is not None for o in loop["objects"])
    # Followed as it went: each block the current one in turn, then settled, the count never going back.
    states = sorted(watch.of("e1"), key=lambda s: s.seq)
    assert all(s.loop is not msgspec.UNSET for s in states) and states[0].loop.left == 2
    currents = [c for c, _ in itertools.groupby(s.loop.current for s in states if s.loop.current)]
    assert sorted(currents) == ["block_1", "block_2"]
    moved = [s.loop.moved for s in states]
    assert moved == sorted(moved) and 1 in moved and moved[-1] == 2
    one = next(s.loop for s in states if s.loop.moved == 1)  # one block settled while the other was still to go
    assert {o.status for o in one.objects} in ({"moved", "moving"}, {"moved", "waiting"})
    for obj in ("block_1", "block_2"):
        assert f"task e1: {obj} moved after 1 attempt(s)" in err or f"task e1: {obj} moved after 2 attempt(s)" in err


def test_a_supervisor_asks_a_loop_to_stack_and_the_sim_judges_the_block_standing_on_the_other(library, tmp_path):
    """empty_crate with two blocks and ``stack: always``: the second block is set on the first, and
    the sim's judge, told which block stands on which, finds it at rest on it (and the first on the floor)."""
    robot_port, port = free_port(), free_port()
    cell = ("--objects", "2")
    with _sim(robot_port, 1, "empty_crate", *cell), \
            _serve(library, robot_port, port, str(tmp_path / "tasks.db"), "--scene", "empty_crate", "--config", "1", *cell) as serve, \
            watching(port):
        with _task(port, "submit", "--task", "empty_crate", "--stack", "always", "--id", "s1", "--wait", "--json", timeout=150) as submit:
            out, err = submit.communicate(timeout=150)
        stop(serve)
    result = json.loads(out)
    assert submit.returncode == 0, (result, err[-3000:])
    assert result["result"] == "success" and result["judged"] and result["verdict_success"], result["verdict_reasons"]
    objects = result["loop"]["objects"]
    assert [o["status"] for o in objects] == ["moved", "moved"] and result["loop"]["ended"] == "empty(source) holds"
    under, top = sorted(objects, key=lambda o: "on" in o)
    assert "on" not in under and top["on"] == under["object"]  # the one set first lies on the floor, the other on it
    assert f"task s1: {top['object']} moved after " in err and f", on {under['object']}" in err


def test_a_loop_task_cancelled_mid_transfer_stops_the_arm_and_reports_the_block_under_way(library, tmp_path):
    robot_port, port = free_port(), free_port()
    cell = ("--objects", "2")
    with _sim(robot_port, 1, "empty_crate", *cell), \
            _serve(library, robot_port, port, str(tmp_path / "tasks.db"), "--scene", "empty_crate", "--config", "1", *cell) as serve, \
            watching(robot_port, port) as watch:
        assert watch.sup.submit(m.TaskRequest(version=m.VERSION, task_id="c1", kind="empty_crate")).accepted
        wait_for(lambda: watch.status("c1") == "running" and watch.newest("c1").step == "move" and watch.moving(), 120,
                 "c1 to move its first block", every=0.005)
        assert watch.sup.act("cancel", "c1").accepted
        wait_for(lambda: watch.status("c1") == "cancelled", 30, "c1 to end cancelled")
        ended = watch.newest("c1")
        time.sleep(0.5)
        stop(serve)
    loop = ended.loop
    assert ended.failed_step == "move" and ended.report.steps[-1].status == "HALTED"
    assert loop.current and loop.moved == 0 and loop.left == 2 and loop.ended == ""
    assert {o.object: o.status for o in loop.objects}[loop.current] == "moving"  # the block in hand when it stopped
    after = [s for s in watch.robot if s.sent_ns / 1e9 >= ended.ended_at]
    assert after and all(max(map(abs, s.dq)) < 0.01 for s in after)  # at rest once the task said cancelled
