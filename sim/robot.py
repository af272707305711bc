"""The simulated Panda behind the executive's robot interface, and the clock that steps physics.

:class:`SimRobot` implements :class:`executive.robot.Robot` on a MuJoCo model built by
``sim.builder``. Every physics step (1 kHz) it closes a computed-torque loop on the seven arm
joints around the current reference, which is one of:

- a running :class:`JointTrajectory` (interpolated at sim time),
- a stop after :meth:`SimRobot.stop` or a tracking failure (the motion layer's jerk-limited
  ``stop_trajectory``),
- streamed joint targets from teleoperation (:meth:`SimRobot.set_joint_targets`),
- holding the last position.

The gripper is a force-limited position loop on the finger-width tendon with Franka semantics:
``gripper_move`` goes to a width, ``gripper_grasp`` closes until the fingers stop and succeeds if
they stop within ``epsilon`` of the expected width, then keeps squeezing with ``force`` newtons
per finger. A grasped block is held by contact friction only.

:class:`SimClock` is the lock-step clock: ``sleep_until(t)`` runs physics steps until sim time
``t``. Contacts of the robot and the blocks are scanned after every physics step and kept as
episodes (:class:`ContactEvent`), so a collision lasting a few milliseconds between two ticks of
the tree is still reported by :meth:`SimRobot.take_contacts`.

Everything done at every physics step is Python between ``mj_step1`` and ``mj_step2`` (and the
contact scan after it), so it is kept to a few in-place numpy operations on views of MuJoCo's
arrays: a trajectory is interpolated at the physics steps' times once, when it is executed, and
the step reads one row of it.
"""

from __future__ import annotations

import enum
import itertools
from dataclasses import dataclass
from typing import Iterable

import mujoco
import numpy as np

from handloop.executive.motion.timing import TimingError, stop_trajectory
from handloop.executive.robot import NO_COMMAND, Action, CommandId, JointTrajectory, RobotError, RobotStatus
from handloop.executive.robot_model import PANDA
from handloop.executive.scene import Scene
from handloop.sim import panda
from handloop.sim.builder import ModelIndex, build_model
from handloop.sim.observe import Contact, ContactScanner, pose_of

OMEGA = 2 * np.pi * 10.0  # rad/s: bandwidth of the joint loop (about 10 Hz)
KP = OMEGA**2
KD = 2.0 * OMEGA  # critically damped
TRACKING_LIMIT = 0.05  # rad: a larger joint error fails the running trajectory
SETTLE_TOLERANCE = 1e-3  # rad: a trajectory is done once its end is held this closely
SETTLE_TIMEOUT = 0.5  # s after the end of a trajectory
START_TOLERANCE = 0.02  # rad: a trajectory must start this close to the measured joints
VELOCITY_LIMITS = PANDA.dq_max  # rad/s, the Panda's published joint velocity limits
BRAKE_ACCELERATION = np.array([7.5, 3.75, 5.0, 6.25, 7.5, 10.0, 10.0])  # rad/s^2, half the Panda's (fallback stop)
GRIPPER_KP = 4000.0  # N/m of width error
GRIPPER_MOVE_FORCE = panda.MAX_GRIPPER_FORCE
GRIPPER_GRASP_SPEED = PANDA.gripper_speed  # m/s of width: a grasp closes at the hand's top speed
GRIPPER_STALL_SPEED = 0.003  # m/s: fingers this slow have stopped
GRIPPER_STALL_STEPS = 40  # physics steps (40 ms) of stillness that end a gripper command
STREAM_VELOCITY_FILTER = 0.2  # weight of the newest finite-difference velocity of streamed targets
CONTACT_MERGE_GAP = 0.005  # s: a contact that returns within this gap continues its episode


@dataclass
class ContactEvent:
    """One episode of a contact pair: from ``t_start`` to ``t_end`` (s), with its peak force (N).

    ``a`` is the moving side (a robot body, else a block), ``b`` what it touched.
    """

    a: str
    b: str
    force: float
    t_start: float
    t_end: float


class ContactLog:
    """Contact episodes of the whole run, updated every physics step."""

    def __init__(self) -> None:
        self.events: list[ContactEvent] = []
        self._last: dict[tuple[str, str], ContactEvent] = {}
        self._touched: dict[int, ContactEvent] = {}  # by id: two episodes of a pair are two entries

    def update(self, t: float, contacts: Iterable[Contact]) -> None:
        """Take in the contacts of the physics step at time ``t``."""
        self.update_pairs(t, {(c.a, c.b): c.force for c in contacts})

    def update_pairs(self, t: float, forces: dict[tuple[str, str], float]) -> None:
        """Like :meth:`update`, with the step's contacts as (a, b) -> force (what the sim scans)."""
        last, touched = self._last, self._touched
        for key, force in forces.items():
            ev = last.get(key)
            if ev is not None and t - ev.t_end <= CONTACT_MERGE_GAP:
                ev.t_end = t
                if force > ev.force:
                    ev.force = force
            else:
                ev = ContactEvent(key[0], key[1], force, t, t)
                self.events.append(ev)
                last[key] = ev
            touched[id(ev)] = ev

    def take(self) -> list[ContactEvent]:
        """Episodes seen since the previous call (still running ones included)."""
        out = list(self._touched.values())
        self._touched = {}
        return out

    def clear(self) -> None:
        self.events.clear()
        self._last.clear()
        self._touched.clear()


class _Mode(enum.Enum):
    HOLD = "hold"
    TRAJECTORY = "trajectory"
    BRAKE = "brake"
    STREAM = "stream"


# The modes and the running action under plain module names: the physics step compares with
# them at every step, and looking up an Enum member costs more than the comparison itself.
_TRAJECTORY, _HOLD, _BRAKE, _STREAM = _Mode.TRAJECTORY, _Mode.HOLD, _Mode.BRAKE, _Mode.STREAM
_RUNNING = Action.RUNNING

_ZERO7 = np.zeros(7)
_ZERO7.flags.writeable = False


class _Samples:
    """A trajectory's q, dq, ddq, interpolated linearly at a time from its start.

    The robot reads its reference at every physics step, at ``k * dt`` from the trajectory's
    start (it starts at a step), so the interpolation at those times is done for the whole
    trajectory at once, here; a time off that grid (none in a lock-step run) is interpolated
    from the trajectory's own samples when asked for.
    """

    def __init__(self, traj: JointTrajectory, dt: float) -> None:
        self.t = traj.t
        self.x = np.hstack([traj.q, traj.dq, traj.ddq])
        self.end = (traj.q[-1].copy(), _ZERO7, _ZERO7)
        self.duration = traj.duration
        self.rate = 1.0 / dt
        self.i = 0
        x = self.x[:1] if len(self.t) < 2 else self._between(np.arange(int(np.floor(self.duration * self.rate + 1e-6)) + 1) * dt)
        # Rows of separate contiguous arrays: one index per step and joint vector.
        self.q, self.dq, self.ddq = (np.ascontiguousarray(x[:, j : j + 7]) for j in (0, 7, 14))
        self.steps = len(self.q)

    def _between(self, t: np.ndarray) -> np.ndarray:
        ts = self.t
        i = np.clip(np.searchsorted(ts, t, side="right") - 1, 0, len(ts) - 2)
        a = (t - ts[i]) / (ts[i + 1] - ts[i])
        return self.x[i] + a[:, None] * (self.x[i + 1] - self.x[i])

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if t >= self.duration:
            return self.end
        u = t * self.rate
        k = int(u + 0.5)
        if abs(u - k) < 1e-6 and k < self.steps:
            return self.q[k], self.dq[k], self.ddq[k]
        x = self._between(np.array([t]))[0]
        return x[:7], x[7:14], x[14:]


class _CubicBrake:
    """Fallback stop from (q0, dq0) when the planner cannot stop from this state (e.g. after a
    collision threw the arm past its velocity limits): velocity falls as a cubic to zero."""

    def __init__(self, q0: np.ndarray, dq0: np.ndarray) -> None:
        self.q0, self.dq0 = q0.copy(), dq0.copy()
        # Peak deceleration of the cubic is 1.5 dq0 / T.
        self.duration = max(0.05, float(np.max(1.5 * np.abs(dq0) / BRAKE_ACCELERATION)))
        self.end = (self.q0 + self.dq0 * self.duration * 0.5, _ZERO7, _ZERO7)

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if t >= self.duration:
            return self.end
        s = t / self.duration
        q = self.q0 + self.dq0 * self.duration * (s - s**3 + 0.5 * s**4)
        dq = self.dq0 * (1 - 3 * s**2 + 2 * s**3)
        ddq = self.dq0 * (-6 * s + 6 * s**2) / self.duration
        return q, dq, ddq


def _brake_from(q: np.ndarray, dq: np.ndarray, ddq: np.ndarray, dt: float) -> _Samples | _CubicBrake:
    """The motion layer's jerk-limited stop (ruckig) from the current state, else the cubic one."""
    try:
        return _Samples(stop_trajectory(q, dq, ddq), dt)
    except (TimingError, ValueError):
        return _CubicBrake(q, dq)


class SimRobot:
    """The Panda in MuJoCo, commanded like the real one (see the module docstring)."""

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, scene: Scene | None = None, tracking_limit: float = TRACKING_LIMIT) -> None:
        self.model, self.data, self.scene = model, data, scene
        self.index = ix = ModelIndex(model)
        self.tracking_limit = tracking_limit
        self.contact_log = ContactLog()
        self._scanner = ContactScanner(ix)
        self._contacts: dict[tuple[str, str], float] = {}
        self._dt = float(model.opt.timestep)
        if not all(isinstance(a, slice) for a in (ix.arm_qpos, ix.arm_dof, ix.arm_act)):
            raise ValueError("SimRobot: the arm's joint and actuator addresses must be consecutive")
        # Views into MuJoCo's arrays (they never move) and work vectors: the control loop
        # works in place on them.
        self._q, self._dq = data.qpos[ix.arm_qpos], data.qvel[ix.arm_dof]
        self._bias, self._ctrl = data.qfrc_bias[ix.arm_dof], data.ctrl[ix.arm_act]
        self._acc = np.zeros(model.nv)
        self._tau = np.zeros(model.nv)
        self._acc_arm, self._tau_arm = self._acc[ix.arm_dof], self._tau[ix.arm_dof]
        self._e, self._kp_e = np.zeros(7), np.zeros(7)
        fq, fv = (int(a) for a in ix.finger_qpos), (int(a) for a in ix.finger_dof)
        (f0, f1), (v0, v1) = fq, fv
        if f1 != f0 + 1 or v1 != v0 + 1:
            raise ValueError("SimRobot: the two finger joints' addresses must be consecutive")
        self._fingers = f0, v0
        self._gripper_act = int(ix.gripper_act)
        self._kin_time = self._com_time = -1.0
        self._container_poses: dict[str, np.ndarray] | None = None
        self._command_ids = itertools.count(1)  # never reset: an id names one command for good
        self._reset_commands()

    @classmethod
    def from_scene(cls, scene: Scene, q: np.ndarray = panda.HOME, width: float = panda.MAX_WIDTH, settle: float = 0.1) -> "SimRobot":
        """Build the scene, put the robot at ``q`` with the fingers at ``width``, let blocks settle.

        Settling lets blocks and lids sink into their rest contacts; the clock restarts at 0.
        """
        model = build_model(scene)
        sim = cls(model, mujoco.MjData(model), scene)
        sim.reset(q, width, settle)
        return sim

    # --- state -------------------------------------------------------------------------
    def reset(self, q: np.ndarray = panda.HOME, width: float = panda.MAX_WIDTH, settle: float = 0.0) -> None:
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        d.qpos[self.index.arm_qpos] = q
        d.qpos[self.index.finger_qpos] = width / 2
        mujoco.mj_forward(m, d)
        self._reset_commands()
        self._gripper_goal = self._w_ref = width
        for _ in range(int(round(settle / m.opt.timestep))):
            self.step()
        d.time = 0.0
        self.contact_log.clear()
        self._contacts = {}
        self._kin_time = self._com_time = -1.0

    def _reset_commands(self) -> None:
        d = self.data
        self._mode = _Mode.HOLD
        self._q_hold = d.qpos[self.index.arm_qpos].copy()
        self._traj: JointTrajectory | None = None
        self._traj_t0 = 0.0
        self._samples: _Samples | None = None
        self._brake: _Samples | _CubicBrake | None = None
        self._brake_t0 = 0.0
        self._stream_q = self._q_hold.copy()
        self._stream_dq = np.zeros(7)
        self._stream_t = -1.0
        self._arm = Action.IDLE
        self._arm_command = self._gripper_command = NO_COMMAND
        self._message = ""
        self._max_error = 0.0
        self._error = 0.0
        self._gripper = Action.IDLE
        self._gripper_mode = "move"
        self._gripper_goal = self._w_ref = self.gripper_width()
        self._gripper_speed = GRIPPER_GRASP_SPEED
        self._gripper_force = GRIPPER_MOVE_FORCE
        self._grasp_width = 0.0
        self._grasp_epsilon = 0.0
        self._still_steps = 0

    @property
    def time(self) -> float:
        return float(self.data.time)

    def joint_positions(self) -> np.ndarray:
        return self.data.qpos[self.index.arm_qpos].copy()

    def joint_velocities(self) -> np.ndarray:
        return self.data.qvel[self.index.arm_dof].copy()

    def gripper_width(self) -> float:
        return float(self.data.qpos[self.index.finger_qpos].sum())

    def status(self) -> RobotStatus:
        return RobotStatus(self._arm, self._gripper, self._message, self._max_error,
                           self._arm_command, self._gripper_command)

    @property
    def tracking_error(self) -> float:
        """The current max joint error (rad) between reference and measured joints."""
        return self._error

    def _sync_kinematics(self, jacobian: bool = False) -> None:
        """Poses (and with ``jacobian`` the data Jacobians need) consistent with the current joints
        (physics leaves them a step old)."""
        t = self.data.time
        if self._kin_time != t:
            mujoco.mj_kinematics(self.model, self.data)
            self._kin_time = t
        if jacobian and self._com_time != t:
            mujoco.mj_comPos(self.model, self.data)
            self._com_time = t

    def tcp_pose(self) -> np.ndarray:
        """``T_world_tcp`` now (4x4)."""
        self._sync_kinematics()
        s = self.index.tcp_site
        return pose_of(self.data.site_xpos[s], self.data.site_xmat[s])

    def container_poses(self) -> dict[str, np.ndarray]:
        """``T_world`` of every container (a fresh copy each call: the caller may keep it).

        Containers are bodies fixed to the world (``ModelIndex.containers``): their poses are
        read once and kept.
        """
        if self._container_poses is None:
            self._sync_kinematics()
            d = self.data
            self._container_poses = {cid: pose_of(d.xpos[b], d.xmat[b]) for cid, b in self.index.containers.items()}
        return {cid: T.copy() for cid, T in self._container_poses.items()}

    def tcp_jacobian(self) -> np.ndarray:
        """The TCP's 6x7 Jacobian (linear rows first, world frame) over the arm joints."""
        self._sync_kinematics(jacobian=True)
        jp, jr = np.zeros((3, self.model.nv)), np.zeros((3, self.model.nv))
        mujoco.mj_jacSite(self.model, self.data, jp, jr, self.index.tcp_site)
        return np.vstack([jp, jr])[:, self.index.arm_dof]

    # --- arm commands --------------------------------------------------------------------
    def execute(self, trajectory: JointTrajectory) -> CommandId:
        q = self.joint_positions()
        lo, hi = self.index.arm_range[:, 0], self.index.arm_range[:, 1]
        name = trajectory.name or "trajectory"
        # A real driver refuses NaN: every comparison below is False for it, so it would pass them.
        for what, values in (("time", trajectory.t), ("position", trajectory.q), ("velocity", trajectory.dq),
                             ("acceleration", trajectory.ddq)):
            bad = np.argwhere(~np.isfinite(values))
            if len(bad):
                i = int(bad[0][0])
                where = f" of {panda.ARM_JOINTS[int(bad[0][1])]}" if values.ndim == 2 else ""
                raise RobotError(f"{name}: sample {i} has a non-finite {what}{where} ({values[tuple(bad[0])]}); refused")
        err = np.abs(trajectory.q[0] - q)
        if err.max() > START_TOLERANCE:
            j = int(np.argmax(err))
            raise RobotError(f"{name}: starts {err[j]:.3f} rad away from the robot at {panda.ARM_JOINTS[j]} (tolerance {START_TOLERANCE})")
        bad = np.argwhere((trajectory.q < lo - 1e-6) | (trajectory.q > hi + 1e-6))
        if len(bad):
            i, j = bad[0]
            raise RobotError(f"{name}: sample {i} puts {panda.ARM_JOINTS[j]} at {trajectory.q[i, j]:.4f} rad, outside [{lo[j]:.4f}, {hi[j]:.4f}]")
        fast = np.argwhere(np.abs(trajectory.dq) > VELOCITY_LIMITS * 1.001)
        if len(fast):
            i, j = fast[0]
            raise RobotError(f"{name}: sample {i} moves {panda.ARM_JOINTS[j]} at {trajectory.dq[i, j]:.3f} rad/s, above its limit {VELOCITY_LIMITS[j]}")
        self._traj, self._traj_t0, self._samples = trajectory, self.time, _Samples(trajectory, self._dt)
        self._mode = _Mode.TRAJECTORY
        self._arm, self._message, self._max_error = Action.RUNNING, "", 0.0
        self._arm_command = next(self._command_ids)
        return self._arm_command

    def stop(self) -> None:
        """Brake to rest along a smooth profile; a running trajectory fails with "stopped"."""
        if self._arm == Action.RUNNING:
            self._arm = Action.FAILED
            self._message = f"{self._traj.name if self._mode == _Mode.TRAJECTORY and self._traj else 'motion'}: stopped"
        self._start_brake()
        if self._gripper == Action.RUNNING and self._gripper_mode == "move":
            self._gripper_goal = self._w_ref = self.gripper_width()
            self._gripper = Action.FAILED

    def _start_brake(self) -> None:
        t = self.time
        ddq = self._reference(t)[2] if self._mode is _Mode.TRAJECTORY else _ZERO7
        self._brake = _brake_from(self.joint_positions(), self.joint_velocities(), ddq, self._dt)
        self._brake_t0 = t
        self._mode = _Mode.BRAKE

    def set_joint_targets(self, q: np.ndarray, dq: np.ndarray | None = None) -> None:
        """Teleoperation: stream a joint target (rad), typically every physics step.

        Without ``dq`` the target velocity is estimated from successive targets. A tracking error
        above the limit fails the arm and brakes, as for trajectories.
        """
        q = np.asarray(q, float)
        t = self.time
        if dq is None:
            if self._mode == _Mode.STREAM and t > self._stream_t:
                fd = (q - self._stream_q) / (t - self._stream_t)
                dq = (1 - STREAM_VELOCITY_FILTER) * self._stream_dq + STREAM_VELOCITY_FILTER * fd
            else:
                dq = np.zeros(7)
        if self._mode != _Mode.STREAM:  # streaming is one arm command, from its first target to hold()
            self._arm, self._message, self._max_error = Action.RUNNING, "", 0.0
            self._arm_command = next(self._command_ids)
        self._stream_q, self._stream_dq, self._stream_t = q.copy(), np.asarray(dq, float).copy(), t
        self._mode = _Mode.STREAM

    def hold(self) -> None:
        """End streaming (or anything else) and hold the current reference position."""
        q, _, _ = self._reference(self.time)
        self._q_hold = q.copy()
        self._mode = _Mode.HOLD
        if self._arm == Action.RUNNING:
            self._arm = Action.SUCCEEDED

    # --- gripper commands ----------------------------------------------------------------
    def gripper_move(self, width: float, speed: float = PANDA.gripper_speed) -> CommandId:
        self._gripper_mode = "move"
        self._gripper_goal = float(np.clip(width, 0.0, panda.MAX_WIDTH))
        self._gripper_speed = max(float(speed), 1e-3)
        self._gripper_force = GRIPPER_MOVE_FORCE
        self._w_ref = self.gripper_width()
        self._gripper, self._still_steps = Action.RUNNING, 0
        self._gripper_command = next(self._command_ids)
        return self._gripper_command

    def gripper_grasp(self, width: float, force: float, epsilon: float = 0.01) -> CommandId:
        self._gripper_mode = "grasp"
        self._gripper_goal = 0.0
        self._gripper_speed = GRIPPER_GRASP_SPEED
        self._gripper_force = float(np.clip(force, 1.0, panda.MAX_GRIPPER_FORCE))
        self._grasp_width, self._grasp_epsilon = float(width), float(epsilon)
        self._w_ref = self.gripper_width()
        self._gripper, self._still_steps = Action.RUNNING, 0
        self._gripper_command = next(self._command_ids)
        return self._gripper_command

    # --- physics -------------------------------------------------------------------------
    def step(self, n: int = 1) -> None:
        """Advance ``n`` physics steps, each: sense, control, integrate, record contacts."""
        m, d = self.model, self.data
        step1, step2, control = mujoco.mj_step1, mujoco.mj_step2, self._control
        scan, record = self._scanner.forces, self.contact_log.update_pairs
        contacts = self._contacts
        for _ in range(n):
            step1(m, d)
            control()
            step2(m, d)
            contacts = scan(d)
            if contacts:
                record(d.time, contacts)
        self._contacts = contacts  # only the last step's are asked for

    def contacts(self) -> list[Contact]:
        """Contact pairs of robot bodies and blocks in the last physics step."""
        return [Contact(a, b, f) for (a, b), f in self._contacts.items()]

    def contact_pairs(self) -> list[tuple[str, str]]:
        """Who touches what in the last physics step (:meth:`contacts` without the forces)."""
        return list(self._contacts)

    def take_contacts(self) -> list[ContactEvent]:
        """Contact episodes seen since the previous call, so short collisions are not missed."""
        return self.contact_log.take()

    def _reference(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        mode = self._mode
        if mode is _TRAJECTORY:
            return self._samples.sample(t - self._traj_t0)
        if mode is _BRAKE:
            return self._brake.sample(t - self._brake_t0)
        if mode is _STREAM:
            return self._stream_q, self._stream_dq, _ZERO7
        return self._q_hold, _ZERO7, _ZERO7

    def _control(self) -> None:
        """One physics step's commands: the arm's computed torque, then the gripper's loop.

        One method with the state in locals: this runs 1000 times per sim second, and each
        attribute or call saved here is a measurable share of the sim's speed.
        """
        d = self.data
        t = d.time
        mode = self._mode
        if mode is _TRAJECTORY:
            q_ref, dq_ref, ddq_ref = self._samples.sample(t - self._traj_t0)
        elif mode is _HOLD:
            q_ref, dq_ref, ddq_ref = self._q_hold, _ZERO7, _ZERO7
        else:
            q_ref, dq_ref, ddq_ref = self._reference(t)
        e, acc = self._e, self._acc_arm
        np.subtract(q_ref, self._q, out=e)
        self._error = error = max(map(abs, e.tolist()))
        # Computed torque: tau = M (ddq_ref + Kp e + Kd de) + bias; mj_step1 left M and bias current.
        np.subtract(dq_ref, self._dq, out=acc)
        acc *= KD
        acc += ddq_ref
        acc += np.multiply(e, KP, out=self._kp_e)
        mujoco.mj_mulM(self.model, d, self._tau, self._acc)
        # MuJoCo clamps the command to the actuators' ctrlrange, the effort limits (sim.panda).
        np.add(self._tau_arm, self._bias, out=self._ctrl)
        if mode is _TRAJECTORY or mode is _STREAM:
            if error > self._max_error:
                self._max_error = error
            if error > self.tracking_limit:
                self._fail_tracking(e, t)
            elif mode is _TRAJECTORY:
                into, duration = t - self._traj_t0, self._traj.duration
                if into >= duration and (error < SETTLE_TOLERANCE or into > duration + SETTLE_TIMEOUT):
                    self._arm = Action.SUCCEEDED
                    self._q_hold = self._traj.q[-1].copy()
                    self._mode = _HOLD
        elif mode is _BRAKE and t - self._brake_t0 >= self._brake.duration:
            self._q_hold = self._brake.end[0].copy()
            self._mode = _HOLD
        self._control_gripper(d)

    def _fail_tracking(self, e: np.ndarray, t: float) -> None:
        j = int(np.argmax(np.abs(e)))
        what = self._traj.name if self._mode is _TRAJECTORY and self._traj.name else self._mode.value
        self._arm = Action.FAILED
        self._message = f"{what}: tracking error {abs(e[j]):.3f} rad at {panda.ARM_JOINTS[j]} (limit {self.tracking_limit}) at t={t:.3f} s"
        self._start_brake()

    def _control_gripper(self, d: mujoco.MjData) -> None:
        f0, v0 = self._fingers
        # The two finger joints are consecutive (checked in __init__): one read each.
        a, b = d.qpos[f0 : f0 + 2].tolist()
        va, vb = d.qvel[v0 : v0 + 2].tolist()
        w, dw = a + b, va + vb
        goal, w_ref = self._gripper_goal, self._w_ref
        step = self._gripper_speed * self._dt
        self._w_ref = w_ref = w_ref + min(max(goal - w_ref, -step), step)
        force = self._gripper_force
        d.ctrl[self._gripper_act] = min(max(GRIPPER_KP * (w_ref - w), -force), force)
        if self._gripper is not _RUNNING:
            return
        ramp_done = w_ref == goal
        blocked = abs(w_ref - w) > 0.002
        self._still_steps = self._still_steps + 1 if abs(dw) < GRIPPER_STALL_SPEED and (ramp_done or blocked) else 0
        if self._gripper_mode == "grasp":
            if self._still_steps >= GRIPPER_STALL_STEPS:
                if abs(w - self._grasp_width) <= self._grasp_epsilon:
                    self._gripper = Action.SUCCEEDED
                else:
                    self._gripper = Action.FAILED
                    self._message = f"grasp: fingers stopped at {w * 1000:.1f} mm, expected {self._grasp_width * 1000:.1f} +- {self._grasp_epsilon * 1000:.1f} mm"
        elif ramp_done and abs(w - goal) < 0.001 and abs(dw) < GRIPPER_STALL_SPEED:
            self._gripper = Action.SUCCEEDED
        elif self._still_steps >= GRIPPER_STALL_STEPS and abs(w - goal) >= 0.002:
            self._gripper = Action.FAILED
            self._message = f"gripper_move: blocked at {w * 1000:.1f} mm on the way to {goal * 1000:.1f} mm"


class SimClock:
    """Sim time for the tick loop: waiting advances the physics in lock-step."""

    lock_step = True

    def __init__(self, sim: SimRobot) -> None:
        self.sim = sim
        self._dt = sim.model.opt.timestep

    def now(self) -> float:
        return self.sim.time

    def sleep_until(self, t: float) -> None:
        """Step physics until sim time reaches ``t`` (to the nearest step)."""
        n = int(round((t - self.sim.time) / self._dt))
        if n > 0:
            self.sim.step(n)
