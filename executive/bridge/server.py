"""The robot side of the bridge, for any in-process :class:`~handloop.executive.robot.Robot`.

A robot driver owns its control loop; :class:`RobotServer` is what that loop calls between
control steps. It publishes the state stream, takes the requests (trajectories in chunks,
gripper commands, stop, ping), keeps the command ids straight, and runs the heartbeat watchdog.
The sim serves through it (``handloop.sim.serve``); a Python driver for a real arm would too.
The robot's own command ids are mapped to the executive's (the ids on the wire).

Threads: zenoh runs the callbacks on its receiving thread, and they only enqueue (a query) or
store (a heartbeat's arrival time). Everything that touches the robot runs on the control loop's
thread, in :meth:`RobotServer.serve_until` and :meth:`RobotServer.publish_state`, so the robot
object needs no locks. The control loop waits for requests between its steps, so a request is
taken as soon as it arrives (one thread wake-up), not at the next control step, and answered at
once: replies go out ``express`` (not held for batching).

Safety, robot side: no heartbeat for ``heartbeat_timeout`` (200 ms) stops the arm (the robot's
own smooth stop) and refuses motion until heartbeats are back; a trajectory whose first sample
is not the current state is refused with the measured difference.

A robot that can follow a moving TCP target (a :class:`Servo`, the sim has one) also takes the
``servo`` stream of a teach-in: only while heartbeats arrive, one command per stream, held where
it is when the stream ends or goes quiet for ``SERVO_TIMEOUT``, stopped when a target jumps.
"""

from __future__ import annotations

import queue
import threading
import time
from dataclasses import dataclass, field
from typing import Callable, Protocol

import numpy as np
import zenoh

from handloop.executive.bridge import messages as m
from handloop.executive.bridge.keys import REQUESTS, Keys
from handloop.executive.bridge.latest import Latest
from handloop.executive.bridge.link import on_zenoh_thread
from handloop.executive.robot import Action, CommandId, JointTrajectory, Robot, RobotError

HEARTBEAT_TIMEOUT = 0.2  # s after the last heartbeat by which the arm is to be at rest
MIN_TRIP = 0.1  # s: the watchdog never trips before two 50 ms heartbeats are missed (network jitter)
START_TOLERANCE = 0.02  # rad between a trajectory's first sample and the measured joints
START_SPEED_TOLERANCE = 0.1  # rad/s between its first velocity and the measured one
JOINT_NAMES = tuple(f"panda_joint{i}" for i in range(1, 8))
SERVO_TIMEOUT = 0.1  # s without a servo target after which the robot holds where it is


class Servo(Protocol):
    """A robot's own TCP servo (e.g. differential IK in its control loop), for the ``servo`` stream."""

    def follow(self, T_world_tcp: np.ndarray) -> str:
        """Follow this target from now on; why it is refused ("" when taken). The first target
        of a stream starts a new arm command."""

    def end(self) -> None:
        """The stream is over: hold where the arm is (the arm command succeeds)."""

    def cancel(self) -> None:
        """Stop following without touching the arm (it is being stopped)."""


@dataclass
class _Assembly:
    """The chunks of one trajectory received so far."""

    command: str
    name: str
    count: int
    chunks: list[m.TrajectoryChunk] = field(default_factory=list)

    def trajectory(self) -> JointTrajectory:
        cat = lambda f: np.array([row for c in self.chunks for row in getattr(c, f)], float)  # noqa: E731
        return JointTrajectory(cat("t"), cat("q"), cat("dq"), cat("ddq"), name=self.name)


class RobotServer:
    """Serves ``robot`` as ``handloop/<name>/...`` on ``session`` (see the module docstring).

    ``now`` is the robot's clock (seconds); the state's ``stamp`` is taken from it.
    """

    def __init__(
        self,
        session: zenoh.Session,
        name: str,
        robot: Robot,
        now: Callable[[], float],
        *,
        heartbeat_timeout: float = HEARTBEAT_TIMEOUT,
        start_tolerance: float = START_TOLERANCE,
        joint_names: tuple[str, ...] = JOINT_NAMES,
        stop_time: Callable[[np.ndarray], float] | None = None,
        servo: Servo | None = None,
    ) -> None:
        self.keys = Keys(name)
        self.robot = robot
        self.now = now
        self.heartbeat_timeout = heartbeat_timeout
        self.start_tolerance = start_tolerance
        self.joint_names = joint_names
        self.stop_time = stop_time
        self.servo = servo
        self._servo_command = ""  # the servo stream being followed ("" none)
        self._servo_refused = ""  # a stream whose target was refused: the rest of it is ignored
        self._servo_at = 0.0  # monotonic time of its newest target
        self._servo_latest = Latest()
        self._wire: dict[CommandId, str] = {}  # the robot's command ids -> the executive's, newest last
        self.watchdog_trips: list[float] = []  # monotonic times the watchdog stopped the arm
        self.last_heartbeat_at = 0.0  # monotonic time of the newest heartbeat (0: none yet)
        self._heartbeat_seen = False
        self._executive_ok = False
        self._refusal = "no heartbeat from an executive yet"
        self._assembly: _Assembly | None = None
        self._seq = 0
        # (kind, query), put on zenoh's thread. Not a SimpleQueue: CPython 3.11's get(timeout=...) can
        # block until the next put once the timeout has passed, and the control loop would stop.
        self._requests: queue.Queue = queue.Queue()
        self._lock = threading.Lock()  # guards the heartbeat time, written by zenoh's thread
        self._session = session
        self._state_pub = session.declare_publisher(self.keys.state, express=True, priority=zenoh.Priority.REAL_TIME,
                                                    congestion_control=zenoh.CongestionControl.DROP)
        self._entities = [
            session.declare_subscriber(self.keys.heartbeat, on_zenoh_thread(self._on_heartbeat)),
            *([session.declare_subscriber(self.keys.servo, on_zenoh_thread(self._servo_latest.put))] if servo is not None else []),
            *(session.declare_queryable(self.keys.request(kind), on_zenoh_thread(lambda q, k=kind: self._requests.put((k, q))),
                                        complete=True)
              for kind in REQUESTS),
        ]
        self._token = session.liveliness().declare_token(self.keys.alive)
        self.bad_messages: list[str] = []  # why payloads were rejected, newest last (bounded)

    # --- zenoh's threads: store and return -------------------------------------------------
    def _on_heartbeat(self, sample: zenoh.Sample) -> None:
        try:
            m.decode(m.Heartbeat, sample.payload.to_bytes())
        except m.MessageError as e:
            self._note_bad(str(e))
            return
        with self._lock:
            self.last_heartbeat_at = time.monotonic()

    def _note_bad(self, why: str) -> None:
        self.bad_messages.append(why)
        del self.bad_messages[:-20]

    # --- the control loop's thread -----------------------------------------------------------
    def serve_until(self, deadline: float) -> None:
        """Handle requests as they come until ``time.monotonic()`` reaches ``deadline``.

        This is the control loop's wait: a request is answered as soon as it arrives, not at the
        next control step.
        """
        while True:
            self.check_watchdog()
            self.take_servo()
            remaining = deadline - time.monotonic()
            try:
                kind, query = self._requests.get(timeout=remaining) if remaining > 0 else self._requests.get_nowait()
            except queue.Empty:
                return
            with query:
                try:
                    reply = self._handle(kind, query)
                except Exception as e:  # a broken request must not take the control loop down
                    reply = self._reply("", False, f"{kind}: internal error {type(e).__name__}: {e}")
                query.reply(query.key_expr, m.encode(reply), express=True)

    def check_watchdog(self) -> None:
        """Stop the arm so that it is at rest ``heartbeat_timeout`` after the last heartbeat.

        With ``stop_time`` (how long the robot's stop takes from joint velocities dq) the
        watchdog trips that much earlier, but never before ``MIN_TRIP``; without it, at
        ``heartbeat_timeout``. Motion is taken again once heartbeats are back.
        """
        with self._lock:
            last = self.last_heartbeat_at
        if last == 0.0:
            return
        age = time.monotonic() - last
        trip = self.heartbeat_timeout
        if self.stop_time is not None and age > MIN_TRIP:
            trip = max(MIN_TRIP, self.heartbeat_timeout - self.stop_time(self.robot.joint_velocities()))
        if age <= trip:
            if not self._executive_ok:
                self._executive_ok, self._refusal = True, ""
            return
        if self._executive_ok:
            self._executive_ok = False
            self._stop()
            self.watchdog_trips.append(time.monotonic())
        self._refusal = f"no heartbeat from the executive for {age * 1000:.0f} ms (limit {self.heartbeat_timeout * 1000:.0f} ms)"

    def _stop(self) -> None:
        """Stop the arm (and any servo stream with it)."""
        if self._servo_command:
            self.servo.cancel()
            self._servo_command = ""
        self.robot.stop()

    def take_servo(self) -> None:
        """Hand the newest servo target to the robot's servo; hold when the stream ends or goes quiet."""
        if self.servo is None:
            return
        new = self._servo_latest.take_new()
        if new is None:
            if self._servo_command and time.monotonic() - self._servo_at > SERVO_TIMEOUT:
                self.servo.end()
                self._servo_command = ""
            return
        try:
            target = m.decode(m.ServoTarget, new[0])
        except m.MessageError as e:
            self._note_bad(str(e))
            return
        if target.command == self._servo_refused:
            return
        if target.end:
            if target.command == self._servo_command:
                self.servo.end()
                self._servo_command = ""
            return
        if not self._executive_ok:
            self._note_bad(f"servo refused: {self._refusal}")
            return
        if target.command != self._servo_command and self._servo_command:
            self.servo.end()  # a new stream replaces the old one
        why = self.servo.follow(np.array(target.T, float).reshape(4, 4))
        if why:
            self._note_bad(why)
            if self._servo_command:  # a jump in a running stream: stop, and take no more of it
                self._servo_refused = target.command
                self._stop()
            return  # (a refused first target starts nothing: the next may start the stream)
        if target.command != self._servo_command:
            self._name(self.robot.status().arm_command, target.command)
            self._servo_command = target.command
        self._servo_at = time.monotonic()

    def publish_state(self) -> None:
        """Put one state message on the stream (call it at the state rate, >= 250 Hz)."""
        st = self.robot.status()
        with self._lock:
            last = self.last_heartbeat_at
        self._seq += 1
        msg = m.State(
            version=m.VERSION, seq=self._seq, stamp=max(self.now(), 0.0), sent_ns=time.time_ns(),
            q=self.robot.joint_positions().tolist(), dq=self.robot.joint_velocities().tolist(),
            gripper_width=min(max(self.robot.gripper_width(), 0.0), 0.5),
            arm=m.CommandStatus(command=self._wire.get(st.arm_command, ""), phase=st.arm.value,
                                message=st.message[:2000] if st.arm is Action.FAILED else "",
                                tracking_error=min(float(st.tracking_error), 100.0)),
            gripper=m.CommandStatus(command=self._wire.get(st.gripper_command, ""), phase=st.gripper.value,
                                    message=st.message[:2000] if st.gripper is Action.FAILED else ""),
            executive_ok=self._executive_ok, refusal=self._refusal,
            heartbeat_age=time.monotonic() - last if last else 0.0,
        )
        self._state_pub.put(m.encode(msg))

    def _handle(self, kind: str, query: zenoh.Query) -> m.Reply:
        cls = _REQUEST_TYPES[kind]
        payload = query.payload.to_bytes() if query.payload is not None else b""
        try:
            request = m.decode(cls, payload)
        except m.MessageError as e:
            self._note_bad(str(e))
            return self._reply("", False, str(e))
        if kind == "ping":
            return self._reply(request.command, True)
        if kind == "stop":
            self._assembly = None
            self._stop()
            return self._reply(request.command, True)
        if not self._executive_ok:
            return self._reply(request.command, False, f"{m.KIND[cls]} refused: {self._refusal}")
        try:
            if kind == "execute":
                return self._take_chunk(request)
            if kind == "gripper_move":
                self._name(self.robot.gripper_move(request.width, request.speed), request.command)
            else:
                self._name(self.robot.gripper_grasp(request.width, request.force, request.epsilon), request.command)
        except (RobotError, ValueError) as e:  # the robot's own checks (limits, shapes)
            return self._reply(request.command, False, str(e))
        return self._reply(request.command, True)

    def _name(self, robot_id: CommandId, wire: str) -> None:
        """Remember that the robot's command ``robot_id`` is the executive's ``wire``."""
        self._wire[robot_id] = wire
        while len(self._wire) > 64:  # only the current commands are ever reported
            del self._wire[next(iter(self._wire))]

    def _take_chunk(self, chunk: m.TrajectoryChunk) -> m.Reply:
        a = self._assembly
        if chunk.index == 0:
            a = self._assembly = _Assembly(chunk.command, chunk.name, chunk.count)
        elif a is None or a.command != chunk.command:
            return self._reply(chunk.command, False, f"execute: chunk {chunk.index} of a trajectory whose chunk 0 was not received")
        elif chunk.index != len(a.chunks) or chunk.count != a.count:
            self._assembly = None
            return self._reply(chunk.command, False, f"execute: chunk {chunk.index}/{chunk.count} out of order (expected {len(a.chunks)}/{a.count})")
        elif chunk.t[0] <= a.chunks[-1].t[-1]:
            self._assembly = None
            return self._reply(chunk.command, False, f"execute: chunk {chunk.index} starts at t={chunk.t[0]}, not after the previous chunk's end {a.chunks[-1].t[-1]}")
        a.chunks.append(chunk)
        if len(a.chunks) < a.count:
            return self._reply(chunk.command, True)
        self._assembly = None
        traj = a.trajectory()
        why = self._start_mismatch(traj)
        if why:
            return self._reply(chunk.command, False, why)
        if self._servo_command:  # a trajectory takes over from a servo stream
            self.servo.cancel()
            self._servo_command = ""
        self._name(self.robot.execute(traj), chunk.command)  # RobotError is answered by the caller
        return self._reply(chunk.command, True)

    def _start_mismatch(self, traj: JointTrajectory) -> str:
        """Why ``traj`` cannot start from the robot's current state ("" when it can)."""
        name = traj.name or "trajectory"
        dq = np.abs(traj.q[0] - self.robot.joint_positions())
        j = int(np.argmax(dq))
        if dq[j] > self.start_tolerance:
            return (f"{name}: first sample is {dq[j]:.4f} rad away from the robot's current state at "
                    f"{self.joint_names[j]} (tolerance {self.start_tolerance} rad)")
        dv = np.abs(traj.dq[0] - self.robot.joint_velocities())
        j = int(np.argmax(dv))
        if dv[j] > START_SPEED_TOLERANCE:
            return (f"{name}: first sample's velocity is {dv[j]:.3f} rad/s away from the robot's at "
                    f"{self.joint_names[j]} (tolerance {START_SPEED_TOLERANCE} rad/s)")
        return ""

    def _reply(self, command: str, accepted: bool, reason: str = "") -> m.Reply:
        return m.Reply(version=m.VERSION, command=command, accepted=accepted, reason=reason[:2000], stamp=max(self.now(), 0.0))

    def close(self) -> None:
        """Undeclare everything (the liveliness token goes at once); the session stays open."""
        for e in (self._token, self._state_pub, *self._entities):
            try:
                e.undeclare()
            except Exception:  # already gone with a closed session
                pass
        while not self._requests.empty():  # unanswered queries are finalized by dropping them
            self._requests.get_nowait()


_REQUEST_TYPES: dict[str, type[m.Message]] = {
    "execute": m.TrajectoryChunk, "gripper_move": m.GripperMove, "gripper_grasp": m.GripperGrasp,
    "stop": m.Stop, "ping": m.Ping,
}
