"""The MuJoCo sim served as a robot over zenoh (``handloop sim serve``), paced by the wall clock.

One scene (a task in a configuration), one :class:`~handloop.sim.robot.SimRobot`, served through
the bridge's :class:`~handloop.executive.bridge.server.RobotServer` like any driver: the state
stream, the requests, the heartbeat watchdog, the liveliness token. On top, what only a sim has:

- the scene camera: rendered frames on ``camera/scene/image`` (only while someone subscribes)
  and its calibration on ``camera/scene/info``, so perception runs in the executive as on a cell;
- ground truth on ``sim/truth`` (containers, lids, blocks, finger contacts), which the executive
  reads only with ``--perception truth``;
- a TCP servo (:class:`~handloop.sim.servo.TcpServo`) for the ``servo`` stream of a teach-in;
- the physics judge: a ``sim/judge`` request lets the block settle, judges the task, replies
  with the verdict and publishes it on ``sim/verdict`` (and prints it on stdout as JSON). The
  scene of a loop task (``empty_crate``, ``empty_box``, ``empty_shelf``: several blocks in the
  source, :func:`~handloop.sim.configurations.objects_scene`) is judged block by block, as the
  sim's own loop is (:func:`~handloop.sim.object_session.judge_blocks`).

Threads: the control loop (this module's :meth:`SimServer.run`) owns the physics; it steps to
wall time, publishes, and waits for requests until the next step. Rendering runs on its own
thread from a copy of the joint positions, so a frame never stalls the control loop.
"""

from __future__ import annotations

import json
import queue
import sys
import threading
import time
from types import SimpleNamespace

import mujoco
import numpy as np
import zenoh
from msgspec import UNSET

from handloop.executive import geometry as g
from handloop.executive.bridge import messages as m
from handloop.executive.bridge.camera import camera_info
from handloop.executive.bridge.keys import Keys
from handloop.executive.bridge.server import HEARTBEAT_TIMEOUT, RobotServer
from handloop.executive.motion.limits import Limits
from handloop.executive.perception.camera import CameraModel
from handloop.executive.scene import Scene
from handloop.sim.configurations import LOOP_TASKS
from handloop.sim.judge import judge
from handloop.sim.object_session import judge_blocks
from handloop.sim.observe import observe
from handloop.sim.robot import SimRobot
from handloop.sim.servo import TcpServo

CAMERA = "scene"
STATE_HZ = 500.0
TRUTH_HZ = 50.0
CAMERA_HZ = 10.0
STOP_MARGIN = 0.02  # s added to the stop's duration: the joint loop settles after its reference
MAX_LAG = 0.1  # s behind the wall clock before the sim gives up catching up (it then runs slower)


class SimServer:
    """``scene`` as robot ``name`` on ``session`` (see the module docstring)."""

    def __init__(self, session: zenoh.Session, name: str, task: str, scene: Scene, *, state_hz: float = STATE_HZ,
                 truth_hz: float = TRUTH_HZ, camera_hz: float = CAMERA_HZ, heartbeat_timeout: float = HEARTBEAT_TIMEOUT) -> None:
        self.task, self.scene = task, scene
        self.keys = Keys(name)
        self.sim = SimRobot.from_scene(scene)
        self.servo = TcpServo(self.sim)
        self.server = RobotServer(session, name, self.sim, lambda: self.sim.time, heartbeat_timeout=heartbeat_timeout,
                                  stop_time=stop_time, servo=self.servo)
        self.state_period, self.truth_period = 1.0 / state_hz, 1.0 / truth_hz
        self.camera_period = 1.0 / camera_hz if camera_hz > 0 else float("inf")
        self.lag_resets = 0
        self._steps_per_state = max(1, int(round(self.state_period / self.sim.model.opt.timestep)))
        self.verdicts: list[m.Verdict] = []
        self._judge_requests: queue.Queue = queue.Queue()
        self._truth_pub = session.declare_publisher(self.keys.sim_truth, express=True)
        self._verdict_pub = session.declare_publisher(self.keys.sim_verdict)
        self._image_pub = session.declare_publisher(self.keys.camera_image(CAMERA), express=True)
        info = m.encode(camera_info(CameraModel.from_spec(scene.camera), CAMERA))
        self._entities = [
            session.declare_queryable(self.keys.camera_info(CAMERA), lambda q: _answer(q, info), complete=True),
            session.declare_queryable(self.keys.sim_judge, self._judge_requests.put, complete=True),
        ]
        self._frames = _FrameThread(self.sim.model, self._image_pub)

    # --- the control loop ------------------------------------------------------------------------
    def run(self, stop: threading.Event) -> None:
        """Serve until ``stop`` is set: physics at wall-clock pace, state, truth, frames, judging."""
        sim, dt = self.sim, self.sim.model.opt.timestep
        self._frames.start(sim.data.qpos)  # the first frame sets up OpenGL: before the clock runs
        origin = time.monotonic() - sim.time  # wall time at which sim time was 0
        next_truth = next_frame = 0.0
        pending: tuple[zenoh.Query, m.JudgeRequest, float] | None = None
        while not stop.is_set():
            behind = time.monotonic() - origin - sim.time
            if behind > MAX_LAG:  # the machine cannot keep up: slow the sim down instead of jumping
                origin += behind - dt
                self.lag_resets += 1
            n = int((time.monotonic() - origin - sim.time) / dt)
            while n > 0:  # catching up, the state stream goes on: one message per state period of physics
                k = min(n, self._steps_per_state)
                self._step(k)
                n -= k
                if n > 0:
                    self.server.publish_state()
            self.server.publish_state()
            if sim.time >= next_truth:
                self._truth_pub.put(m.encode(_truth(sim)))
                next_truth = sim.time + self.truth_period
            if sim.time >= next_frame and self._image_pub.matching_status.matching:
                self._frames.request(sim.data.qpos, sim.time)
                next_frame = sim.time + self.camera_period
            if pending is None:
                pending = self._next_judge_request()
            elif sim.time >= pending[2]:
                self._judge(*pending[:2])
                pending = None
            self.server.serve_until(origin + sim.time + self.state_period)

    def _step(self, k: int) -> None:
        """``k`` physics steps; while a teach-in's servo stream runs, one IK step before each."""
        if not self.servo.active:
            self.sim.step(k)
            return
        for _ in range(k):
            self.servo.step()
            self.sim.step(1)

    def _next_judge_request(self) -> tuple[zenoh.Query, m.JudgeRequest, float] | None:
        try:
            query = self._judge_requests.get_nowait()
        except queue.Empty:
            return None
        try:
            req = m.decode(m.JudgeRequest, query.payload.to_bytes() if query.payload is not None else b"")
        except m.MessageError as e:
            with query:
                query.reply_err(str(e).encode())
            return None
        return query, req, self.sim.time + req.settle_s

    def _judge(self, query: zenoh.Query, req: m.JudgeRequest) -> None:
        spans = [(s.t_start, s.t_end, s.name) for s in req.steps]
        stacked = {} if req.stacked is UNSET else dict(req.stacked)
        verdict = self._loop_verdict(spans, stacked) if self.task in LOOP_TASKS else self._verdict(spans)
        payload = m.encode(verdict)
        with query:
            query.reply(query.key_expr, payload)
        self._verdict_pub.put(payload)
        self.verdicts.append(verdict)
        print(json.dumps({"verdict": {"task": verdict.task, "success": verdict.success, "reasons": verdict.reasons,
                                      "collisions": [c.bodies for c in verdict.collisions], "block_pose": verdict.block_pose,
                                      "stamp": round(verdict.stamp, 3)}}), flush=True)

    def _verdict(self, spans: list) -> m.Verdict:
        """The judge of a single transfer: its block at rest in the sink, no contact a step does not allow."""
        v = judge(self.sim, self.task, self.scene, step_of_time=spans)
        x, y, yaw = g.planar_of(v.block_pose)
        return m.Verdict(
            version=m.VERSION, task=self.task, success=bool(v.success), reasons=[r[:2000] for r in v.reasons][:100],
            collisions=_collisions(v.collisions),
            block_pose=[round(float(x), 4), round(float(y), 4), round(float(v.block_pose[2, 3]), 4), round(float(np.degrees(yaw)), 2)],
            stamp=self.sim.time,
        )

    def _loop_verdict(self, spans: list, stacked: dict[str, str]) -> m.Verdict:
        """The judge of a loop task: every block at rest on the sink's floor, or on the block the
        loop says it ``stacked`` it on, no contact a step does not allow (a block standing in a
        container, or on the block it was stacked on, is no collision); no one block's pose."""
        unknown = sorted((set(stacked) | set(stacked.values())) - {b.id for b in self.scene.blocks})
        if unknown:
            return m.Verdict(version=m.VERSION, task=self.task, success=False, stamp=self.sim.time,
                             reasons=[f"the judge request stacks {', '.join(unknown)[:200]}, which the scene does not hold"])
        judged, found = judge_blocks(self.sim, self.scene, self.task, spans, stacked, frozenset(stacked))
        reasons = list(dict.fromkeys(r for why in judged.values() for r in why))  # (a box's open lid: once, not per block)
        reasons += [c.describe() for c in found]
        return m.Verdict(version=m.VERSION, task=self.task, success=not reasons, reasons=[r[:2000] for r in reasons][:100],
                         collisions=_collisions(found), stamp=self.sim.time)

    def close(self) -> None:
        """Undeclare everything and stop the frame thread (the session stays open)."""
        self._frames.close()
        self.server.close()
        for e in (*self._entities, self._truth_pub, self._verdict_pub, self._image_pub):
            try:
                e.undeclare()
            except Exception:  # already gone with a closed session
                pass


def stop_time(dq: np.ndarray, limits: Limits = Limits()) -> float:
    """How long the sim's stop takes from joint velocities ``dq`` (s), a bound for its jerk-limited
    profile: per joint, decelerating at the acceleration limit plus ramping it up and down."""
    a, j = limits.ddq, limits.dddq
    return float(np.max(np.abs(dq) / a + a / j)) + STOP_MARGIN


def _collisions(found: list) -> list[m.Collision]:
    return [m.Collision(bodies=[c.a, c.b], step=c.step, t=max(c.t_start, 0.0), force_n=min(max(c.force, 0.0), 1e9)) for c in found][:1000]


def _answer(query: zenoh.Query, payload: bytes) -> None:
    with query:
        query.reply(query.key_expr, payload)


def _truth(sim: SimRobot) -> m.Truth:
    obs = observe(sim)
    flat = lambda d: {k: T.ravel().tolist() for k, T in d.items()}  # noqa: E731
    return m.Truth(version=m.VERSION, stamp=obs.time, containers=flat(obs.containers), lid_angles=obs.lid_angles,
                   blocks=flat(obs.blocks), finger_contacts={b: len(obs.finger_contacts.get(b, ())) for b in obs.blocks})


class _FrameThread:
    """Renders camera frames from joint snapshots on its own thread (and its own MuJoCo data)."""

    def __init__(self, model: mujoco.MjModel, pub: zenoh.Publisher) -> None:
        self.model, self.pub = model, pub
        self.data = mujoco.MjData(model)
        self._snap: tuple[np.ndarray, float] | None = None
        self._cond = threading.Condition()
        self._closed = False
        self._seq = 0
        self.errors: list[str] = []
        self._thread = threading.Thread(target=self._loop, name="camera frames", daemon=True)
        self.ready = threading.Event()
        self._warm: np.ndarray | None = None

    def start(self, qpos: np.ndarray, timeout: float = 60.0) -> None:
        """Start the thread and wait until it rendered a first frame (or failed to)."""
        if not self._thread.is_alive():
            self._warm = qpos.copy()
            self._thread.start()
            self.ready.wait(timeout)

    def request(self, qpos: np.ndarray, stamp: float) -> None:
        with self._cond:
            self._snap = (qpos.copy(), stamp)
            self._cond.notify()

    def _loop(self) -> None:
        from handloop.sim.builder import CAMERA as SIM_CAMERA
        from handloop.sim.render import render

        view = SimpleNamespace(model=self.model, data=self.data)
        try:
            self._render(view, render, SIM_CAMERA, self._warm)
        finally:
            self.ready.set()
        while True:
            with self._cond:
                self._cond.wait_for(lambda: self._closed or self._snap is not None)
                if self._closed:
                    return
                qpos, stamp = self._snap
                self._snap = None
            img = self._render(view, render, SIM_CAMERA, qpos)
            if img is None:
                continue
            self._seq += 1
            h, w = img.shape[:2]
            self.pub.put(m.encode(m.CameraImage(version=m.VERSION, camera=CAMERA, seq=self._seq, stamp=stamp,
                                                width=w, height=h, data=img.tobytes())))

    def _render(self, view, render, camera: str, qpos: np.ndarray) -> np.ndarray | None:
        self.data.qpos[:] = qpos
        mujoco.mj_forward(self.model, self.data)
        try:
            return render(view, camera)
        except Exception as e:  # no GL: say so once per kind, keep serving the robot
            if str(e) not in self.errors:
                self.errors.append(str(e))
                print(f"handloop sim serve: camera frame not rendered: {e}", file=sys.stderr, flush=True)
            return None

    def close(self) -> None:
        with self._cond:
            self._closed = True
            self._cond.notify()
        if self._thread.is_alive():
            self._thread.join(timeout=5.0)
