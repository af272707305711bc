"""Blending: pickup, move and placedown planned and checked as one motion, run without a stop.

Tree layer: the kinematic cell (tests/cell.py) with a planner that joins the chain's lines into
one trajectory: one command for the three rules, each step still checks A and B (B at its
junction, the arm moving), and a motion no step carries on is stopped. Motion layer: the real
planner on the synthetic crate_to_crate demonstration (tests/motion_synth.py).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from py_trees.common import Status

import motion_synth as synth
from handloop.executive.blending import BLENDS, Blending
from handloop.executive.context import StepPlan
from handloop.executive.loop import TickLoop
from handloop.executive.motion import blend
from handloop.executive.motion.allowed import allowed_contacts
from handloop.executive.motion.collision import PlanningScene
from handloop.executive.motion.kinematics import ArmKinematics
from handloop.executive.motion.limits import Limits
from handloop.executive.motion.planner import PlanningError, TrajectoryPlanner
from handloop.executive.robot import JointTrajectory
from handloop.executive.robot_model import PANDA
from handloop.executive.scene import BoxPart
from handloop.executive.segment import CartesianPath, GripperAction
from handloop.executive.steps import step_nodes
from tests.cell import Cell, LinePlanner
from tests.test_steps import LOOP, run_until_done, sequence


class BlendingLinePlanner(LinePlanner):
    """The cell's line planner, which also plans a chain as one trajectory through all its lines."""

    blends = True

    def __init__(self) -> None:
        super().__init__()
        self.chains: list[list[str]] = []

    def scene_of(self, world):
        return None

    def plan_blend(self, legs, q_start, scene) -> StepPlan:
        self.chains.append([s for s, _, _ in legs])
        items, t, q, ends = [], [], [], []
        for step, parts, roles in legs:
            for item in self.plan_step(step, parts, q[-1][-1] if q else q_start, None, roles).items:
                if isinstance(item, GripperAction):
                    items.append(item)
                    continue
                skip = 1 if t else 0
                t.append(item.t[skip:] + (t[-1][-1] if t else 0.0))
                q.append(item.q[skip:])
            ends.append((step, float(t[-1][-1]), q[-1][-1].copy()))
        tt, qq = np.concatenate(t), np.concatenate(q)
        items.append(JointTrajectory(tt, qq, np.gradient(qq, tt, axis=0), np.zeros_like(qq), "+".join(s for s, _, _ in legs)))
        return StepPlan(items, plan_ms=0.1, legs=ends)


def blending_cell(**kw) -> tuple[Cell, object]:
    cell = Cell(**kw)
    cell.planner = cell.ctx.planner = BlendingLinePlanner()
    root = sequence(cell, LOOP)
    cell.ctx.blending = Blending(step_nodes(root))
    return cell, root


def test_the_chain_runs_as_one_command_and_every_step_checks_its_states():
    cell, root = blending_cell()
    statuses = run_until_done(cell, root)
    assert statuses[-1] == Status.SUCCESS
    assert cell.planner.chains == [["pickup", "move", "placedown"]]
    # One trajectory for the three rules; each step has its own record, one after the other.
    assert [t.name for t in cell.robot.sent] == ["approach", "pickup+move+placedown", "leave", "safemove"]
    recs = {r.name: r for r in cell.ctx.records}
    assert [r.name for r in cell.ctx.records] == LOOP and all(r.status == "SUCCESS" for r in cell.ctx.records)
    assert recs["pickup"].t_end == recs["move"].t_start and recs["move"].t_end == recs["placedown"].t_start
    blended = cell.robot.sent[1]
    assert recs["placedown"].t_end - recs["pickup"].t_start >= blended.duration
    # The floor's chain: pickup rests at the grasp, then the junctions pass as via points.
    assert [k for k, _ in recs["pickup"].chain] == ["rest", "via"]
    np.testing.assert_allclose(recs["pickup"].chain[-1][1], recs["move"].chain[0][1])
    np.testing.assert_allclose(recs["placedown"].chain[-1][1], blended.q[-1])
    assert cell.robot.stops == 0
    assert cell.world.containers["crate_b"].contents == {"block_1"}


def test_an_end_state_that_does_not_hold_at_the_blend_point_fails_the_step_and_stops_the_robot():
    cell, root = blending_cell(slip=True)  # the fingers close, but the block stays behind
    statuses = run_until_done(cell, root)
    assert statuses[-1] == Status.FAILURE
    pickup = cell.ctx.records[-1]
    assert pickup.name == "pickup" and pickup.status == "FAILURE"
    assert "end state O(.) does not hold at the blend point: block_1 is still in crate crate_a" in pickup.reason
    assert cell.robot.stops == 1  # the command ran on into move: it is stopped
    assert [r.name for r in cell.ctx.records] == ["approach", "pickup"]


def test_a_start_state_that_fails_when_the_next_step_takes_over_stops_the_robot():
    cell, root = blending_cell()
    # The sink is no longer located when placedown takes over: its A fails, and it must stop the
    # motion it did not send.
    orig = cell.observe

    def observe():
        if any(r.name == "pickup" for r in cell.ctx.records):  # while move runs
            cell.world.set_located(cell.sink.id, False)
        return orig()

    cell.ctx.observe = observe
    statuses = run_until_done(cell, root)
    assert statuses[-1] == Status.FAILURE
    last = cell.ctx.records[-1]
    assert last.name == "placedown" and last.status == "FAILURE"
    assert cell.robot.stops == 1


def test_a_motion_that_no_step_carries_on_is_stopped_by_the_tick_loop():
    cell = Cell()
    cell.planner = cell.ctx.planner = BlendingLinePlanner()
    root = sequence(cell, ["approach", "pickup"])  # the tree ends after pickup: nobody takes move's part
    order = step_nodes(root)
    chain = sequence(cell, ["move", "placedown"])
    cell.ctx.blending = Blending(order + step_nodes(chain))
    result = TickLoop(root, cell.ctx, 100.0).run(timeout_s=60.0)
    assert result.status == Status.SUCCESS
    assert cell.robot.sent[-1].name == "pickup+move+placedown"
    assert cell.robot.stops == 1


def test_blends_are_the_pairs_the_paper_chains_without_a_stop():
    assert BLENDS == {("pickup", "move"), ("move", "placedown")}


# --- the motion ------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def chain():
    panda = ArmKinematics()
    scene = synth.bench_scene()
    parts = synth.crate_to_crate(panda, scene)
    planner = TrajectoryPlanner(clearance=synth.CLEARANCE, speed=math.inf)
    ps = PlanningScene.from_scene(scene)
    q = PANDA.home.copy()
    for step in ("approach",):
        p = planner.plan(step, parts[step], q, ps, allowed_contacts(step, synth.SOURCE, synth.SINK, synth.BLOCK))
        q, ps = p.q_end, p.scene
    return planner, parts, q, ps


def legs_of(parts) -> list[blend.Leg]:
    return [blend.Leg(s, parts[s], allowed_contacts(s, synth.SOURCE, synth.SINK, synth.BLOCK))
            for s in ("pickup", "move", "placedown")]


def test_the_blended_chain_is_faster_than_its_rules_one_by_one_and_within_the_limits(chain):
    planner, parts, q0, scene = chain
    b = blend.plan_blended(planner, legs_of(parts), q0, scene)
    q, ps, alone = q0, scene, 0.0
    for leg in legs_of(parts):
        p = planner.plan(leg.step, leg.parts, q, ps, leg.allowed)
        alone += p.duration
        q, ps = p.q_end, p.scene
    traj = b.items[-1]
    assert isinstance(b.items[0], GripperAction) and b.items[0].kind == "grasp"
    assert traj.duration < alone
    assert b.junctions[-1] == pytest.approx(traj.duration) and 0 < b.junctions[0] < b.junctions[1] < traj.duration
    L = Limits()
    assert np.all(np.abs(traj.dq) <= L.dq * 1.001) and np.all(np.abs(traj.ddq) <= L.ddq * 1.001)
    np.testing.assert_allclose(traj.dq[[0, -1]], 0.0, atol=1e-9)  # at rest only at the chain's ends
    np.testing.assert_allclose(traj.q[-1], q, atol=1e-6)  # it ends where the rules one by one end
    # It does not stop at a junction: the slowest joint speed between the ends is far from rest.
    i0, i1 = (np.searchsorted(traj.t, t) for t in b.junctions[:2])
    assert min(np.abs(traj.dq[i]).max() for i in (i0, i1)) > 0.05
    # It leaves the taught path only near the junctions, by less than the blend radius.
    tcp = np.array([planner.panda.fk(x)[:3, 3] for x in traj.q[::5]])
    taught = np.concatenate([p.T[:, :3, 3] for s in ("pickup", "move", "placedown") for p in parts[s]
                             if isinstance(p, CartesianPath)])
    off = np.min(np.linalg.norm(tcp[:, None] - taught[None], axis=2), axis=1)
    assert off.max() < blend.BLEND_RADIUS


def test_an_obstacle_on_the_rounded_corner_refuses_the_blend(chain):
    planner, parts, q0, scene = chain
    b = blend.plan_blended(planner, legs_of(parts), q0, scene)
    traj = b.items[-1]
    t_mid = b.junctions[0]
    T_mid = planner.panda.fk(traj.q[int(np.searchsorted(traj.t, t_mid))])
    T_box = np.eye(4)
    T_box[:3, 3] = T_mid[:3, 3] + [0.0, 0.0, 0.02]  # just above the TCP: the hand passes through it
    blocked = PlanningScene(scene.obstacles + [BoxPart("post", (0.01, 0.01, 0.01), T_box, "wall")], scene.held,
                            scene.finger_opening)
    with pytest.raises(PlanningError, match="blended motion pickup\\+move\\+placedown: collision"):
        blend.plan_blended(planner, legs_of(parts), q0, blocked)


def test_the_corner_is_kept_where_the_demonstration_shows_care():
    # 31 waypoints 1 cm apart, a junction at 15: without a zone the 2.5 cm on either side go.
    p = np.stack([np.linspace(0, 0.3, 31), np.zeros(31), np.zeros(31)], axis=1)
    keep = blend.corner_keep(p, [15], np.zeros(30, bool), radius=0.025)
    assert np.flatnonzero(~keep).tolist() == [13, 14, 15, 16, 17]
    zone = np.zeros(30, bool)
    zone[15:] = True  # from the junction on the path is in a care zone: only the side before is rounded
    keep = blend.corner_keep(p, [15], zone, radius=0.025)
    assert np.flatnonzero(~keep).tolist() == [13, 14]
    # A short leg is rounded over a third of its length at most.
    keep = blend.corner_keep(p[10:], [5], np.zeros(20, bool), radius=0.025)
    assert np.flatnonzero(~keep).tolist() == [4, 5, 6, 7]
