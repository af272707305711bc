"""Inverse kinematics along a Cartesian TCP path: one joint configuration per waypoint.

Sampling (:func:`resample`). IK runs on waypoints, not on every 1 kHz sample: consecutive
waypoints are at most ``spacing`` (20 mm) and ``angle_spacing`` (5 deg) of TCP motion and, while
the TCP moves, ``max_dt`` (0.1 s) apart; a pause is one interval (no waypoints inside it), and a
pause at either end of the path is a hold before the first or after the last waypoint. Between
waypoints the robot follows the timed spline (:mod:`executive.motion.timing`); its TCP stays
within about 0.2 mm of the taught path on the benchmark task (measured and reported by the
planner). Coarser spacing costs more, not less: 25-30 mm made one Newton step miss the
tolerance more often and the collision check split more intervals. Collision coverage between
waypoints is handled by :mod:`executive.motion.collision` on the timed trajectory itself.

Solver (:class:`PathIK`). Damped least squares on the TCP twist error (pinocchio's ``log6``,
Jacobian in the TCP frame), one Newton step per waypoint, linearised at the extrapolation of the
previous two solutions, to the configuration nearest to the previous solution plus a nullspace
step towards the robot model's ``home`` (a comfortable posture, away from the joint
limits). Everything is verified afterwards for all waypoints at once: pose error, joint limits,
and a bound on the joint step between waypoints (a path through a singularity is reported, not
jumped). A waypoint that fails gets a fresh Newton step, else the careful solver (more damping,
clipping to the limits, a bounded step per iteration).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from handloop.executive.motion.kinematics import ArmKinematics, pose_error
from handloop.executive.motion.limits import Limits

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
    rest_speed: float = 0.002  # m/s: slower TCP motion is rest (a DMP's residual wiggle during a pause)
    rest_rate: float = 0.02  # rad/s: the same for rotation
    anchor_every: int = 1  # waypoints per fresh Jacobian and posture step on the fast path (see _fast)
    anchor_error: float = 4.0  # and where the prediction is off by more than this times the tolerance (sharp turns)
    start_pos_tol: float = 0.005  # m: how far a path may start from the TCP at q_start
    start_ori_tol: float = np.radians(2.0)


MAX_RESTARTS = 4
"""Waypoints the careful solver takes one at a time before it takes all the rest of a path."""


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


@dataclass
class Waypoints:
    """A path resampled for IK (see :func:`resample`), with the taught TCP's peaks."""

    t: np.ndarray  # (N,) path time of each waypoint (s)
    T: np.ndarray  # (N, 4, 4) TCP poses
    peaks: tuple[float, float, float]  # the taught path's TCP speed (m/s), acceleration (m/s^2), rotation rate (rad/s)
    hold: tuple[float, float] = (0.0, 0.0)  # s of rest on the path before the first and after the last waypoint


def waypoints(t: np.ndarray, T: np.ndarray, opt: IKOptions = IKOptions()) -> tuple[np.ndarray, np.ndarray]:
    """(t, T) of :func:`resample`: the waypoints IK solves for."""
    w = resample(t, T, opt)
    return w.t, w.T


def resample(t: np.ndarray, T: np.ndarray, opt: IKOptions = IKOptions()) -> Waypoints:
    """The waypoints IK solves for: the path resampled at an even spacing of TCP motion.

    The spacing unit is the largest of translation / ``spacing``, rotation / ``angle_spacing``
    and time / ``max_dt``; the path is cut into equal pieces of at most one unit, and each cut is
    interpolated between the path's own samples (linear position and time, geodesic rotation).
    Even spacing matters to the timing: waypoints picked from the path's own samples would have
    time steps that jump between one and two sample periods. First and last samples included.
    Also returns the taught path's TCP speed, acceleration and rotation rate peaks (finite
    differences of its samples) for the timing's Cartesian limits.
    """
    t = np.asarray(t, float)
    T = np.asarray(T, float)
    n = len(t)
    if n < 2:
        return Waypoints(t.copy(), T.copy(), (0.0, 0.0, 0.0))
    dt = t[1:] - t[:-1]
    pos = T[:, :3, 3]
    d = pos[1:] - pos[:-1]
    dp = np.sqrt(np.einsum("ij,ij->i", d, d))
    # Rotation angle between consecutive samples: trace(Ra^T Rb) is the elementwise product summed.
    R = T[:, :3, :3].reshape(n, 9)
    ang = np.arccos(np.minimum(np.maximum((np.einsum("ij,ij->i", R[:-1], R[1:]) - 1.0) * 0.5, -1.0), 1.0))
    # Time counts only while the TCP moves: a pause is one interval, not a waypoint every max_dt.
    moving = (dp > opt.rest_speed * dt) | (ang > opt.rest_rate * dt)
    hold = (0.0, 0.0)
    if moving.any():
        # Rest at either end is a hold, not part of the interpolated motion: the first waypoint
        # is where the TCP starts to move, the last where it stops (with the path's own end
        # poses, so the motion starts and ends exactly there).
        a, b = int(np.argmax(moving)), n - 2 - int(np.argmax(moving[::-1]))  # first and last moving interval
        if a > 0 or b < n - 2:
            hold = (float(t[a] - t[0]), float(t[-1] - t[b + 1]))
            T_first, T_last = T[0], T[-1]
            t, T, n = t[a:b + 2], T[a:b + 2], b + 2 - a
            dt, d, dp, ang, moving = dt[a:b + 1], d[a:b + 1], dp[a:b + 1], ang[a:b + 1], moving[a:b + 1]
            pos, R = pos[a:b + 2], R[a:b + 2]
            T = T.copy()
            T[0], T[-1] = T_first, T_last
    step = np.maximum(np.maximum(dp * (1.0 / opt.spacing), ang * (1.0 / opt.angle_spacing)), dt * moving * (1.0 / opt.max_dt))
    s = np.zeros(n)
    np.cumsum(step, out=s[1:])
    pieces = max(int(np.ceil(s[-1] - 1e-9)), 1)
    u = np.arange(pieces + 1) * (s[-1] / pieces)
    i = np.minimum(np.searchsorted(s, u, side="right") - 1, n - 2)
    f = np.minimum((u - s[i]) / np.maximum(step[i], 1e-300), 1.0)
    out = np.empty((len(u), 4, 4))
    out[:, 3] = (0.0, 0.0, 0.0, 1.0)
    fc = f[:, None]
    out[:, :3, 3] = pos[i] + fc * d[i]
    Ri, Rn = T[i, :3, :3], T[i + 1, :3, :3]
    # Always along the geodesic (exp of a fraction of the log), however small the turn: a linear
    # blend of two matrices is no rotation (its columns shrink by ~angle^2 / 8), and the pose
    # error read against such a target reached 0.55 deg on a plain 90 deg turn at 110 deg/s.
    out[:, :3, :3] = Ri @ rotation_matrices(fc * rotation_vectors(Ri.transpose(0, 2, 1) @ Rn))
    out[0], out[-1] = T[0], T[-1]
    vel = d / dt[:, None]
    acc_peak = 0.0
    if n > 2:
        acc = (vel[1:] - vel[:-1]) / (0.5 * (dt[1:] + dt[:-1]))[:, None]
        acc_peak = float(np.sqrt(np.einsum("ij,ij->i", acc, acc).max()))
    peaks = (float((dp / dt).max()), acc_peak, float((ang / dt).max()))
    tw = t[i] + f * dt[i]
    tw[0], tw[-1] = t[0], t[-1]
    return Waypoints(tw, out, peaks, hold)


def rotation_vectors(R: np.ndarray) -> np.ndarray:
    """Rotation vectors of rotation matrices (N, 3, 3); for the small angles between samples."""
    c = np.clip((np.trace(R, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0)
    ang = np.arccos(c)
    v = np.stack([R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]], axis=1)
    s = np.sin(ang)
    scale = np.where(s > 1e-9, ang / np.maximum(2.0 * s, 1e-300), 0.5)
    if np.any(ang > np.pi - 1e-3):
        raise ValueError("path turns the TCP by about 180 deg between two samples; sample it more densely")
    return v * scale[:, None]


def rotation_matrices(w: np.ndarray) -> np.ndarray:
    """Rotation matrices of rotation vectors (N, 3) (Rodrigues' formula)."""
    ang = np.linalg.norm(w, axis=1)
    k = w / np.maximum(ang, 1e-300)[:, None]
    K = np.zeros((len(w), 3, 3))
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -k[:, 2], k[:, 1], -k[:, 0]
    K[:, 1, 0], K[:, 2, 0], K[:, 2, 1] = k[:, 2], -k[:, 1], k[:, 0]
    s, c = np.sin(ang)[:, None, None], np.cos(ang)[:, None, None]
    return np.eye(3) + s * K + (1.0 - c) * (K @ K)


class PathIK:
    """Solves waypoint sequences for one arm (:class:`ArmKinematics`)."""

    def __init__(self, panda: ArmKinematics, limits: Limits = Limits(), options: IKOptions = IKOptions()) -> None:
        self.panda = panda
        self.limits = limits
        self.opt = options
        self.lo = np.maximum(limits.q_lo, panda.q_min)
        self.hi = np.minimum(limits.q_hi, panda.q_max)
        self.home = np.clip(panda.robot.home, self.lo, self.hi)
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

        Fast path: one Newton step per waypoint from the previous solution, everything checked
        afterwards for all waypoints at once (pose error, joint limits, step bound); from the
        first waypoint that fails, the careful solver takes that waypoint and the fast path
        resumes after it.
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
        frames: list = [None] * n
        frames[0] = self._frames()  # fk() above left pinocchio's data at q_start
        # The posture step scales with how far the TCP moves: where the path comes to rest, the
        # joints do too, instead of drifting in the nullspace with the TCP standing still.
        dp, da = pose_error(T[1:], T[:-1])
        gains = opt.posture_gain * np.minimum(1.0, dp / opt.spacing + da / opt.angle_spacing)
        gain_list = gains.tolist()
        posture = gains[:, None] * self.home  # g_i * HOME: z_i = posture_i - g_i q
        tcp = np.empty((n, 4, 4))
        tcp[0] = T0
        pos_err, ori_err = np.zeros(n), np.zeros(n)
        iters, restarts, start = 0, 0, 1
        joints = np.array(frames[:1])  # (a one-waypoint path has no more)
        while start < n:
            iters += self._fast(T, q, frames, start, gain_list, posture)
            joints = np.array(frames)
            tcp[start:] = joints[start:, 7] @ self._T7_tcp
            pos_err[start:], ori_err[start:] = pose_error(tcp[start:], T[start:])
            bad = self._first_failure(q, pos_err, ori_err, start)
            if bad >= n:
                break
            restarts += 1
            # Repair the failing waypoint (a fresh Newton step, else the careful solver) and
            # resume the fast path after it; after too many restarts, carefully to the end.
            stop = bad + 1 if restarts <= MAX_RESTARTS else n
            for i in range(bad, stop):
                q[i], k = self._repair(T[i], q[i], q[i - 1], i, n, gain_list[i - 1])
                iters += k
                frames[i] = self._frames()
                tcp[i] = frames[i][7] @ self._T7_tcp
                pos_err[i], ori_err[i] = pose_error(tcp[i], T[i])
            start = stop
            joints = np.array(frames)
        T_tcp = tcp
        pos_err[0], ori_err[0] = 0.0, 0.0  # waypoint 0 is the robot's state, by definition
        bad_err = np.flatnonzero((pos_err > opt.pos_tol) | (ori_err > opt.ori_tol))
        if len(bad_err):
            i = int(bad_err[0])
            raise IKError(i, n, T[i], f"IK error {pos_err[i] * 1e3:.2f} mm / {np.degrees(ori_err[i]):.2f} deg exceeds the bound")
        return IKPath(np.asarray(t, float), q, np.asarray(T, float), T_tcp, joints, pos_err, ori_err, iters)

    def _frames(self) -> list[np.ndarray]:
        """The joint frames pinocchio's data was last computed at (base first)."""
        return [o.homogeneous for o in self.panda.data.oMi.tolist()]

    def _fast(self, T: np.ndarray, q: np.ndarray, frames: list, start: int, gains: list, posture: np.ndarray) -> int:
        """One Newton step per waypoint from ``start`` on, linearised at an extrapolation.

        The step is linearised at q_p = q_(i-1) + (q_(i-1) - q_(i-2)), within a second-order
        error of the solution, so one step lands within about 0.01 mm (one step linearised at
        q_(i-1) itself left 0.5-0.6 mm at the 20 mm spacing). It goes to the configuration
        nearest to q_(i-1) + z (z: the posture step towards HOME) that meets the target to
        first order, so the nullspace follows the posture step, not the extrapolation (which
        made the arm drift by 2 rad over a path); typically 0.1 mm / 0.01 deg off.

        ``anchor_every`` > 1 reuses an anchor step's Jacobian for the next waypoints and only
        corrects their (small) prediction error: 20 % less IK time, but then the nullspace
        carries the extrapolation's momentum until the next anchor, which showed as joint
        acceleration peaks of 4.2-4.8 instead of 2.9 rad/s^2 on the benchmark; default 1.
        Nothing is checked here (see :meth:`_first_failure`): each numpy call on a 6- or
        7-vector costs 1-3 us on the target machine, more than its arithmetic, and this is the
        planner's hottest loop, so it makes as few calls as it can. Leaves pinocchio's data at
        the last waypoint. Returns the number of steps.
        """
        model, data, fid = self.panda.model, self.panda.data, self.panda.tcp_id
        oMi, lam, every = data.oMi, self._lam, self.opt.anchor_every
        # A predictor this far off gets a fresh Jacobian: the old one corrects small errors only.
        big_p, big_o = (self.opt.anchor_error * self.opt.pos_tol) ** 2, (self.opt.anchor_error * self.opt.ori_tol) ** 2
        fk, place, log6, SE3, jacobian, LOCAL = (pin.forwardKinematics, pin.updateFramePlacement, pin.log6, pin.SE3,
                                                  pin.computeFrameJacobian, pin.LOCAL)
        prev = q[start - 1]
        trend = q[start - 1] - q[start - 2] if start >= 2 else np.zeros(7)
        Jt = chol = None
        for i in range(start, len(T)):
            qp = prev + trend
            fk(model, data, qp)
            err = log6(place(model, data, fid).actInv(SE3(T[i]))).vector
            anchor = chol is None or (i - start) % every == 0
            if not anchor:
                e0, e1, e2, e3, e4, e5 = err.tolist()
                anchor = e0 * e0 + e1 * e1 + e2 * e2 > big_p or e3 * e3 + e4 * e4 + e5 * e5 > big_o
            if anchor:
                # Anchor: a fresh Jacobian, and the solution nearest to prev + z that meets the
                # target to first order about qp, so the nullspace follows the posture step z,
                # not the extrapolation (which made the arm drift by 2 rad over a path).
                J = jacobian(model, data, qp, fid, LOCAL)
                Jt, chol = J.T, _LLT(J @ J.T + lam)
                r = posture[i - 1] - gains[i - 1] * prev - trend  # (prev + z) - qp
                qi = qp + r + Jt @ chol.solve(err - J @ r)
            else:
                # Between anchors: correct only the predictor's (second-order) error, with the
                # anchor's factorisation; its Jacobian is one or two waypoints old, which
                # leaves a few percent of an error that is itself below 0.5 mm.
                qi = qp + Jt @ chol.solve(err)
            q[i] = qi
            fk(model, data, qi)
            frames[i] = [o.homogeneous for o in oMi.tolist()]
            trend, prev = qi - prev, qi
        return len(T) - start

    def _repair(self, T: np.ndarray, q_fast: np.ndarray, q_prev: np.ndarray, i: int, n: int,
                gain: float) -> tuple[np.ndarray, int]:
        """A waypoint the fast path missed: one Newton step with a fresh Jacobian from the fast
        solution if that meets the tolerance, the limits and the step bound; else the careful
        solver. Leaves pinocchio's data at the result."""
        opt = self.opt
        model, data, fid = self.panda.model, self.panda.data, self.panda.tcp_id
        pin.forwardKinematics(model, data, q_fast)
        err = pin.log6(pin.updateFramePlacement(model, data, fid).actInv(pin.SE3(T))).vector
        J = pin.computeFrameJacobian(model, data, q_fast, fid, pin.LOCAL)
        q = q_fast + J.T @ _solve_spd(J @ J.T + self._lam, err)
        pin.forwardKinematics(model, data, q)
        a, b, c, d, e, f = pin.log6(pin.updateFramePlacement(model, data, fid).actInv(pin.SE3(T))).vector.tolist()
        ok = a * a + b * b + c * c < self._p2 and d * d + e * e + f * f < self._o2
        if ok and np.all((q >= self.lo) & (q <= self.hi)) and np.abs(q - q_prev).max() <= opt.max_iter_step:
            return q, 1
        return self._solve_one(T, q_prev, i, n, gain=gain)

    def _first_failure(self, q: np.ndarray, pos_err: np.ndarray, ori_err: np.ndarray, start: int) -> int:
        """First waypoint from ``start`` whose fast solution misses the solver's own tolerance,
        leaves the joint limits or steps too far from its predecessor (else len(q))."""
        opt = self.opt
        qs = q[start:]
        bad = (pos_err[start:] > opt.stop_fraction * opt.pos_tol) | (ori_err[start:] > opt.stop_fraction * opt.ori_tol) \
            | (np.abs(qs - q[start - 1:-1]).max(axis=1) > opt.max_iter_step) | ((qs < self.lo) | (qs > self.hi)).any(axis=1)
        k = np.flatnonzero(bad)
        return start + int(k[0]) if len(k) else len(q)

    def solve_pose(self, T: np.ndarray, q_seed: np.ndarray | None = None) -> np.ndarray:
        """One pose from a seed configuration (default home; no joint-step bound). Raises :class:`IKError`."""
        seed = self.home if q_seed is None else np.asarray(q_seed, float)
        q, _ = self._solve_one(np.asarray(T, float), seed, 0, 1, bound_step=False)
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
