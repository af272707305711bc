"""Perception's speed work must not change what it sees: verdicts and poses pinned.

The values below were produced by the code before the speed changes of issue #13 item 5
(main at d30afb0) on synthetic frames (a lens with distortion, blur and noise): a clean view, the
source lifted 2 cm, and one of its markers printed upside down. The faster code must give the
same verdicts (status, reason, used and missing markers) and the same poses to 1e-12; the edge-
refined corners agree to 1e-9 px. The speed paths' own shortcuts are checked against what they
replace.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from handloop.executive import geometry as g
from handloop.executive.perception import estimate as E
from handloop.executive.perception.camera import CameraModel
from handloop.executive.perception.checks import judge_frame
from handloop.executive.perception.detect import MarkerDetector
from handloop.executive.perception.edges import STEP
from handloop.executive.perception.layout import default_markers
from handloop.executive.perception.limits import TrustLimits
from handloop.executive.perception.registry import MarkerRegistry
from handloop.executive.perception.synthetic import Faults, planted_pose, synthetic_image
from handloop.executive.scene import BlockSpec, CameraSpec, ContainerSpec, Scene

LIFTED = ("its markers are 19 mm above where a container standing on the table has them; its corners miss the table-plane pose by "
          "0.44 px RMS (limit 0.35 px) (lifted, tilted, or a marker not where it is registered?)")
FLIPPED = ("markers 0 and 1 disagree by 180.0 deg and 378 mm on where the container stands (one printed upside down, moved, or "
           "registered wrong?)")
SINK = ("sink", "ok", "", (2, 3), (), (0.49998817083224684, 0.250009460215141, 0.436177889900625), -0.0001496669522365366, 0.01260553970647737)
# case -> per container: (id, status, reason, used, missing, pose, measures' height_m, rms_px)
PINNED = {
    "clean": [("source", "ok", "", (0, 1), (), (0.499990838900548, -0.2500344956078949, -0.43613222009325153),
               -0.0001787134752193903, 0.014196009999319668), SINK],
    "lifted": [("source", "rejected", LIFTED, (), (), None, 0.01948717132480388, 0.44492517670032095), SINK],
    "flipped": [("source", "rejected", FLIPPED, (), (), None, None, None), SINK],
}
CORNERS = {  # the clean frame's edge-refined corners of a container marker and a surveyed reference
    0: [[460.889829484082, 148.863246917984], [489.120946703071, 161.914762801236], [475.92193141786, 190.136181850297],
        [447.730633611221, 177.017316357598]],
    30: [[65.887077315954, 389.542216973979], [107.580844031288, 389.397267313808], [107.417183657175, 430.992192130677],
         [65.699697730111, 431.18206472235]],
}


def _scene() -> Scene:
    a = ContainerSpec("source", "crate", (0.5, -0.25, np.radians(-25.0)), tab=0.12, inner=(0.2, 0.16, 0.06))
    b = ContainerSpec("sink", "crate", (0.5, 0.25, np.radians(25.0)), inner=(0.2, 0.16, 0.06), tab=0.12)
    a, b = replace(a, markers=default_markers(a, 0)), replace(b, markers=default_markers(b, 2))
    return Scene([a, b], [BlockSpec("block_1", inside="source")], camera=CameraSpec(pos=(0.55, 0.0, 1.0), target=(0.55, 0.0, 0.0)))


def _camera(scene: Scene) -> CameraModel:
    ideal = CameraModel.from_spec(scene.camera)
    return CameraModel(ideal.K, ideal.width, ideal.height, ideal.T_world, dist=np.array([0.02, -0.01, 0.0, 0.0, 0.0]))


def _faults(case: str, scene: Scene) -> Faults:
    source = scene.container("source")
    return {"clean": Faults(), "lifted": Faults(T_world_container={"source": planted_pose(source, lift=0.02)}),
            "flipped": Faults(flipped={source.markers[0].id})}[case]


@pytest.mark.parametrize("case", sorted(PINNED))
def test_the_verdicts_and_poses_are_those_of_the_code_before_the_speed_work(case):
    scene = _scene()
    camera = _camera(scene)
    image = synthetic_image(scene, camera, faults=_faults(case, scene), blur_px=0.7, noise=2.0, seed=3)
    detections = MarkerDetector().detect(image)
    if case == "clean":
        found = {d.id: d.corners for d in detections}
        for i, corners in CORNERS.items():
            assert np.abs(found[i] - np.array(corners)).max() < 1e-9
    verdicts = judge_frame(detections, camera, MarkerRegistry.from_scene(scene), TrustLimits())
    for v, (cid, status, reason, used, missing, pose, height, rms) in zip(verdicts, PINNED[case], strict=True):
        assert (v.container, v.status, v.reason, v.used, v.missing) == (cid, status, reason, used, missing)
        if pose is None:
            assert v.pose is None
        else:
            assert np.abs(np.subtract(v.pose, pose)).max() < 1e-12
        if height is not None:
            assert abs(v.measures["height_m"] - height) < 1e-12
            assert abs(v.measures["rms_px"] - rms) < 1e-12


def test_the_3x3_inverse_is_numpys_and_a_singular_matrix_gets_the_pseudo_inverse():
    rng = np.random.default_rng(7)
    for _ in range(500):
        J = rng.normal(size=(8, 3)) * rng.uniform(0.01, 100.0, 3)
        A = J.T @ J
        expected = np.linalg.inv(A)
        assert np.abs(E._inverse(A) - expected).max() <= 1e-12 * np.abs(expected).max()
    singular = np.diag([2.0, 0.0, 1.0])
    assert np.array_equal(E._inverse(singular), np.linalg.pinv(singular))


def test_each_views_own_normalized_corners_stacked_are_the_stack_normalized():
    scene = _scene()
    camera = _camera(scene)
    registry = MarkerRegistry.from_scene(scene)
    views = [E.MarkerView(e, np.array([[100.0, 80.0], [140.5, 81.25], [139.0, 120.75], [99.5, 119.0]]) + 37.0 * k)
             for k, e in enumerate(registry.of("source"))]
    stacked = camera.normalize(np.concatenate([v.pixels for v in views]))
    assert np.array_equal(E.normalized(views, camera), stacked)
    # Kept for the camera asked: another camera gets its own.
    other = replace(camera, K=camera.K * [[1.1], [1.1], [1.0]])
    assert np.array_equal(views[0].normalized(other), other.normalize(views[0].pixels))
    assert np.array_equal(views[0].normalized(camera), camera.normalize(views[0].pixels))
    assert not np.array_equal(views[0].normalized(other), views[0].normalized(camera))


def test_the_cached_camera_and_marker_geometry_is_read_only_and_follows_a_replaced_pose():
    scene = _scene()
    camera = _camera(scene)
    assert np.array_equal(camera.T_camera_world, g.inverse(camera.T_world))
    with pytest.raises(ValueError):
        camera.T_camera_world[0, 3] = 1.0
    moved = replace(camera, T_world=camera.T_world @ g.transform(p=np.array([0.0, 0.01, 0.0])))
    assert np.array_equal(moved.T_camera_world, g.inverse(moved.T_world))
    assert not np.array_equal(moved.T_camera_world, camera.T_camera_world)
    entry = MarkerRegistry.from_scene(scene).of("sink")[0]
    with pytest.raises(ValueError):
        entry.corners()[0, 0] = 1.0


def test_the_profile_sample_count_is_the_length_of_the_offsets_it_replaces():
    rng = np.random.default_rng(3)
    reaches = np.concatenate([rng.uniform(1.5, 20.0, 5000), np.arange(1.5, 20.0, STEP / 2), np.arange(1.5, 20.0, STEP) + 1e-9])
    for r in reaches.tolist():
        assert math.ceil((r + 1e-9 + r) / STEP) == len(np.arange(-r, r + 1e-9, STEP))
