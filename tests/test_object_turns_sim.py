"""A teacher who entered at a slant, in the sim: the block next to a wall is picked at the turn of
its symmetry that comes in from the other side, and set down in the sink, judged by physics."""

from __future__ import annotations

from dataclasses import replace

import pytest

from handloop.sim.configurations import objects_scene
from handloop.sim.object_session import empty_source
from handloop.sim.teacher import teach
from handloop.skills.learn import learn_file
from handloop.skills.reproduce import LibraryProvider
from handloop.skills.taught_object import taught_object

pytestmark = pytest.mark.slow

FRONT_GAP = 0.013  # m: the block's side from the source's front wall (layout seed 0's block_2)


@pytest.fixture(scope="module")
def slanted_skill(tmp_path_factory):
    """crate_to_crate taught by the fast_tremor teacher: the grasp turned 90 deg, entries slanted 30 deg."""
    demo = tmp_path_factory.mktemp("slant") / "crate.json"
    teach("crate_to_crate", config=1, seed=0, out=demo, style="fast_tremor")
    skill = learn_file(demo).skill
    return skill, taught_object(skill)


def test_a_block_next_to_the_front_wall_is_picked_at_the_turn_that_comes_in_from_the_other_side(slanted_skill):
    skill, taught = slanted_skill
    scene = objects_scene(1, 1, seed=0)
    source = scene.container("source")
    # Square to the crate, FRONT_GAP from its front wall: at the taught turn the slanted approach
    # passes the wall within the planner's clearance, turned 90 deg a finger is on the wall.
    x = -source.inner[0] / 2 + FRONT_GAP + scene.blocks[0].size[0] / 2
    scene = replace(scene, blocks=[replace(scene.blocks[0], offset=(x, 0.0, 0.0))])
    r = empty_source(scene, LibraryProvider(skills=[skill]), "crate_to_crate/crate/crate/block_1", taught, config=1)
    assert r.success, (r.reasons, r.objects)
    (o,) = r.objects
    assert o["status"] == "moved" and o["judged"] == "in sink", o
    assert o["attempts"] == 1 and r.collisions == []
    assert r.ended.startswith("empty(source) holds")
    # Neither of the two least turns from the taught grasp (one puts a finger on the wall, the
    # other's slant passes the wall within the clearance): a turn half a turn from one of them.
    assert abs(o["grasp_turn"]) > 46.0, o
