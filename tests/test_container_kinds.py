"""The registry of container kinds: every consumer looks a kind up, so a new kind is one entry."""

from dataclasses import replace

import numpy as np
import pytest

from handloop.executive import container_kinds as ck
from handloop.executive.motion.collision import PlanningScene
from handloop.executive.perception.layout import default_markers
from handloop.executive.scene import ContainerSpec, Scene, SceneError
from handloop.sim import configurations as cfg


@pytest.fixture
def tray(monkeypatch):
    """A new kind, registered as one entry: a low crate, markers on its tab."""
    kind = replace(ck.CONTAINER_KINDS["crate"], name="tray", description="a crate with 3 cm walls", inner=(0.24, 0.18, 0.03))
    monkeypatch.setitem(ck.CONTAINER_KINDS, "tray", kind)
    return kind


def test_a_new_kind_is_one_registry_entry(tray):
    c = cfg.container("sink", "tray", (0.55, 0.28, 30.0), cfg.SINK_FIRST_MARKER)
    assert c.inner == tray.inner and c.outer[2] == pytest.approx(c.floor_z + 0.03)
    assert {p.name for p in c.parts()} >= {"sink/floor", "sink/wall_front", "sink/tab"} and not c.has_lid
    assert [m.id for m in c.markers] == [2, 3] and [m.id for m in default_markers(c, 2)] == [2, 3]
    floor = PlanningScene.from_scene(Scene([c], [])).obstacle("sink/floor")
    assert np.allclose(floor.T[:2, 3], [0.55, 0.28])


def test_each_kind_is_built_from_its_entry():
    shelf = cfg.container("source", "shelf", (0.55, -0.28, 0.0), 0)
    crate = cfg.container("sink", "crate", (0.55, 0.28, 0.0), 2)
    box = cfg.container("sink", "box", (0.48, 0.28, 0.0), 2)
    assert {"source/board", "source/lip", "source/base"} <= {p.name for p in shelf.parts()}
    assert "source/wall_front" not in {p.name for p in shelf.parts()}
    assert shelf.outer[2] == pytest.approx(shelf.floor_z + shelf.inner[2] + shelf.wall)  # the board on top
    assert [p.name for p in box.lid_parts()] == ["sink/lid", "sink/handle"] and crate.lid_parts() == []
    top = shelf.markers[0].T[2, 3]
    assert top == pytest.approx(shelf.outer[2]) and crate.markers[0].T[2, 3] < 0.01  # "top" vs "tab"
    assert cfg.scene_for("shelf_to_crate").block("block_1").offset == ck.CONTAINER_KINDS["shelf"].block_offset


def test_an_unknown_kind_is_refused_with_the_known_ones():
    with pytest.raises(SceneError, match=r"container 'c': unknown container kind 'bin' \(kinds: crate, shelf, box\)"):
        ContainerSpec("c", "bin", (0.5, 0.0, 0.0))
    with pytest.raises(SceneError, match="unknown container kind 'bin'"):
        cfg.container("c", "bin", (0.5, 0.0, 0.0), 0)
