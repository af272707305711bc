"""ruckig timing: every sample within the velocity, acceleration and jerk limits; stops come to rest."""

from __future__ import annotations

import numpy as np
import pytest
import ruckig

from handloop.executive import geometry as g
from handloop.executive.motion.ik import PathIK, waypoints
from handloop.executive.motion.kinematics import ArmKinematics
from handloop.executive.robot_model import PANDA
from handloop.executive.motion.limits import Limits
from handloop.executive.motion.timing import TimeParametrizer, stop_trajectory
from handloop.executive.robot import JointTrajectory

DT = 1e-3


@pytest.fixture(scope="module")
def panda() -> ArmKinematics:
    return ArmKinematics()


def assert_within(tr: JointTrajectory, lim: Limits, rel: float = 1e-6) -> None:
    """Velocity, acceleration and jerk within ``lim`` at every sample, by finite differences too."""
    dt = np.diff(tr.t)[:, None]
    assert np.all(np.abs(tr.dq) <= lim.dq * (1 + rel) + 1e-9)
    assert np.all(np.abs(tr.ddq) <= lim.ddq * (1 + rel) + 1e-9)
    # Finite differences of the samples themselves: positions -> velocity, velocities -> acceleration,
    # accelerations -> jerk. A limit-respecting motion's difference quotient is a mean over the step.
    assert np.all(np.abs(np.diff(tr.q, axis=0) / dt) <= lim.dq * (1 + rel) + 1e-9)
    assert np.all(np.abs(np.diff(tr.dq, axis=0) / dt) <= lim.ddq * (1 + rel) + 1e-9)
    assert np.all(np.abs(np.diff(tr.ddq, axis=0) / dt) <= lim.dddq * (1 + rel) + 1e-6)
    # The samples are one consistent motion: positions integrate the velocities.
    assert np.abs(np.diff(tr.q, axis=0) - 0.5 * (tr.dq[1:] + tr.dq[:-1]) * dt).max() < 1e-5


def paths(panda: ArmKinematics) -> list[tuple[np.ndarray, np.ndarray]]:
    """Joint waypoint paths: TCP lines from PANDA.home across the table, taught fast (1 s)."""
    ik = PathIK(panda)
    T_home = panda.fk(PANDA.home)
    out = []
    for goal, yaw in (([0.5, -0.3, 0.1], 0.7), ([0.6, 0.35, 0.3], -0.5), ([0.35, 0.1, 0.05], 0.0)):
        t = np.arange(101) / 100.0
        s = t ** 3 * (10 - 15 * t + 6 * t * t)
        T = np.repeat(T_home[None], len(t), axis=0)
        T[:, :3, 3] = T_home[:3, 3] + s[:, None] * (np.array(goal) - T_home[:3, 3])
        for i, si in enumerate(s):
            T[i, :3, :3] = g.rot_z(si * yaw) @ T_home[:3, :3]
        res = ik.solve(*waypoints(t, T, ik.opt), PANDA.home)
        out.append((res.t, res.q, res.T_tcp))
    return out


@pytest.mark.parametrize("speed", [0.5, 1.0, 4.0])
def test_every_sample_respects_the_limits(panda, speed):
    tp = TimeParametrizer()
    for t, q, T_tcp in paths(panda):
        res = tp.follow(t, q, T_tcp, speed=speed)
        tr = res.trajectory
        assert_within(tr, tp.limits)
        assert np.allclose(np.diff(tr.t), DT, atol=1e-9) or np.diff(tr.t)[:-1].max() < DT + 1e-9
        assert np.allclose(tr.q[0], q[0]) and np.allclose(tr.q[-1], q[-1])
        assert np.abs(tr.dq[[0, -1]]).max() == 0.0 and np.abs(tr.ddq[[0, -1]]).max() == 0.0
        # It passes the waypoints: each lies between the two samples around its time.
        for k in range(1, len(q) - 1):
            i = int(np.searchsorted(tr.t, res.waypoint_times[k]))
            assert np.abs(tr.q[i] - q[k]).max() <= np.abs(tr.dq[i]).max() * DT + 1e-9


def test_tcp_stays_below_the_cartesian_limits(panda):
    tp = TimeParametrizer()
    for t, q, T_tcp in paths(panda):
        tr = tp.follow(t, q, T_tcp, speed=4.0).trajectory
        p = np.array([panda.fk(x)[:3, 3] for x in tr.q[::5]])
        v = np.linalg.norm(np.diff(p, axis=0), axis=1) / (5 * DT)
        assert v.max() <= tp.limits.cart_v


def test_speed_factor_stretches_the_taught_timing(panda):
    tp = TimeParametrizer()
    t, q, T_tcp = paths(panda)[2]
    t = 4.0 * t  # taught slowly enough that speed 1 is feasible as taught
    slow = tp.follow(t, q, T_tcp, speed=0.5).trajectory.duration
    normal = tp.follow(t, q, T_tcp, speed=1.0).trajectory.duration
    assert normal >= t[-1] - t[0] - 1e-6
    assert slow == pytest.approx(2.0 * normal, rel=0.05)


def test_a_start_in_motion_is_ruckigs_own_profile(panda):
    # A start that is not at rest: ruckig takes the first waypoint interval, into the spline's
    # state at waypoint 1; the pieces evaluate to ruckig's own at_time.
    tp = TimeParametrizer()
    t, q, T_tcp = paths(panda)[0]
    dq0 = np.full(7, 0.05)
    res = tp.follow(4.0 * t, q, T_tcp, dq0=dq0)
    tr, wt, m = res.trajectory, res.waypoint_times, res.motion
    assert res.ruckig_calls == 1
    otg, inp, traj = ruckig.Ruckig(7), ruckig.InputParameter(7), ruckig.Trajectory(7)
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = tp.limits.dq, tp.limits.ddq, tp.limits.dddq
    inp.synchronization = ruckig.Synchronization.Time
    inp.current_position, inp.current_velocity, inp.current_acceleration = q[0], dq0, np.zeros(7)
    inp.target_position, inp.target_velocity, inp.target_acceleration = [x[0] for x in m.evaluate(np.array([wt[1] + 1e-12]))]
    inp.minimum_duration = 4.0 * (t[1] - t[0]) * res.time_scale
    otg.calculate(inp, traj)
    assert traj.duration == pytest.approx(wt[1], abs=1e-9)
    inside = np.flatnonzero(tr.t < wt[1])
    assert len(inside) > 10
    for i in inside:
        p, v, a = traj.at_time(tr.t[i])
        assert np.allclose(tr.q[i], p, atol=1e-9) and np.allclose(tr.dq[i], v, atol=1e-8)
        assert np.allclose(tr.ddq[i], a, atol=1e-6)


def test_from_rest_the_spline_starts_and_ends_smoothly(panda):
    # Rest to rest is one C2 spline (zero velocity and acceleration at both ends, no ruckig):
    # no bursts near the acceleration limit where the motion starts and stops, as ruckig's
    # time-synchronised end profiles had (4.5-12 rad/s^2 for a motion of a few mrad).
    tp = TimeParametrizer()
    for t, q, T_tcp in paths(panda):
        res = tp.follow(4.0 * t, q, T_tcp)
        tr = res.trajectory
        assert res.ruckig_calls == 0
        ends = (tr.t < 0.2) | (tr.t > tr.duration - 0.2)
        assert np.all(np.abs(tr.ddq[ends]).max(axis=0) < 0.1 * tp.limits.ddq)
        assert np.abs(tr.ddq[[0, -1]]).max() == 0.0 and np.abs(tr.ddq[1]).max() < 0.01


def test_trajectory_is_continuous_through_every_waypoint(panda):
    # Spline inside, ruckig at the ends: position, velocity, acceleration agree on both sides.
    tp = TimeParametrizer()
    for t, q, T_tcp in paths(panda):
        res = tp.follow(t, q, T_tcp)
        m, wt = res.motion, res.waypoint_times
        before = m.evaluate(wt[1:-1] - 1e-9)
        after = m.evaluate(wt[1:-1] + 1e-9)
        for x, y, tol in zip(before, after, (1e-8, 1e-6, 1e-4)):
            assert np.abs(x - y).max() < tol
        assert np.allclose(m.evaluate(wt)[0], q, atol=1e-9)  # it passes every waypoint exactly
        assert res.ruckig_calls == 0


def test_pieces_travel_and_range_match_dense_samples(panda):
    tp = TimeParametrizer()
    t, q, T_tcp = paths(panda)[1]
    res = tp.follow(t, q, T_tcp)
    m, wt = res.motion, res.waypoint_times
    dense_tv = np.zeros_like(res.tv)
    for i in range(len(wt) - 1):
        Q = m.evaluate(np.linspace(wt[i], wt[i + 1] - 1e-12, 20001))[0]
        dense_tv[i] = np.abs(np.diff(Q, axis=0)).sum(axis=0)
    assert np.all(res.tv >= dense_tv - 1e-12)  # a bound the collision check relies on
    assert np.allclose(res.tv, dense_tv, rtol=1e-6, atol=1e-9)  # and exact
    # Travel between any two times (what the collision check's splits use) is exact too.
    rng = np.random.default_rng(0)
    ta, tb = np.sort(rng.uniform(0.0, m.duration, (2, 5)), axis=0)
    c = m.travel_to(np.concatenate([ta, tb]))
    for k in range(5):
        Q = m.evaluate(np.linspace(ta[k], tb[k], 20001))[0]
        assert np.allclose(c[5 + k] - c[k], np.abs(np.diff(Q, axis=0)).sum(axis=0), rtol=1e-6, atol=1e-9)
    # The position-limit check's bound: within an interval no joint gets beyond both waypoints
    # by more than half its travel in excess of their distance.
    for i in range(len(wt) - 1):
        Q = m.evaluate(np.linspace(wt[i], wt[i + 1], 2001))[0]
        slack = 0.5 * (res.tv[i] - np.abs(q[i + 1] - q[i]))
        assert np.all(Q.max(axis=0) <= np.maximum(q[i], q[i + 1]) + slack + 1e-12)
        assert np.all(Q.min(axis=0) >= np.minimum(q[i], q[i + 1]) - slack - 1e-12)


def test_a_path_beyond_a_position_limit_is_a_timing_error():
    from handloop.executive.motion.timing import TimingError

    lim = Limits()
    q = np.tile(PANDA.home, (5, 1))
    q[:, 3] = np.linspace(-2.0, lim.q_max[3] + 0.01, 5)  # joint 4 ends past its upper limit
    with pytest.raises(TimingError) as e:
        TimeParametrizer(lim).follow(np.arange(5.0), q)
    assert "position limits" in e.value.reason and e.value.sample == 3


def test_trajectories_are_sampled_only_when_read(panda):
    tp = TimeParametrizer()
    t, q, T_tcp = paths(panda)[0]
    res = tp.follow(t, q, T_tcp)
    tr = res.trajectory
    assert not tr.sampled and tr.duration == pytest.approx(res.waypoint_times[-1])
    assert tr.q.shape == (len(tr.t), 7) and tr.sampled
    assert np.allclose(tr.q[1:-1], res.motion.evaluate(tr.t[1:-1])[0], atol=1e-12)
    qs, dqs = tr.sample(0.5 * tr.duration)
    q_ref, dq_ref, _ = res.motion.evaluate(np.array([0.5 * tr.duration]))
    assert np.abs(qs - q_ref[0]).max() < 1e-5 and np.abs(dqs - dq_ref[0]).max() < 1e-2


def test_stop_from_full_speed_comes_to_rest_within_the_limits():
    lim = Limits()
    rng = np.random.default_rng(3)
    for _ in range(5):
        dq = lim.dq * rng.choice([-1.0, 1.0], size=7)  # every joint at its velocity limit
        # A state within the limits: at full speed the acceleration cannot point further out
        # (the jerk limit would carry the velocity past its limit before it could turn).
        ddq = -np.sign(dq) * lim.ddq * rng.uniform(0.0, 0.5, size=7)
        tr = stop_trajectory(PANDA.home, dq, ddq, lim)
        assert np.allclose(tr.dq[0], dq) and np.allclose(tr.ddq[0], ddq)
        assert np.abs(tr.dq[-1]).max() < 1e-9 and np.abs(tr.ddq[-1]).max() < 1e-9
        assert_within(tr, lim)
        assert tr.duration < 1.0


def test_stop_with_the_published_limits_from_their_full_speed():
    lim = Limits(margin=1.0)
    tr = TimeParametrizer(lim).stop(PANDA.home, PANDA.dq_max.copy(), np.zeros(7))
    assert np.abs(tr.dq[-1]).max() < 1e-9
    assert np.all(np.abs(tr.ddq) <= PANDA.ddq_max + 1e-9)
    assert np.all(np.abs(np.diff(tr.ddq, axis=0)) / DT <= PANDA.dddq_max * (1 + 1e-6))


def test_margin_scales_the_published_limits():
    lim = Limits(margin=0.5)
    assert np.allclose(lim.dq, 0.5 * PANDA.dq_max) and np.allclose(lim.dddq, 0.5 * PANDA.dddq_max)
    assert lim.cart_v == pytest.approx(0.85)
    with pytest.raises(ValueError):
        Limits(margin=1.5)


def test_a_start_faster_than_the_limits_is_braked_first(panda):
    # A start state outside the velocity limit: ruckig prepends a brake phase, sampled exactly.
    tp = TimeParametrizer()
    t, q, T_tcp = paths(panda)[0]
    dq0 = np.zeros(7)
    dq0[0] = 1.2 * tp.limits.dq[0]
    tr = tp.follow(4.0 * t, q, T_tcp, dq0=dq0).trajectory
    assert np.allclose(tr.dq[0], dq0) and np.allclose(tr.q[0], q[0])
    assert np.abs(np.diff(tr.q, axis=0) / np.diff(tr.t)[:, None] - 0.5 * (tr.dq[1:] + tr.dq[:-1])).max() < 1e-2
    later = tr.t > 0.5
    assert np.all(np.abs(tr.dq[later]) <= tp.limits.dq * (1 + 1e-6))
    assert np.allclose(tr.q[-1], q[-1]) and np.abs(tr.dq[-1]).max() == 0.0


def test_a_state_ruckig_refuses_is_a_timing_error():
    from handloop.executive.motion.timing import TimingError

    with pytest.raises(TimingError):
        stop_trajectory(PANDA.home, np.full(7, np.nan), np.zeros(7))


def test_holds_rest_at_the_path_ends(panda):
    tp = TimeParametrizer()
    t, q, T_tcp = paths(panda)[0]
    plain = tp.follow(t, q, T_tcp)
    held = tp.follow(t, q, T_tcp, hold=(0.3, 0.5), speed=0.5)
    wt = held.waypoint_times
    assert wt[0] == pytest.approx(0.6) and held.trajectory.duration == pytest.approx(wt[-1] + 1.0)
    tr = held.trajectory
    before, after = tr.t < wt[0] - 1e-9, tr.t > wt[-1] + 1e-9
    assert np.abs(tr.q[before] - q[0]).max() == 0.0 and np.abs(tr.q[after] - q[-1]).max() < 1e-12
    assert np.abs(tr.dq[before | after]).max() < 1e-12
    assert_within(tr, tp.limits)
    assert plain.waypoint_times[0] == 0.0 and held.tv.shape == plain.tv.shape
