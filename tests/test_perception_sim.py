"""Perception on MuJoCo renders of the paper's scenes: every configuration located within 5 mm
and 1 deg, an occluded container not seen, a flipped marker texture and a lifted container
rejected with their reasons; the perceive and bench commands on the sim camera."""

import json

import mujoco
import numpy as np
import pytest

from handloop.bench.perception import figures as bench_figures
from handloop.cli import main
from handloop.executive.perception.camera import CameraModel
from handloop.executive.perception.locate import PerceptionSource, locate, not_located
from handloop.executive.perception.registry import MarkerRegistry
from handloop.executive.scene import Scene
from handloop.sim import configurations as cfg
from handloop.sim.builder import build_spec, marker_geom
from handloop.sim.render import render
from handloop.sim.robot import SimRobot


def scene_frames(task: str, config: int):
    """What the perception bench is given: the scene and a camera grab (settle-free, faster)."""
    scene = cfg.scene_for(task, config)
    robot = SimRobot.from_scene(scene, settle=0.0)
    return scene, lambda: render(robot)


def _robot(scene: Scene, spec_edit=None, model_edit=None) -> SimRobot:
    spec = build_spec(scene)
    if spec_edit:
        spec_edit(spec)
    model = spec.compile()
    if model_edit:
        model_edit(model)
    robot = SimRobot(model, mujoco.MjData(model), scene)
    robot.reset()
    return robot


def _locate(scene: Scene, robot: SimRobot, n_frames: int = 1):
    est = locate(lambda: render(robot), CameraModel.from_spec(scene.camera), MarkerRegistry.from_scene(scene), n_frames)
    return {e.id: e for e in est}


def _error(e, c):
    dyaw = np.degrees(abs(np.arctan2(np.sin(e.pose[2] - c.pose[2]), np.cos(e.pose[2] - c.pose[2]))))
    return np.hypot(e.pose[0] - c.pose[0], e.pose[1] - c.pose[1]), dyaw


@pytest.mark.slow
@pytest.mark.parametrize("task", cfg.TASKS)
def test_every_configuration_is_located_within_5_mm_and_1_deg(task):
    for k in cfg.CONFIGURATIONS:
        scene, grab = scene_frames(task, k)
        est = locate(grab, CameraModel.from_spec(scene.camera), MarkerRegistry.from_scene(scene), n_frames=2)
        assert not_located(est, [cfg.SOURCE, cfg.SINK]) == [], (task, k)
        for e in est:
            dpos, dyaw = _error(e, scene.container(e.id))
            assert dpos < 0.005 and dyaw < 1.0, (task, k, e.id, dpos, dyaw)
            assert e.reason == "" and len(e.markers) == 2


def test_occluded_markers_give_not_seen():
    scene = cfg.scene_for("crate_to_crate", 2)

    def cover(spec, ids):
        for c in scene.containers:
            for m in c.markers:
                if m.id in ids:
                    T = c.T_world @ m.T
                    spec.worldbody.add_geom(name=f"cover_{m.id}", type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.65 * m.size, 0.65 * m.size, 0.004],
                                            pos=(T[:3, 3] + [0.0, 0.0, 0.03]).tolist(), rgba=[0.3, 0.3, 0.3, 1.0])

    ids = [m.id for m in scene.container(cfg.SOURCE).markers]
    est = _locate(scene, _robot(scene, lambda s: cover(s, ids[:1])))
    assert est[cfg.SOURCE].status == "located" and f"marker {ids[0]} not seen" in est[cfg.SOURCE].reason
    est = _locate(scene, _robot(scene, lambda s: cover(s, ids)), n_frames=3)
    assert est[cfg.SOURCE].status == "not_seen" and est[cfg.SOURCE].pose is None
    assert "none of its markers" in est[cfg.SOURCE].reason
    assert est[cfg.SINK].status == "located"
    assert not_located(list(est.values()), [cfg.SOURCE, cfg.SINK])[0].startswith("source not seen")


def test_flipped_marker_texture_is_rejected():
    scene = cfg.scene_for("box_to_box", 8)
    sink = scene.container(cfg.SINK)
    flipped = sink.markers[1].id

    def flip(model):
        mat = model.geom(marker_geom(sink.id, flipped)).matid[0]
        tex = model.mat_texid[mat][mujoco.mjtTextureRole.mjTEXROLE_RGB]
        w, h, n, adr = model.tex_width[tex], model.tex_height[tex], model.tex_nchannel[tex], model.tex_adr[tex]
        img = model.tex_data[adr:adr + w * h * n].reshape(h, w, n)
        model.tex_data[adr:adr + w * h * n] = img[::-1, ::-1].ravel()  # printed upside down

    est = _locate(scene, _robot(scene, model_edit=flip))
    assert est[cfg.SINK].status == "rejected" and est[cfg.SINK].pose is None
    assert "disagree by 180.0 deg" in est[cfg.SINK].reason
    assert est[cfg.SOURCE].status == "located"


@pytest.mark.parametrize("task, container", [("crate_to_crate", cfg.SINK), ("shelf_to_crate", cfg.SOURCE)])
def test_container_off_the_table_plane_is_rejected(task, container):
    scene = cfg.scene_for(task, 1)

    def lift(model):
        model.body(container).pos[2] += 0.03  # standing on something 3 cm high

    est = _locate(scene, _robot(scene, model_edit=lift))
    assert est[container].status == "rejected"
    assert "mm above where a container standing on the table has them" in est[container].reason


def test_perception_source_is_what_observe_needs():
    scene, grab = scene_frames("shelf_to_crate", 3)
    source = PerceptionSource.for_scene(scene, grab, n_frames=2)
    est = source.locate()
    assert {e.id: e.kind for e in est} == {cfg.SOURCE: "shelf", cfg.SINK: "crate"}
    for e in est:
        assert e.status == "located" and e.sigma[0] < 0.003 and len(e.pose) == 3


def test_perceive_task_json_and_the_saved_files(tmp_path, capsys):
    assert main(["perceive", "--task", "crate_to_crate", "--config", "5", "--frames", "1", "--save", str(tmp_path), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    rows = {r["id"]: r for r in out["containers"]}
    assert set(rows) == {cfg.SOURCE, cfg.SINK}
    src, snk = cfg.configuration(5).poses()
    for row, truth in ((rows[cfg.SOURCE], src), (rows[cfg.SINK], snk)):
        assert row["status"] == "located" and row["kind"] == "crate" and row["reason"] == ""
        assert np.allclose(row["truth"], truth, atol=1e-4)
        assert np.allclose(row["pose"][:2], truth[:2], atol=0.005) and abs(row["pose"][2] - truth[2]) < 1.0
    # The saved frame, camera and markers work as files, without the sim.
    args = [str(tmp_path / "frame.png"), "--camera", str(tmp_path / "camera.json"), "--markers", str(tmp_path / "markers.json"), "--json"]
    assert main(["perceive", *args]) == 0
    again = {r["id"]: r for r in json.loads(capsys.readouterr().out)["containers"]}
    for cid in rows:
        assert np.allclose(again[cid]["pose"], rows[cid]["pose"], atol=2e-4)
        assert "truth" not in again[cid]


def test_perceive_errors_are_one_line(tmp_path, capsys):
    assert main(["perceive", str(tmp_path / "x.png"), "--task", "crate_to_crate"]) == 2
    assert "not both" in capsys.readouterr().err
    assert main(["perceive", str(tmp_path / "x.png"), "--camera", str(tmp_path / "c.json"), "--markers", "m.json"]) == 1
    assert "c.json: cannot read: no such file" in capsys.readouterr().err
    scene = cfg.scene_for("crate_to_crate", 1)
    CameraModel.from_spec(scene.camera).save(tmp_path / "c.json")
    MarkerRegistry.from_scene(scene).save(tmp_path / "m.json")
    files = ["--camera", str(tmp_path / "c.json"), "--markers", str(tmp_path / "m.json")]
    assert main(["perceive", str(tmp_path / "x.png"), *files]) == 1
    assert "x.png: no such image file" in capsys.readouterr().err
    (tmp_path / "x.png").write_bytes(b"not a png")
    assert main(["perceive", str(tmp_path / "x.png"), *files]) == 1
    assert "x.png: not an image OpenCV can read" in capsys.readouterr().err
    assert main(["perceive", *files]) == 2
    assert "give IMAGE..." in capsys.readouterr().err


def test_bench_figures_meet_their_targets():
    figures = bench_figures(scene_frames, ["crate_to_crate"], (1, 8), repeat=2)
    by_name = {f["name"]: f for f in figures}
    assert set(by_name) >= {"position error, median", "position error, max", "yaw error, median", "yaw error, max", "containers located"}
    for f in figures:
        assert set(f) == {"name", "value", "unit", "spread", "target", "met"}
    assert by_name["containers located"]["value"] == 100.0
    assert by_name["position error, max"]["met"] and by_name["position error, max"]["value"] < 5.0
    assert by_name["yaw error, max"]["met"] and by_name["yaw error, max"]["value"] < 1.0
