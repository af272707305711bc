"""The task service: accepts tasks, queues them, runs one at a time on the robot, keeps the log.

Threads, and who touches what:

- the **desk** (:mod:`handloop.service.server`'s thread) calls :meth:`TaskService.submit`,
  :meth:`TaskService.act` and :meth:`TaskService.status` for the queries zenoh's callbacks
  handed it; each takes the service's lock briefly and never waits for the robot;
- the **runner** (this module's thread) takes the next task off the queue and runs its tree
  (:meth:`handloop.executive.bridge.run.RemoteCell.run`, ticking at 100 Hz on the wall clock);
  cancel and pause reach the tick loop as flags it polls between ticks;
- the **beat** republishes every task that is not final, and the executive's state, every second.

A task's status goes queued -> running (<-> paused) -> succeeded | failed | cancelled, with
teach_in_needed between queued and running when its skill is missing and a teach-in is
configured (:mod:`handloop.service.teach`). Every status change is written to the task log
(:mod:`handloop.service.tasklog`) before it is published.
"""

from __future__ import annotations

import threading
import time
import uuid
from collections.abc import Mapping
from pathlib import Path
from typing import Callable, Protocol

import msgspec

from handloop.executive.bridge.run import RemoteCell, RemoteReport
from handloop.executive.loop_run import LoopRun
from handloop.executive.robot import RobotError
from handloop.executive.scene import Scene
from handloop.service import messages as m
from handloop.service.admission import Admitted, LoopKind, Rejected, TreeCatalog, admit
from handloop.service.progress import Progress, loop_progress, loop_waiting
from handloop.service.queue import QueueFull, TaskQueue
from handloop.service.tasklog import TaskLog
from handloop.service.teach import Taught, TeachIn, TeachInError, TeachJob
from handloop.skills.reproduce import LibraryProvider

BEAT_S = 1.0  # states of unfinished tasks are republished at least this often
RECONNECT_S = 1.0  # how long one attempt to find a lost robot waits
STOPPED = "executive stopped"


class Publisher(Protocol):
    """Where states go (the zenoh front: ``task/state/<id>`` and ``executive/state``)."""

    def task(self, state: m.TaskState) -> None: ...

    def executive(self, state: m.ExecutiveState) -> None: ...


class _Task:
    """A task the service knows: the request as accepted and its newest state."""

    def __init__(self, request: m.TaskRequest, state: m.TaskState) -> None:
        self.request = request
        self.state = state


class TaskService:
    """The supervisor-facing executive of one robot (see the module docstring)."""

    def __init__(
        self,
        robot: str,
        scene: Scene,
        cell: Callable[[], RemoteCell],
        library: Callable[[], object],
        log: TaskLog,
        publish: Publisher,
        *,
        catalog: TreeCatalog | None = None,
        queue_size: int = 16,
        teach_in: TeachIn | None = None,
        task_timeout: float = 600.0,
        log_dir: Path | None = None,
        loops: Mapping[str, LoopKind] | None = None,
    ) -> None:
        """``cell`` makes the robot's bridge client (again after the robot was lost); ``library``
        opens the skill library (once per thread that uses it: SQLite connections stay in theirs);
        ``loops``: the loop tasks this cell runs, by loop kind (none: loop tasks are rejected)."""
        self.robot = robot
        self.scene = scene
        self.executive_id = uuid.uuid4().hex[:12]
        self._make_cell = cell
        self._open_library = library
        self._log = log
        self._pub = publish
        self._catalog = catalog or TreeCatalog()
        self._teach_in = teach_in
        self._task_timeout = task_timeout
        self._log_dir = log_dir
        self._loops = dict(loops or {})
        self._lock = threading.RLock()
        self._wake = threading.Condition(self._lock)
        self._stop = threading.Event()
        self._tasks: dict[str, _Task] = {}
        self._queue = TaskQueue(queue_size)
        self._current: str | None = None
        self._cancel: str | None = None  # the reason the current task is to end ("" : none)
        self._teach_go = threading.Event()
        self._paused = False
        self._lost: str | None = "robot not found yet"
        self._cell: RemoteCell | None = None
        self._exec_seq = 0
        self._exec_last: tuple | None = None
        self._local = threading.local()
        for request, state in log.recover(time.time()):
            self._tasks[request.task_id] = _Task(request, state)
            if state.status == "queued":  # accepted before the restart: it keeps its place, even above capacity
                self._queue.push(request.task_id, request.priority, force=True)
        self._threads = [threading.Thread(target=self._run_loop, name="task runner", daemon=True),
                         threading.Thread(target=self._beat_loop, name="task states", daemon=True)]

    # --- life cycle -------------------------------------------------------------------------
    def start(self) -> None:
        for task in list(self._tasks.values()):
            if task.state.status not in m.FINAL:  # (final ones answer the status query)
                self._publish(task)
        for t in self._threads:
            t.start()

    def stop(self, timeout: float = 10.0) -> None:
        """Stop: a running task is halted (the robot stops) and failed "executive stopped";
        queued tasks stay queued in the log for the next start."""
        with self._wake:
            self._stop.set()
            if self._current is not None:
                self._cancel = STOPPED
            self._teach_go.set()
            self._wake.notify_all()
        for t in self._threads:
            t.join(timeout)
        if self._cell is not None:
            self._cell.stop_if_moving()
            self._cell.close()

    # --- the desk's calls -------------------------------------------------------------------
    def submit(self, request: m.TaskRequest) -> m.TaskReply:
        """Accept ``request`` (queued, with its position) or reject it with the field and why."""
        with self._lock:
            known = self._tasks.get(request.task_id)
            if known is not None:
                return self._repeat(known, request)
            if len(self._queue) >= self._queue.capacity:
                return _rejected(request, "", f"queue full ({self._queue.capacity} tasks waiting)")
        try:
            admitted = self._admit(request)
        except Rejected as e:
            return _rejected(request, e.field, str(e))
        now = time.time()
        state = m.TaskState(version=m.VERSION, task_id=request.task_id, seq=0, stamp=now, status="queued",
                            kind=request.kind, tree=request.tree, source=admitted.source, sink=admitted.sink, object=admitted.object,
                            priority=request.priority, stack=request.stack, accepted_at=now)
        if admitted.loop is not None:
            state.loop = loop_waiting(admitted.objects)
        with self._wake:
            if request.task_id in self._tasks:  # (only the desk submits, but stay exact)
                return self._repeat(self._tasks[request.task_id], request)
            try:
                state.position = self._queue.push(request.task_id, request.priority)
            except QueueFull as e:
                return _rejected(request, "", str(e))
            self._log.add(request, state)
            task = self._tasks[request.task_id] = _Task(request, state)
            self._renumber()
            self._publish(task)
            self._wake.notify_all()
        self._publish_executive()
        return m.TaskReply(version=m.VERSION, task_id=request.task_id, accepted=True, status="queued", position=state.position,
                           source=admitted.source, sink=admitted.sink, object=admitted.object)

    def _repeat(self, known: _Task, request: m.TaskRequest) -> m.TaskReply:
        """A task id seen before: the same request is acknowledged, another one refused."""
        before, now = known.request.content(), request.content()
        if before != now:
            differs = next(f for f in now if now[f] != before[f])
            return _rejected(request, differs, f"task_id {request.task_id!r} was already used for another request"
                                               f" ({differs} was {before[differs]!r}, now {now[differs]!r})")
        s = known.state
        return m.TaskReply(version=m.VERSION, task_id=request.task_id, accepted=True, duplicate=True, status=s.status,
                           position=s.position, source=s.source, sink=s.sink, object=s.object)

    def act(self, action: m.InstantAction) -> m.ActionReply:
        """Cancel, pause, resume or teach, now; refused with a reason when it cannot apply."""
        def reply(ok: bool, reason: str = "") -> m.ActionReply:
            return m.ActionReply(version=m.VERSION, action=action.action, task_id=action.task_id, accepted=ok, reason=reason)

        with self._wake:
            task = self._tasks.get(action.task_id) if action.task_id else None
            if action.task_id and task is None:
                return reply(False, f"no task {action.task_id!r}")
            if action.action in ("cancel", "teach") and task is None:
                return reply(False, f"{action.action} needs the task_id")
            if action.action in ("pause", "resume") and task is not None and action.task_id != self._current:
                return reply(False, f"task {action.task_id!r} is not running (it is {task.state.status}); pause and resume act on the running task")
            if action.action == "pause":
                self._paused = True
            elif action.action == "resume":
                self._paused = False
                self._wake.notify_all()
            elif action.action == "teach":
                if task.state.status != "teach_in_needed":
                    return reply(False, f"task {action.task_id!r} does not wait for a teach-in (it is {task.state.status})")
                self._teach_go.set()
            else:  # cancel
                status = task.state.status
                if status in m.FINAL:
                    return reply(False, f"task {action.task_id!r} has already ended ({status})")
                if status == "queued":
                    self._queue.remove(action.task_id)
                    self._renumber()
                    self._finish(task, "cancelled", "cancelled while queued")
                else:
                    self._cancel = "cancelled"
                    self._teach_go.set()
        self._publish_executive()
        return reply(True)

    def status(self, query: m.StatusQuery) -> m.TaskList:
        """One task's state, or the newest ``limit`` tasks' (oldest first)."""
        with self._lock:
            if query.task_id:
                task = self._tasks.get(query.task_id)
                states = [msgspec.structs.replace(task.state)] if task is not None else []
                reason = "" if task is not None else f"no task {query.task_id!r}"
            else:
                states, reason = [msgspec.structs.replace(t.state) for t in list(self._tasks.values())[-query.limit:]], ""
            return m.TaskList(version=m.VERSION, tasks=list(states), executive=self._executive_state(), reason=reason)

    # --- the runner -------------------------------------------------------------------------
    def _run_loop(self) -> None:
        while not self._stop.is_set():
            if not self._robot_ready():
                self._stop.wait(0.2)
                continue
            with self._wake:
                next_id = None if self._paused else self._queue.pop()
                if next_id is None:
                    self._wake.wait(0.5)
                    continue
                self._current, self._cancel = next_id, None
                self._teach_go.clear()
                task = self._tasks[next_id]
                s = task.state
                s.status, s.position, s.started_at, s.reason = "running", 0, time.time(), ""
                self._log.update(s)
                self._renumber()
            try:
                self._run(task)
            finally:
                with self._lock:
                    self._current = None
                self._publish_executive()

    def _robot_ready(self) -> bool:
        """Whether the robot is there (a lost one is looked for again with a new bridge client)."""
        cell = self._cell
        if cell is not None and cell.robot.lost is None:
            return True
        if cell is not None:
            self._lost = cell.robot.lost
            cell.close()
            self._cell = None
            self._publish_executive()
        cell = self._make_cell()
        try:
            cell.wait_ready(RECONNECT_S)
        except RobotError as e:
            cell.close()
            self._lost = str(e)
            self._publish_executive()
            return False
        self._cell, self._lost = cell, None
        self._publish_executive()
        return True

    def _run(self, task: _Task) -> None:
        """Run one task (status running already) to its end: succeeded, failed or cancelled."""
        s = task.state
        self._publish(task)
        self._publish_executive()
        try:
            admitted = self._admit(task.request)
        except Rejected as e:  # the cell or the library changed since it was accepted
            return self._finish(task, "failed", str(e))
        if admitted.skill is not None:
            skill = admitted.skill
        else:
            taught = self._teach(task, admitted)
            if taught is None:
                return
            if taught.transported:  # the demonstration was the transport asked for: nothing is left to run
                return self._finish(task, "succeeded", f"done by the teach-in's demonstration ({taught.how}); "
                                    f"skill {taught.skill} stored for the next request",
                                    report=m.RunSummary(success=True, judged=taught.judged, verdict_success=taught.judged))
            skill = taught.skill
        segments = LibraryProvider(self._library())
        inputs = {"source": admitted.source, "sink": admitted.sink, "object": admitted.object, "skill": skill}
        loop: LoopRun | None = None
        if admitted.taught is not None:  # the object loop as the run's objects service, as the sim's loop runs it
            loop = LoopRun.of(admitted.taught, segments, admitted.objects)
            segments, inputs = loop.segments, LoopRun.inputs(admitted.source, admitted.sink, skill, admitted.stack)
        progress = Progress(loop.loop if loop is not None else None)
        clock = _RunClock(self._task_timeout)
        log_path = self._log_dir / f"{s.task_id}.jsonl" if self._log_dir is not None else None
        try:
            report = self._cell.run(admitted.tree, segments, inputs, services=loop.services if loop is not None else None,
                                    scene=admitted.scene, stacked=loop.stacked if loop is not None else None, timeout_s=None,
                                    log_path=log_path, on_start=progress.attach, on_tick=lambda _: self._follow(task, progress, clock),
                                    cancel=lambda: self._cancel is not None or clock.over(),
                                    hold=lambda: self._paused)
        except RobotError as e:  # the robot went, or refused something outside a step
            return self._finish(task, "failed", str(e))
        except Exception as e:  # a broken tree or skill fails its task, not the service
            return self._finish(task, "failed", f"internal error {type(e).__name__}: {e}")
        if progress.loop is not None:  # each object's result as the loop ended (the judge's verdict is in the report)
            with self._lock:
                s.loop = loop_progress(progress.loop)
        self._conclude(task, report, clock)

    def _admit(self, request: m.TaskRequest) -> Admitted:
        return admit(request, self.scene, self._catalog, self._library(), self._teach_in is not None, self._loops)

    def _follow(self, task: _Task, progress: Progress, clock: _RunClock) -> None:
        """After each tick: publish when the step, its status or the progress changed."""
        changed = progress.read()
        status = "paused" if progress.held else "running"
        clock.paused(status == "paused")
        s = task.state
        if not changed and status == s.status:
            return
        snap = progress.last
        with self._lock:
            s.step, s.step_status, s.steps_done, s.steps_total = snap.step, snap.step_status, snap.steps_done, snap.steps_total
            s.live_tree = progress.tree_text()
            if snap.loop is not None:
                s.loop = snap.loop
            if status != s.status:
                s.status = status
                self._log.update(s)
        self._publish(task)
        self._publish_executive()

    def _conclude(self, task: _Task, report: RemoteReport, clock: _RunClock) -> None:
        run = report.run
        summary = _summary(report)
        failed = [st for st in run.steps if st["status"] in ("FAILURE", "HALTED")]
        if run.cancelled:
            why = self._cancel or (f"timed out after {self._task_timeout:.0f} s" if clock.over() else "cancelled")
            status = "failed" if why != "cancelled" else "cancelled"
        elif report.success:
            status, why = "succeeded", ""
        else:
            status, why = "failed", (report.reasons[0] if report.reasons else "failed")
        task.state.steps_done = sum(st["status"] == "SUCCESS" for st in run.steps)
        self._finish(task, status, why, failed[-1]["name"] if failed and status != "succeeded" else "", summary)

    def _teach(self, task: _Task, admitted: Admitted) -> Taught | None:
        """Wait for the supervisor's ``teach`` (or cancel), then teach the skill in; None if it ended the task."""
        s = task.state
        with self._lock:
            s.status = "teach_in_needed"
            s.reason = (f"no skill for {admitted.task_kind} ({admitted.source_kind} -> {admitted.sink_kind}, object "
                        f"{admitted.object}): send the teach action to teach it in")
            self._log.update(s)
        self._publish(task)
        self._publish_executive()
        self._teach_go.wait()
        if self._cancel is not None:
            self._finish(task, "cancelled" if self._cancel == "cancelled" else "failed", self._cancel)
            return None
        job = TeachJob(s.task_id, admitted, self._cell.robot, getattr(self._cell, "session", None), self.scene,
                       cancelled=lambda: self._cancel is not None)
        with self._lock:
            s.status, s.reason = "running", "teach-in under way"
            self._log.update(s)
        self._publish(task)
        try:
            skill = self._teach_in(job)
        except (TeachInError, RobotError) as e:
            self._finish(task, "failed", f"teach-in failed: {e}")
            return None
        with self._lock:
            s.reason = ""
        return skill if isinstance(skill, Taught) else Taught(str(skill))

    def _finish(self, task: _Task, status: str, reason: str, failed_step: str = "", report: m.RunSummary | None = None) -> None:
        s = task.state
        with self._lock:
            s.status, s.reason, s.failed_step, s.report = status, reason[:2000], failed_step, report
            s.step = s.step_status = s.live_tree = ""
            s.position, s.ended_at = 0, time.time()
            self._log.update(s)
        self._publish(task)

    # --- states -----------------------------------------------------------------------------
    def _publish(self, task: _Task) -> None:
        with self._lock:
            s = task.state
            s.seq += 1
            s.stamp = time.time()
            state = msgspec.structs.replace(s)  # a copy: the runner goes on changing s
        self._pub.task(state)

    def _renumber(self) -> None:
        """Queue positions changed: tell every queued task its new one (under the lock)."""
        for i, tid in enumerate(self._queue.ids(), 1):
            s = self._tasks[tid].state
            if s.position != i:
                s.position = i
                self._publish(self._tasks[tid])

    def _executive_state(self) -> m.ExecutiveState:
        with self._lock:
            current = self._tasks.get(self._current) if self._current else None
            if self._lost is not None and (current is None or current.state.status not in ("running", "paused")):
                mode, reason = "robot_lost", self._lost
            elif current is not None and current.state.status == "teach_in_needed":
                mode, reason = "teach_in", current.state.reason
            elif self._paused:
                mode, reason = "paused", ""
            elif current is not None:
                mode, reason = "busy", ""
            else:
                mode, reason = "idle", ""
            return m.ExecutiveState(version=m.VERSION, executive=self.executive_id, seq=self._exec_seq, stamp=time.time(),
                                    state=mode, task_id=self._current or "", queued=len(self._queue), reason=reason[:2000])

    def _publish_executive(self, force: bool = False) -> None:
        with self._lock:
            st = self._executive_state()
            key = (st.state, st.task_id, st.queued, st.reason)
            if key == self._exec_last and not force:
                return
            self._exec_last = key
            self._exec_seq += 1
            st.seq = self._exec_seq
        self._pub.executive(st)

    def _beat_loop(self) -> None:
        while not self._stop.wait(BEAT_S):
            with self._lock:
                alive = [t for t in self._tasks.values() if t.state.status not in m.FINAL]
            for task in alive:
                self._publish(task)
            self._publish_executive(force=True)

    def _library(self):
        """This thread's skill library (SQLite connections do not cross threads)."""
        lib = getattr(self._local, "library", None)
        if lib is None:
            lib = self._local.library = self._open_library()
        return lib


class _RunClock:
    """A run's time limit, not counting the time it was paused."""

    def __init__(self, limit_s: float) -> None:
        self.limit = limit_s
        self.t0 = time.monotonic()
        self.paused_s = 0.0
        self._since: float | None = None

    def paused(self, now_paused: bool) -> None:
        now = time.monotonic()
        if now_paused and self._since is None:
            self._since = now
        elif not now_paused and self._since is not None:
            self.paused_s += now - self._since
            self._since = None

    def over(self) -> bool:
        now = time.monotonic()
        held = self.paused_s + (now - self._since if self._since is not None else 0.0)
        return now - self.t0 - held > self.limit


def _rejected(request: m.TaskRequest, field: str, reason: str) -> m.TaskReply:
    return m.TaskReply(version=m.VERSION, task_id=request.task_id, accepted=False, reason=reason[:2000], field=field)


def _summary(report: RemoteReport) -> m.RunSummary:
    run, v = report.run, report.verdict
    return m.RunSummary(
        success=report.success,
        steps=[m.StepState(name=st["name"][:128], status=st["status"][:16], duration_s=max(float(st["duration_s"]), 0.0),
                           reason=st["reason"][:2000]) for st in run.steps][:1000],
        duration_s=max(run.duration_s, 0.0), plan_ms=max(run.plan_ms, 0.0), reasons=[r[:2000] for r in report.reasons][:100],
        judged=v is not None, verdict_success=bool(v is not None and v.success),
        verdict_reasons=[r[:2000] for r in v.reasons][:100] if v is not None else [])
