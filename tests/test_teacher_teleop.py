"""The teleoperation pieces: the hand's reach profile, tremor, and the differential IK follower."""

from __future__ import annotations

import numpy as np
import pytest

from handloop.executive import geometry as g
from handloop.sim import panda
from handloop.sim.builder import build_model
from handloop.sim.configurations import scene_for
from handloop.sim.robot import SimClock, SimRobot
from handloop.sim.teleop import CONTROL_DT, DifferentialIK, Reach, Teleop, Tremor, min_jerk

DOWN = np.diag([1.0, -1.0, -1.0])


@pytest.fixture(scope="module")
def ik() -> DifferentialIK:
    return DifferentialIK(build_model(scene_for("crate_to_crate")))


def _reach(**kw) -> Reach:
    T0 = g.transform(DOWN, [0.30, 0.0, 0.45])
    T1 = g.transform(DOWN @ g.rot_z(0.5), [0.55, -0.25, 0.15])
    return Reach(T0, T1, kw.pop("duration", 2.0), **kw)


def test_min_jerk_starts_and_ends_at_rest():
    t = np.linspace(0.0, 1.0, 2001)
    s = min_jerk(t)
    v = np.gradient(s, t)
    assert s[0] == 0.0 and s[-1] == 1.0
    assert abs(v[0]) < 1e-3 and abs(v[-1]) < 1e-3
    assert np.all(np.diff(s) >= 0)
    assert v.max() == pytest.approx(1.875, rel=1e-3)  # the profile's peak speed


def test_reach_goes_from_start_to_goal_pose():
    r = _reach()
    assert np.allclose(r.pose(0.0), r.T0, atol=1e-9)
    assert np.allclose(r.pose(r.duration), r.T1, atol=1e-9)
    assert np.allclose(r.pose(r.duration + 1.0), r.T1, atol=1e-9)  # held afterwards
    p, q = r.sample(np.linspace(0.0, r.duration, 500))
    assert np.allclose(np.linalg.norm(q, axis=1), 1.0)


def test_skew_makes_the_speed_uneven():
    early = _reach(skew=0.8).progress(np.array([1.0]))[0]
    late = _reach(skew=1.25).progress(np.array([1.0]))[0]
    assert early > 0.5 > late  # at half time, a fast-starting hand is past half way


def test_bow_and_bezier_controls_bend_the_path():
    bow = np.array([0.0, 0.0, 0.03])
    straight, bowed = _reach(), _reach(bow=bow)
    mid = straight.duration / 2
    assert bowed.pose(mid)[2, 3] - straight.pose(mid)[2, 3] == pytest.approx(0.03, abs=1e-6)
    up = _reach(controls=(np.array([0.30, 0.0, 0.65]), np.array([0.55, -0.25, 0.35])))
    assert up.pose(mid)[2, 3] > straight.pose(mid)[2, 3] + 0.1
    assert np.allclose(up.pose(up.duration), up.T1, atol=1e-9)


def test_tremor_is_about_a_millimetre_at_a_few_hertz():
    tremor = Tremor(np.random.default_rng(3))
    t = np.arange(0.0, 20.0, CONTROL_DT)
    d = tremor.offsets(t)
    rms = np.sqrt(np.mean(d[:, :3] ** 2, axis=0))
    assert np.allclose(rms, 0.0004, rtol=0.25)
    assert 0.0005 < np.max(np.linalg.norm(d[:, :3], axis=1)) < 0.002  # peaks of 0.5 .. 2 mm
    spectrum = np.abs(np.fft.rfft(d[:, 0]))
    freq = np.fft.rfftfreq(len(t), CONTROL_DT)
    assert 3.0 <= freq[np.argmax(spectrum)] <= 9.0
    assert spectrum[freq > 15.0].max() < 0.01 * spectrum.max()  # band-limited
    again = Tremor(np.random.default_rng(3)).offsets(t[:100])
    assert np.array_equal(again, d[:100])  # one seed, one teacher


def test_ik_reaches_a_pose_and_keeps_joint_limits(ik):
    T = g.transform(DOWN, [0.55, -0.28, 0.05])
    q, err = ik.solve(panda.HOME, T)
    assert err < 1e-4
    assert np.allclose(ik.fk(q)[:3, 3], T[:3, 3], atol=1e-4)
    assert np.all(q >= ik.q_lo) and np.all(q <= ik.q_hi)
    far = g.transform(DOWN, [1.5, 0.0, 0.3])  # out of reach: stays inside the limits, reports the miss
    q, err = ik.solve(panda.HOME, far, iterations=500)
    assert err > 0.3
    assert np.all(q >= ik.q_lo) and np.all(q <= ik.q_hi)


def test_ik_limits_joint_speed_per_step(ik):
    q = panda.HOME.copy()
    p, quat = g.transform_to_pose(g.transform(DOWN, [0.6, 0.3, 0.1]))  # far: the step saturates
    q1 = ik.step(q, p, quat)
    assert np.max(np.abs(q1 - q)) <= np.max(ik.dq_step) + 1e-12
    assert np.max(np.abs(q1 - q)) > 0.5 * np.max(ik.dq_step)


def test_robot_follows_the_streamed_hand_within_a_millimetre():
    sim = SimRobot.from_scene(scene_for("crate_to_crate"))
    clock = SimClock(sim)
    seen: list[float] = []
    teleop = Teleop(sim, clock, DifferentialIK(sim.model), on_step=seen.append)
    T0 = teleop.target
    T1 = g.transform(DOWN @ g.rot_z(-0.3), [0.50, -0.20, 0.25])
    reach = Reach(T0, T1, 1.5)
    teleop.follow_reach(reach)
    assert len(seen) == 1500 and seen[-1] == pytest.approx(1.5, abs=1e-6)  # one physics step per target
    teleop.hold(0.5)
    assert np.linalg.norm(sim.tcp_pose()[:3, 3] - T1[:3, 3]) < 0.001
    assert g.quat_angle(g.matrix_to_quat(sim.tcp_pose()[:3, :3]), g.matrix_to_quat(T1[:3, :3])) < np.radians(0.2)
    pos, rot = teleop.lag()
    assert pos < 1e-4 and rot < 1e-3
    assert not [c for c in sim.contacts() if c.a.startswith(panda.ROBOT_PREFIX)]  # touched nothing
