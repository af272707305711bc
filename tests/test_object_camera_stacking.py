"""Stacking with the camera (``perception="camera"``): a block set on another is seen one block
higher (its marker 4.4 % larger than at the floor), located there, and the block under it, hidden,
keeps the pose the last picture gave it; judged by physics."""

from __future__ import annotations

import pytest

from handloop.sim.configurations import objects_scene
from handloop.sim.object_session import empty_source
from handloop.skills.reproduce import LibraryProvider
from tests.test_object_loop_sim import crate_skill  # noqa: F401 (a fixture)

pytestmark = pytest.mark.slow


def test_a_full_standard_crate_takes_a_fourth_block_on_top_seen_by_the_camera(crate_skill):  # noqa: F811
    skill, taught = crate_skill
    scene = objects_scene(1, 4, seed=0, stack=True, sink_inner=(0.20, 0.16, 0.06))  # 3 places side by side
    r = empty_source(scene, LibraryProvider(skills=[skill]), "crate_to_crate/crate/crate/block_1", taught,
                     stack="when_full", config=1, perception="camera")
    assert r.success, (r.reasons, r.objects)
    on = [o for o in r.objects if o["on"]]
    assert len(on) == 1 and on[0]["judged"] == f"on {on[0]['on']}"
    assert r.moved == 4 and r.collisions == []
    assert all(o["attempts"] == 1 and o["failures"] == [] for o in r.objects), r.objects  # let go where it was put
    assert r.ended.startswith("empty(source) holds")
    assert r.camera["position_mm"][1] < 0.5
