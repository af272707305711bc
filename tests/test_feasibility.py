"""Whole-task feasibility: every rule is planned, chained, before the first one moves."""

from __future__ import annotations

import numpy as np
import pytest

from handloop import trees
from handloop.executive.context import Context
from handloop.executive.feasibility import check_task, lid_let_go, tree_steps
from handloop.executive.nodes import default_registry
from handloop.executive.motion.planner import TrajectoryPlanner
from handloop.executive.planning import CLEARANCE, WorldStepPlanner
from handloop.executive.rules import Roles
from handloop.executive.trees import load_tree
from handloop.executive.world import WorldState
from handloop.sim.configurations import BLOCK, SINK, SOURCE, scene_for
from handloop.sim.observe import observe
from handloop.sim.robot import SimClock, SimRobot
from handloop.sim.session import reproduce
from handloop.skills.reproduce import LibraryProvider

from tests.taught import observed_world, taught_provider

pytestmark = pytest.mark.slow
TASK = "box_to_box"
SKILL = "box_to_box/box/box/block_1"
# Found by planning random placements: both lids open, the block lifted, then move's path runs the
# held block into the open source lid. Without the whole-task check the robot stopped there.
STUCK = ((0.383, -0.243, -34.886), (0.594, 0.292, -23.579))
STEPS = ["pre_sink", "pre_source", "approach", "pickup", "move", "placedown", "leave", "post_sink", "post_source", "safemove"]


@pytest.fixture(scope="module")
def provider(tmp_path_factory) -> LibraryProvider:
    return taught_provider(TASK, tmp_path_factory.mktemp("demo"))


def test_the_tree_gives_its_steps_in_the_order_they_run():
    scene = scene_for(TASK, 1)
    sim = SimRobot.from_scene(scene)
    ctx = Context(WorldState(scene, sim.joint_positions()), sim, SimClock(sim), lambda: observe(sim).toobserved_world())
    built = load_tree(trees.path(TASK), default_registry(), ctx, inputs={"source": SOURCE, "sink": SINK, "object": BLOCK, "skill": SKILL})
    try:
        assert tree_steps(built.root) == STEPS
    finally:
        built.release()


def test_an_opened_lid_stands_where_its_handle_was_let_go():
    box = scene_for(TASK, 1).container(SINK)
    handle = next(p for p in box.lid_parts() if p.name.endswith("/handle"))
    for deg in (0.0, 37.5, 103.0):
        T = box.T_world @ box.T_hinge @ box.T_hinge_lid(np.radians(deg)) @ handle.T
        assert np.degrees(lid_let_go(box, box.T_world, T)) == pytest.approx(deg, abs=0.5)


def test_all_ten_rules_plan_in_the_teaching_configuration(provider):
    # approach reaches into the source after pre_source opened it: this plans only if the chain
    # moved the lid out of the way.
    world = observed_world(scene_for(TASK, 1))
    f = check_task(STEPS, world, provider, WorldStepPlanner().planner, Roles(SOURCE, SINK, BLOCK), SKILL)
    assert f.ok, f.reason
    assert [r.step for r in f.rules] == STEPS


def test_a_task_that_would_stop_with_the_lids_open_is_refused_before_anything_moves(provider):
    unrepaired = WorldStepPlanner(TrajectoryPlanner(clearance=CLEARANCE))  # the check itself, without the repair
    r = reproduce(TASK, scene_for(TASK, None, *STUCK), provider, SKILL, planner=unrepaired)
    assert not r.success
    assert r.joint_travel_rad == 0.0 and r.steps == []  # no step started, so no lid was opened
    assert r.tree_status == "NOT_STARTED"
    assert "rule move cannot be planned" in r.reasons[0] and "source/lid" in r.reasons[0]
    assert r.feasibility is not None and r.feasibility["rules"][-1]["step"] == "move"


def test_with_the_repair_the_same_placement_plans_through_with_move_changed(provider):
    f = check_task(STEPS, observed_world(scene_for(TASK, None, *STUCK)), provider, WorldStepPlanner().planner,
                   Roles(SOURCE, SINK, BLOCK), SKILL)
    assert f.ok, f.reason
    assert [r.step for r in f.rules if r.repair] == ["move"]


# A placement of study seed 1 where the sink's lid arc (post_sink.3) cannot be followed from the
# posture the way to its handle ends in. The repair used to replace part of the arc itself by a
# joint-space join while the hand held the handle: in the study such runs stopped on a tracking
# error (the handle cannot leave its circle) or lost the handle.
ARC = ((0.331, -0.6023, 10.72), (0.3486, -0.1173, -12.55))


def test_a_lid_arc_is_never_repaired_the_way_to_its_handle_is(provider):
    f = check_task(STEPS, observed_world(scene_for(TASK, None, *ARC)), provider, WorldStepPlanner().planner,
                   Roles(SOURCE, SINK, BLOCK), SKILL)
    assert f.ok, f.reason
    repaired = {r.step: r.repair for r in f.rules if r.repair}
    assert all(".3:" not in note for note in repaired.values()), repaired  # no arc (part 3 of a lid rule) changed
    assert repaired["post_sink"].startswith("post_sink.1:") and "post_sink.3 unreachable from where it ended" in repaired["post_sink"]


def test_the_placement_whose_lid_arc_needed_another_posture_succeeds_by_physics(provider):
    r = reproduce(TASK, scene_for(TASK, None, *ARC), provider, SKILL)
    assert r.success, r.reasons


# Study seed 1, placement 32: pre_source's way to the source handle, solved forwards from every
# entry posture tried, reaches joint 4's limit or ends where the lid's arc cannot be followed;
# solved back from another posture at the handle it plans (the task is then refused later, at
# post_source, before motion).
BACK = ((0.3144, -0.1599, -11.71), (0.4404, 0.2627, 56.19))


def test_the_way_to_a_handle_is_solved_back_from_a_posture_the_lid_arc_can_be_followed_from(provider):
    f = check_task(STEPS, observed_world(scene_for(TASK, None, *BACK)), provider, WorldStepPlanner().planner,
                   Roles(SOURCE, SINK, BLOCK), SKILL)
    pre_source = next(r for r in f.rules if r.step == "pre_source")
    assert pre_source.ok, pre_source.reason
    assert pre_source.repair.startswith("pre_source.1:") and "solved back from another posture at its end" in pre_source.repair
