"""The symmetric grasp-yaw repair: a block's taught transfer replayed with the hand turned about the block."""

from __future__ import annotations

import numpy as np
import pytest
from py_trees.common import Status

from handloop.executive import geometry as g
from handloop.executive.object_frames import GRASP_TURN, step_frames
from handloop.executive.rules import Roles
from handloop.executive.segment import Frames
from handloop.executive.symmetric_grasp import GraspTurn, grasp_turn, same_pose, symmetric_turns

DOWN = g.transform(np.diag([1.0, -1.0, -1.0]))  # the hand pointing down


def test_a_square_block_has_three_symmetric_turns_an_oblong_one_the_half_turn():
    assert np.degrees(symmetric_turns(np.pi / 2)) == pytest.approx([90.0, -90.0, 180.0])
    assert np.degrees(symmetric_turns(np.pi)) == pytest.approx([180.0])


def _transfer(tilt_at_release: float = 0.0):
    """A block in the source frame, the hand grasping it turned 90 deg and off-centre, released in the sink."""
    T_block = g.planar(0.01, -0.02, 0.3, z=0.03)
    grasp = T_block @ g.planar(0.004, 0.002, np.pi / 2, z=0.01) @ DOWN
    release = g.planar(-0.03, 0.05, -0.7, z=0.2) @ g.transform(g.rot_z(0.0) @ _rot_x(tilt_at_release)) @ DOWN
    return T_block, grasp, release


def _rot_x(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])


@pytest.mark.parametrize("turn", symmetric_turns(np.pi / 2))
def test_the_turned_transfer_sets_the_block_down_where_it_was_taught(turn):
    T_block, grasp, release = _transfer()
    t = grasp_turn(turn, np.pi / 2, T_block, grasp, release)
    assert t is not None and t.note == f"grasp yaw {np.degrees(turn):+.0f} deg"
    # The hand on the block is turned by `turn` about the block's vertical axis ...
    turned_grasp = t.T_source @ grasp
    rel, rel0 = g.inverse(T_block) @ turned_grasp, g.inverse(T_block) @ grasp
    assert np.allclose(g.planar(0, 0, turn) @ rel0, rel)
    # ... and the block, held rigidly, ends where the taught transfer set it down, modulo its symmetry.
    end_taught = release @ g.inverse(grasp) @ T_block
    end_turned = t.T_sink @ release @ g.inverse(turned_grasp) @ T_block
    assert np.allclose(end_turned[:3, 3], end_taught[:3, 3], atol=1e-9)
    assert same_pose(end_taught, end_turned, np.pi / 2)


def test_a_hand_that_tilts_between_grasp_and_release_allows_no_turn():
    # Out of a shelf the hand turns from leaning into it to pointing down: a turned grasp would set the block down elsewhere.
    T_block, grasp, release = _transfer(tilt_at_release=np.radians(45))
    assert all(grasp_turn(t, np.pi / 2, T_block, grasp, release) is None for t in symmetric_turns(np.pi / 2))


def test_an_oblong_block_is_not_turned_by_a_quarter_turn():
    T_block, grasp, release = _transfer()
    assert grasp_turn(np.pi / 2, np.pi, T_block, grasp, release) is None
    assert grasp_turn(np.pi, np.pi, T_block, grasp, release) is not None


def test_the_turn_applies_to_the_pick_and_place_rules_only():
    from tests.cell import Cell

    cell = Cell()
    roles = Roles("crate_a", "crate_b", "block_1")
    plain = {s: step_frames(cell.ctx, s, roles) for s in ("pre_source", "approach", "pickup", "move", "placedown", "leave", "safemove")}
    A, B = g.planar(0.1, 0.0, 0.0) @ g.planar(0, 0, np.pi / 2), g.planar(0.0, 0.2, np.pi / 2)
    cell.ctx.services[GRASP_TURN] = GraspTurn(np.pi / 2, A, B)
    for step, f in plain.items():
        turned = step_frames(cell.ctx, step, roles)
        src = f.T_world_source @ A if step in ("approach", "pickup") else f.T_world_source
        snk = f.T_world_sink @ B if step in ("move", "placedown", "leave") else f.T_world_sink
        assert np.allclose(turned.T_world_source, src) and np.allclose(turned.T_world_sink, snk), step


def test_a_turned_step_says_so_in_its_feedback():
    from tests.cell import Cell
    from tests.test_steps import node, tick

    cell = Cell()
    cell.ctx.services[GRASP_TURN] = GraspTurn(-np.pi / 2, np.eye(4), np.eye(4))
    n = node(cell, "approach")
    assert tick(cell, n) == [Status.RUNNING]
    assert "repaired: grasp yaw -90 deg" in n.feedback_message


# --- in the sim: the reachability class and a reproduction ------------------------------------
TASK = "crate_to_crate"
SEED = 5  # a development seed


@pytest.fixture(scope="module")
def turned_skill():
    """crate_to_crate taught by the ``turned`` teacher (the hand turned 180 deg on the block)."""
    from handloop.sim.study import teach_style
    from handloop.skills.rules import Skill

    return Skill.from_dict(teach_style(TASK, "turned", SEED)["segmented"])


@pytest.mark.slow
def test_the_reachability_class_accepts_a_placement_reachable_at_a_symmetric_grasp_yaw(turned_skill, monkeypatch):
    from handloop.executive.motion.planner import TrajectoryPlanner
    from handloop.executive.planning import CLEARANCE
    from handloop.sim import placements
    from handloop.sim.placements import draw, grasp_turns, reachable, scene_of

    planner = TrajectoryPlanner(clearance=CLEARANCE)
    p = draw(TASK, SEED, 0)  # the taught grasp yaw puts joint 7 at its limit at the sink's entry
    assert [None if t is None else round(np.degrees(t.turn)) for t in grasp_turns(turned_skill, scene_of(TASK, p))] == [
        None, 90, -90, 180]
    assert reachable(TASK, p, turned_skill, planner).ok
    monkeypatch.setattr(placements, "grasp_turns", lambda skill, scene: [None])  # as taught only
    reach = reachable(TASK, p, turned_skill, planner)
    assert not reach.ok and "joint 7 at its limit" in reach.why, reach.why


@pytest.mark.slow
@pytest.mark.parametrize("method", ["segmented", "frameless"])
def test_a_task_refused_at_the_taught_grasp_yaw_runs_turned_and_sets_the_block_down(turned_skill, method):
    """The planner stands in for a wrist at its limit: it refuses approach with the hand at the taught
    yaw on the block. The whole-task check then picks a symmetric alternative, and physics judges the run."""
    from handloop.executive.motion.planner import PlanningError, TrajectoryPlanner
    from handloop.executive.motion.repair import JoinRepair
    from handloop.executive.planning import CLEARANCE, WorldStepPlanner
    from handloop.executive.segment import CartesianPath
    from handloop.sim.placements import draw, scene_of
    from handloop.sim.session import reproduce
    from handloop.sim.study import _provider

    scene = scene_of(TASK, draw(TASK, SEED, 1))

    class WristAtItsLimit(TrajectoryPlanner):
        taught: np.ndarray | None = None  # the approach's end as the method adapts it (the check asks that first)

        def plan(self, step, parts, q, scene, allowed):
            if step == "approach":
                end = [p for p in parts if isinstance(p, CartesianPath)][-1].T[-1]
                self.taught = end if self.taught is None else self.taught
                if np.dot(end[:2, 0], self.taught[:2, 0]) > np.cos(np.radians(30)):
                    raise PlanningError(step, "approach", "unreachable", "approach: unreachable: joint 7 at its limit")
            return super().plan(step, parts, q, scene, allowed)

    provider, ref = _provider(method, {"segmented": turned_skill.to_dict()})
    planner = WorldStepPlanner(WristAtItsLimit(clearance=CLEARANCE, repair=JoinRepair()))
    r = reproduce(TASK, scene, provider, ref, planner=planner)
    rules = r.feasibility["rules"]
    if method == "frameless":  # its frames do not turn, so it has no symmetric alternative: refused as taught
        assert r.tree_status == "NOT_STARTED" and "joint 7 at its limit" in r.reasons[0]
        return
    assert r.success, r.reasons
    assert rules[0]["step"] == "approach" and rules[0]["repair"].startswith("grasp yaw +90 deg")
    assert [x["step"] for x in rules if x["repair"].startswith("grasp yaw")] == ["approach"]
