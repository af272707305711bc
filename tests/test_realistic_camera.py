"""The realistic camera: seeded faults on the sim's renders, and perception's trust under them."""

from __future__ import annotations

import numpy as np
import pytest

from handloop.bench.perception import WRONG, accuracy_missed, condition_figures
from handloop.executive.perception.locate import locate
from handloop.executive.perception.registry import MarkerRegistry
from handloop.sim.camera import camera_condition, condition_camera
from handloop.sim.realistic_camera import CONDITIONS, Conditions, believed_camera, degrade


def test_degrading_is_seeded_and_changes_the_image():
    img = np.full((48, 64, 3), 128, np.uint8)
    img[10:30, 20:40] = 20
    c = CONDITIONS["realistic"]
    a = degrade(img, c, np.random.default_rng([0, 1]))
    assert np.array_equal(a, degrade(img, c, np.random.default_rng([0, 1])))  # the same frame each run
    assert not np.array_equal(a, degrade(img, c, np.random.default_rng([0, 2])))  # the next frame differs
    assert a.dtype == np.uint8 and a.shape == img.shape and np.abs(a.astype(int) - img).mean() > 1.0
    assert np.array_equal(degrade(img, Conditions(), np.random.default_rng(0)), img)  # clean is the render


def test_the_extrinsic_error_moves_the_believed_camera_by_its_size():
    from handloop.executive.scene import CameraSpec

    spec = CameraSpec()
    true, off = believed_camera(spec, Conditions()), believed_camera(spec, CONDITIONS["extrinsic"])
    assert np.linalg.norm(off.T_world[:3, 3] - true.T_world[:3, 3]) == pytest.approx(0.002)
    angle = np.degrees(np.arccos((np.trace(true.T_world[:3, :3].T @ off.T_world[:3, :3]) - 1) / 2))
    assert angle == pytest.approx(0.2, abs=1e-6)
    assert camera_condition("camera") == "clean" and camera_condition("camera:realistic") == "realistic"


def test_a_camera_whose_calibration_tilted_is_rejected_not_acted_on():
    scene, grab, camera = condition_camera("crate_to_crate", 1, "clean")
    camera = believed_camera(scene.camera, Conditions("tilted", extrinsic_deg=1.0), seed=3)
    estimates = locate(grab, camera, MarkerRegistry.from_scene(scene), n_frames=2)
    assert [e.status for e in estimates] == ["rejected", "rejected"]
    assert "the camera's calibrated pose is off" in estimates[0].reason and estimates[0].pose is None


@pytest.mark.slow
def test_the_condition_bench_counts_every_container_and_accepts_no_wrong_pose():
    figs = condition_figures(condition_camera, ["crate_to_crate"], (1, 2), ["clean", "realistic", "arm_over_source"], frames=3)
    by = {f["name"]: f for f in figs}
    for cond in ("clean", "realistic", "arm_over_source"):
        shares = [by[f"{cond}/containers {s}"]["value"] for s in ("located", "rejected", "not seen")]
        assert sum(shares) == pytest.approx(100.0, abs=0.2)
        assert by[f"{cond}/{WRONG}"]["value"] == 0 and by[f"{cond}/{WRONG}"]["met"] is True
    assert by["clean/containers located"]["value"] == 100.0 and by["clean/position error, max"]["value"] < 0.5
    assert by["arm_over_source/containers not seen"]["value"] == 50.0  # the arm hides the source's markers
    assert by["realistic/position error, max"]["value"] > by["clean/position error, max"]["value"]
    assert not accuracy_missed(figs)


def _located(task: str, config: int, condition: str, frames: int = 3, lift: float = 0.0, calibration: Conditions | None = None,
             model_edit=None):
    """(scene, estimates by id) of a configuration seen under ``condition`` (its image faults, seeded by
    the configuration), the sink lifted by ``lift`` m, perception given the camera ``calibration``'s
    extrinsic error implies (default: the condition's)."""
    import mujoco

    from handloop.sim.builder import build_model
    from handloop.sim.configurations import scene_for
    from handloop.sim.realistic_camera import conditions, realistic_grab
    from handloop.sim.render import render
    from handloop.sim.robot import SimRobot

    scene = scene_for(task, config)
    model = build_model(scene)
    model.body("sink").pos[2] += lift  # standing on something
    if model_edit:
        model_edit(model)
    robot = SimRobot(model, mujoco.MjData(model), scene)
    robot.reset()
    camera = believed_camera(scene.camera, calibration or conditions(condition), seed=config)
    grab = realistic_grab(lambda: render(robot), conditions(condition), seed=config, K=camera.K)
    return scene, {e.id: e for e in locate(grab, camera, MarkerRegistry.from_scene(scene), n_frames=frames)}


def test_an_extrinsic_error_the_images_cannot_show_is_measured_on_the_surveyed_reference():
    from handloop.executive.geometry import planar_error

    # harsh's calibration error (4 mm, 0.4 deg) in configuration 8 moved the sink's estimate 5.8 mm
    # in clean, self-consistent images, and it was accepted. The table's references put the camera
    # where it is: both containers within a millimetre.
    scene, est = _located("crate_to_crate", 8, "clean", frames=2, calibration=CONDITIONS["harsh"])
    for c in scene.containers:
        assert est[c.id].located, est[c.id].reason
        assert planar_error(est[c.id].pose, c.pose)[0] < 0.001
    # A camera knocked 12 mm sideways is not patched: nothing it sees is trusted.
    scene, est = _located("crate_to_crate", 8, "clean", frames=2, calibration=Conditions("knocked", extrinsic_mm=12.0))
    for e in est.values():
        assert e.status == "rejected" and e.pose is None
        assert "the reference markers put the camera 11.8 mm" in e.reason and "the camera's calibrated pose is off" in e.reason


def test_a_reference_marker_moved_since_its_survey_is_not_trusted():
    from handloop.sim.builder import REFERENCE, marker_geom

    def bump(model):
        model.geom(marker_geom(REFERENCE, 33)).pos[0] += 0.01  # pushed 1 cm along the table

    scene, est = _located("crate_to_crate", 1, "clean", frames=2, model_edit=bump)
    for e in est.values():
        assert e.status == "rejected" and "misses the camera the other references agree on" in e.reason


def test_an_overexposed_frame_keeps_a_good_pose_and_still_rejects_a_lifted_container():
    from handloop.executive.geometry import planar_error

    # bright: gain 1.6-1.9, the white paper clips and the black squares look 0.2-0.3 px smaller.
    scene, est = _located("crate_to_crate", 3, "bright")
    for c in scene.containers:
        assert est[c.id].located, est[c.id].reason
        assert planar_error(est[c.id].pose, c.pose)[0] < 0.001
    scene, est = _located("crate_to_crate", 3, "bright", lift=0.01)
    assert est["sink"].status == "rejected" and "mm above where a container standing on the table" in est["sink"].reason
    assert est["source"].located
