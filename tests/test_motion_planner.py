"""Planning rules end to end: the crate_to_crate task plans, failures say what, where and why."""

from __future__ import annotations

import json

import numpy as np
import pytest

from handloop.executive import geometry as g
import motion_synth as synth

from handloop.bench import motion as bench
from handloop.cli import main
from handloop.executive.motion.allowed import allowed_contacts
from handloop.executive.motion.collision import PlanningScene
from handloop.executive.robot_model import PANDA
from handloop.executive.motion.planner import TrajectoryPlanner, PlanningError
from handloop.executive.robot import JointTrajectory
from handloop.executive.scene import BoxPart
from handloop.executive.segment import GripperAction


@pytest.fixture(scope="module")
def planner() -> TrajectoryPlanner:
    return TrajectoryPlanner(clearance=synth.CLEARANCE)


@pytest.fixture(scope="module")
def task(planner):
    scene = synth.bench_scene()
    return scene, synth.crate_to_crate(planner.panda, scene)


def test_crate_to_crate_plans_every_rule(planner, task):
    scene, parts = task
    run = bench.plan_task(planner, scene, parts)
    assert [p.step for p in run.plans] == list(synth.STEPS)
    q = PANDA.home
    for plan, step in zip(run.plans, synth.STEPS):
        kinds = [type(x) for x in plan.items]
        assert kinds == [JointTrajectory if not isinstance(x, GripperAction) else GripperAction for x in parts[step]]
        for tr in plan.trajectories:
            assert np.allclose(tr.q[0], q) and tr.t[0] == 0.0  # starts where the robot is
            q = tr.q[-1]
        assert np.allclose(plan.q_end, q)
        assert {"ik", "collision", "timing", "total"} <= set(plan.ms)
        assert plan.deviation["max_tcp_mm"] < 2.0
    pickup, placedown, leave = run.plans[1], run.plans[3], run.plans[4]
    assert pickup.scene.held is not None and pickup.scene.held.id == synth.BLOCK
    assert placedown.scene.held is not None  # carried down into the sink, let go when leave starts
    assert leave.scene.held is None
    placed = leave.scene.obstacle(synth.BLOCK)
    sink = scene.container(synth.SINK)
    assert sink.contains_point(sink.T_world, placed.T[:3, 3])


def test_a_box_in_the_way_is_a_collision_naming_both_bodies(planner, task):
    scene, parts = task
    path = parts["move"][0]
    lifted = g.transform(p=path.T[0][:3, 3] - [0, 0, 0.01])  # the block in the gripper, pads 1 cm above its middle
    ps = PlanningScene.from_scene(scene, block_poses={synth.BLOCK: lifted})
    mid = path.T[len(path.T) // 2][:3, 3]
    ps.obstacles.append(BoxPart("crate_c/wall_left", (0.05, 0.005, 0.1), g.transform(p=mid - [0, 0, 0.05]), "wall"))
    held = ps.grasp(synth.BLOCK, path.T[0], 0.04)
    q0 = planner.ik.solve_pose(path.T[0], PANDA.home)
    with pytest.raises(PlanningError) as e:
        planner.plan("move", parts["move"], q0, held, allowed_contacts("move", synth.SOURCE, synth.SINK, synth.BLOCK))
    err = e.value
    assert err.kind == "collision" and err.step == "move" and err.part == "move"
    assert err.bodies[1] == "crate_c/wall_left" and err.bodies[0] in (synth.BLOCK, "panda_hand", "panda_leftfinger", "panda_rightfinger", "panda_link7")
    assert 0 < err.sample < len(path.t) and err.pose.shape == (4, 4)
    assert err.message.startswith(f"move: sample {err.sample} of move: collision between {err.bodies[0]} and crate_c/wall_left")


def test_nothing_is_planned_past_a_failing_part(planner, task):
    scene, parts = task
    ps = PlanningScene.from_scene(scene)
    ps.obstacles.append(BoxPart("wall/x", (0.3, 0.3, 0.01), g.transform(p=[0.5, -0.25, 0.12]), "wall"))
    with pytest.raises(PlanningError) as e:
        planner.plan("approach", parts["approach"], PANDA.home, ps, allowed_contacts("approach", synth.SOURCE, synth.SINK, synth.BLOCK))
    assert e.value.kind == "collision" and e.value.bodies[1] == "wall/x"


def test_bench_prints_its_figures_as_json(capsys):
    assert main(["bench", "motion", "--json", "--repeat", "2"]) == 0
    figs = json.loads(capsys.readouterr().out)["figures"]
    names = {f["name"] for f in figs}
    assert {"task_plan_ms", "task_plan_cpu_ms", "ik_us_per_waypoint", "collision_checks_per_s/handloop/home",
            "ruckig_us_per_call", "task_stage_cpu_ms/rollout"} <= names
    assert {f"rule_plan_ms/{s}" for s in synth.STEPS} <= names and {f"timing_ms/{s}" for s in synth.STEPS} <= names
    for f in figs:
        assert set(f) == {"name", "value", "unit", "spread", "target", "met"}
    task_fig = next(f for f in figs if f["name"] == "task_plan_ms")
    assert task_fig["target"] == bench.TASK_TARGET_MS and isinstance(task_fig["met"], bool)
