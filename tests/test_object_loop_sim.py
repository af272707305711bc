"""The object loops in the sim: one taught transfer empties a crate or a box, judged by physics."""

from __future__ import annotations

import pytest

from handloop.sim.configurations import BLOCK, SOURCE, objects_scene, scene_for
from handloop.sim.object_session import empty_source
from handloop.sim.teacher import teach
from handloop.skills.learn import learn_file
from handloop.skills.reproduce import LibraryProvider
from handloop.skills.taught_object import taught_object

pytestmark = pytest.mark.slow


def _taught(task: str, tmp_path):
    demo = tmp_path / f"{task}.json"
    teach(task, config=1, seed=0, out=demo)
    skill = learn_file(demo).skill
    teaching = scene_for(task, 1)
    block = teaching.block(BLOCK)
    return skill, taught_object(skill, block.T_container(teaching.container(SOURCE)), block.size)


@pytest.fixture(scope="module")
def crate_skill(tmp_path_factory):
    return _taught("crate_to_crate", tmp_path_factory.mktemp("crate"))


def test_three_blocks_are_moved_side_by_side_at_a_turned_source_and_sink(crate_skill):
    skill, taught = crate_skill
    assert taught.opening == pytest.approx(0.08) and abs(taught.grasp_yaw) < 0.01

    scene = objects_scene(8, 3, seed=2)
    r = empty_source(scene, LibraryProvider(skills=[skill]), "crate_to_crate/crate/crate/block_1",
                     taught, config=8)
    assert r.success, (r.reasons, r.objects)
    assert r.moved == 3 and [o["judged"] for o in r.objects] == ["in sink"] * 3
    assert r.ended.startswith("empty(source) holds") and r.collisions == []
    assert sorted(o["place"] for o in r.objects) == [0, 1, 2]
    assert all(o["cycle_s"] > 5.0 for o in r.objects)


def test_a_full_standard_crate_takes_a_fourth_block_on_top_when_stacking_is_asked_for(crate_skill):
    skill, taught = crate_skill
    scene = objects_scene(1, 4, seed=0, stack=True, sink_inner=(0.20, 0.16, 0.06))  # 3 places side by side
    assert scene.container("sink").capacity == 6
    r = empty_source(scene, LibraryProvider(skills=[skill]), "crate_to_crate/crate/crate/block_1",
                     taught, stack="when_full", config=1)
    assert r.success, (r.reasons, r.objects)
    on = [o for o in r.objects if o["on"]]
    assert len(on) == 1 and on[0]["judged"] == f"on {on[0]['on']}"  # at rest, upright, square on it
    assert sorted(o["place"] for o in r.objects if not o["on"]) == [0, 1, 2]
    assert r.moved == 4 and r.collisions == []


def test_a_box_is_opened_once_emptied_and_closed_at_the_end(tmp_path):
    skill, taught = _taught("box_to_box", tmp_path)
    scene = objects_scene(1, 2, seed=0, task="empty_box")
    r = empty_source(scene, LibraryProvider(skills=[skill]), "box_to_box/box/box/block_1", taught,
                     task="empty_box", config=1)
    assert r.success, (r.reasons, r.objects)  # the judge also finds both lids closed
    assert r.moved == 2 and r.collisions == []
    names = [s["name"] for s in r.steps]
    assert names.count("pre_sink") == names.count("post_source") == 1
    assert names.index("post_sink") > max(i for i, n in enumerate(names) if n == "leave")
