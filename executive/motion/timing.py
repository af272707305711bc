"""Time parametrisation with ruckig: joint waypoints -> a jerk-limited 1 kHz joint trajectory.

Method (ruckig's community version has no intermediate waypoints):

1. Time-scale the waypoint path uniformly so that its finite-difference joint velocity,
   acceleration and jerk, and its TCP speed and acceleration, stay below the limits (times a
   headroom); the speed factor stretches (< 1) or compresses (> 1) the taught timing, never
   past the limits.
2. One ruckig call per waypoint interval: from the state reached at waypoint i to waypoint i+1
   with the path's velocity and acceleration there, time-synchronised, no faster than the
   scaled interval. Each interval ends exactly in the state the next one starts from, so the
   trajectory is continuous in position, velocity and acceleration at every waypoint and the
   velocity, acceleration and jerk limits hold exactly (ruckig's guarantee). Durations are
   discretised to the 1 ms control period, so every waypoint falls on a sample.
3. The 1 kHz samples are evaluated from ruckig's own piecewise-constant-jerk profiles, in
   numpy for all intervals at once (calling ``Trajectory.at_time`` 1000 times a second of motion
   from Python would cost more than the planning itself).

A trajectory starts in the given state (rest by default) and ends at rest. Plans join at rest:
a step's trajectory starts where the previous one stopped (v = a = 0 on both sides), and
gripper actions happen at rest, so junctions are continuous in position, velocity and
acceleration. :func:`stop_trajectory` brings the arm to rest from any state.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import ruckig

from executive.motion.kinematics import pose_error
from executive.motion.limits import Limits
from executive.robot import N_JOINTS, JointTrajectory

RATE = 1000.0  # Hz, the Panda's control rate
HEADROOM_V = 0.9  # fraction of the velocity limit the scaled path may use at a waypoint
HEADROOM_A = 0.8  # the same for acceleration and jerk (ruckig needs room between waypoints)


class TimingError(Exception):
    """The waypoints cannot be timed within the limits (ruckig refused, or a position limit)."""

    def __init__(self, sample: int, reason: str) -> None:
        super().__init__(f"sample {sample}: {reason}")
        self.sample = sample
        self.reason = reason


@dataclass
class TimedPath:
    """A timed joint trajectory and how it relates to its waypoints."""

    trajectory: JointTrajectory
    waypoint_times: np.ndarray  # (N,) when the trajectory passes each waypoint (s)
    time_scale: float  # >= 1/speed: how much slower than the path's own timing
    deviation: np.ndarray  # (N-1, 7) max |q(t) - linear interpolation| per interval and joint (rad)
    worst_sample: np.ndarray  # (N-1,) sample index of the largest deviation in each interval
    ruckig_calls: int
    tv: np.ndarray  # (N-1, 7) bound on each joint's travel (total variation) in each interval


class TimeParametrizer:
    """Times waypoint paths for one set of :class:`Limits` at the control rate."""

    def __init__(self, limits: Limits = Limits(), rate: float = RATE) -> None:
        self.limits = limits
        self.dt = 1.0 / rate
        self._otg = ruckig.Ruckig(N_JOINTS, self.dt)
        self._inp = ruckig.InputParameter(N_JOINTS)
        self._traj = ruckig.Trajectory(N_JOINTS)
        inp = self._inp
        inp.max_velocity = limits.dq.tolist()
        inp.max_acceleration = limits.ddq.tolist()
        inp.max_jerk = limits.dddq.tolist()
        # Continuous durations: ruckig's discrete mode can jump to a far longer duration when
        # the rounded one falls into a DOF's blocked interval (measured: 27 ms -> 655 ms). The
        # waypoints therefore fall between control samples.
        inp.synchronization = ruckig.Synchronization.Time

    # --- scaling ------------------------------------------------------------------------
    def time_scale(self, t: np.ndarray, q: np.ndarray, tcp: np.ndarray | None = None, speed: float = 1.0) -> float:
        """Smallest factor >= 1/speed that keeps the path's finite differences within limits."""
        if speed <= 0:
            raise ValueError(f"speed must be > 0, got {speed}")
        L = self.limits
        k = 1.0 / speed
        dt = np.diff(t)
        if len(dt) == 0:
            return k
        v = np.diff(q, axis=0) / dt[:, None]
        k = max(k, float(np.max(np.abs(v) / (HEADROOM_V * L.dq))))
        if tcp is not None:
            p = tcp[:, :3, 3]
            vp = np.linalg.norm(np.diff(p, axis=0), axis=1) / dt
            k = max(k, float(vp.max()) / (HEADROOM_V * L.cart_v))
            _, ang = pose_error(tcp[:-1], tcp[1:])
            k = max(k, float((ang / dt).max()) / (HEADROOM_V * L.rot_v))
        if len(dt) >= 2:
            mid = 0.5 * (dt[1:] + dt[:-1])
            a = np.diff(v, axis=0) / mid[:, None]
            k = max(k, float(np.sqrt(np.max(np.abs(a) / (HEADROOM_A * L.ddq)))))
            if tcp is not None:
                vv = np.diff(p, axis=0) / dt[:, None]
                ap = np.linalg.norm(np.diff(vv, axis=0), axis=1) / mid
                k = max(k, float(np.sqrt(ap.max() / (HEADROOM_A * L.cart_a))))
            if len(dt) >= 3:
                jk = np.diff(a, axis=0) / (0.5 * (mid[1:] + mid[:-1]))[:, None]
                k = max(k, float(np.cbrt(np.max(np.abs(jk) / (HEADROOM_A * L.dddq)))))
        return k

    # --- following waypoints ------------------------------------------------------------
    def follow(
        self,
        t: np.ndarray,
        q: np.ndarray,
        tcp: np.ndarray | None = None,
        speed: float = 1.0,
        dq0: np.ndarray | None = None,
        ddq0: np.ndarray | None = None,
        name: str = "",
    ) -> TimedPath:
        """A 1 kHz trajectory through joint waypoints ``q`` (N, 7) taught at times ``t``.

        ``tcp`` (N, 4, 4) are the TCP poses at the waypoints (for the Cartesian limits);
        ``dq0``/``ddq0`` the state the trajectory starts in (default rest). Raises
        :class:`TimingError`.
        """
        t = np.asarray(t, float)
        q = np.asarray(q, float)
        n = len(q)
        L = self.limits
        if n < 2:
            return self._still(q[0], name)
        t = _strictly_increasing(t)
        k = self.time_scale(t, q, tcp, speed)
        ts = (t - t[0]) * k
        vel, acc = self._waypoint_states(ts, q, np.zeros(N_JOINTS) if dq0 is None else np.asarray(dq0, float))
        acc[0] = np.zeros(N_JOINTS) if ddq0 is None else np.asarray(ddq0, float)

        inp, otg, traj = self._inp, self._otg, self._traj
        durations = np.empty(n - 1)
        t_rows, j_rows = [], []
        ql, vl, al = q.tolist(), vel.tolist(), acc.tolist()
        dts = np.diff(ts).tolist()
        for i in range(n - 1):
            inp.current_position, inp.current_velocity, inp.current_acceleration = ql[i], vl[i], al[i]
            inp.target_position, inp.target_velocity, inp.target_acceleration = ql[i + 1], vl[i + 1], al[i + 1]
            inp.minimum_duration = dts[i]
            try:
                otg.calculate(inp, traj)
            except (ruckig.RuckigError, RuntimeError) as e:
                raise TimingError(i, f"ruckig: {str(e).strip()}") from None
            durations[i] = traj.duration
            # Only phase durations and jerks cross into Python (each attribute read costs ~1 us);
            # the states at the phase boundaries are integrated back in numpy below.
            profs = traj.profiles[0]
            t_rows.append([pr.t for pr in profs])
            j_rows.append([pr.j for pr in profs])
        tt = np.zeros((n - 1, N_JOINTS, 8))
        np.cumsum(np.array(t_rows), axis=2, out=tt[:, :, 1:])
        pj = np.array(j_rows)
        pp, pv, pa = _integrate(q[:-1], vel[:-1], acc[:-1], np.diff(tt, axis=2), pj)
        # A profile with a pre-phase (brake or acceleration phase: a start state outside the
        # limits) has phases summing to less than the duration; sample those with ruckig.
        fallback: dict[int, ruckig.Trajectory] = {}
        for i in np.flatnonzero(np.abs(tt[:, :, -1] - durations[:, None]).max(axis=1) > 1e-9):
            fallback[int(i)] = self._exact(ql[i], vl[i], al[i], ql[i + 1], vl[i + 1], al[i + 1], dts[i])
        tv = _travel(np.diff(tt, axis=2), pj, pa, pv, pp)
        for i in fallback:
            tv[i] = durations[i] * L.dq  # no faster than the velocity limit
        traj_out, wt, dev, worst = self._sample(q, durations, tt, pj, pa, pv, pp, fallback, name)
        bad = np.flatnonzero((traj_out.q < L.q_min).any(axis=1) | (traj_out.q > L.q_max).any(axis=1))
        if len(bad):
            i = int(np.searchsorted(wt, traj_out.t[bad[0]]))
            raise TimingError(max(i - 1, 0), f"trajectory leaves the joint position limits at t = {traj_out.t[bad[0]]:.3f} s")
        return TimedPath(traj_out, wt, k, dev, worst, n - 1, tv)

    def _exact(self, p0, v0, a0, p1, v1, a1, T) -> ruckig.Trajectory:
        inp = self._inp
        inp.current_position, inp.current_velocity, inp.current_acceleration = p0, v0, a0
        inp.target_position, inp.target_velocity, inp.target_acceleration = p1, v1, a1
        inp.minimum_duration = T
        traj = ruckig.Trajectory(N_JOINTS)
        self._otg.calculate(inp, traj)
        return traj

    def _waypoint_states(self, ts: np.ndarray, q: np.ndarray, v0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Velocity and acceleration at each waypoint, from the C2 cubic spline through them.

        The spline is clamped to the start velocity ``v0`` and to rest at the end. Its states
        are mutually consistent (each interval's cubic meets both ends' position, velocity and
        acceleration exactly), so ruckig can follow them closely; finite differences over
        unevenly spaced waypoints are not, and made ruckig stray by millimetres.
        """
        L = self.limits
        n = len(q)
        h = np.diff(ts)
        vel = np.zeros_like(q)
        vel[0] = v0
        if n > 2:
            # Unknown velocities m_1..m_{n-2}: the spline's second derivative is continuous.
            inv = 1.0 / h
            A = np.zeros((n - 2, n - 2))
            idx = np.arange(n - 2)
            A[idx, idx] = 2.0 * (inv[:-1] + inv[1:])
            A[idx[1:], idx[:-1]] = inv[1:-1]
            A[idx[:-1], idx[1:]] = inv[1:-1]
            dq = np.diff(q, axis=0)
            rhs = 3.0 * (dq[:-1] * (inv[:-1] ** 2)[:, None] + dq[1:] * (inv[1:] ** 2)[:, None])
            rhs[0] -= inv[0] * vel[0]
            vel[1:-1] = np.linalg.solve(A, rhs)
        # Acceleration at the start of each interval's cubic (equal to the previous one's end).
        dq = np.diff(q, axis=0)
        acc = np.zeros_like(q)
        acc[1:-1] = (6.0 * dq[1:] / (h[1:, None] ** 2) - (4.0 * vel[1:-1] + 2.0 * vel[2:]) / h[1:, None])
        acc = np.clip(acc, -HEADROOM_A * L.ddq, HEADROOM_A * L.ddq)
        # A target ruckig accepts: the velocity the jerk-limited ramp to ``acc`` started from,
        # v - a|a|/(2j), must be within the velocity limit as well as v itself.
        ramp = acc * np.abs(acc) / (2 * L.dddq)
        vmax = HEADROOM_V * L.dq
        vel[1:] = np.clip(vel, np.maximum(-vmax, -vmax + ramp), np.minimum(vmax, vmax + ramp))[1:]
        return vel, acc

    def _sample(self, q, durations, tt, pj, pa, pv, pp, fallback, name):
        """Evaluate all intervals' profiles on the 1 kHz grid (plus deviation per interval).

        Vectorised over samples and joints; this is the largest array work of planning (7 x
        1000 values per second of motion), so it keeps temporaries few.
        """
        n_int = len(durations)
        starts = np.concatenate([[0.0], np.cumsum(durations)])
        total = float(starts[-1])
        n_grid = int(np.floor(total / self.dt + 1e-6))
        t = np.arange(n_grid + 1) * self.dt
        if total - t[-1] > 1e-6:  # end between two grid points: finish on the last waypoint
            t = np.append(t, total)
        t[-1] = total
        grid = t[:-1]
        S = len(grid)
        # Per joint, the (interval, phase) each sample falls in: phase start times are sorted
        # along the whole trajectory, so one searchsorted over all joints' starts (each joint
        # shifted by a multiple of a large offset) finds them, and its result indexes every
        # per-phase coefficient array laid out the same way (joint, interval, phase). A
        # zero-length phase shares its start with the next one and "right" skips past it.
        def joint_major(x: np.ndarray) -> np.ndarray:
            return np.ascontiguousarray(x[:, :, :7].transpose(1, 0, 2)).ravel()

        begin = joint_major(starts[:-1, None, None] + tt)
        span = total + 1.0
        offs = np.repeat(np.arange(N_JOINTS) * span, n_int * 7)
        query = (grid[None, :] + 1e-12 + (np.arange(N_JOINTS) * span)[:, None]).ravel()
        cell = np.searchsorted(begin + offs, query, side="right") - 1
        cell = np.maximum(cell, np.repeat(np.arange(N_JOINTS) * n_int * 7, S))  # before the first phase
        h = np.tile(grid, N_JOINTS) - begin[cell]
        j = joint_major(pj)[cell]
        a0 = joint_major(pa)[cell]
        v0 = joint_major(pv)[cell]
        hj = h * j
        Q = np.empty((S + 1, N_JOINTS))
        DQ = np.empty_like(Q)
        DDQ = np.empty_like(Q)
        Q[:-1] = (joint_major(pp)[cell] + h * (v0 + h * (0.5 * a0 + hj / 6.0))).reshape(N_JOINTS, S).T
        DQ[:-1] = (v0 + h * (a0 + 0.5 * hj)).reshape(N_JOINTS, S).T
        DDQ[:-1] = (a0 + hj).reshape(N_JOINTS, S).T
        for i, tr in fallback.items():
            for s in np.flatnonzero((grid >= starts[i]) & (grid < starts[i + 1])):
                Q[s], DQ[s], DDQ[s] = tr.at_time(float(grid[s] - starts[i]))[:3]
        # The end: the last waypoint, at rest.
        Q[-1], DQ[-1], DDQ[-1] = q[-1], 0.0, 0.0
        # Deviation from the straight joint segments between waypoints, on every 4th sample
        # (it changes little within 4 ms).
        sub = np.arange(0, S, 4)
        seg = np.clip(np.searchsorted(starts, grid[sub] + 1e-9, side="right") - 1, 0, n_int - 1)
        f = (grid[sub] - starts[seg]) / np.maximum(durations[seg], 1e-12)
        err = np.abs(Q[sub] - q[seg] - f[:, None] * (q[seg + 1] - q[seg]))
        dev = np.zeros((n_int, N_JOINTS))
        worst = np.zeros(n_int, int)
        has = np.flatnonzero(np.bincount(seg, minlength=n_int))  # intervals with samples
        first = np.searchsorted(seg, has)
        dev[has] = np.maximum.reduceat(err, first, axis=0)
        # Per interval, the sample where the summed joint deviation is largest (for the TCP check).
        score = err.sum(axis=1)
        top = np.maximum.reduceat(score, first)
        at = np.flatnonzero(score >= np.repeat(top, np.diff(np.append(first, len(score)))))
        _, pick = np.unique(seg[at], return_index=True)
        worst[has] = sub[at[pick]]
        return JointTrajectory(t, Q, DQ, DDQ, name), starts, dev, worst

    def _still(self, q: np.ndarray, name: str) -> TimedPath:
        z = np.zeros((1, N_JOINTS))
        return TimedPath(JointTrajectory(np.zeros(1), q[None].copy(), z, z.copy(), name), np.zeros(1), 1.0,
                         np.zeros((0, N_JOINTS)), np.zeros(0, int), 0, np.zeros((0, N_JOINTS)))

    # --- stopping -----------------------------------------------------------------------
    def stop(self, q: np.ndarray, dq: np.ndarray, ddq: np.ndarray, name: str = "stop") -> JointTrajectory:
        """Decelerate from state (q, dq, ddq) to rest as fast as the limits allow."""
        inp = ruckig.InputParameter(N_JOINTS)
        inp.control_interface = ruckig.ControlInterface.Velocity
        inp.synchronization = ruckig.Synchronization.No  # each joint stops as soon as it can
        inp.duration_discretization = ruckig.DurationDiscretization.Discrete
        inp.current_position = np.asarray(q, float).tolist()
        inp.current_velocity = np.asarray(dq, float).tolist()
        inp.current_acceleration = np.asarray(ddq, float).tolist()
        inp.target_velocity = [0.0] * N_JOINTS
        inp.target_acceleration = [0.0] * N_JOINTS
        inp.max_velocity = self.limits.dq.tolist()
        inp.max_acceleration = self.limits.ddq.tolist()
        inp.max_jerk = self.limits.dddq.tolist()
        traj = ruckig.Trajectory(N_JOINTS)
        try:
            self._otg.calculate(inp, traj)
        except (ruckig.RuckigError, RuntimeError) as e:
            raise TimingError(0, f"ruckig cannot stop from this state: {str(e).strip()}") from None
        T = traj.duration
        t = np.arange(int(np.floor(T / self.dt - 1e-9)) + 1) * self.dt
        t = np.append(t, T) if T - t[-1] > 1e-9 else t  # the last sample is the state at rest
        out = np.array([np.concatenate(traj.at_time(x)[:3]) for x in t]).reshape(len(t), 3, N_JOINTS)
        return JointTrajectory(t, out[:, 0], out[:, 1], out[:, 2], name)


def stop_trajectory(q: np.ndarray, dq: np.ndarray, ddq: np.ndarray, limits: Limits = Limits()) -> JointTrajectory:
    """The trajectory that brings the arm from state (q, dq, ddq) to rest within ``limits``."""
    return TimeParametrizer(limits).stop(q, dq, ddq)


def _integrate(p, v, a, dur, jerk):
    """States at the start of each constant-jerk phase, from the start state (I, 7) onwards.

    Returns (p, v, a) of shape (I, 7, 8): the last entry is the state at the profile's end.
    Acceleration, then velocity, then position are running sums over the phases.
    """
    shape = dur.shape[:2] + (8,)
    A, V, P = np.empty(shape), np.empty(shape), np.empty(shape)
    jh = jerk * dur
    A[..., 0] = a
    np.cumsum(jh, axis=2, out=A[..., 1:])
    A[..., 1:] += a[..., None]
    a_k = A[..., :7]
    V[..., 0] = v
    np.cumsum(dur * (a_k + 0.5 * jh), axis=2, out=V[..., 1:])
    V[..., 1:] += v[..., None]
    P[..., 0] = p
    np.cumsum(dur * (V[..., :7] + dur * (0.5 * a_k + jh / 6.0)), axis=2, out=P[..., 1:])
    P[..., 1:] += p[..., None]
    return P, V, A


def _travel(dur, jerk, acc, vel, pos) -> np.ndarray:
    """(I, 7) bound on each joint's total variation per interval, from the profiles' phases.

    Within a constant-jerk phase the velocity is quadratic; where it keeps its sign the travel
    is exactly |delta p|, otherwise at most the phase's duration times its largest speed.
    """
    v0, v1, a0 = vel[..., :7], vel[..., 1:], acc[..., :7]
    with np.errstate(divide="ignore", invalid="ignore"):
        h_ext = np.where(jerk != 0, -a0 / jerk, -1.0)
        v_ext = np.where(jerk != 0, v0 - a0 * a0 / (2 * jerk), v0)
    v_ext = np.where((h_ext > 0) & (h_ext < dur), v_ext, v0)
    lo = np.minimum(np.minimum(v0, v1), v_ext)
    hi = np.maximum(np.maximum(v0, v1), v_ext)
    flip = (lo < 0) & (hi > 0)
    travel = np.where(flip, dur * np.maximum(-lo, hi), np.abs(pos[..., 1:] - pos[..., :7]))
    return travel.sum(axis=2)


def _strictly_increasing(t: np.ndarray) -> np.ndarray:
    """Path times with repeated stamps nudged apart (1 us), so intervals have a duration."""
    out = t.copy()
    for i in range(1, len(out)):
        if out[i] <= out[i - 1]:
            out[i] = out[i - 1] + 1e-6
    return out
