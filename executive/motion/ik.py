"""Inverse kinematics along a Cartesian TCP path: one joint configuration per waypoint.

Sampling. IK runs on waypoints, not on every 1 kHz sample: consecutive waypoints are at most
``spacing`` (20 mm) and ``angle_spacing`` (5 deg) of TCP motion and ``max_dt`` (0.1 s) apart,
i.e. about 12 Hz at 0.25 m/s and 10 Hz at rest. Between waypoints the robot follows ruckig's
smoothed joint trajectory; its TCP stays within about 0.6 mm of the taught path on the benchmark
task (the planner measures and reports it), while IK on every 1 kHz sample would cost 100 times
more for no measurable gain, and at 10 mm the benchmark task's planning takes 20 % longer for
0.3 mm less deviation. Collision coverage between waypoints is handled by
:mod:`executive.motion.collision` on the timed trajectory itself.

Solver. Damped least squares on the TCP twist error (pinocchio's ``log6``, Jacobian in the TCP
frame), warm-started from the previous waypoint's solution, with a nullspace step towards
:data:`~executive.motion.kinematics.HOME` (a comfortable posture, away from the joint limits),
joint positions clipped to the limits, and a bound on the joint step between waypoints so that a
path through a singularity is reported instead of jumping.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from executive.motion.kinematics import HOME, Panda, pose_error
from executive.motion.limits import Limits

try:  # eigenpy ships with pinocchio; its small SPD solve is ~3x cheaper than numpy's here
    from eigenpy import LLT as _LLT
except ImportError:  # pragma: no cover - pinocchio always brings eigenpy
    _LLT = None


@dataclass(frozen=True)
class IKOptions:
    """Tolerances and tuning of the path IK."""

    pos_tol: float = 1e-3  # m, required at every waypoint
    ori_tol: float = np.radians(0.5)  # rad, required at every waypoint
    # The solver stops at half the required error, so the final check has slack.
    stop_fraction: float = 0.5
    max_iterations: int = 40
    damping: float = 1e-6  # lambda^2 of the damped least squares (m^2) on the fast path
    # The careful solver (used where one step is not enough) damps more: robust near
    # singularities, at the price of more iterations.
    careful_damping: float = 1e-4
    posture_gain: float = 0.02  # fraction of the way to HOME stepped per waypoint (nullspace)
    max_iter_step: float = 0.3  # rad, largest joint change in one Newton iteration
    max_joint_step: float = 0.35  # rad, largest joint change between consecutive waypoints
    spacing: float = 0.020  # m of TCP travel between waypoints
    angle_spacing: float = np.radians(5.0)  # rad of TCP rotation between waypoints
    max_dt: float = 0.1  # s of path time between waypoints
    start_pos_tol: float = 0.005  # m: how far a path may start from the TCP at q_start
    start_ori_tol: float = np.radians(2.0)


class IKError(Exception):
    """A waypoint the arm cannot reach (or only by a joint-space jump)."""

    def __init__(self, sample: int, n_samples: int, pose: np.ndarray, reason: str) -> None:
        super().__init__(f"sample {sample} of {n_samples}: {reason}")
        self.sample = sample
        self.n_samples = n_samples
        self.pose = pose
        self.reason = reason


@dataclass
class IKPath:
    """Joint waypoints solving a TCP path, with what FK gives at each and the errors."""

    t: np.ndarray  # (N,) path time of each waypoint (s)
    q: np.ndarray  # (N, 7)
    T_target: np.ndarray  # (N, 4, 4) wanted TCP poses
    T_tcp: np.ndarray  # (N, 4, 4) reached TCP poses (FK of q)
    joints: np.ndarray  # (N, 8, 4, 4) joint frames at q (index 0: base), for the collision check
    pos_err: np.ndarray  # (N,) m
    ori_err: np.ndarray  # (N,) rad
    iterations: int  # Newton iterations over the whole path


def waypoints(t: np.ndarray, T: np.ndarray, opt: IKOptions = IKOptions()) -> tuple[np.ndarray, np.ndarray]:
    """The waypoints IK solves for: the path resampled at an even spacing of TCP motion.

    The spacing unit is the largest of translation / ``spacing``, rotation / ``angle_spacing``
    and time / ``max_dt``; the path is cut into equal pieces of at most one unit, and each cut is
    interpolated between the path's own samples (linear position and time, geodesic rotation).
    Even spacing matters to the timing: waypoints picked from the path's own samples would have
    time steps that jump between one and two sample periods, and the finite differences that
    give the velocity and acceleration at each waypoint would be noise. Returns (t, T), first
    and last samples included.
    """
    t = np.asarray(t, float)
    T = np.asarray(T, float)
    if len(t) < 2:
        return t.copy(), T.copy()
    dp = np.linalg.norm(np.diff(T[:, :3, 3], axis=0), axis=1)
    w = _rotvec(np.swapaxes(T[:-1, :3, :3], 1, 2) @ T[1:, :3, :3])  # relative rotations
    step = np.maximum.reduce([dp / opt.spacing, np.linalg.norm(w, axis=1) / opt.angle_spacing, np.diff(t) / opt.max_dt])
    s = np.concatenate([[0.0], np.cumsum(step)])
    pieces = max(int(np.ceil(s[-1] - 1e-9)), 1)
    u = np.linspace(0.0, s[-1], pieces + 1)
    i = np.clip(np.searchsorted(s, u, side="right") - 1, 0, len(t) - 2)
    f = np.clip((u - s[i]) / np.maximum(s[i + 1] - s[i], 1e-300), 0.0, 1.0)
    out = np.empty((len(u), 4, 4))
    out[:, 3] = (0.0, 0.0, 0.0, 1.0)
    out[:, :3, 3] = T[i, :3, 3] + f[:, None] * (T[i + 1, :3, 3] - T[i, :3, 3])
    out[:, :3, :3] = T[i, :3, :3] @ _rotmat(f[:, None] * w[i])
    out[0], out[-1] = T[0], T[-1]
    return t[i] + f * (t[i + 1] - t[i]), out


def _rotvec(R: np.ndarray) -> np.ndarray:
    """Rotation vectors of rotation matrices (N, 3, 3); for the small angles between samples."""
    c = np.clip((np.trace(R, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0)
    ang = np.arccos(c)
    v = np.stack([R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]], axis=1)
    s = np.sin(ang)
    scale = np.where(s > 1e-9, ang / np.maximum(2.0 * s, 1e-300), 0.5)
    if np.any(ang > np.pi - 1e-3):
        raise ValueError("path turns the TCP by about 180 deg between two samples; sample it more densely")
    return v * scale[:, None]


def _rotmat(w: np.ndarray) -> np.ndarray:
    """Rotation matrices of rotation vectors (N, 3) (Rodrigues' formula)."""
    ang = np.linalg.norm(w, axis=1)
    k = w / np.maximum(ang, 1e-300)[:, None]
    K = np.zeros((len(w), 3, 3))
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -k[:, 2], k[:, 1], -k[:, 0]
    K[:, 1, 0], K[:, 2, 0], K[:, 2, 1] = k[:, 2], -k[:, 1], k[:, 0]
    s, c = np.sin(ang)[:, None, None], np.cos(ang)[:, None, None]
    return np.eye(3) + s * K + (1.0 - c) * (K @ K)


class PathIK:
    """Solves waypoint sequences for one :class:`Panda` model."""

    def __init__(self, panda: Panda, limits: Limits = Limits(), options: IKOptions = IKOptions()) -> None:
        self.panda = panda
        self.limits = limits
        self.opt = options
        self.lo = np.maximum(limits.q_lo, panda.q_min)
        self.hi = np.minimum(limits.q_hi, panda.q_max)
        self.home = np.clip(HOME, self.lo, self.hi)
        self._T7_tcp = panda.T_joint7_tcp
        self._p2 = (options.stop_fraction * options.pos_tol) ** 2
        self._o2 = (options.stop_fraction * options.ori_tol) ** 2
        self._lam = options.damping * np.eye(6)
        self._lam_careful = options.careful_damping * np.eye(6)
        self._lo_list, self._hi_list = self.lo.tolist(), self.hi.tolist()

    def solve(self, t: np.ndarray, T: np.ndarray, q_start: np.ndarray) -> IKPath:
        """Joint waypoints for TCP poses ``T`` (N, 4, 4); waypoint 0 is ``q_start`` itself.

        The path must start at the TCP (within ``start_pos_tol``/``start_ori_tol``): the robot
        is there, and a trajectory must begin where the robot is. Raises :class:`IKError`.
        """
        opt = self.opt
        n = len(T)
        q_start = np.asarray(q_start, float)
        if np.any(q_start < self.panda.q_min - 1e-6) or np.any(q_start > self.panda.q_max + 1e-6):
            j = int(np.argmax((q_start < self.panda.q_min) | (q_start > self.panda.q_max)))
            raise IKError(0, n, T[0], f"start configuration has joint {j + 1} outside its limits ({q_start[j]:.3f} rad)")
        T0 = self.panda.fk(q_start)
        dp, da = pose_error(T0, T[0])
        if dp > opt.start_pos_tol or da > opt.start_ori_tol:
            raise IKError(0, n, T[0], f"path starts {dp * 1e3:.1f} mm / {np.degrees(da):.1f} deg away from the TCP at the start configuration")
        q = np.empty((n, 7))
        q[0] = q_start
        frames = [self.panda.joint_poses(q_start)]
        iters = 0
        model, data, fid = self.panda.model, self.panda.data, self.panda.tcp_id
        oMi = data.oMi
        lam, home, no_posture = self._lam, self.home, np.zeros(7)
        p2, o2 = self._p2, self._o2
        # The posture step scales with how far the TCP moves: where the path comes to rest, the
        # joints do too, instead of drifting in the nullspace with the TCP standing still.
        dp, da = pose_error(T[1:], T[:-1])
        gains = (opt.posture_gain * np.minimum(1.0, dp / opt.spacing + da / opt.angle_spacing)).tolist()
        M = pin.updateFramePlacement(model, data, fid)  # TCP at q_start (joint_poses ran FK)
        careful_from = n
        for i in range(1, n):
            # Fast path: Newton steps from the previous solution (whose FK is still in
            # pinocchio's data), the posture step z in the TCP task's nullspace:
            # dq = z + J+ (e - J z); one step is usually enough. Joint limits and the step
            # bound are checked afterwards for all waypoints at once. (Each numpy call on a
            # 7-vector costs 1-3 us here and this is the planner's hottest loop, so it makes as
            # few calls as it can.)
            qi = q[i - 1]
            Mt = pin.SE3(T[i])
            err = pin.log6(M.actInv(Mt)).vector
            z = gains[i - 1] * (home - qi)
            for _ in range(3):
                J = pin.computeFrameJacobian(model, data, qi, fid, pin.LOCAL)
                qi = qi + z + J.T @ _solve_spd(J @ J.T + lam, err - J @ z)
                pin.forwardKinematics(model, data, qi)
                M = pin.updateFramePlacement(model, data, fid)
                err = pin.log6(M.actInv(Mt)).vector
                iters += 1
                a, b, c, d, e, f = err.tolist()
                if a * a + b * b + c * c < p2 and d * d + e * e + f * f < o2:
                    break
                z = no_posture  # further steps only correct the TCP error
            else:
                careful_from = i
                break
            q[i] = qi
            frames.append([o.homogeneous for o in oMi.tolist()])
        careful_from = self._first_violation(q[:careful_from])
        if careful_from < n:
            # Near a limit or a hard spot: the careful solver (clipping, step bound) from there.
            del frames[careful_from:]
            for i in range(careful_from, n):
                q[i], k = self._solve_one(T[i], q[i - 1], i, n, gain=gains[i - 1])
                iters += k
                frames.append([o.homogeneous for o in oMi.tolist()])
        joints = np.array(frames)
        T_tcp = joints[:, 7] @ self._T7_tcp
        pos_err, ori_err = pose_error(T_tcp, T)
        pos_err[0], ori_err[0] = 0.0, 0.0  # waypoint 0 is the robot's state, by definition
        bad = np.flatnonzero((pos_err > opt.pos_tol) | (ori_err > opt.ori_tol))
        if len(bad):
            i = int(bad[0])
            raise IKError(i, n, T[i], f"IK error {pos_err[i] * 1e3:.2f} mm / {np.degrees(ori_err[i]):.2f} deg exceeds the bound")
        return IKPath(np.asarray(t, float), q, np.asarray(T, float), T_tcp, joints, pos_err, ori_err, iters)

    def _first_violation(self, q: np.ndarray) -> int:
        """First waypoint outside the joint limits or too big a step from its predecessor (else len(q))."""
        bad = (np.abs(np.diff(q, axis=0)).max(axis=1) > self.opt.max_iter_step) \
            | (q[1:] < self.lo).any(axis=1) | (q[1:] > self.hi).any(axis=1)
        k = np.flatnonzero(bad)
        return int(k[0]) + 1 if len(k) else len(q)

    def solve_pose(self, T: np.ndarray, q_seed: np.ndarray = HOME) -> np.ndarray:
        """One pose from a seed configuration (no joint-step bound). Raises :class:`IKError`."""
        q, _ = self._solve_one(np.asarray(T, float), np.asarray(q_seed, float), 0, 1, bound_step=False)
        dp, da = pose_error(self.panda.fk(q), T)
        if dp > self.opt.pos_tol or da > self.opt.ori_tol:
            raise IKError(0, 1, T, f"IK error {dp * 1e3:.2f} mm / {np.degrees(da):.2f} deg exceeds the bound")
        return q

    def _solve_one(self, T: np.ndarray, q_prev: np.ndarray, i: int, n: int, bound_step: bool = True,
                   seed: np.ndarray | None = None, gain: float | None = None) -> tuple[np.ndarray, int]:
        """The careful solver: Newton iterations from ``seed`` (default ``q_prev``) to pose ``T``.

        Returns (q, iterations) and leaves pinocchio's data at q. Every numpy call on a 6- or
        7-vector costs 1-3 us on the target machine, more than its arithmetic, so the loop is
        written for few calls: scalar
        checks on Python floats, and the posture term folded into the seed. Seeding at
        ``q + z`` and then taking minimum-norm steps lands (to first order) at
        ``q + J+ e + (I - J+ J) z``: the nullspace projection of the posture step ``z``.
        """
        opt = self.opt
        model, data, fid = self.panda.model, self.panda.data, self.panda.tcp_id
        M_target = pin.SE3(T)
        p2, o2, lam, cap = self._p2, self._o2, self._lam_careful, opt.max_iter_step
        lo, hi = self._lo_list, self._hi_list
        gain = opt.posture_gain if gain is None else gain
        q = (q_prev if seed is None else seed) + gain * (self.home - q_prev)
        ep = eo = 0.0
        for it in range(opt.max_iterations):
            pin.forwardKinematics(model, data, q)
            err = pin.log6(pin.updateFramePlacement(model, data, fid).actInv(M_target)).vector
            a, b, c, d, e, f = err.tolist()
            ep, eo = a * a + b * b + c * c, d * d + e * e + f * f
            if ep < p2 and eo < o2:
                break
            # (computeFrameJacobian does not refresh data.oMi, hence the separate FK above.)
            J = pin.computeFrameJacobian(model, data, q, fid, pin.LOCAL)
            dq = J.T @ _solve_spd(J @ J.T + lam, err)
            big = max(map(abs, dq.tolist()))
            if big > cap:
                dq *= cap / big
            q = q + dq
            ql = q.tolist()
            if any(x < l for x, l in zip(ql, lo)) or any(x > h for x, h in zip(ql, hi)):
                q = np.minimum(np.maximum(q, self.lo), self.hi)
        else:
            at = np.flatnonzero((q <= self.lo + 1e-9) | (q >= self.hi - 1e-9))
            why = f"joint {at[0] + 1} at its limit" if len(at) else "no convergence (out of reach or singular)"
            raise IKError(i, n, T, f"unreachable: {why}, {np.sqrt(ep) * 1e3:.1f} mm / {np.degrees(np.sqrt(eo)):.1f} deg off")
        if bound_step:
            jump = max(abs(x - y) for x, y in zip(q.tolist(), q_prev.tolist()))
            if jump > opt.max_joint_step:
                j = int(np.argmax(np.abs(q - q_prev)))
                raise IKError(i, n, T, f"joint {j + 1} would jump {jump:.2f} rad between waypoints (singularity or branch change)")
        return q, it


def _solve_spd(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    return _LLT(A).solve(b) if _LLT is not None else np.linalg.solve(A, b)
