"""The MuJoCo scene: every task kind and configuration builds, names match the scene, markers and
camera agree with the description (rendered and detected), scenes round-trip through JSON."""

from dataclasses import replace

import cv2
import mujoco
import numpy as np
import pytest

from handloop.executive import geometry as g
from handloop.executive.scene import Scene, SceneError
from handloop.sim import configurations as cfg
from handloop.sim.builder import CAMERA, build_model, build_spec, hinge_joint, marker_geom
from handloop.sim.robot import SimRobot


@pytest.mark.parametrize("task", cfg.TASKS)
def test_every_configuration_builds_with_named_parts(task):
    for k in cfg.CONFIGURATIONS:
        scene = cfg.scene_for(task, k)
        model = build_model(scene)
        for c in scene.containers:
            assert model.body(c.id).id > 0
            for part in c.parts() + c.lid_parts():
                assert model.geom(part.name).id >= 0
            for m in c.markers:
                assert model.geom(marker_geom(c.id, m.id)).contype == 0
        assert model.body(cfg.BLOCK).jntnum == 1
        assert model.jnt_type[model.body(cfg.BLOCK).jntadr] == mujoco.mjtJoint.mjJNT_FREE
        assert model.neq == 1 and model.eq_type[0] == mujoco.mjtEq.mjEQ_JOINT  # only the finger mimic: no weld
        assert model.opt.timestep == pytest.approx(0.001)


def test_configurations_follow_figure_9():
    s1, k1 = cfg.configuration(1).poses()
    assert (s1, k1) == (cfg.TEACH_SOURCE, cfg.TEACH_SINK)
    expect = {
        2: ((0, 0, 45), (0, 0, 0)), 3: ((0, 0, -45), (0, 0, 0)), 4: ((0, 0.1, 0), (0, 0, 0)),
        5: ((0, 0, 0), (0, 0, 45)), 6: ((0, 0, 0), (0, 0, -45)), 7: ((0, 0, 0), (0, 0.1, 0)),
        8: ((0, 0, 45), (0, 0, -45)),
    }
    for k, (ds, dk) in expect.items():
        s, t = cfg.configuration(k).poses()
        assert np.allclose(np.subtract(s, s1), ds) and np.allclose(np.subtract(t, k1), dk), k
    with pytest.raises(SceneError, match="configuration"):
        cfg.configuration(9)
    with pytest.raises(SceneError, match="unknown task"):
        cfg.scene_for("crate_to_shelf")


def test_explicit_poses_override_the_configuration():
    scene = cfg.scene_for("crate_to_crate", 2, sink_pose=(0.45, 0.3, 10.0))
    src, snk = scene.container(cfg.SOURCE), scene.container(cfg.SINK)
    assert np.allclose(src.pose, (cfg.TEACH_SOURCE[0], cfg.TEACH_SOURCE[1], np.radians(cfg.TEACH_SOURCE[2] + 45)))
    assert np.allclose(snk.pose, (0.45, 0.3, np.radians(10.0)))
    assert cfg.parse_pose("0.5,-0.2,30") == (0.5, -0.2, 30.0)
    with pytest.raises(SceneError, match="--sink-pose"):
        cfg.parse_pose("0.5,-0.2", "--sink-pose")


def test_containers_stay_10_cm_apart_in_every_configuration():
    for task in cfg.TASKS:
        for k in cfg.CONFIGURATIONS:
            sim = SimRobot.from_scene(cfg.scene_for(task, k), settle=0.0)
            mujoco.mj_forward(sim.model, sim.data)
            # The marker tabs lie flat on the table (3 mm): nothing passes over them low enough to matter.
            src = {sim.model.geom(p.name).id for p in sim.scene.container(cfg.SOURCE).parts() if p.role != "tab"}
            snk = {sim.model.geom(p.name).id for p in sim.scene.container(cfg.SINK).parts() if p.role != "tab"}
            d = sim.data
            for gi in src:
                for gj in snk:
                    dist = mujoco.mj_geomDistance(sim.model, d, gi, gj, 0.5, None)
                    assert dist > 0.10, (task, k, sim.model.geom(gi).name, sim.model.geom(gj).name)


def test_scene_round_trips_through_json(tmp_path):
    scene = cfg.scene_for("box_to_box", 8)
    path = tmp_path / "scene.json"
    scene.save(path)
    again = Scene.load(path)
    a, b = build_model(scene), build_model(again)
    assert a.ngeom == b.ngeom
    assert np.allclose(a.geom_pos, b.geom_pos) and np.allclose(a.body_pos, b.body_pos)
    assert [m.id for m in again.container(cfg.SINK).markers] == [2, 3]


def test_block_starts_in_the_source_and_shelf_block_near_the_front():
    for task in cfg.TASKS:
        scene = cfg.scene_for(task)
        model = build_model(scene)
        data = mujoco.MjData(model)
        mujoco.mj_forward(model, data)
        p = data.xpos[model.body(cfg.BLOCK).id]
        source = scene.container(cfg.SOURCE)
        assert source.contains_point(source.T_world, p)
    shelf = cfg.scene_for("shelf_to_crate").container(cfg.SOURCE)
    assert shelf.kind == "shelf" and shelf.lip > 0


def test_lid_hinge_is_a_limited_joint_about_the_hinge_axis():
    model = build_model(cfg.scene_for("box_to_box"))
    j = model.joint(hinge_joint(cfg.SOURCE))
    assert model.jnt_type[j.id] == mujoco.mjtJoint.mjJNT_HINGE
    assert model.jnt_range[j.id][0] == 0.0 and np.pi / 2 < model.jnt_range[j.id][1] < 2.1
    assert np.allclose(model.jnt_axis[j.id], [0, 1, 0])


def test_rendered_markers_are_detected_where_the_scene_says():
    scene = cfg.scene_for("crate_to_crate", 2)
    sim = SimRobot.from_scene(scene, settle=0.0)
    from handloop.sim.render import render

    img = render(sim, CAMERA)
    assert img.shape == (scene.camera.height, scene.camera.width, 3) and img.dtype == np.uint8
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    detector = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50), params)
    corners, ids, _ = detector.detectMarkers(cv2.cvtColor(img, cv2.COLOR_RGB2GRAY))
    assert ids is not None
    found = {int(i): c[0] for i, c in zip(ids.ravel(), corners)}
    T_cam_world = g.inverse(scene.camera.T_world)
    checked = 0
    for c in scene.containers:
        for m in c.markers:
            s = m.size / 2
            # ArUco corner order: top-left, top-right, bottom-right, bottom-left of the image;
            # in the marker frame x is image right and y image up.
            pts = np.array([[-s, s, 0, 1], [s, s, 0, 1], [s, -s, 0, 1], [-s, -s, 0, 1]]).T
            pc = (T_cam_world @ c.T_world @ m.T @ pts)[:3]
            uv = ((scene.camera.K @ pc)[:2] / pc[2]).T
            assert m.id in found, f"marker {m.id} not detected"
            assert np.abs(found[m.id] - uv).max() < 1.0, (m.id, found[m.id], uv)
            checked += 1
    assert checked == 4


def test_spec_is_editable_before_compiling():
    spec = build_spec(cfg.scene_for("crate_to_crate"))
    spec.worldbody.add_geom(name="probe", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.01, 0, 0], pos=[0, 0, 1])
    assert spec.compile().geom("probe").id >= 0


def test_video_writer_writes_rendered_frames(tmp_path):
    from handloop.sim.render import VideoWriter

    sim = SimRobot.from_scene(cfg.scene_for("shelf_to_crate"), settle=0.0)
    path = tmp_path / "run.mp4"
    with VideoWriter(path, fps=10, size=(320, 240)) as video:
        for _ in range(4):
            video.add_sim(sim)
            sim.step(50)
    assert video.frames == 4
    cap = cv2.VideoCapture(str(path))
    n = 0
    while True:
        ok, frame = cap.read()
        if not ok:
            break
        assert frame.shape == (240, 320, 3)
        n += 1
    assert n == 4


def test_ids_the_model_could_not_tell_apart_are_refused():
    scene = cfg.scene_for("crate_to_crate")
    scene.blocks[0].id = cfg.SOURCE
    with pytest.raises(SceneError, match="used twice"):
        build_model(scene)
    scene = cfg.scene_for("crate_to_crate")
    scene.containers[1] = replace(scene.containers[1], id="panda_bin")
    with pytest.raises(SceneError, match="panda_"):
        build_model(scene)
