"""IK along Cartesian paths: reach across the table within the bounds, report what is out of reach."""

from __future__ import annotations

import numpy as np
import pytest

from handloop.executive import geometry as g
from handloop.executive.motion.collision import PlanningScene
from handloop.executive.motion.ik import IKError, IKOptions, PathIK, resample, waypoints
from handloop.executive.motion.kinematics import ArmKinematics, pose_error
from handloop.executive.robot_model import PANDA
from handloop.executive.motion.planner import TrajectoryPlanner, PlanningError
from handloop.executive.motion.allowed import NONE
from handloop.executive.scene import Scene
from handloop.executive.segment import CartesianPath

POS_TOL, ORI_TOL = 1e-3, np.radians(0.5)


@pytest.fixture(scope="module")
def panda() -> ArmKinematics:
    return ArmKinematics()


@pytest.fixture(scope="module")
def ik(panda) -> PathIK:
    return PathIK(panda)


def line(T0: np.ndarray, T1: np.ndarray, duration: float = 2.0, rate: float = 100.0) -> tuple[np.ndarray, np.ndarray]:
    """A minimum-jerk straight line with a yaw turn about world z from pose T0 to T1."""
    t = np.arange(int(duration * rate) + 1) / rate
    u = t / duration
    s = u ** 3 * (10 - 15 * u + 6 * u * u)
    yaw = np.arctan2(T1[1, 0], T1[0, 0]) - np.arctan2(T0[1, 0], T0[0, 0])
    T = np.repeat(T0[None], len(t), axis=0)
    T[:, :3, 3] = T0[:3, 3] + s[:, None] * (T1[:3, 3] - T0[:3, 3])
    for i, si in enumerate(s):
        T[i, :3, :3] = g.rot_z(si * yaw) @ T0[:3, :3]
    return t, T


def table_targets(panda: ArmKinematics) -> list[np.ndarray]:
    """TCP-down poses over the table area in front of the robot, with different yaws."""
    R0 = panda.fk(PANDA.home)[:3, :3]
    out = []
    for x in (0.35, 0.5, 0.65):
        for y in (-0.35, 0.0, 0.35):
            for z in (0.05, 0.25):
                for yaw in (-0.6, 0.6):
                    out.append(g.transform(g.rot_z(yaw) @ R0, np.array([x, y, z])))
    return out


def test_ik_reaches_the_table_area_along_paths_within_the_bounds(panda, ik):
    T_home = panda.fk(PANDA.home)
    for T_goal in table_targets(panda):
        t, T = line(T_home, T_goal)
        tw, Tw = waypoints(t, T, ik.opt)
        res = ik.solve(tw, Tw, PANDA.home)
        dp, da = pose_error(np.array([panda.fk(q) for q in res.q]), Tw)
        assert dp.max() < POS_TOL and da.max() < ORI_TOL
        assert np.all(res.q >= ik.lo - 1e-9) and np.all(res.q <= ik.hi + 1e-9)
        assert np.abs(np.diff(res.q, axis=0)).max() <= ik.opt.max_joint_step
        assert np.allclose(res.q[0], PANDA.home)


def test_single_poses_across_the_table(panda, ik):
    for T_goal in table_targets(panda):
        q = ik.solve_pose(T_goal, PANDA.home)
        dp, da = pose_error(panda.fk(q), T_goal)
        assert dp < POS_TOL and da < ORI_TOL


def test_waypoints_are_evenly_spaced_and_keep_the_ends(panda):
    opt = IKOptions()
    t, T = line(panda.fk(PANDA.home), g.transform(panda.fk(PANDA.home)[:3, :3], np.array([0.5, 0.3, 0.1])))
    w = resample(t, T, opt)
    tw, Tw = w.t, w.T
    # The end poses are the path's own; the near-rest ends of the minimum-jerk profile (below
    # rest_speed) are holds before and after, not interpolated motion.
    assert np.allclose(Tw[0], T[0]) and np.allclose(Tw[-1], T[-1])
    assert tw[0] - t[0] == pytest.approx(w.hold[0]) and t[-1] - tw[-1] == pytest.approx(w.hold[1])
    assert 0.0 < w.hold[0] < 0.15 and 0.0 < w.hold[1] < 0.15
    dp, da = pose_error(Tw[1:], Tw[:-1])
    assert dp.max() <= opt.spacing + 1e-9 and da.max() <= opt.angle_spacing + 1e-9
    assert np.diff(tw).max() <= opt.max_dt + 1e-9
    # Even spacing: no waypoint step is much shorter than the rest.
    units = np.maximum(dp / opt.spacing, np.diff(tw) / opt.max_dt)
    assert units.min() > 0.9 * units.max()


def test_pauses_are_holds_or_one_waypoint_interval(panda):
    opt = IKOptions()
    T0, T1 = panda.fk(PANDA.home), g.transform(panda.fk(PANDA.home)[:3, :3], np.array([0.5, 0.3, 0.1]))
    t, T = line(T0, T1)
    rest = np.arange(1, 101) / 100.0  # one second at rest
    # At the end: a hold after the last waypoint.
    w = resample(np.concatenate([t, t[-1] + rest]), np.concatenate([T, np.repeat(T[-1:], len(rest), axis=0)]), opt)
    assert w.hold[1] == pytest.approx(1.0 + resample(t, T, opt).hold[1]) and len(w.t) == len(resample(t, T, opt).t)
    # Between two motions: one waypoint interval across the pause, no waypoint inside it.
    t2, T2 = line(T1, T0)
    tt = np.concatenate([t, t[-1] + rest, t[-1] + rest[-1] + t2[1:]])
    TT = np.concatenate([T, np.repeat(T[-1:], len(rest), axis=0), T2[1:]])
    w = resample(tt, TT, opt)
    inside = (w.t > t[-1] + 0.01) & (w.t < t[-1] + 0.99)
    assert not inside.any()
    assert np.diff(w.t).max() > 1.0


def test_unreachable_pose_is_reported_with_sample_and_pose(panda, ik):
    T_home = panda.fk(PANDA.home)
    far = g.transform(T_home[:3, :3], np.array([1.4, 0.0, 0.3]))  # beyond the arm's 0.85 m reach
    t, T = line(T_home, far)
    tw, Tw = waypoints(t, T, ik.opt)
    with pytest.raises(IKError) as e:
        ik.solve(tw, Tw, PANDA.home)
    assert 0 < e.value.sample < len(tw)
    assert e.value.pose.shape == (4, 4)
    assert "unreachable" in e.value.reason or "jump" in e.value.reason or "exceeds" in e.value.reason


def test_planner_reports_unreachable_with_step_part_sample_pose(panda):
    T_home = panda.fk(PANDA.home)
    far = g.transform(T_home[:3, :3], np.array([1.4, 0.0, 0.3]))
    t, T = line(T_home, far)
    planner = TrajectoryPlanner(panda=panda)
    scene = PlanningScene.from_scene(Scene([], []))
    with pytest.raises(PlanningError) as e:
        planner.plan("approach", [CartesianPath("approach.1", t, T)], PANDA.home, scene, NONE)
    err = e.value
    assert err.kind == "unreachable" and err.step == "approach" and err.part == "approach.1"
    assert 0 < err.sample < len(t)
    assert err.pose.shape == (4, 4) and err.bodies is None
    assert err.message.startswith(f"approach: sample {err.sample} of approach.1: ")


def test_path_must_start_at_the_tcp(panda, ik):
    T_home = panda.fk(PANDA.home)
    T0 = T_home.copy()
    T0[0, 3] += 0.05
    t, T = line(T0, T_home)
    with pytest.raises(IKError) as e:
        ik.solve(*waypoints(t, T, ik.opt), PANDA.home)
    assert e.value.sample == 0 and "50.0 mm" in e.value.reason


def test_posture_stays_comfortable_when_the_tcp_comes_back(panda, ik):
    # Out and back: the nullspace term keeps the arm from drifting into another posture.
    T_home = panda.fk(PANDA.home)
    T_goal = g.transform(g.rot_z(0.8) @ T_home[:3, :3], np.array([0.55, -0.3, 0.1]))
    t1, T1 = line(T_home, T_goal)
    t2, T2 = line(T_goal, T_home)
    out = ik.solve(*waypoints(t1, T1, ik.opt), PANDA.home)
    back = ik.solve(*waypoints(t2, T2, ik.opt), out.q[-1])
    assert np.abs(back.q[-1] - PANDA.home).max() < 0.25


def test_coarse_waypoints_take_more_newton_steps_and_stay_within_bounds(panda):
    coarse = PathIK(panda, options=IKOptions(spacing=0.08, angle_spacing=0.3, max_dt=1.0))
    T_home = panda.fk(PANDA.home)
    T_goal = g.transform(g.rot_z(0.6) @ T_home[:3, :3], np.array([0.6, -0.3, 0.1]))
    t, T = line(T_home, T_goal)
    tw, Tw = waypoints(t, T, coarse.opt)
    res = coarse.solve(tw, Tw, PANDA.home)
    assert res.iterations > len(tw)  # more than one Newton step per waypoint was needed
    dp, da = pose_error(np.array([panda.fk(q) for q in res.q]), Tw)
    assert dp.max() < POS_TOL and da.max() < ORI_TOL



@pytest.mark.parametrize("peak_deg_s", [95.0, 105.0, 110.0, 114.0, 120.0])
def test_a_hand_turn_is_interpolated_along_the_geodesic_at_any_rate(panda, ik, peak_deg_s):
    """Waypoints between path samples are rotations (never a blend of matrices), so a plain
    90 deg turn on the spot is planned whatever its speed (105-114 deg/s used to be refused)."""
    T0 = panda.fk(PANDA.home)
    duration = 1.875 * 90.0 / peak_deg_s  # a minimum-jerk turn peaks at 1.875 x its mean rate
    t, T = line(T0, g.transform(g.rot_z(np.pi / 2) @ T0[:3, :3], T0[:3, 3]), duration, rate=100.0)
    w = resample(t, T, ik.opt)
    R = w.T[:, :3, :3]
    assert np.abs(np.einsum("nji,njk->nik", R, R) - np.eye(3)).max() < 1e-9
    res = ik.solve(w.t, w.T, PANDA.home)
    assert res.ori_err.max() < 0.1 * ORI_TOL
