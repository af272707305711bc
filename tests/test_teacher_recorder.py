"""The demonstration recorder: samples the sim robot at 250 Hz, keeps marks, events and intervals."""

from __future__ import annotations

import numpy as np
import pytest

from handloop.sim.configurations import BLOCK, SINK, SOURCE, scene_for
from handloop.sim.recorder import RATE_HZ, Recorder
from handloop.sim.robot import SimRobot
from handloop.skills.demonstration import Demonstration


@pytest.fixture()
def recorded():
    scene = scene_for("shelf_to_crate")
    sim = SimRobot.from_scene(scene)
    rec = Recorder(sim)
    rec.mark("approach")
    for k in range(1000):  # one second of physics
        if k == 400:
            sim.gripper_grasp(0.04, 20.0)
            rec.gripper_command = 0.04
            rec.event(sim.time, "grasp", 0.04, 20.0)
            rec.mark("pickup")
        sim.step()
        rec.on_step(sim.time)
    return scene, sim, rec


def test_samples_at_250_hz_of_sim_time(recorded):
    scene, sim, rec = recorded
    demo = rec.finish("shelf_to_crate", scene)
    assert RATE_HZ >= 100.0
    assert len(demo.t) == 251  # t = 0 and every 4 ms up to 1 s
    assert np.allclose(np.diff(demo.t), 1.0 / RATE_HZ, atol=1e-9)
    assert demo.rate_hz == pytest.approx(250.0)


def test_samples_are_what_the_robot_did(recorded):
    scene, sim, rec = recorded
    demo = rec.finish("shelf_to_crate", scene)
    assert np.allclose(demo.position[-1], sim.tcp_pose()[:3, 3])
    assert np.allclose(demo.joints[-1], sim.joint_positions())
    assert demo.gripper_width[-1] == pytest.approx(sim.gripper_width())
    assert demo.gripper_width[0] == pytest.approx(0.08, abs=1e-3)
    assert demo.gripper_width[-1] < 0.03  # closing on nothing at 0.1 m/s since t = 0.4 s
    assert demo.gripper_command[0] == pytest.approx(0.08, abs=1e-3)
    assert demo.gripper_command[-1] == pytest.approx(0.04)


def test_marks_events_and_task_come_from_the_buttons_and_the_scene(recorded):
    scene, sim, rec = recorded
    demo = rec.finish("shelf_to_crate", scene, {"teacher": "test"})
    assert [m.step for m in demo.marks] == ["approach", "pickup"]
    assert demo.marks[1].t == pytest.approx(0.4)
    assert [(e.kind, e.width, e.force) for e in demo.events] == [("grasp", 0.04, 20.0)]
    assert demo.task.kind == "shelf_to_crate"
    assert (demo.task.source_id, demo.task.source_kind, demo.task.sink_id, demo.task.sink_kind) == (SOURCE, "shelf", SINK, "crate")
    assert demo.task.object_id == BLOCK and demo.task.object_size == (0.04, 0.04, 0.04)
    assert np.allclose(demo.T_world_source, scene.container(SOURCE).T_world)
    assert np.allclose(demo.T_world_sink, scene.container(SINK).T_world)
    assert demo.metadata == {"teacher": "test"}
    assert rec.intervals() == [(0.0, pytest.approx(0.4), "approach"), (pytest.approx(0.4), pytest.approx(1.0), "pickup")]


def test_finishing_twice_does_not_repeat_a_sample(recorded, tmp_path):
    scene, sim, rec = recorded
    rec.finish("shelf_to_crate", scene)
    demo = rec.finish("shelf_to_crate", scene)  # would raise on a repeated time stamp
    path = demo.save(tmp_path / "d.json")
    assert len(Demonstration.load(path).t) == len(demo.t)
