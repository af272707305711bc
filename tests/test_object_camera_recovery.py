"""The object loop's recovery with the camera (``perception="camera"``): only rendered images say
where the blocks are. A block that slips out of the hand in transit (a real slip in MuJoCo: its
friction drops to 0.02) is lost, not held, until the next picture; the camera finds it on the
table (reported there, the loop goes on) or back in the source (retried, then skipped)."""

from __future__ import annotations

import pytest

from handloop.sim.configurations import objects_scene
from handloop.sim.object_session import empty_source
from handloop.sim.observe import observe
from handloop.skills.reproduce import LibraryProvider
from tests.test_object_loop_sim import _slipping, crate_skill  # noqa: F401 (a fixture)

pytestmark = pytest.mark.slow

SKILL = "crate_to_crate/crate/crate/block_1"


def test_a_block_that_slips_onto_the_table_is_found_there_by_the_camera_and_the_loop_goes_on(crate_skill):  # noqa: F811
    skill, taught = crate_skill
    hands, slippery = _slipping([0.5])
    r = empty_source(objects_scene(1, 3, seed=2), LibraryProvider(skills=[skill]), SKILL, taught, config=1,
                     robot=slippery, perception="camera")
    lost = hands[0].slipped[0]
    objects = {o["object"]: o for o in r.objects}
    o = objects[lost]
    assert o["status"] == "dropped" and o["lies"] == "table", o
    assert o["reason"].startswith(f"move: end state R({lost}) does not hold: the gripper is empty")
    assert "left the hand without being let go" in o["reason"] and "it fell onto the table, at (" in o["reason"]
    # Where the camera saw it on the table is where it lies in physics.
    truth = observe(hands[0].sim).blocks[lost]
    x, y = (float(v) for v in o["reason"].split("it fell onto the table, at (")[1].split(",")[:2])
    assert abs(x - truth[0, 3]) < 0.002 and abs(y - truth[1, 3]) < 0.002
    assert r.moved == 2 and all(v["judged"] == "in sink" for b, v in objects.items() if b != lost)
    assert r.ended.startswith("empty(source) holds")
    assert [c["bodies"] for c in r.collisions] == [[lost, "table"]]  # its fall, and nothing else
    assert r.camera["position_mm"][1] < 0.5  # every picture's blocks, the one on the table included


def test_a_block_that_slips_back_into_the_source_is_seen_there_retried_then_skipped(crate_skill):  # noqa: F811
    skill, taught = crate_skill
    hands, slippery = _slipping([0.0, 0.0])  # at the start of move, over the source: it falls back in
    r = empty_source(objects_scene(1, 2, seed=1), LibraryProvider(skills=[skill]), SKILL, taught, config=1,
                     robot=slippery, perception="camera")
    lost = hands[0].slipped
    assert len(lost) == 2 and lost[0] == lost[1]
    objects = {o["object"]: o for o in r.objects}
    o = objects[lost[0]]
    assert o["status"] == "skipped" and o["attempts"] == 2 and o["lies"] == "source", o
    assert [f.split(":")[0] for f in o["failures"]] == ["attempt 1", "attempt 2"]
    assert o["recovery"][1].startswith("still in source: its grasp chosen again")
    other = next(b for b in objects if b != lost[0])
    assert objects[other]["judged"] == "in sink" and r.moved == 1
    assert r.ended == f"empty(source) holds (given up on: {lost[0]})"
    assert {c["bodies"][0] for c in r.collisions} <= {lost[0]}
    assert r.camera["position_mm"][1] < 0.5
