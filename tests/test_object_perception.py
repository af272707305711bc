"""Blocks located from MuJoCo renders of the markers on their tops: within the error docs/objects.md
states, over configurations and seeds; a block on another one block high, a block fallen onto the
table there; a tipped block, a marker of another size, a stack too high, a marker that belongs
to no object and a block that moves between frames are refused with their reasons."""

import dataclasses

import mujoco
import numpy as np
import pytest

from handloop.executive import geometry as g
from handloop.executive.perception.camera import CameraModel
from handloop.executive.perception.locate import PerceptionSource
from handloop.executive.perception.objects import (FIRST_OBJECT_MARKER, OBJECT_SCALE, TABLE, ObjectLocator, ObjectPerceptionError,
                                                   not_located_objects, object_camera, object_markers)
from handloop.sim.configurations import SINK, SOURCE, objects_scene
from handloop.sim.observe import observe
from handloop.sim.render import render
from handloop.sim.robot import SimRobot

# docs/objects.md, "Blocks from the camera": the stated error of a located block on clean renders.
MAX_POSITION_MM = 0.5
MAX_YAW_DEG = 0.2


def _containers(scene, sim) -> dict:
    est = PerceptionSource.for_scene(scene, lambda: render(sim), n_frames=1).locate()
    assert all(e.located for e in est), [e.reason for e in est]
    return {e.id: e.T_world for e in est}


def _locator(scene, sim, n_frames: int = 1, scene_of_registry=None, grab=None) -> ObjectLocator:
    camera = object_camera(CameraModel.from_spec(scene.camera))
    grab = grab or (lambda: render(sim, width=camera.width, height=camera.height))
    return ObjectLocator(camera, scene_of_registry or scene, grab, n_frames)


def _set_block(sim, block: str, T: np.ndarray) -> None:
    _, qadr, _ = sim.index.blocks[block]
    sim.data.qpos[qadr:qadr + 3] = T[:3, 3]
    sim.data.qpos[qadr + 3:qadr + 7] = g.matrix_to_quat(T[:3, :3])
    mujoco.mj_forward(sim.model, sim.data)


def _errors(estimates, sim):
    truth = observe(sim).blocks
    out = []
    for e in estimates:
        x, y, yaw = g.planar_of(truth[e.id])
        dyaw = np.degrees(abs(np.arctan2(np.sin(e.pose[2] - yaw), np.cos(e.pose[2] - yaw))))
        out.append((1000 * np.hypot(e.pose[0] - x, e.pose[1] - y), dyaw))
    return np.array(out)


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 3])
def test_blocks_are_located_within_the_stated_error(seed):
    for k in (1, 4, 6, 8):
        scene = objects_scene(k, 6, seed)
        sim = SimRobot.from_scene(scene, settle=0.0)
        est = _locator(scene, sim).locate(_containers(scene, sim))
        assert not_located_objects(est) == [], (k, seed)
        assert {e.container for e in est} == {SOURCE}
        err = _errors(est, sim)
        assert err[:, 0].max() < MAX_POSITION_MM and err[:, 1].max() < MAX_YAW_DEG, (k, seed, err)


def test_a_block_in_the_sink_is_located_there_with_its_full_yaw():
    scene = objects_scene(2, 3, 1)
    sim = SimRobot.from_scene(scene, settle=0.0)
    containers = _containers(scene, sim)
    sink = scene.container(SINK)
    # Turned 120 deg: a square block looks the same at 30 deg, its marker does not.
    _set_block(sim, "block_2", containers[SINK] @ g.planar(0.05, -0.04, np.radians(120), z=sink.floor_z + 0.02))
    est = {e.id: e for e in _locator(scene, sim).locate(containers)}
    assert est["block_2"].located and est["block_2"].container == SINK
    assert abs(est["block_2"].z - observe(sim).blocks["block_2"][2, 3]) < 1e-3
    err = _errors([est["block_2"]], sim)
    assert err[0, 0] < MAX_POSITION_MM and err[0, 1] < MAX_YAW_DEG


def test_a_block_on_another_block_is_located_one_block_high():
    scene = objects_scene(1, 3, 0)
    sim = SimRobot.from_scene(scene, settle=0.0)
    below = observe(sim).blocks["block_1"]
    _set_block(sim, "block_2", below @ g.transform(p=[0.0, 0.0, 0.04]))
    est = {e.id: e for e in _locator(scene, sim).locate(_containers(scene, sim))}
    # The one below is hidden: whether that is right is the world state's to say (executive.observe).
    assert est["block_1"].status == "not_seen" and "marker 40 is not seen" in est["block_1"].reason
    assert est["block_2"].located and est["block_2"].level == 1 and est["block_2"].container == SOURCE
    assert abs(est["block_2"].z - observe(sim).blocks["block_2"][2, 3]) < 1e-3
    err = _errors([est["block_2"]], sim)
    assert err[0, 0] < MAX_POSITION_MM and err[0, 1] < MAX_YAW_DEG
    assert est["block_3"].located and est["block_3"].level == 0


def test_a_marker_of_another_size_and_a_stack_too_high_are_refused_for_their_size():
    scene = objects_scene(1, 4, 0)
    larger = dataclasses.replace(scene, blocks=[dataclasses.replace(b, size=(0.044, 0.044, 0.044)) if b.id == "block_2" else b
                                                for b in scene.blocks])
    sim = SimRobot.from_scene(larger, settle=0.0)  # its marker is printed 10 % larger than perception was told
    T = observe(sim).blocks["block_1"]
    _set_block(sim, "block_3", T @ g.transform(p=[0.0, 0.0, 0.04]))
    _set_block(sim, "block_4", T @ g.transform(p=[0.0, 0.0, 0.08]))  # three high: the loop stacks two at most
    est = {e.id: e for e in _locator(scene, sim).locate(_containers(scene, sim))}
    assert est["block_2"].status == "rejected"
    assert "larger than printed at source's floor, " in est["block_2"].reason
    assert "larger 1 block above it (limit 3 %): no block can stand at its height in source" in est["block_2"].reason
    assert est["block_4"].status == "rejected" and "higher than 2 blocks" in est["block_4"].reason


def test_a_tipped_block_is_refused_and_a_fallen_one_is_found_on_the_table():
    scene = objects_scene(1, 3, 0)
    sim = SimRobot.from_scene(scene, settle=0.0)
    T = observe(sim).blocks["block_1"]
    # On one edge, turned 40 deg about its x axis.
    c, s = np.cos(np.radians(40)), np.sin(np.radians(40))
    _set_block(sim, "block_1", T @ g.transform(np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])))
    _set_block(sim, "block_3", g.planar(0.45, 0.0, np.radians(20), z=0.02))  # on the table between the crates
    est = {e.id: e for e in _locator(scene, sim).locate(_containers(scene, sim))}
    assert est["block_1"].status == "rejected" and "tilts" in est["block_1"].reason
    assert est["block_3"].located and est["block_3"].container == TABLE and est["block_3"].level == 0
    assert abs(est["block_3"].z - 0.02) < 1e-6
    err = _errors([est["block_3"]], sim)
    assert err[0, 0] < MAX_POSITION_MM and err[0, 1] < MAX_YAW_DEG
    assert est["block_2"].located


def test_a_marker_of_no_object_rejects_the_picture():
    scene = objects_scene(3, 4, 0)
    sim = SimRobot.from_scene(scene, settle=0.0)
    fewer = objects_scene(3, 3, 0)  # perception told of three blocks, four are in view
    est = _locator(fewer, sim, scene_of_registry=fewer).locate(_containers(scene, sim))
    assert len(est) == 3 and all(e.status == "rejected" for e in est)
    assert f"object marker(s) {FIRST_OBJECT_MARKER + 3} in view belong to no object" in est[0].reason


def test_a_block_that_moves_between_frames_is_refused():
    scene = objects_scene(1, 2, 0)
    sim = SimRobot.from_scene(scene, settle=0.0)
    containers = _containers(scene, sim)
    T = observe(sim).blocks["block_1"]
    frame = [0]
    camera = object_camera(CameraModel.from_spec(scene.camera))

    def grab():
        frame[0] += 1
        _set_block(sim, "block_1", T @ g.transform(p=[0.012 * (frame[0] % 2), 0.0, 0.0]))
        return render(sim, width=camera.width, height=camera.height)

    est = {e.id: e for e in _locator(scene, sim, n_frames=4, grab=grab).locate(containers)}
    assert est["block_1"].status == "rejected" and "jump between frames" in est["block_1"].reason
    assert est["block_2"].located


def test_looking_needs_a_located_container_and_frames_of_the_model_size():
    scene = objects_scene(1, 1, 0)
    sim = SimRobot.from_scene(scene, settle=0.0)
    with pytest.raises(ObjectPerceptionError, match="no located container"):
        _locator(scene, sim).locate({})
    small = _locator(scene, sim, grab=lambda: render(sim))
    with pytest.raises(ObjectPerceptionError, match="640x480 pixels but its camera model is 1280x960"):
        small.locate(_containers(scene, sim))


def test_the_top_marker_covers_the_top_and_leaves_the_physics_alone():
    scene = objects_scene(1, 9, 0)
    markers = object_markers(scene)
    assert [m.id for m in markers.values()] == list(range(FIRST_OBJECT_MARKER, FIRST_OBJECT_MARKER + 9))
    m = markers["block_1"]
    assert np.isclose(m.size, 0.03) and np.isclose(m.T[2, 3], 0.02)
    sim = SimRobot.from_scene(scene, settle=0.0)
    body = sim.model.body("block_1")
    assert np.isclose(body.mass[0], scene.block("block_1").mass)
    geom = sim.model.geom(f"block_1/marker_{m.id}")
    assert geom.contype[0] == 0 and geom.conaffinity[0] == 0
    assert OBJECT_SCALE * scene.camera.width == object_camera(CameraModel.from_spec(scene.camera)).width


def test_object_camera_keeps_the_projection():
    scene = objects_scene(1, 1, 0)
    base = CameraModel.from_spec(scene.camera)
    big = object_camera(base, 2)
    p = np.array([[0.55, -0.28, 0.05], [0.4, 0.2, 0.0]])
    # A pixel of the small image covers 2 x 2 pixels of the big one: centres map as (u + 0.5) * 2 - 0.5.
    assert np.allclose((base.project(p) + 0.5) * 2 - 0.5, big.project(p))
