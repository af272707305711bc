"""The scripted teacher over zenoh (``handloop teach --robot NAME --publish``): it publishes its hand.

In-process, the scripted teacher (:mod:`handloop.sim.teacher`) drives the sim's joints itself.
Here the same teacher, with the same script, style and seed, is a remote teleoperator, as a
person with a VR controller is: it publishes where its hand is (``teleop/target``, every
``1000 / rate_hz`` ms of its hand's 1 kHz motion) and its button presses (``teleop/button``),
and watches the robot it teaches through the robot's own streams (``state``; ``sim/truth`` for
the lids, as a person sees them). The executive (``handloop teach --robot NAME --record`` or
``handloop serve``) alone commands the robot: it forwards the hand to the robot's servo and
the buttons to the gripper, records the robot, learns and stores (docs/teach-in.md).

What the teacher needs of the robot is behind :class:`WatchedRobot`, which stands where the
in-process teacher has its :class:`~handloop.sim.robot.SimRobot`: the time (the robot's clock:
the hand moves in robot time, so a sim that runs slower than the wall clock is still taught
at its own pace), the measured joints and gripper, the gripper's progress after a button
press, and the lid angles.
"""

from __future__ import annotations

import time
from typing import Callable

import numpy as np
import zenoh

from handloop.executive import geometry as g
from handloop.executive.bridge import messages as m
from handloop.executive.bridge.keys import Keys
from handloop.executive.bridge.latest import Latest
from handloop.executive.bridge.truth import ZenohTruth
from handloop.executive.robot import Action, RobotStatus
from handloop.executive.scene import Scene
from handloop.sim.builder import build_model
from handloop.sim.configurations import scene_for
from handloop.sim.styles import SCRIPTED, Style
from handloop.sim.styles import style as named_style
from handloop.sim.teacher import Choices, Person, TeachError, Teacher, script
from handloop.sim.teleop import DifferentialIK, Teleop, Tremor

RATE_HZ = 250.0  # hand targets per second (the stream needs >= 100)
LEAD = 0.02  # s the teacher's hand may run ahead of the robot's clock
ROBOT_SILENT = 5.0  # s without a state before the teacher gives up
SCENE_TOLERANCE = 0.01  # m: the containers the teacher sees must stand where its scene says


class WatchedRobot:
    """Robot ``robot`` as the remote teacher sees it, and the buttons it presses (see the module docstring)."""

    def __init__(self, session: zenoh.Session, robot: str, scene: Scene) -> None:
        self.keys = Keys(robot)
        self.scene = scene
        self.model = build_model(scene)  # for the teacher's own estimate of how the arm will move
        self._fk = DifferentialIK(self.model)
        self._states, self._status = Latest(), Latest()
        self.truth = ZenohTruth(session, robot)
        self._state: m.State | None = None
        self._t = 0.0  # the teacher's clock (robot time)
        self._seq = 0
        self._press_from: str | None = None  # the gripper command before the latest press (None: no press pending)
        self._arm_from = ""
        self._next_look = 0.0  # monotonic time of the next look at the executive's status
        self._entities = [
            session.declare_subscriber(self.keys.state, self._states.put),
            session.declare_subscriber(self.keys.teleop("status"), self._status.put),
        ]
        self._targets = session.declare_publisher(self.keys.teleop("target"), express=True)
        self._buttons = session.declare_publisher(self.keys.teleop("button"), congestion_control=zenoh.CongestionControl.BLOCK)

    # --- what the teacher sees --------------------------------------------------------------
    def state(self) -> m.State:
        new = self._states.take_new()
        if new is not None:
            try:
                self._state = m.decode(m.State, new[0])
            except m.MessageError:
                pass  # a garbled state is no sight of the robot: keep the last good one
        if self._state is None:
            raise TeachError(f"no state from robot {self.keys.robot!r}")
        return self._state

    def teach_in_status(self) -> m.TeleopStatus | None:
        new = self._status.take_new()
        if new is None:
            return None
        try:
            return m.decode(m.TeleopStatus, new[0])
        except m.MessageError:
            return None

    def wait_recording(self, timeout: float) -> None:
        """Until the robot streams its state and the executive says it records."""
        t_end = time.monotonic() + timeout
        while time.monotonic() < t_end:
            st = self.teach_in_status()
            if st is not None and st.phase == "recording" and self._states.wait_new(0.1):
                self._t = self.state().stamp
                self._arm_from = self.state().arm.command
                return
            time.sleep(0.01)
        raise TeachError(f"no executive records a teach-in of robot {self.keys.robot!r} within {timeout:.0f} s "
                         f"(start 'handloop teach --robot {self.keys.robot} --record' or a teach-in of 'handloop serve')")

    def _check_executive(self) -> None:
        """A teach-in the executive ended (it refused a target, lost the robot) ends the teacher's too."""
        now = time.monotonic()
        if now < self._next_look:
            return
        self._next_look = now + 0.1
        st = self.teach_in_status()
        if st is not None and st.phase == "failed":
            raise TeachError(f"the executive ended the teach-in: {st.message}")

    def check_scene(self) -> None:
        """The containers stand where the teacher's scene has them (else it would reach into thin air)."""
        truth = self.truth.wait(ROBOT_SILENT)
        for c in self.scene.containers:
            if c.id in truth.containers:
                off = float(np.linalg.norm(np.array(truth.containers[c.id]).reshape(4, 4)[:3, 3] - c.T_world[:3, 3]))
                if off > SCENE_TOLERANCE:
                    raise TeachError(f"{c.id} stands {off * 1000:.0f} mm from where the teacher's scene has it: "
                                     "teach the configuration the robot serves (--config)")

    @property
    def time(self) -> float:
        return self._t

    def now(self) -> float:
        return self._t

    def sleep_until(self, t: float) -> None:
        """The hand's clock advances to ``t``; it waits while it is more than LEAD ahead of the robot."""
        self._t = max(self._t, t)
        self._check_executive()
        t_end = time.monotonic() + ROBOT_SILENT
        while self.state().stamp < self._t - LEAD:
            if time.monotonic() > t_end:
                raise TeachError(f"robot {self.keys.robot!r} sent no state for {ROBOT_SILENT:.0f} s")
            self._states.wait_new(0.01)

    def joint_positions(self) -> np.ndarray:
        return np.array(self.state().q)

    def gripper_width(self) -> float:
        return float(self.state().gripper_width)

    def tcp_pose(self) -> np.ndarray:
        return self._fk.fk(self.joint_positions())

    def lid_angles(self) -> dict[str, float]:
        t = self.truth.newest()
        return {} if t is None else dict(t.lid_angles)

    def status(self) -> RobotStatus:
        """The arm's and gripper's progress as the teacher sees it: a gripper button counts as
        running until the robot reports a new gripper command; the arm only from the teach-in on."""
        st = self.state()
        if self._press_from is not None and st.gripper.command != self._press_from:
            self._press_from = None
        gripper = Action.RUNNING if self._press_from is not None else Action(st.gripper.phase)
        arm = Action(st.arm.phase) if st.arm.command != self._arm_from else Action.IDLE
        message = st.arm.message if arm is Action.FAILED else st.gripper.message
        return RobotStatus(arm, gripper, message)

    # --- what the teacher does --------------------------------------------------------------
    def publish_hand(self, p: np.ndarray, quat: np.ndarray) -> None:
        self._seq += 1
        T = g.pose_to_transform(p, quat)
        self._targets.put(m.encode(m.TeleopTarget(version=m.VERSION, seq=self._seq, t=self._t, T=T.ravel().tolist())))

    def press(self, button: m.TeleopButton, **fields) -> None:
        self._seq += 1
        self._buttons.put(m.encode(m.TeleopEvent(version=m.VERSION, seq=self._seq, t=self._t, button=button, **fields)))

    def gripper_grasp(self, width: float, force: float, epsilon: float = 0.01) -> None:
        self._press_from = self.state().gripper.command
        self.press("grasp", width=float(width), force=float(force))

    def gripper_move(self, width: float, speed: float = 0.1) -> None:
        self._press_from = self.state().gripper.command
        self.press("release", width=float(width))

    def close(self) -> None:
        for e in (*self._entities, self._targets, self._buttons):
            try:
                e.undeclare()
            except Exception:  # already gone with a closed session
                pass
        self.truth.close()


class PublishingTeleop(Teleop):
    """The teacher's hand as a VR controller: published, not turned into joint targets here.

    The teacher still runs the IK on its own copy of the arm (``q_cmd``), only to judge how long
    a reach will take; whether the robot keeps up it judges from the robot's measured joints.
    """

    def __init__(self, robot: WatchedRobot, ik: DifferentialIK, tremor: Tremor, every: int) -> None:
        super().__init__(robot, robot, ik, tremor)
        self.watched = robot
        self.every = every
        self._n = 0

    def command(self, p: np.ndarray, quat: np.ndarray) -> None:
        self.q_cmd = self.ik.step(self.q_cmd, p, quat)
        self._n += 1
        if self._n % self.every == 0:
            self.watched.publish_hand(p, quat)

    def lag(self) -> tuple[float, float]:
        q = self.watched.joint_positions()
        self.q_cmd = q  # what the teacher sees re-anchors its estimate
        e = self.ik.error(q, self.p, self.quat)
        return float(np.linalg.norm(e[:3])), float(np.linalg.norm(e[3:]))


class _Marks:
    """Stands for the in-process recorder: the mark button goes out on the stream (if the style presses it)."""

    def __init__(self, robot: WatchedRobot, press: bool) -> None:
        self.robot, self.press = robot, press
        self.gripper_command = 0.0
        self.marks: list[tuple[float, str]] = []

    def mark(self, step: str) -> None:
        self.marks.append((self.robot.time, step))
        if self.press:
            self.robot.press("mark", step=step)

    def event(self, t: float, kind: str, width: float, force: float = 0.0) -> None:
        """The executive records the gripper's events from the robot: nothing to write down here."""

    def grasping(self, what: str) -> None:
        """The executive sees where the object stood at the grasp: nothing to write down here."""


class RemoteTeacher(Teacher):
    """The scripted teacher acting through :class:`WatchedRobot` instead of an in-process sim."""

    def __init__(self, robot: WatchedRobot, person: Person, progress: Callable[[str], None] | None = None,
                 seed: int = 0, rate_hz: float = RATE_HZ) -> None:
        super().__init__(robot, person, progress, seed)  # type: ignore[arg-type]  # WatchedRobot stands for SimRobot
        self.clock = robot
        self.recorder = _Marks(robot, self.style.marks)  # type: ignore[assignment]
        self.teleop = PublishingTeleop(robot, self.ik, person.tremor, max(1, int(round(1000.0 / rate_hz))))

    def lid_angle(self, container: str) -> float:
        angles = self.sim.lid_angles()
        if container not in angles:
            raise TeachError(f"no lid angle of {container} from the robot's sim/truth stream")
        return angles[container]


def teach_remote(session: zenoh.Session, robot: str, task: str, config: int = 1, seed: int = 0,
                 style: Style | str = SCRIPTED, progress: Callable[[str], None] | None = None,
                 rate_hz: float = RATE_HZ, wait: float = 60.0, outcome_timeout: float = 300.0) -> m.TeleopStatus:
    """Teach ``task`` to robot ``robot`` over zenoh; the executive's last word on the teach-in.

    Waits up to ``wait`` s for an executive that records, performs the script, presses done
    and waits up to ``outcome_timeout`` s for ``stored`` or ``failed``. A teacher that cannot go
    on presses abort and raises :class:`TeachError`.
    """
    if not 100.0 <= rate_hz <= 1000.0:
        raise ValueError(f"--rate must be 100-1000 Hz, got {rate_hz:g}")
    st = style if isinstance(style, Style) else named_style(style, seed)
    scene = scene_for(task, config)
    watched = WatchedRobot(session, robot, scene)
    try:
        watched.wait_recording(wait)
        watched.check_scene()
        teacher = RemoteTeacher(watched, Person(np.random.default_rng(seed), st), progress, seed, rate_hz)
        try:
            teacher.perform(script(task, scene, teacher.teleop.target.copy(), teacher.lid_angle, Choices.draw(st, seed)))
        except TeachError as e:
            watched.press("abort", message=str(e)[:2000])
            raise
        watched.press("done")
        t_end = time.monotonic() + outcome_timeout
        while time.monotonic() < t_end:
            status = watched.teach_in_status()
            if status is not None and status.phase in ("stored", "failed"):
                return status
            time.sleep(0.05)
        raise TeachError(f"the executive did not say within {outcome_timeout:.0f} s whether it stored the teach-in")
    finally:
        watched.close()
