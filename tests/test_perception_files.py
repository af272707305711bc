"""Perception's files and layout: the camera model and marker registry round-trip and refuse bad
input with the field named; markers sit where the layout promises on every container kind."""

import json
from dataclasses import replace

import numpy as np
import pytest

from handloop.executive import geometry as g
from handloop.executive.perception.camera import CameraError, CameraModel
from handloop.executive.perception.layout import CELLS, QUIET_CELLS, WALL_CLEARANCE, default_markers, printed_size
from handloop.executive.perception.registry import MarkerEntry, MarkerRegistry, RegistryError
from handloop.executive.scene import BlockSpec, CameraSpec, ContainerSpec, Scene


def _scene(tab: float = 0.12) -> Scene:
    a = ContainerSpec("source", "shelf", (0.5, -0.25, np.radians(-25)), inner=(0.2, 0.26, 0.14), elevation=0.1, lip=0.015, tab=tab)
    b = ContainerSpec("sink", "crate", (0.5, 0.25, np.radians(25)), tab=tab)
    a, b = replace(a, markers=default_markers(a, 0)), replace(b, markers=default_markers(b, 2))
    return Scene([a, b], [BlockSpec("block_1", inside="source")])


def test_camera_model_round_trips_and_projects_like_the_spec(tmp_path):
    spec = CameraSpec(pos=(0.55, 0.0, 1.0), target=(0.55, 0.0, 0.0))
    cam = CameraModel.from_spec(spec)
    assert cam.K[0, 2] == pytest.approx((spec.width - 1) / 2)  # pixel centres at integers
    cam.save(tmp_path / "camera.json")
    back = CameraModel.load(tmp_path / "camera.json")
    assert np.allclose(back.K, cam.K) and np.allclose(back.T_world, cam.T_world) and (back.width, back.height) == (640, 480)
    # The point the camera looks at lands on the optical centre; a point 0.1 m towards +x lands
    # above it in the image (up = +x).
    pix = back.project(np.array([[0.55, 0.0, 0.0], [0.65, 0.0, 0.0]]))
    assert np.allclose(pix[0], [319.5, 239.5])
    assert pix[1, 1] < pix[0, 1] - 10
    # A ray through a pixel meets the table where that pixel's point was.
    P = back.intersect_heights(pix, np.zeros(2))
    assert np.allclose(P, [[0.55, 0.0, 0.0], [0.65, 0.0, 0.0]], atol=1e-9)


def test_camera_model_with_distortion_undistorts_its_own_projection():
    cam = CameraModel.from_spec(CameraSpec())
    cam = CameraModel(cam.K, cam.width, cam.height, cam.T_world, dist=np.array([-0.2, 0.05, 0.001, -0.001, 0.0]))
    P = np.array([[0.3, 0.3, 0.0], [0.7, -0.4, 0.05]])
    pix = cam.project(P)
    assert np.allclose(cam.intersect_heights(pix, P[:, 2]), P, atol=1e-6)


@pytest.mark.parametrize("edit, message", [
    (lambda d: d.update(format="other"), "format must be"),
    (lambda d: d.update(version=7), "version 7 not supported"),
    (lambda d: d.pop("K"), "missing field 'K'"),
    (lambda d: d.update(K=[[1, 0], [0, 1]]), "K must be a 3x3"),
    (lambda d: d.update(dist=[0.1, 0.2, 0.3]), "dist must have"),
    (lambda d: d.update(T_world_camera=(2 * np.eye(4)).tolist()), "not a proper rotation"),
])
def test_camera_file_errors_name_the_field(tmp_path, edit, message):
    d = CameraModel.from_spec(CameraSpec()).to_dict()
    edit(d)
    path = tmp_path / "camera.json"
    path.write_text(json.dumps(d))
    with pytest.raises(CameraError, match=message) as err:
        CameraModel.load(path)
    assert str(path) in str(err.value)


def test_broken_json_names_the_line(tmp_path):
    path = tmp_path / "camera.json"
    path.write_text('{\n "format": "handloop.camera",\n oops\n}')
    with pytest.raises(CameraError, match=r"camera.json:3: not valid JSON"):
        CameraModel.load(path)
    with pytest.raises(RegistryError, match="no such file"):
        MarkerRegistry.load(tmp_path / "missing.json")


def test_registry_from_scene_round_trips(tmp_path):
    scene = _scene()
    reg = MarkerRegistry.from_scene(scene)
    assert reg.containers == {"source": "shelf", "sink": "crate"}
    assert [m.id for m in reg.markers] == [0, 1, 2, 3]
    reg.save(tmp_path / "markers.json")
    back = MarkerRegistry.load(tmp_path / "markers.json")
    assert back.containers == reg.containers
    for a, b in zip(reg.markers, back.markers):
        assert (a.id, a.container, a.kind, a.size) == (b.id, b.container, b.kind, b.size)
        assert np.allclose(a.T, b.T)
    assert back.entry(2).container == "sink" and back.entry(9) is None
    assert [m.id for m in back.of("source")] == [0, 1]


def test_registry_refuses_duplicates_and_unknown_containers(tmp_path):
    reg = MarkerRegistry.from_scene(_scene())
    d = reg.to_dict()
    d["markers"][1]["id"] = 0
    (tmp_path / "dup.json").write_text(json.dumps(d))
    with pytest.raises(RegistryError, match="marker 0 is registered twice"):
        MarkerRegistry.load(tmp_path / "dup.json")
    d = reg.to_dict()
    d["markers"][0]["container"] = "shelf_b"
    (tmp_path / "unknown.json").write_text(json.dumps(d))
    with pytest.raises(RegistryError, match="unknown container 'shelf_b'"):
        MarkerRegistry.load(tmp_path / "unknown.json")
    d = reg.to_dict()
    del d["markers"][2]["size"]
    (tmp_path / "nosize.json").write_text(json.dumps(d))
    with pytest.raises(RegistryError, match=r"markers\[2\] is missing field 'size'"):
        MarkerRegistry.load(tmp_path / "nosize.json")


def test_marker_corners_follow_aruco_order():
    e = MarkerEntry(5, "sink", "crate", 0.06, g.transform(p=[0.1, 0.0, 0.003]))
    c = e.corners()
    # Top left, top right, bottom right, bottom left of the printed image (x right, y up).
    assert np.allclose(c[:, :2], [[0.07, 0.03], [0.13, 0.03], [0.13, -0.03], [0.07, -0.03]])
    assert np.allclose(c[:, 2], 0.003)


@pytest.mark.parametrize("tab", [0.08, 0.12])
def test_layout_keeps_prints_on_their_surface_and_clear_of_the_wall(tab):
    scene = _scene(tab)
    for c in scene.containers:
        ms = c.markers
        assert len(ms) == 2 and ms[0].size == ms[1].size > 0
        ox, oy, height = c.outer
        for m in ms:
            h = printed_size(m.size) / 2
            x, y, z = m.T[:3, 3]
            assert np.allclose(m.T[:3, 2], [0, 0, 1])  # face up
            assert np.allclose(m.T[:3, 1], [1, 0, 0])  # image up towards the back
            assert abs(y) + h <= oy + 1e-9
            if c.kind == "shelf":
                assert z == pytest.approx(height) and abs(x) + h <= ox + 1e-9
            else:
                assert x + h <= ox + c.tab + 1e-9
                # The black square starts far enough behind the wall to be seen over it.
                black_start = x - m.size / 2 - ox
                assert black_start >= WALL_CLEARANCE * height - 1e-9
        # The two prints do not overlap.
        assert abs(ms[0].T[1, 3] - ms[1].T[1, 3]) >= printed_size(ms[0].size)
    assert printed_size(0.06) == pytest.approx(0.06 * (CELLS + 2 * QUIET_CELLS) / CELLS)


def test_layout_gives_a_deeper_tab_larger_markers():
    small = default_markers(ContainerSpec("a", "crate", (0, 0, 0), tab=0.08), 0)
    large = default_markers(ContainerSpec("a", "crate", (0, 0, 0), tab=0.12), 0)
    assert small[0].size < large[0].size == pytest.approx(0.06)
    assert default_markers(ContainerSpec("a", "crate", (0, 0, 0), tab=0.0), 0) == []
    assert [m.id for m in default_markers(ContainerSpec("a", "box", (0, 0, 0)), 7)] == [7, 8]
