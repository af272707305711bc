"""The loop study (sim.loop_study): placements drawn for the loop's containers, a placement the
reachability class refuses counted and not run, every run judged block by block, causes counted."""

from __future__ import annotations

import pytest

from handloop.executive.placement import placement_problems
from handloop.sim import loop_study, placements as study_placements
from handloop.sim.configurations import LOOP_INNER, LOOP_SHELF_INNER, LOOP_TASKS, objects_scene
from handloop.sim.placements import GAP, Reach, draw


@pytest.mark.parametrize("task, inner", [("empty_crate", LOOP_INNER), ("empty_shelf", LOOP_SHELF_INNER)])
def test_placements_keep_the_loops_larger_containers_apart(task, inner):
    drawn = loop_study.placements(task, 12, 0)
    for p in drawn:
        scene = objects_scene(None, 3, 0, task, source_pose=p.source, sink_pose=p.sink)
        assert placement_problems(scene.containers, gap=GAP) == []
    # the standard containers' draw would stand some of the larger ones too close: the loop's is its own
    assert any(p != draw(LOOP_TASKS[task], 0, p.index) for p in drawn)
    reach = loop_study.reach_scene(task, drawn[0])
    assert [b.id for b in reach.blocks] == ["block_1"] and reach.container("source").inner == inner


def test_a_cause_names_the_fate_and_the_step():
    skipped = {"status": "skipped", "failures": ["attempt 1: pickup: not planned: ...", "attempt 2: pickup: not planned: ..."],
               "cause": "predicted collision", "judged": "not inside the sink"}
    assert loop_study.block_cause(skipped) == "skipped: pickup predicted collision"
    moved = {"object": "block_2", "status": "moved", "failures": [],
             "judged": "block_2 does not lie on the floor of sink (underside 41 mm above it: on another block?); ..."}
    assert loop_study.block_cause(moved) == "judge: does not lie on the floor of sink"
    assert loop_study.block_cause({"status": "waiting", "failures": [], "cause": "", "judged": ""}) == "not tried"
    near_wall = {"status": "not pickable", "failures": [], "cause": "", "judged": "",
                 "reason": "at 11 deg not reachable: approach: sample 191 of approach: collision between panda_leftfinger "
                           "and source/wall_left ...; at -79 deg a finger would touch a wall"}
    assert loop_study.block_cause(near_wall) == "not pickable: approach within clearance of source/wall"
    under_lid = dict(near_wall, reason="at 28 deg not reachable: approach: sample 284 of approach: collision between "
                                       "panda_hand and source/lid on the way ...; at -62 deg a finger would touch a wall")
    assert loop_study.block_cause(under_lid) == "not pickable: approach within clearance of source/lid"
    boxed_in = dict(near_wall, reason="at -5 deg a finger would touch a wall; at 85 deg a finger would touch block_5")
    assert loop_study.block_cause(boxed_in) == "not pickable: the fingers fit at no yaw"


def test_a_small_loop_study_runs_the_reachable_placement_and_counts_the_other(monkeypatch):
    real = study_placements.reachable

    def refuse_the_second(task, p, skill, planner, scene=None):
        return Reach(False, "sink grasp pose unreachable: refused by the test") if p.index == 1 else real(task, p, skill, planner, scene)

    monkeypatch.setattr(study_placements, "reachable", refuse_the_second)
    rows, untaught = loop_study.run_loop_study(["empty_crate"], 2, 0, ["scripted"], [3], {"empty_crate": 2}, progress=False)
    assert untaught == {}
    ran, refused = rows
    assert (ran.placement, ran.reachable, ran.layout_seed, ran.blocks, ran.moved) == (0, True, 3, 2, 2)
    assert ran.causes == "" and ran.sim_s > 0 and ran.ended.startswith("empty(source) holds")
    assert (refused.placement, refused.reachable, refused.moved, refused.sim_s) == (1, False, None, 0.0)
    text = loop_study.summary(rows, untaught)
    assert "| empty_crate | scripted | 1 | 2/2 | 100 | 1/1 | 0 | 1 |" in text
    assert "- empty_crate: sink grasp pose unreachable: 1" in text
