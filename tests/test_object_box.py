"""The grasp slid along the pads (executive.grasp_slide): the taught segments shifted, never turned,
so the hand holds the block off its pads' centre and lets it go where its place is.

Geometry only (no sim): the frames ``step_frames`` gives a pick and a place step of an object
loop when the object's assignment has a slide, against the frames without one.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from handloop.executive import geometry as g
from handloop.executive.grasp_footprint import FINGER_WIDTH
from handloop.executive.grasp_slide import SLIDE_MARGIN, max_slide, offset_in_object, slid, slides
from handloop.executive.object_frames import OBJECTS, Assignment, TaughtObject, pick_frame, place_frame, step_frames
from handloop.executive.rules import Roles

SIZE = (0.04, 0.04, 0.04)
GRASP_YAW = np.radians(-1.7)  # the hand's yaw relative to the block as the scripted teacher grasped it
T_SOURCE_OBJECT = g.planar(0.004, -0.002, np.radians(1.0))  # where the taught block stood (source frame)
T_SINK_OBJECT = g.planar(-0.003, 0.005, np.radians(-2.0), 0.02)
TAUGHT = TaughtObject(SIZE, T_SOURCE_OBJECT, T_SINK_OBJECT, GRASP_YAW, 0.0, 0.08)
# The taught grasp (source frame): above the taught block's centre, turned by the grasp yaw, pointing down.
T_GRASP = T_SOURCE_OBJECT @ g.planar(0.0, 0.0, GRASP_YAW, 0.035) @ g.transform(np.diag([1.0, -1.0, -1.0]))
T_RELEASE = T_SINK_OBJECT @ g.inverse(T_SOURCE_OBJECT) @ T_GRASP  # the hand holds it as it grasped it


def test_a_block_is_held_up_to_where_its_pads_leave_its_faces():
    assert max_slide(SIZE, GRASP_YAW) == pytest.approx((0.04 - FINGER_WIDTH) / 2 - SLIDE_MARGIN)
    assert max_slide(SIZE, GRASP_YAW) == pytest.approx(0.008)
    # An oblong block: the side along the hand's x is under the pads (the long one with the hand square to it).
    assert max_slide((0.06, 0.03, 0.04), 0.0) == pytest.approx(0.06 / 2 - FINGER_WIDTH / 2 - SLIDE_MARGIN)
    assert max_slide((0.06, 0.03, 0.04), np.radians(90.0)) == pytest.approx(0.03 / 2 - FINGER_WIDTH / 2 - SLIDE_MARGIN)
    assert max_slide((0.02, 0.02, 0.02), 0.0) == 0.0  # pads wider than the face: held centred only
    assert slides(SIZE, GRASP_YAW)[0] == 0.0  # as taught first
    assert sorted(slides(SIZE, GRASP_YAW)) == pytest.approx([-0.008, 0.0, 0.008])
    assert slides((0.02, 0.02, 0.02), 0.0) == (0.0,)


def _ctx(block_in_source: np.ndarray, slide: float, T_sink_place: np.ndarray | None):
    source = SimpleNamespace(T_world=g.planar(0.48, -0.28, np.radians(45.0)), spec=SimpleNamespace(kind="box"))
    sink = SimpleNamespace(T_world=g.planar(0.48, 0.28, np.radians(-45.0)), spec=SimpleNamespace(kind="box"))
    block = SimpleNamespace(T_world=source.T_world @ block_in_source)
    world = SimpleNamespace(containers={"source": source, "sink": sink}, blocks={"block_3": block})
    yaw = g.planar_of(block_in_source)[2]
    loop = SimpleNamespace(taught=TAUGHT, assignment=lambda obj: Assignment(obj, yaw, T_sink_place, slide))
    return SimpleNamespace(world=world, services={OBJECTS: loop}), source, sink


ROLES = Roles("source", "sink", "block_3")
NOW = g.planar(0.052, -0.0035, np.radians(27.7))  # layout seed 3's block near the back, turned 28 deg
PLACE = g.planar(0.05, -0.046, np.radians(90.0))


@pytest.mark.parametrize("slide", [-0.008, -0.005, 0.006])
def test_the_slid_pick_is_the_object_relative_grasp_moved_along_the_pads(slide):
    ctx, source, _ = _ctx(NOW, slide, PLACE)
    F = step_frames(ctx, "approach", ROLES).T_world_source
    unslid = pick_frame(source.T_world, NOW, TAUGHT)
    grasp = F @ T_GRASP
    centred = unslid @ T_GRASP
    # The hand's pose relative to the block now: the taught one, moved ``slide`` along the hand's own x.
    assert np.allclose(grasp[:3, :3], centred[:3, :3], atol=1e-12)  # not turned
    assert np.allclose(grasp[:3, 3] - centred[:3, 3], slide * centred[:3, 0], atol=1e-12)
    in_block = g.inverse(source.T_world @ NOW) @ grasp
    assert np.hypot(*in_block[:2, 3]) == pytest.approx(abs(slide), abs=1e-9)
    # Every pose of the taught segment moves by the same horizontal shift: its shape and heights as taught.
    for T_taught in (T_GRASP, g.planar(-0.05, 0.01, 0.3, 0.25) @ T_GRASP):
        d = (F @ T_taught)[:3, 3] - (unslid @ T_taught)[:3, 3]
        assert np.allclose(d, slide * centred[:3, 0], atol=1e-12) and d[2] == pytest.approx(0.0, abs=1e-12)
    assert np.allclose(step_frames(ctx, "pickup", ROLES).T_world_source, F)


@pytest.mark.parametrize("slide", [-0.008, 0.008])
def test_held_slid_the_block_is_let_go_at_its_place(slide):
    ctx, source, sink = _ctx(NOW, slide, PLACE)
    grasp = step_frames(ctx, "approach", ROLES).T_world_source @ T_GRASP
    block_in_hand = g.inverse(grasp) @ (source.T_world @ NOW)  # how the slid grasp holds it
    for step in ("move", "placedown", "leave"):
        release = step_frames(ctx, step, ROLES).T_world_sink @ T_RELEASE
        block = release @ block_in_hand
        place = place_frame(sink.T_world, PLACE, TAUGHT) @ T_SINK_OBJECT  # where the block lands unslid
        assert np.allclose(block[:3, 3], place[:3, 3], atol=1e-9), step
        assert np.allclose(block[:3, :3], place[:3, :3], atol=1e-9), step
    assert np.linalg.norm((step_frames(ctx, "leave", ROLES).T_world_sink @ T_RELEASE)[:2, 3]
                          - (place_frame(sink.T_world, PLACE, TAUGHT) @ T_RELEASE)[:2, 3]) == pytest.approx(abs(slide))


def test_without_a_slide_the_frames_are_the_object_relative_ones():
    ctx, source, sink = _ctx(NOW, 0.0, PLACE)
    assert np.allclose(step_frames(ctx, "approach", ROLES).T_world_source, pick_frame(source.T_world, NOW, TAUGHT))
    assert np.allclose(step_frames(ctx, "placedown", ROLES).T_world_sink, place_frame(sink.T_world, PLACE, TAUGHT))


def test_slid_is_a_translation_about_the_object():
    T_frame_object = g.planar(0.03, -0.01, 0.7)
    F = slid(np.eye(4), T_frame_object, offset_in_object(0.2, 0.005))
    assert np.allclose(F[:3, :3], np.eye(3))
    assert np.allclose(F[:2, 3], T_frame_object[:2, :2] @ (0.005 * np.array([np.cos(0.2), np.sin(0.2)])))
