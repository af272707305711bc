"""The executive side of the bridge: a :class:`~handloop.executive.robot.Robot` over zenoh.

:class:`ZenohRobot` reads the robot's state stream (only the newest message is kept: a ring of
one), sends commands as requests with a fresh command id each, and sends the heartbeat from its
own thread. Every command gets an integer :data:`~handloop.executive.robot.CommandId` here (on
the wire ``<executive id>-<n>``), and :meth:`ZenohRobot.status` names the command each channel's
state is about, as the robot's state message does: a SUCCEEDED about an earlier command can never
complete a new one.

Safety, executive side: the robot counts as lost when its newest state is older than
``stale_after`` (100 ms) or its liveliness token goes. From then on the running command reads
FAILED with "robot lost: ...", every motion request raises without being sent, stop sends
nothing, and heartbeats stop (so a robot that still hears us brakes by its own watchdog).
Being lost is final for this client: a new run makes a new one.
"""

from __future__ import annotations

import itertools
import threading
import time
import uuid
from dataclasses import dataclass

import numpy as np
import zenoh

from handloop.executive.bridge import messages as m
from handloop.executive.bridge.keys import REQUESTS, Keys
from handloop.executive.bridge.latest import Latest
from handloop.executive.robot import NO_COMMAND, Action, CommandId, JointTrajectory, RobotError, RobotStatus
from handloop.executive.robot_model import PANDA

HEARTBEAT_PERIOD = 0.05  # s
STALE_AFTER = 0.1  # s: older robot state means the robot is lost
LATE_GRACE = 0.005  # s to wait for a queued state before calling a stale robot lost
REQUEST_TIMEOUT = 1.0  # s for a reply
CHUNK_SAMPLES = 500  # trajectory samples per request


class RobotLost(RobotError):
    """The robot's state went stale or its liveliness token went; nothing more is sent to it."""


@dataclass
class Sent:
    """One request the client sent, for the record (``ZenohRobot.sent``)."""

    at: float  # time.monotonic()
    kind: str
    command: str


class ZenohRobot:
    """Robot ``name`` served on ``session`` (see the module docstring)."""

    def __init__(
        self,
        session: zenoh.Session,
        name: str,
        *,
        heartbeat_period: float = HEARTBEAT_PERIOD,
        stale_after: float = STALE_AFTER,
        request_timeout: float = REQUEST_TIMEOUT,
    ) -> None:
        self.keys = Keys(name)
        self.name = name
        self.executive_id = uuid.uuid4().hex[:12]
        self.heartbeat_period = heartbeat_period
        self.stale_after = stale_after
        self.request_timeout = request_timeout
        self.sent: list[Sent] = []
        self.heartbeats = 0
        self.lost: str | None = None  # why the robot is lost (None: it is not)
        self.lost_at = 0.0  # time.monotonic() when it was found lost
        self.lost_at_wall = 0.0  # time.time() of the same moment, for other processes' clocks
        self.bad_messages: list[str] = []
        self._ids = itertools.count(1)
        self._lock = threading.Lock()
        self._latest = Latest()  # newest state payload and its arrival time
        self._state: m.State | None = None
        self._state_at = 0.0
        self._alive = False
        self._token_gone = False
        self._arm_command = NO_COMMAND  # the last arm / gripper command the robot accepted
        self._gripper_command = NO_COMMAND
        self._ids_on_wire: dict[str, CommandId] = {}  # our commands as the wire spells them
        self._session = session
        # The state's callback stays on zenoh-python's own Python thread: on zenoh's receiving thread
        # it would take the GIL 1 000 times a second on the thread that also delivers the replies,
        # and a reply then waits behind it (round trip median 383 against 534 us, docs/performance.md).
        self._sub = session.declare_subscriber(self.keys.state, self._latest.put)
        self._alive_sub = session.liveliness().declare_subscriber(self.keys.alive, self._on_alive, history=True)
        self._heartbeat_pub = session.declare_publisher(self.keys.heartbeat, express=True, priority=zenoh.Priority.REAL_TIME)
        # Replies as they come (no consolidation holding them until the robot's final message),
        # requests not held for batching: a request's round trip is the robot's, not zenoh's.
        self._queriers = {k: session.declare_querier(self.keys.request(k), timeout=request_timeout, express=True,
                                                     consolidation=zenoh.ConsolidationMode.NONE) for k in REQUESTS}
        self._servo_pub = session.declare_publisher(self.keys.servo, express=True, priority=zenoh.Priority.REAL_TIME)
        self._servo_wire = ""  # the servo stream being sent ("" none)
        self._servo_seq = 0
        self._closed = threading.Event()
        self._heartbeat_thread = threading.Thread(target=self._heartbeat_loop, name=f"heartbeat {name}", daemon=True)
        self._heartbeat_thread.start()

    # --- zenoh's threads: store and return -----------------------------------------------
    def _on_alive(self, sample: zenoh.Sample) -> None:
        with self._lock:
            if sample.kind == zenoh.SampleKind.PUT:
                self._alive = True
            else:
                self._alive, self._token_gone = False, True

    # --- our own threads ---------------------------------------------------------------------
    def _heartbeat_loop(self) -> None:
        seq = 0
        next_at = time.monotonic()
        while not self._closed.is_set():
            self._check_presence()
            if self.lost is None:
                seq += 1
                try:
                    self._heartbeat_pub.put(m.encode(m.Heartbeat(version=m.VERSION, executive=self.executive_id, seq=seq,
                                                                 period_ms=self.heartbeat_period * 1000)))
                except zenoh.ZError:  # the session was closed under us: nothing left to keep alive
                    return
                self.heartbeats += 1
            next_at += self.heartbeat_period
            self._closed.wait(max(next_at - time.monotonic(), 0.0))

    # --- presence ----------------------------------------------------------------------------
    def wait_ready(self, timeout: float = 10.0) -> None:
        """Block until the robot's token and a fresh state are here and the robot takes our
        heartbeat (``executive_ok``); RobotLost after ``timeout``."""
        t_end = time.monotonic() + timeout
        while time.monotonic() < t_end:
            self._take_newest()
            with self._lock:
                alive = self._alive
            st = self._state
            if alive and st is not None and time.monotonic() - self._state_at <= self.stale_after and st.executive_ok:
                return
            time.sleep(0.01)
        seen = ("no liveliness token" if not self._alive else "no state" if self._state is None
                else f"it does not take our heartbeat: {self._state.refusal}")
        raise RobotLost(f"robot lost: robot {self.name!r} not found within {timeout:.1f} s ({seen} on {self.keys.prefix}/...)")

    def _take_newest(self) -> None:
        new = self._latest.take_new()
        if new is None:
            return
        payload, at = new
        try:
            self._state, self._state_at = m.decode(m.State, payload), at
        except m.MessageError as e:
            self.bad_messages.append(str(e))
            del self.bad_messages[:-20]

    def _check_presence(self) -> None:
        """Latch ``lost`` when the token went or the newest state is too old."""
        if self.lost is not None:
            return
        self._take_newest()
        with self._lock:
            gone = self._token_gone
        now = time.monotonic()
        why = None
        if gone:
            why = f"robot lost: the liveliness token of robot {self.name!r} went"
        elif self._state is not None and now - self._state_at > self.stale_after and not self._late_state_arrives():
            why = f"robot lost: no state from robot {self.name!r} for {(now - self._state_at) * 1000:.0f} ms (limit {self.stale_after * 1000:.0f} ms)"
        if why is not None:
            with self._lock:
                if self.lost is None:
                    self.lost, self.lost_at, self.lost_at_wall = why, now, time.time()

    def _late_state_arrives(self) -> bool:
        """Whether a state turns up within a few ms after all: if this process itself was not
        scheduled for a while, states wait in zenoh's queue and that is no lost robot."""
        if not self._latest.wait_new(LATE_GRACE):
            return False
        self._take_newest()
        return time.monotonic() - self._state_at <= self.stale_after

    def _state_now(self) -> m.State:
        self._check_presence()
        if self._state is None:
            raise RobotLost(f"robot lost: no state from robot {self.name!r} yet (call wait_ready first)")
        return self._state

    @property
    def state(self) -> m.State | None:
        """The newest state message (None before the first)."""
        self._take_newest()
        return self._state

    @property
    def max_state_gap(self) -> float:
        """The longest time (s) between two state messages so far."""
        return self._latest.max_gap

    @property
    def state_age(self) -> float:
        """Seconds since the newest state arrived."""
        self._take_newest()
        return time.monotonic() - self._state_at

    # --- Robot interface ---------------------------------------------------------------------
    def joint_positions(self) -> np.ndarray:
        return np.array(self._state_now().q)

    def joint_velocities(self) -> np.ndarray:
        return np.array(self._state_now().dq)

    def gripper_width(self) -> float:
        return float(self._state_now().gripper_width)

    def status(self) -> RobotStatus:
        st = self._state_now()
        arm, arm_id, arm_msg = status_of(st.arm, self._ids_on_wire.get(st.arm.command, NO_COMMAND), self._arm_command, self.lost)
        grip, grip_id, grip_msg = status_of(st.gripper, self._ids_on_wire.get(st.gripper.command, NO_COMMAND), self._gripper_command, self.lost)
        message = arm_msg if arm is Action.FAILED else grip_msg if grip is Action.FAILED else ""
        error = st.arm.tracking_error if arm_id != NO_COMMAND else 0.0
        return RobotStatus(arm, grip, message, error, arm_id, grip_id)

    def execute(self, trajectory: JointTrajectory) -> CommandId:
        self._servo_wire = ""  # a trajectory takes over from a servo stream (the robot ends it)
        command, wire = self._new_command()
        n = len(trajectory.t)
        count = max(1, -(-n // CHUNK_SAMPLES))
        t, q, dq, ddq = trajectory.t, trajectory.q, trajectory.dq, trajectory.ddq
        for i in range(count):
            s = slice(i * CHUNK_SAMPLES, min((i + 1) * CHUNK_SAMPLES, n))
            chunk = m.TrajectoryChunk(version=m.VERSION, command=wire, name=trajectory.name[:128], index=i, count=count,
                                      t=t[s].tolist(), q=q[s].tolist(), dq=dq[s].tolist(), ddq=ddq[s].tolist())
            self._request("execute", chunk)
        self._arm_command = command
        return command

    def gripper_move(self, width: float, speed: float = PANDA.gripper_speed) -> CommandId:
        command, wire = self._new_command()
        self._request("gripper_move", m.GripperMove(version=m.VERSION, command=wire, width=float(width), speed=float(speed)))
        self._gripper_command = command
        return command

    def gripper_grasp(self, width: float, force: float, epsilon: float = 0.01) -> CommandId:
        command, wire = self._new_command()
        self._request("gripper_grasp", m.GripperGrasp(version=m.VERSION, command=wire, width=float(width),
                                                      force=float(force), epsilon=float(epsilon)))
        self._gripper_command = command
        return command

    def stop(self) -> None:
        """Ask the robot to brake to rest; a lost robot is sent nothing (its own watchdog stops it)."""
        self._check_presence()
        if self.lost is not None:
            return
        try:
            self._request("stop", m.Stop(version=m.VERSION, command=self._new_command()[1]))
        except RobotError:
            pass  # stop is best effort: a robot that does not answer is lost and brakes on its own

    def servo(self, T_world_tcp: np.ndarray) -> CommandId:
        """Send one TCP target of a teleoperation stream (the robot's own servo follows it).

        The first target starts a new arm command, the stream's; it lasts until :meth:`servo_end`
        or until targets stop coming (the robot then holds). Nothing is sent to a lost robot."""
        self._check_presence()
        if self.lost is not None:
            raise RobotLost(f"servo not sent: {self.lost}")
        if not self._servo_wire:
            self._arm_command, self._servo_wire = self._new_command()
        self._servo_seq += 1
        self._servo_pub.put(m.encode(m.ServoTarget(version=m.VERSION, command=self._servo_wire, seq=self._servo_seq,
                                                   T=np.asarray(T_world_tcp, float).ravel().tolist())))
        return self._arm_command

    def servo_end(self, T_world_tcp: np.ndarray) -> None:
        """End the servo stream: the robot holds where it is (its arm command succeeds)."""
        if not self._servo_wire or self.lost is not None:
            self._servo_wire = ""
            return
        self._servo_seq += 1
        self._servo_pub.put(m.encode(m.ServoTarget(version=m.VERSION, command=self._servo_wire, seq=self._servo_seq,
                                                   T=np.asarray(T_world_tcp, float).ravel().tolist(), end=True)))
        self._servo_wire = ""

    def ping(self) -> float:
        """One request round trip (s), through the robot's control loop."""
        wire = self._new_command()[1]
        t0 = time.perf_counter()
        self._request("ping", m.Ping(version=m.VERSION, command=wire, sent_ns=time.time_ns()))
        return time.perf_counter() - t0

    # --- requests ------------------------------------------------------------------------------
    def _new_command(self) -> tuple[CommandId, str]:
        """A fresh command id, and how it is spelled on the wire (unique across executives)."""
        command = next(self._ids)
        wire = f"{self.executive_id}-{command}"
        self._ids_on_wire[wire] = command
        return command, wire

    def _request(self, kind: str, request: m.Message) -> m.Reply:
        """Send one request and wait for its reply; refused or unanswered raises RobotError."""
        self._check_presence()
        if self.lost is not None:
            raise RobotLost(f"{kind} not sent: {self.lost}")
        self.sent.append(Sent(time.monotonic(), kind, request.command))
        reply = None
        for r in self._queriers[kind].get(payload=m.encode(request)):
            if r.ok is None:
                continue
            try:
                got = m.decode(m.Reply, r.ok.payload.to_bytes())
            except m.MessageError as e:
                self.bad_messages.append(str(e))
                continue
            if got.command in (request.command, ""):  # "" : the robot could not read the request
                reply = got
                break  # the robot's one answer: no need to wait for the end of the query
        if reply is None:
            with self._lock:
                if self.lost is None:
                    self.lost = f"robot lost: no reply to {kind} from robot {self.name!r} within {self.request_timeout:.1f} s"
                    self.lost_at, self.lost_at_wall = time.monotonic(), time.time()
            raise RobotLost(f"{kind}: {self.lost}")
        if not reply.accepted:
            raise RobotError(reply.reason)
        return reply

    def close(self) -> None:
        """Stop the heartbeat and undeclare everything (the session stays open)."""
        self._closed.set()
        self._heartbeat_thread.join(timeout=1.0)
        for e in (self._sub, self._alive_sub, self._heartbeat_pub, self._servo_pub, *self._queriers.values()):
            try:
                e.undeclare()
            except Exception:  # already gone with a closed session
                pass


def status_of(reported: m.CommandStatus, reported_id: CommandId, mine: CommandId, lost: str | None) -> tuple[Action, CommandId, str]:
    """One channel's (state, command id, message) as the Robot interface reports it.

    ``reported_id`` is the command the robot's status names, as our id (NO_COMMAND: none of ours,
    e.g. an earlier executive's); the step nodes count a state only for the id they were given,
    so a status about another command never completes theirs. A lost robot fails ``mine``, the
    command in flight, unless the robot last said it had ended.
    """
    ended = reported_id == mine and reported.phase in ("succeeded", "failed")
    if lost is not None and mine != NO_COMMAND and not ended:
        return Action.FAILED, mine, lost
    if reported_id == NO_COMMAND:
        return Action.IDLE, NO_COMMAND, ""
    return Action(reported.phase), reported_id, reported.message
