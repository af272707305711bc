"""A task run against a robot served over zenoh (``handloop run --robot NAME``).

The same tree, step nodes, planner and skill segments as a sim run, but the robot is a
:class:`~handloop.executive.bridge.client.ZenohRobot`, time is the robot's own as its state stream
tells it (:class:`~handloop.executive.bridge.robot_clock.RobotClock`: the wall clock's pace on a
real arm, slower when a sim on a loaded machine falls behind), so steps plan in the worker by
default (:mod:`handloop.executive.plan_worker`), joint state comes
from the robot's state stream and the TCP pose from forward kinematics. Container poses come
from the robot's camera over zenoh (``perception="camera"``, as on a cell) or from the sim's
ground truth (``perception="truth"``, only a sim has it). At the end the run asks the robot to
judge it (``sim/judge``): a sim answers with the physics judge's verdict, a real robot does not
answer and the run reports no verdict. :class:`RemoteCell` is the robot and its sensors for any
number of such runs: ``handloop serve`` keeps one for its whole life (``handloop.service``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np
import zenoh

from handloop import trees
from handloop.executive.bridge import messages as m
from handloop.executive.bridge.camera import ZenohCamera
from handloop.executive.bridge.client import STALE_AFTER, ZenohRobot
from handloop.executive.bridge.keys import Keys
from handloop.executive.bridge.robot_clock import RobotClock
from handloop.executive.bridge.truth import ZenohTruth, poses
from handloop.executive.context import StepRecord
from handloop.executive.motion.kinematics import ArmKinematics
from handloop.executive.planning import WorldStepPlanner
from handloop.executive.scene import Scene
from handloop.executive.segment import SegmentProvider
from handloop.executive.task import TaskReport, run_task
from handloop.executive.world import Observation

RATE_HZ = 100.0  # ticks per second of the tree
JUDGE_TIMEOUT = 10.0  # s for the sim's verdict (it lets the block settle first)


@dataclass
class RemoteReport:
    """How a run against a served robot went, as ``handloop run --robot --json`` prints it."""

    robot: str
    run: TaskReport
    verdict: m.Verdict | None  # the sim's judgement (None: the robot does not judge, or was lost)
    bridge: dict = field(default_factory=dict)  # what was sent, heartbeats, robot lost and when

    @property
    def success(self) -> bool:
        return self.run.success and (self.verdict is None or self.verdict.success)

    @property
    def reasons(self) -> list[str]:
        return self.run.reasons + (list(self.verdict.reasons) if self.verdict is not None else [])

    def as_dict(self) -> dict:
        return {**self.run.as_dict(), "robot": self.robot, "success": self.success, "reasons": self.reasons,
                "verdict": None if self.verdict is None else _verdict_dict(self.verdict), "bridge": self.bridge}


class RemoteCell:
    """A robot served over zenoh and the sensors that come with it: what a task run drives.

    One cell serves one run (``handloop run --robot``) or a service's whole life (``handloop
    serve``, which makes a new cell when the robot was lost: being lost is final for a client).
    """

    def __init__(self, session: zenoh.Session, robot_name: str, scene: Scene, *, perception: str = "truth",
                 stale_after: float = STALE_AFTER, speed: float = 1.0, plan: str | None = None) -> None:
        self.session, self.name, self.scene, self.perception = session, robot_name, scene, perception
        self.speed = speed  # --speed of every run (executive.motion.pace)
        self.plan = plan  # --plan of every run (None: as the wall clock is, in the worker; executive.plan_worker)
        self.robot = ZenohRobot(session, robot_name, stale_after=stale_after)
        self.truth = ZenohTruth(session, robot_name) if perception == "truth" else None
        self.camera = ZenohCamera(session, robot_name) if perception == "camera" else None
        self.clock = RobotClock(self.robot)
        self._arm = ArmKinematics()
        self._services: dict | None = None

    def wait_ready(self, timeout: float) -> None:
        """Block until the robot (and the sim's ground truth, if used) is there; RobotLost otherwise."""
        self.robot.wait_ready(timeout)
        if self.truth is not None:
            self.truth.wait(timeout)

    def sensors(self) -> Observation:
        """One observation: joints and gripper from the state stream, the TCP by forward kinematics,
        containers and blocks from the sim's ground truth when it is used."""
        robot = self.robot
        q = robot.joint_positions()
        obs = Observation(time=self.clock.now(), q=q, gripper_width=robot.gripper_width(), T_world_tcp=self._arm.fk(q))
        t = self.truth.newest() if self.truth is not None else None
        if t is not None:
            obs.containers, obs.blocks = poses(t.containers), poses(t.blocks)
            obs.lid_angles, obs.finger_contacts = dict(t.lid_angles), dict(t.finger_contacts)
        return obs

    def services(self, timeout: float) -> dict:
        """The nodes' extras: the camera's perception when containers are located by camera."""
        if self._services is None:
            self._services = {}
            if self.camera is not None:
                from handloop.executive.perception.locate import PerceptionSource
                from handloop.executive.perception.registry import MarkerRegistry

                self._services["perception"] = PerceptionSource(self.camera.model(timeout), MarkerRegistry.from_scene(self.scene),
                                                                self.camera.grab)
        return self._services

    def run(self, tree: str | Path, segments: SegmentProvider, inputs: dict[str, str], *, log_path: str | Path | None = None,
            timeout_s: float | None = 180.0, connect_timeout: float = 20.0, watch: bool = False, services: dict | None = None,
            scene: Scene | None = None, stacked: Callable[[], dict[str, str]] | None = None, **hooks) -> RemoteReport:
        """Tick ``tree`` against the robot (:func:`~handloop.executive.task.run_task`, ``hooks`` are its
        ``on_tick``, ``on_start``, ``cancel``, ``hold``); then ask the robot to judge the run (not a
        cancelled one: there is nothing to judge). ``services``: the run's own, besides the cell's
        (a loop tree's object loop, :class:`~handloop.executive.loop_run.LoopRun`); ``scene``: the
        run's view of the cell, if not the cell's (a stacking loop's sink holds more); ``stacked``:
        after the run, each block a loop set on another and the one under it, for the judge."""
        report = run_task(tree, self.robot, self.clock, self.sensors, segments, WorldStepPlanner(speed=self.speed), scene=scene or self.scene,
                          inputs=inputs, services={**self.services(connect_timeout), **(services or {})}, containers_known=self.camera is None,
                          rate_hz=RATE_HZ, timeout_s=timeout_s, log_path=log_path, watch=watch, plan=self.plan, **hooks)
        judge = self.robot.lost is None and not report.cancelled
        verdict = _ask_judge(self.session, self.robot, report.records, stacked() if stacked else {}) if judge else None
        return RemoteReport(self.name, report, verdict, _bridge_figures(self.robot))

    def stop_if_moving(self) -> None:
        """Stop a moving arm by request (when a run ends between two ticks, where the loop does not halt)."""
        robot = self.robot
        if robot.lost is None and robot.state is not None and robot.state.arm.phase == "running":
            robot.stop()

    def close(self) -> None:
        """Undeclare the robot and sensors (the session stays open); the robot's heartbeat stops."""
        for part in (self.camera, self.truth, self.robot):
            if part is not None:
                part.close()


def run_remote(session: zenoh.Session, robot_name: str, task: str, scene: Scene, segments: SegmentProvider, skill: str,
               roles: dict[str, str], *, perception: str = "truth", log_path: str | Path | None = None,
               timeout_s: float = 180.0, connect_timeout: float = 20.0, watch: bool = False,
               stale_after: float = STALE_AFTER, speed: float = 1.0, plan: str | None = None) -> RemoteReport:
    """Run ``task``'s tree against robot ``robot_name`` (:func:`~handloop.executive.task.run_task`); ask the robot to judge it."""
    cell = RemoteCell(session, robot_name, scene, perception=perception, stale_after=stale_after, speed=speed, plan=plan)
    try:
        cell.wait_ready(connect_timeout)
        return cell.run(trees.path(task), segments, {**roles, "skill": skill}, log_path=log_path, timeout_s=timeout_s,
                        connect_timeout=connect_timeout, watch=watch)
    finally:
        # However the run ended (Ctrl-C or SIGTERM may strike between two ticks, where the loop
        # does not halt the tree), a moving arm is stopped by request before the heartbeat goes.
        cell.stop_if_moving()
        cell.close()


def _ask_judge(session: zenoh.Session, robot: ZenohRobot, records: list[StepRecord],
               stacked: dict[str, str]) -> m.Verdict | None:
    """The sim's verdict on the run (None from a robot that does not judge). The records are on
    the robot's clock already (:class:`RobotClock`), the one the judge's contact log keeps."""
    spans = [m.StepSpan(name=r.name[:128], t_start=max(r.t_start, 0.0), t_end=max(r.t_end, 0.0)) for r in records]
    return ask_judge(session, robot.name, f"{robot.executive_id}-judge", spans, stacked)


def ask_judge(session: zenoh.Session, robot_name: str, command: str, spans: list[m.StepSpan],
              stacked: dict[str, str] | None = None) -> m.Verdict | None:
    """Ask the sim serving ``robot_name`` to judge the task now (None from a robot that does not judge);
    ``stacked``: the blocks a loop set on others (each with the one under it)."""
    request = m.JudgeRequest(version=m.VERSION, command=command, steps=spans[:1000])
    if stacked:
        request.stacked = dict(list(stacked.items())[:64])
    for reply in session.get(Keys(robot_name).sim_judge, payload=m.encode(request), timeout=JUDGE_TIMEOUT):
        if reply.ok is not None:
            try:
                return m.decode(m.Verdict, reply.ok.payload.to_bytes())
            except m.MessageError:
                return None
    return None


def _verdict_dict(v: m.Verdict) -> dict:
    return {"task": v.task, "success": v.success, "reasons": list(v.reasons),
            "collisions": [{"bodies": c.bodies, "step": c.step, "t": round(c.t, 3), "force_n": round(c.force_n, 1)} for c in v.collisions],
            "block_pose": list(v.block_pose)}


def _bridge_figures(robot: ZenohRobot) -> dict:
    after = [s for s in robot.sent if robot.lost and s.at > robot.lost_at]
    return {
        "requests_sent": len(robot.sent), "heartbeats_sent": robot.heartbeats,
        "lost": robot.lost, "lost_at_wall": robot.lost_at_wall if robot.lost else None,
        "last_state_wall": round(time.time() - robot.state_age, 4),
        "requests_after_lost": len(after),
        "last_request_wall": round(time.time() - (time.monotonic() - robot.sent[-1].at), 4) if robot.sent else None,
        "max_state_gap_ms": round(robot.max_state_gap * 1000, 1),
        "bad_messages": robot.bad_messages[-5:],
        "joint_speed_max_end": round(float(np.max(np.abs(robot.state.dq))), 4) if robot.state else None,
    }
