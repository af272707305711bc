"""Perception on synthetic images (markers warped into the camera through its model, blurred and
noisy): corner accuracy, planar pose accuracy, and the trust checks against planted faults."""

from dataclasses import replace

import numpy as np
import pytest

from handloop.executive import geometry as g
from handloop.executive.perception import estimate as E
from handloop.executive.perception.camera import CameraModel
from handloop.executive.perception.checks import FrameVerdict
from handloop.executive.perception.detect import MarkerDetector
from handloop.executive.perception.edges import refine_all, refine_corners
from handloop.executive.perception.layout import default_markers
from handloop.executive.perception.limits import TrustLimits
from handloop.executive.perception.locate import PerceptionError, PerceptionSource, locate, not_located
from handloop.executive.perception.registry import MarkerEntry, MarkerRegistry
from handloop.executive.perception.synthetic import Faults, planted_pose, synthetic_image
from handloop.executive.perception.trust import fuse
from handloop.executive.scene import BlockSpec, CameraSpec, ContainerSpec, MarkerSpec, Scene

CAMERA = CameraSpec(pos=(0.55, 0.0, 1.0), target=(0.55, 0.0, 0.0))


def _scene(source=(0.5, -0.25, -25.0), sink=(0.5, 0.25, 25.0), source_kind="crate") -> Scene:
    kw = dict(inner=(0.2, 0.26, 0.14), elevation=0.1, lip=0.015) if source_kind == "shelf" else dict(inner=(0.2, 0.16, 0.06))
    a = ContainerSpec("source", source_kind, (source[0], source[1], np.radians(source[2])), tab=0.12, **kw)
    b = ContainerSpec("sink", "crate", (sink[0], sink[1], np.radians(sink[2])), inner=(0.2, 0.16, 0.06), tab=0.12)
    a, b = replace(a, markers=default_markers(a, 0)), replace(b, markers=default_markers(b, 2))
    return Scene([a, b], [BlockSpec("block_1", inside="source")], camera=CAMERA)


def _setup(scene: Scene, dist=None):
    cam = CameraModel.from_spec(scene.camera)
    if dist is not None:
        cam = CameraModel(cam.K, cam.width, cam.height, cam.T_world, dist=np.asarray(dist))
    return cam, MarkerRegistry.from_scene(scene)


def _by_id(estimates):
    return {e.id: e for e in estimates}


def _errors(e, c):
    dyaw = np.degrees(abs(np.arctan2(np.sin(e.pose[2] - c.pose[2]), np.cos(e.pose[2] - c.pose[2]))))
    return np.hypot(e.pose[0] - c.pose[0], e.pose[1] - c.pose[1]), dyaw


def test_edge_refined_corners_are_unbiased_where_contour_corners_shrink():
    scene = _scene()
    cam, reg = _setup(scene)
    img = synthetic_image(scene, cam, blur_px=0.7, noise=2.0, seed=3)
    truth = {e.id: cam.project((scene.container(e.container).T_world @ np.c_[e.corners(), np.ones(4)].T).T[:, :3]) for e in reg.markers}

    def shrink_and_error(refinement):
        dets = [d for d in MarkerDetector(refinement).detect(img) if d.id in truth]  # not the table's references
        assert sorted(d.id for d in dets) == [0, 1, 2, 3]
        shrink, err = [], []
        for d in dets:
            t = truth[d.id]
            centre = t.mean(axis=0)
            shrink += list(np.linalg.norm(t - centre, axis=1) - np.linalg.norm(d.corners - centre, axis=1))
            err += list(np.linalg.norm(d.corners - t, axis=1))
        return np.mean(shrink), np.sqrt(np.mean(np.square(err)))

    contour_shrink, contour_err = shrink_and_error("contour")
    edge_shrink, edge_err = shrink_and_error("edge")
    assert contour_shrink > 0.3  # half a pixel inwards along both axes, as the docs say
    assert abs(edge_shrink) < 0.1 and edge_err < 0.12
    assert edge_err < contour_err / 3


@pytest.mark.parametrize("dist", [None, [-0.15, 0.03, 0.0005, -0.0005, 0.0]])
def test_planar_pose_is_accurate_over_turns_and_shifts(dist):
    rng = np.random.default_rng(7)
    worst_pos = worst_yaw = 0.0
    for k in range(6):
        scene = _scene(source=(0.5 + rng.uniform(-0.03, 0.03), -0.25 + rng.uniform(0, 0.1), -25 + rng.uniform(-45, 45)),
                       sink=(0.5 + rng.uniform(-0.03, 0.03), 0.25 + rng.uniform(0, 0.1), 25 + rng.uniform(-45, 45)),
                       source_kind="shelf" if k % 2 else "crate")
        cam, reg = _setup(scene, dist)
        img = synthetic_image(scene, cam, blur_px=0.8, noise=3.0, seed=k)
        est = _by_id(locate([img], cam, reg, n_frames=1))
        for c in scene.containers:
            e = est[c.id]
            assert e.status == "located", (k, c.id, e.reason)
            dpos, dyaw = _errors(e, c)
            worst_pos, worst_yaw = max(worst_pos, dpos), max(worst_yaw, dyaw)
            assert e.sigma[0] < 0.002 and e.sigma[1] < np.radians(0.3)
            assert e.markers == tuple(m.id for m in c.markers)
    assert worst_pos < 0.001 and worst_yaw < 0.25


def test_closed_form_guess_is_close_and_the_plane_prior_picks_the_ippe_branch():
    scene = _scene(source=(0.55, -0.2, 10.0))
    cam, reg = _setup(scene)
    img = synthetic_image(scene, cam, seed=1)
    dets = {d.id: d for d in MarkerDetector().detect(img)}
    src = scene.container("source")
    views = [E.MarkerView(e, dets[e.id].corners) for e in reg.of("source")]
    guess = E.planar_guess(views, cam)
    assert np.hypot(guess[0] - src.pose[0], guess[1] - src.pose[1]) < 0.002
    fit = E.planar_fit(views, cam, guess)
    assert fit.rms_px < 0.15
    for v in views:
        branches = E.ippe_branches(v, cam, fit.pose)
        assert len(branches) == 2
        tilts = sorted(b.tilt_deg for b in branches)
        assert tilts[0] < 3.0 < tilts[1]  # one branch lies on the table, the other is the flip


def test_hidden_markers_give_not_seen_and_one_hidden_still_locates():
    scene = _scene()
    cam, reg = _setup(scene)
    est = _by_id(locate([synthetic_image(scene, cam, Faults(hidden={0}))], cam, reg, n_frames=1))
    assert est["source"].status == "located" and "marker 0 not seen" in est["source"].reason
    assert est["source"].markers == (1,)
    est = _by_id(locate([synthetic_image(scene, cam, Faults(hidden={0, 1}))], cam, reg, n_frames=1))
    assert est["source"].status == "not_seen" and est["source"].pose is None
    assert "none of its markers (0, 1) seen" in est["source"].reason
    assert est["sink"].status == "located"


def test_occluding_plate_gives_not_seen():
    scene = _scene()
    cam, reg = _setup(scene)
    sink = scene.container("sink")
    ox, oy, _ = sink.outer
    corners = np.array([[ox - 0.01, -oy - 0.02, 0.1], [ox + 0.14, -oy - 0.02, 0.1], [ox + 0.14, oy + 0.02, 0.1], [ox - 0.01, oy + 0.02, 0.1]])
    plate = (sink.T_world @ np.c_[corners, np.ones(4)].T).T[:, :3]
    est = _by_id(locate([synthetic_image(scene, cam, Faults(occluders=[plate]))], cam, reg, n_frames=1))
    assert est["sink"].status == "not_seen"
    assert est["source"].status == "located"


def test_upside_down_marker_is_rejected_as_disagreeing():
    scene = _scene()
    cam, reg = _setup(scene)
    est = _by_id(locate([synthetic_image(scene, cam, Faults(flipped={3}))], cam, reg, n_frames=1))
    assert est["sink"].status == "rejected" and est["sink"].pose is None
    assert "markers 2 and 3 disagree by 180.0 deg" in est["sink"].reason
    assert est["source"].status == "located"


def test_a_majority_of_markers_outvotes_a_flipped_one():
    scene = _scene()
    sink = scene.container("sink")
    top = sink.T_tab_top()
    R = sink.markers[0].T[:3, :3]
    sink = replace(sink, markers=[MarkerSpec(10 + i, 0.035, top @ g.transform(R, [0.02, y, 0.0])) for i, y in enumerate((0.06, 0.0, -0.06))])
    scene.containers[1] = sink  # frozen specs: swap in the re-marked sink
    cam, reg = _setup(scene)
    est = _by_id(locate([synthetic_image(scene, cam, Faults(flipped={11}))], cam, reg, n_frames=1))
    assert est["sink"].status == "located"
    assert "marker 11 outvoted by the others" in est["sink"].reason
    dpos, dyaw = _errors(est["sink"], sink)
    assert dpos < 0.002 and dyaw < 0.3


@pytest.mark.parametrize("lift, tilt, words", [(0.03, 0.0, "mm above where"), (0.0, -8.0, "tilt"), (-0.02, 0.0, "mm below where")])
def test_container_off_the_table_plane_is_rejected(lift, tilt, words):
    scene = _scene()
    cam, reg = _setup(scene)
    faults = Faults(T_world_container={"sink": planted_pose(scene.container("sink"), lift, tilt)})
    est = _by_id(locate([synthetic_image(scene, cam, faults)], cam, reg, n_frames=1))
    assert est["sink"].status == "rejected"
    assert words in est["sink"].reason
    assert est["source"].status == "located"


def test_a_second_print_of_a_marker_is_rejected():
    scene = _scene()
    cam, reg = _setup(scene)
    # An unregistered crate in view that carries a copy of the source's marker 0.
    stray = ContainerSpec("stray", "crate", (0.75, 0.0, 0.0), tab=0.12)
    stray = replace(stray, markers=[MarkerSpec(0, scene.container("source").markers[0].size, default_markers(stray, 0)[0].T)])
    img = synthetic_image(Scene(scene.containers + [stray], scene.blocks, camera=scene.camera), cam)
    est = _by_id(locate([img], cam, reg, n_frames=1))
    assert est["source"].status == "rejected" and "marker 0 seen 2 times" in est["source"].reason


def _verdict(status="ok", pose=(0.5, -0.25, 0.1), reason="", cov=None):
    return FrameVerdict("source", "crate", status, reason, pose if status == "ok" else None,
                        (np.diag([1e-8, 1e-8, 1e-6]) if cov is None else cov) if status == "ok" else None, used=(0, 1) if status == "ok" else ())


def test_fusing_frames_tolerates_one_bad_frame_in_five_but_not_two():
    limits = TrustLimits()
    good = [_verdict(pose=(0.5 + 1e-4 * i, -0.25, 0.1)) for i in range(5)]
    e = fuse(good, limits)
    assert e.status == "located" and e.frames == 5
    assert e.pose[0] == pytest.approx(0.5002, abs=1e-6)
    moved = good[:4] + [_verdict(pose=(0.52, -0.25, 0.1))]
    e = fuse(moved, limits)
    assert e.status == "located" and e.frames == 4 and "4 of 5 frames used" in e.reason
    assert e.pose[0] == pytest.approx(0.50015, abs=1e-6)
    e = fuse(good[:3] + [_verdict(pose=(0.52, -0.25, 0.1)), _verdict(pose=(0.5, -0.25, 0.2))], limits)
    assert e.status == "rejected" and "jump between frames: 2 of 5" in e.reason
    flipped = "markers 0 and 1 disagree by 180.0 deg"
    e = fuse(good[:3] + [_verdict("rejected", reason=flipped)] * 2, limits)
    assert e.status == "rejected" and e.reason.startswith(flipped) and "(2 of 5 frames)" in e.reason
    e = fuse(good[:2] + [_verdict("not_seen", reason="none of its markers (0, 1) seen")] * 3, limits)
    assert e.status == "not_seen" and "in 3 of 5 frames" in e.reason


def test_fused_yaw_does_not_split_at_plus_minus_pi():
    frames = [_verdict(pose=(0.5, -0.25, np.pi - 1e-3)), _verdict(pose=(0.5, -0.25, -np.pi + 1e-3))]
    e = fuse(frames, TrustLimits())
    assert e.status == "located" and abs(abs(e.pose[2]) - np.pi) < 1e-6


def test_too_uncertain_an_estimate_is_rejected():
    e = fuse([_verdict(cov=np.diag([1e-4, 1e-4, 1e-6]))], TrustLimits())
    assert e.status == "rejected" and "too uncertain" in e.reason and e.pose is None


def test_perception_source_grabs_frames_and_reports_failures():
    scene = _scene()
    cam, reg = _setup(scene)
    frames = [synthetic_image(scene, cam, seed=i) for i in range(3)]
    calls = []

    def grab():
        calls.append(1)
        return frames[len(calls) % 3]

    source = PerceptionSource(cam, reg, grab, n_frames=3)
    est = source.locate()
    assert len(calls) == 3 and [e.id for e in est] == ["source", "sink"]
    assert all(e.status == "located" and e.frames == 3 for e in est)
    assert not_located(est, ["source", "sink"]) == []
    assert not_located(est, ["shelf_b"]) == ["shelf_b: not in the marker registry"]

    def broken():
        raise OSError("USB camera unplugged")

    with pytest.raises(PerceptionError, match="grabbing camera frame 1 of 5 failed: USB camera unplugged"):
        PerceptionSource(cam, reg, broken).locate()
    with pytest.raises(PerceptionError, match="image is 320x240 pixels but the camera model is 640x480"):
        locate([np.zeros((240, 320), np.uint8)], cam, reg)


def test_not_located_names_the_reason():
    scene = _scene()
    cam, reg = _setup(scene)
    est = locate([synthetic_image(scene, cam, Faults(hidden={2, 3}))], cam, reg, n_frames=1)
    problems = not_located(est, ["source", "sink"])
    assert problems == ["sink not seen: none of its markers (2, 3) seen"]


def test_marker_entry_kind_reaches_the_estimate():
    reg = MarkerRegistry({"c": "box"}, [MarkerEntry(4, "c", "box", 0.05, np.eye(4))])
    cam = CameraModel.from_spec(CAMERA)
    est = locate([np.full((480, 640), 128, np.uint8)], cam, reg, n_frames=1)
    assert est[0].kind == "box" and est[0].status == "not_seen"


def test_all_markers_of_a_frame_refine_at_once_as_each_alone():
    scene = _scene()
    cam, _ = _setup(scene)
    img = synthetic_image(scene, cam, blur_px=0.7, noise=2.0, seed=5)
    found = MarkerDetector("contour").detect(img)
    assert len(found) >= 4
    fine = img.astype(np.float32)
    # The first marker's corners moved to the image's top left corner, where only the table is:
    # its edges have no contrast.
    c = found[0].corners
    corners = [d.corners for d in found] + [c - c.min(axis=0) + 20.0]
    together = refine_all(fine, corners)
    alone = [refine_corners(fine, c) for c in corners]
    assert together[-1] is None and alone[-1] is None
    for a, b in zip(alone[:-1], together[:-1]):
        assert a is not None and b is not None
        assert np.abs(a - b).max() < 1e-9
    assert refine_all(fine, []) == []


def test_the_detector_refines_in_the_part_of_the_image_around_the_markers_to_the_same_corners():
    # MarkerDetector converts only the box around the markers to float; refine_all with that
    # part and its origin must sample exactly what it samples in the whole image.
    scene = _scene()
    cam, _ = _setup(scene)
    img = synthetic_image(scene, cam, blur_px=0.7, noise=2.0, seed=5)
    contour = MarkerDetector("contour").detect(img)
    whole = refine_all(img.astype(np.float32), [d.corners for d in contour])
    edge = {d.id: d for d in MarkerDetector().detect(img)}
    assert len(edge) == len(contour) >= 4
    for d, w in zip(contour, whole):
        assert w is not None and edge[d.id].edge_refined
        assert np.array_equal(edge[d.id].corners, w)
    # The part starts well inside the image but short of every marker (the surveyed references
    # lie near the image's edges) by more than the refinement's sampling reach.
    lo = np.min([d.corners.reshape(4, 2).min(axis=0) for d in contour], axis=0)
    x0, y0 = int(lo[0]) // 2, int(lo[1]) // 2
    assert x0 >= 20 or y0 >= 20
    part = refine_all(img[y0:, x0:].astype(np.float32), [d.corners for d in contour], origin=(x0, y0))
    assert all(np.array_equal(p, w) for p, w in zip(part, whole))
