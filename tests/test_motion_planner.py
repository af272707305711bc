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
from handloop.executive.segment import CartesianPath, GripperAction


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


def _lid_rule(parts) -> list:
    """A pre_source rule in the shape of a box's: the way to a "handle" (approach), the grasp, the
    lid's "arc" (10 cm to the side, in 1 s), the release."""
    way = parts["approach"][0]
    T0 = way.T[-1]
    s = np.linspace(0.0, 1.0, 101)
    s = 10 * s**3 - 15 * s**4 + 6 * s**5
    arc = np.array([g.transform(T0[:3, :3], T0[:3, 3] + [0.0, 0.10 * u, 0.0]) for u in s])
    return [CartesianPath("pre_source.1", way.t, way.T), GripperAction("pre_source.2", "grasp", 0.02),
            CartesianPath("pre_source.3", np.linspace(0.0, 1.0, 101), arc), GripperAction("pre_source.4", "release", 0.08)]


class _Recorder:
    """A repair that records what it was asked to repair and repairs nothing."""

    def __init__(self) -> None:
        self.asked: list[tuple[str, object]] = []

    def repair(self, planner, step, part, q, scene, allowed, ms, dev, counts, why, accept=None):
        self.asked.append((part.name, accept))
        return None


def test_a_lid_arc_is_never_repaired_and_the_way_to_its_handle_must_end_where_it_can_be_followed(task):
    scene, parts = task
    rule = _lid_rule(parts)
    ps = PlanningScene.from_scene(scene)
    ps.obstacles = [o for o in ps.obstacles if o.role == "table"]  # the arc leaves the crate sideways
    arc_end = rule[2].T[-1][:3, 3]
    ps.obstacles.append(BoxPart("wall/x", (0.02, 0.02, 0.02), g.transform(p=arc_end + [0, 0.04, 0]), "wall"))
    recorder = _Recorder()
    planner = TrajectoryPlanner(clearance=synth.CLEARANCE, repair=recorder)
    allowed = allowed_contacts("pre_source", synth.SOURCE, synth.SINK, synth.BLOCK)
    with pytest.raises(PlanningError) as e:
        planner.plan("pre_source", rule, PANDA.home, ps, allowed)
    # The arc (the lid's own motion while the hand holds its handle) is refused, not repaired: a
    # join there would drag the handle off its circle (the study's tracking-error stops).
    assert e.value.part == "pre_source.3" and e.value.kind == "collision"
    assert [name for name, _ in recorder.asked] == ["pre_source.1"]
    accept = recorder.asked[0][1]
    q_end = planner.plan("pre_source", rule[:1], PANDA.home, ps, allowed).q_end
    assert callable(accept) and accept(q_end) is False  # no posture at the handle gets past the wall
    # Without the wall the arc is followed from where the way to the handle ends: no repair asked.
    ps.obstacles.pop()
    recorder.asked.clear()
    plan = planner.plan("pre_source", rule, PANDA.home, ps, allowed)
    assert recorder.asked == [] and len(plan.trajectories) == 2


def test_a_lid_swung_by_its_handle_stands_in_the_planning_scene_where_the_hand_let_it_go(planner):
    # After a pre_ rule's release the rule's last path (the retreat from the handle) was planned
    # against the lid where it stood when the rule started (closed), not where the hand left it.
    from handloop.sim.configurations import scene_for

    ps = PlanningScene.from_scene(scene_for("box_to_box", 1))
    handle = ps.obstacle("source/handle").T
    down = np.diag([1.0, -1.0, -1.0])  # TCP z (the approach) pointing down
    q = planner.ik.solve_pose(g.transform(down, handle[:3, 3]), PANDA.home)
    held = planner._gripper("pre_source", GripperAction("pre_source.2", "grasp", 0.01), q, ps)
    assert held.handle == "source" and held.held is None and held.finger_opening == 0.01
    lid = held.lids["source"]
    opened = lid.parts(np.radians(95.0))
    at = next(p for p in opened if p.role == "handle").T
    q2 = planner.ik.solve_pose(g.transform(down, at[:3, 3]), q)
    after = planner._gripper("pre_source", GripperAction("pre_source.4", "release", 0.08), q2, held)
    assert after.handle is None and after.finger_opening == 0.08
    plate = next(p for p in opened if p.role == "lid")
    assert np.allclose(after.obstacle("source/lid").T, plate.T, atol=0.01)  # within the 0.5 deg search step
    assert not np.allclose(ps.obstacle("source/lid").T, plate.T, atol=0.01)
