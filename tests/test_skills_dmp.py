"""Position and quaternion DMPs: reproduction, new goals, rotations, rest at the ends, serialisation."""

from __future__ import annotations

import json

import numpy as np
import pytest

from handloop.executive.geometry import quat_angle, quat_exp, quat_mul
from handloop.skills.dmp import DMPError, PositionDMP, QuaternionDMP


def _path(t: np.ndarray) -> np.ndarray:
    """A curved 3-D reach that starts and ends at rest (the shape of an approach)."""
    x = t / t[-1]
    s = 10 * x**3 - 15 * x**4 + 6 * x**5
    return np.stack([0.3 * s, 0.1 * np.sin(np.pi * s), 0.25 * np.sin(np.pi * s) ** 2 + 0.05 * s], axis=1)


def _rotations(t: np.ndarray) -> np.ndarray:
    x = t / t[-1]
    s = 10 * x**3 - 15 * x**4 + 6 * x**5
    r = np.stack([0.5 * s, 0.3 * np.sin(np.pi * s), 0.8 * s], axis=1)  # up to ~55 deg
    return quat_mul(np.array([0.0, 1.0, 0.0, 0.0]), quat_exp(r))  # gripper pointing down, then turning


@pytest.fixture(scope="module")
def demo() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    t = np.linspace(0.0, 3.0, 3001)  # 3 s at 1 kHz
    return t, _path(t), _rotations(t)


def test_position_reproduces_the_demonstration_within_1mm(demo):
    t, y, _ = demo
    dmp = PositionDMP.fit(t, y, n_basis=30)
    tr, yr = dmp.rollout()
    assert tr[0] == 0.0 and tr[-1] == pytest.approx(3.0) and len(tr) == len(t)
    assert np.linalg.norm(yr - y, axis=1).max() < 1e-3


def test_position_fits_uneven_100hz_timestamps():
    rng = np.random.default_rng(3)
    t = np.cumsum(np.r_[0.0, rng.uniform(0.007, 0.01, 400)])
    y = _path(t)
    tr, yr = PositionDMP.fit(t, y, n_basis=40).rollout(dt=0.001)
    resampled = np.stack([np.interp(t, tr, yr[:, k]) for k in range(3)], axis=1)
    assert np.linalg.norm(resampled - y, axis=1).max() < 1e-3


def test_goal_shifted_by_10cm_is_reached_within_1mm(demo):
    t, y, _ = demo
    dmp = PositionDMP.fit(t, y, n_basis=30)
    for shift in ([0.1, 0, 0], [0, 0.1, 0], [0, 0, -0.1], [-0.07, 0.07, 0]):
        goal = y[-1] + np.array(shift)
        _, yr = dmp.rollout(goal=goal)
        assert np.linalg.norm(yr[-1] - goal) < 1e-3, shift
        assert np.linalg.norm(yr[0] - y[0]) < 1e-9


def test_translated_start_and_goal_keep_the_shape(demo):
    """Forcing in absolute units: moving start and goal together moves the whole path."""
    t, y, _ = demo
    dmp = PositionDMP.fit(t, y, n_basis=30)
    delta = np.array([0.05, -0.12, 0.03])
    _, yr = dmp.rollout(start=y[0] + delta, goal=y[-1] + delta)
    assert np.linalg.norm(yr - (y + delta), axis=1).max() < 1e-3


def test_new_start_blends_into_the_taught_path(demo):
    t, y, _ = demo
    dmp = PositionDMP.fit(t, y, n_basis=30)
    start = y[0] + np.array([0.0, 0.1, 0.0])
    _, yr = dmp.rollout(start=start)
    assert np.linalg.norm(yr[0] - start) < 1e-9
    assert np.linalg.norm(yr[-1] - y[-1]) < 1e-3
    late = slice(int(0.6 * len(t)), None)  # the goal end follows the demonstration closely
    assert np.linalg.norm(yr[late] - y[late], axis=1).max() < 5e-3


def test_endpoints_are_at_rest(demo):
    t, y, _ = demo
    dmp = PositionDMP.fit(t, y, n_basis=30)
    for goal in (None, y[-1] + [0.1, 0.0, 0.05]):
        tr, yr = dmp.rollout(goal=goal)
        v = np.linalg.norm(np.diff(yr, axis=0), axis=1) / np.diff(tr)
        assert v[0] < 1e-3 and v[-1] < 5e-3  # m/s
        assert v.max() > 0.1


def test_new_duration_scales_time(demo):
    t, y, _ = demo
    dmp = PositionDMP.fit(t, y, n_basis=30)
    tr, yr = dmp.rollout(duration=6.0, dt=0.002)
    assert tr[-1] == pytest.approx(6.0)
    assert np.linalg.norm(yr - y, axis=1).max() < 1e-3  # same samples, half the speed


def test_quaternion_reproduces_within_half_a_degree(demo):
    t, _, q = demo
    dmp = QuaternionDMP.fit(t, q, n_basis=30)
    _, qr = dmp.rollout()
    assert np.degrees(quat_angle(qr, q)).max() < 0.5


def test_quaternion_goal_45deg_away_reached_with_unit_norm(demo):
    t, _, q = demo
    dmp = QuaternionDMP.fit(t, q, n_basis=30)
    for axis in np.eye(3):
        goal = quat_mul(q[-1], quat_exp(np.radians(45.0) * axis))
        _, qr = dmp.rollout(goal=goal)
        assert np.degrees(quat_angle(qr[-1], goal)) < 0.5
        assert np.degrees(quat_angle(qr[0], q[0])) < 1e-4  # arccos resolution
        assert np.abs(np.linalg.norm(qr, axis=1) - 1.0).max() < 1e-12


def test_quaternion_rotated_task_keeps_its_shape(demo):
    """Start and goal turned alike (a turned source): the whole path turns with them."""
    t, _, q = demo
    dmp = QuaternionDMP.fit(t, q, n_basis=30)
    turn = quat_exp(np.array([0.0, 0.0, np.radians(45.0)]))
    _, qr = dmp.rollout(start=quat_mul(turn, q[0]), goal=quat_mul(turn, q[-1]))
    assert np.degrees(quat_angle(qr, quat_mul(turn, q))).max() < 0.5


def test_quaternion_sign_of_the_input_does_not_matter(demo):
    t, _, q = demo
    flipped = q.copy()
    flipped[::7] *= -1.0
    _, a = QuaternionDMP.fit(t, q).rollout()
    _, b = QuaternionDMP.fit(t, flipped).rollout()
    assert np.degrees(quat_angle(a, b)).max() < 1e-4


def test_dict_round_trip_gives_the_same_rollout(demo):
    t, y, q = demo
    for cls, data in ((PositionDMP, y), (QuaternionDMP, q)):
        dmp = cls.fit(t, data, n_basis=25)
        copy = cls.from_dict(json.loads(json.dumps(dmp.to_dict())))
        goal = None if cls is QuaternionDMP else data[-1] + 0.05
        a = dmp.rollout(goal=goal, duration=2.0)[1]
        b = copy.rollout(goal=goal, duration=2.0)[1]
        assert np.array_equal(a, b)
        assert copy.n_basis == 25


def test_from_dict_rejects_wrong_parameters(demo):
    t, y, _ = demo
    d = PositionDMP.fit(t, y).to_dict()
    with pytest.raises(DMPError, match="quaternion"):
        QuaternionDMP.from_dict(d)
    bad = dict(d, weights=[[1.0, 2.0]])
    with pytest.raises(DMPError, match="weights"):
        PositionDMP.from_dict(bad)
    missing = {k: v for k, v in d.items() if k != "K"}
    with pytest.raises(DMPError, match="'K'"):
        PositionDMP.from_dict(missing)


def test_bad_inputs_are_named():
    t = np.linspace(0, 1, 50)
    with pytest.raises(DMPError, match="increase strictly.*sample 10"):
        PositionDMP.fit(np.r_[t[:10], t[9:49]], np.zeros((50, 3)))
    with pytest.raises(DMPError, match=r"y must have shape \(50, d\)"):
        PositionDMP.fit(t, np.zeros((49, 3)))
    with pytest.raises(DMPError, match="norm"):
        QuaternionDMP.fit(t, np.tile([1.0, 1.0, 0.0, 0.0], (50, 1)))
    with pytest.raises(DMPError, match="n_basis"):
        PositionDMP.fit(t, np.zeros((50, 3)), n_basis=2)
    dmp = PositionDMP.fit(t, np.zeros((50, 3)))
    with pytest.raises(DMPError, match="goal must be 3"):
        dmp.rollout(goal=[1.0, 2.0])
    with pytest.raises(DMPError, match="duration"):
        dmp.rollout(duration=-1.0)


def test_trajectory_fit_ignores_a_hand_tremor():
    t = np.linspace(0.0, 3.0, 301)
    clean = _path(t)
    tremor = 0.0004 * np.sin(2 * np.pi * 9.0 * t)[:, None] * np.array([1.0, 0.6, 0.3])
    forcing = PositionDMP.fit(t, clean + tremor, n_basis=40).rollout(dt=0.01)[1]
    trajectory = PositionDMP.fit(t, clean + tremor, n_basis=40, method="trajectory").rollout(dt=0.01)[1]
    err_forcing = np.linalg.norm(forcing - clean, axis=1).max()
    err_trajectory = np.linalg.norm(trajectory - clean, axis=1).max()
    assert err_trajectory < 0.5e-3  # below the tremor's own amplitude
    assert err_trajectory < 0.5 * err_forcing  # tremor velocity at the start misleads the forcing fit


def test_trajectory_fit_is_exact_on_clean_data_and_generalises(demo):
    t, y, q = demo
    dmp = PositionDMP.fit(t[::10], y[::10], n_basis=30, method="trajectory")
    _, yr = dmp.rollout(dt=0.01)
    assert np.linalg.norm(yr - y[::10], axis=1).max() < 1e-4
    goal = y[-1] + np.array([0.0, 0.1, 0.0])
    assert np.linalg.norm(dmp.rollout(goal=goal)[1][-1] - goal) < 1e-3
    qd = QuaternionDMP.fit(t[::10], q[::10], n_basis=30, method="trajectory")
    assert np.degrees(quat_angle(qd.rollout(dt=0.01)[1], q[::10])).max() < 0.05
    fine = PositionDMP.fit(t, y, n_basis=30, method="trajectory")  # 1 kHz: fitted on a coarser grid
    assert np.linalg.norm(fine.rollout()[1] - y, axis=1).max() < 1e-4


@pytest.mark.parametrize("turn_deg", [175.0, 180.0, 190.0, 230.0])
def test_a_half_turn_is_learned_the_way_the_teacher_turned(turn_deg):
    """A wrist turned 180 deg or a little more: the log map's shortest rotation flips near the
    start; the primitive must still turn the taught way round (it turned back, 170 deg off)."""
    t = np.linspace(0.0, 2.0, 401)
    u = t / 2.0
    angle = np.radians(turn_deg) * (10 * u**3 - 15 * u**4 + 6 * u**5)
    q0 = np.array([0.0, 1.0, 0.0, 0.0])  # pointing down
    q = quat_mul(quat_exp(angle[:, None] * np.array([0.0, 0.0, 1.0])), q0)
    dmp = QuaternionDMP.fit(t, q, n_basis=30, method="trajectory")
    _, qr = dmp.rollout(dt=0.005)
    assert np.degrees(quat_angle(qr, q)).max() < 1.0
    # A new start 20 deg further round keeps turning the same way.
    start = quat_mul(quat_exp(np.radians(-20.0) * np.array([0.0, 0.0, 1.0])), q0)
    _, qs = dmp.rollout(start=start, dt=0.005)
    turned = float(np.sum(quat_angle(qs[1:], qs[:-1])))
    assert abs(turned - np.radians(turn_deg + 20.0)) < np.radians(2.0)
