"""The scripted teacher demonstrates crate_to_crate and shelf_to_crate in the sim (config 1)."""

from __future__ import annotations


import numpy as np
import pytest

from handloop.executive import geometry as g
from handloop.executive.motion.kinematics import ArmKinematics
from handloop.sim import panda
from handloop.sim.configurations import BLOCK, SINK, scene_for
from handloop.sim.observe import observe
from handloop.sim.robot import SimRobot
from handloop.cli import main
from handloop.sim.teacher import MoveTo, Pause, Person, TeachError, Teacher, check_success, demonstrate, pick_from_above
from handloop.skills.demonstration import Demonstration
from handloop.skills.segmentation import TASK_RULES, segment


@pytest.fixture(scope="module")
def crate():
    return demonstrate("crate_to_crate", config=1, seed=0)


@pytest.fixture(scope="module")
def shelf():
    return demonstrate("shelf_to_crate", config=1, seed=0)


def _block_in_sink(lesson) -> None:
    """Independently of the teacher's own judgement: all block corners inside the sink, let go."""
    obs = observe(lesson.sim)
    T = obs.blocks[BLOCK]
    corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]) * 0.02
    sink = lesson.scene.container(SINK)
    assert all(sink.contains_point(obs.containers[SINK], T[:3, :3] @ c + T[:3, 3], margin=0.003) for c in corners)
    assert obs.block_speeds[BLOCK][0] < 0.005
    assert BLOCK not in obs.finger_contacts
    assert lesson.verdict.success and not lesson.verdict.collisions


def _check_pick_and_place(lesson, task: str) -> None:
    demo = lesson.demo
    assert demo.rate_hz >= 100.0
    assert np.all(np.diff(demo.t) > 0)
    assert [m.step for m in demo.marks] == list(TASK_RULES[task])
    assert [e.kind for e in demo.events] == ["grasp", "release"]
    grasp, release = demo.events
    marks = {m.step: m.t for m in demo.marks}
    assert marks["pickup"] == pytest.approx(grasp.t) and marks["leave"] == pytest.approx(release.t)
    assert grasp.width == pytest.approx(0.04, abs=0.002) and grasp.force > 0
    assert release.width == pytest.approx(panda.MAX_WIDTH)
    # The grasp happened near the source and the release near the sink.
    i, j = demo.index_at(grasp.t), demo.index_at(release.t)
    src, snk = demo.T_world_source[:3, 3], demo.T_world_sink[:3, 3]
    assert np.linalg.norm(demo.position[i, :2] - src[:2]) < 0.15
    assert np.linalg.norm(demo.position[j, :2] - snk[:2]) < 0.05
    # The gripper held the block in between: its width stayed at the block's.
    assert np.all(np.abs(demo.gripper_width[i + 250 : j] - 0.04) < 0.002)
    _block_in_sink(lesson)


def test_crate_demonstration_has_the_six_rules_and_puts_the_block_in_the_sink(crate):
    _check_pick_and_place(crate, "crate_to_crate")


def test_shelf_demonstration_has_the_six_rules_and_puts_the_block_in_the_sink(shelf):
    _check_pick_and_place(shelf, "shelf_to_crate")


def test_shelf_block_was_lifted_over_the_lip_and_pulled_out(shelf):
    demo = shelf.demo
    shelf_spec = shelf.scene.container("source")
    front = -(shelf_spec.inner[0] / 2 + shelf_spec.wall)
    i = demo.index_at(demo.events[0].t)
    k = demo.index_at(next(m.t for m in demo.marks if m.step == "move"))
    p_src = (g.inverse(demo.T_world_source) @ np.c_[demo.position[i:k], np.ones(k - i)].T).T[:, :3]
    # While the block is in the shelf it rises over the lip but stays well under the board.
    inside = p_src[:, 0] > front + 0.02
    lift = p_src[inside, 2].max() - p_src[0, 2]
    assert shelf_spec.lip < lift < 0.04
    # Pickup ends out in front of the shelf, the block hanging above the shelf's height.
    assert p_src[-1, 0] < front - 0.05
    assert p_src[-1, 2] > shelf_spec.outer[2] + 0.03
    # At the grasp the hand points into the shelf (its +x) and down, not straight down.
    z_tool = (g.inverse(demo.T_world_source)[:3, :3] @ g.quat_to_matrix(demo.quaternion[i]))[:, 2]
    assert z_tool[0] > 0.5 and -0.9 < z_tool[2] < -0.3


def test_recorded_tcp_is_the_robot_forward_kinematics(crate):
    demo = crate.demo
    arm = ArmKinematics()
    for i in np.linspace(0, len(demo.t) - 1, 7).astype(int):
        T = arm.fk(demo.joints[i])
        assert np.allclose(T[:3, 3], demo.position[i], atol=1e-6)
        assert g.quat_angle(g.matrix_to_quat(T[:3, :3]), demo.quaternion[i]) < 1e-5


def test_demonstration_starts_and_ends_at_home_at_rest_with_tremor(crate):
    demo = crate.demo
    home = ArmKinematics().fk(panda.HOME)[:3, 3]
    assert np.linalg.norm(demo.position[0] - home) < 0.002
    assert np.linalg.norm(demo.position[-1] - home) < 0.003
    speed = np.linalg.norm(np.diff(demo.smoothed(0.05).position, axis=0), axis=1) * demo.rate_hz
    assert speed[-50:].max() < 0.02 and speed.max() > 0.2  # at rest as segmentation counts it (tremor only)
    # While the teacher waits before grasping, the hand still trembles (sub-millimetre).
    g0 = demo.index_at(demo.events[0].t)
    still = demo.position[g0 - 100 : g0]
    jitter = np.linalg.norm(still - still.mean(axis=0), axis=1)
    assert 2e-5 < jitter.max() < 0.002


def test_segmentation_cuts_the_demonstration_at_the_marks(crate):
    seg = segment(crate.demo)
    assert seg.method == "marked"
    assert [r.step for r in seg.rules] == list(TASK_RULES["crate_to_crate"])
    assert [r.frame for r in seg.rules] == ["source", "source", "world", "sink", "sink", "world"]


def test_human_timing_differs_by_seed():
    a, b = Person(np.random.default_rng(1)), Person(np.random.default_rng(2))
    da = [a.seconds(1.0) for _ in range(10)]
    db = [b.seconds(1.0) for _ in range(10)]
    assert da != db
    assert all(0.85 <= d <= 1.2 for d in da + db)
    assert len(set(np.round(da, 6))) == 10  # each reach takes its own time


def test_a_failed_demonstration_raises():
    scene = scene_for("crate_to_crate")
    sim = SimRobot.from_scene(scene)
    teacher = Teacher(sim, Person(np.random.default_rng(0)))
    pick = pick_from_above(scene.container("source"), scene.block(BLOCK))
    teacher.perform(pick.steps + [Pause(0.2)])  # picks the block up and keeps it
    with pytest.raises(TeachError, match="not inside sink"):
        check_success(teacher, "crate_to_crate", scene)


def test_a_hand_the_robot_cannot_follow_raises():
    sim = SimRobot.from_scene(scene_for("crate_to_crate"))
    teacher = Teacher(sim, Person(np.random.default_rng(0)))
    far = g.transform(np.diag([1.0, -1.0, -1.0]), [1.3, 0.0, 0.3])
    with pytest.raises(TeachError, match="cannot follow"):
        teacher.perform([MoveTo(far, 1.0, what="far away")])


def test_teach_command_writes_a_loadable_demonstration(tmp_path, capsys):
    out = tmp_path / "crate.demo.json.gz"
    assert main(["teach", "--task", "crate_to_crate", "--out", str(out), "--seed", "3"]) == 0
    demo = Demonstration.load(out)
    assert demo.task.kind == "crate_to_crate" and demo.metadata["seed"] == 3
    assert [m.step for m in demo.marks] == list(TASK_RULES["crate_to_crate"])
    err = capsys.readouterr().err
    assert "mark: approach" in err and "judged successful" in err


def test_teach_command_refuses_a_directory_as_output(tmp_path, capsys):
    assert main(["teach", "--task", "crate_to_crate", "--out", str(tmp_path)]) == 1
    assert "is a directory" in capsys.readouterr().err
