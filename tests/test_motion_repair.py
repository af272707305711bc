"""Repair instead of refusal: a path's free-space part is replaced, its shape near containers kept."""

from __future__ import annotations

import numpy as np
import pytest

from handloop.executive import geometry as g
from handloop.executive.feasibility import check_task
from handloop.executive.motion.collision import PlanningScene
from handloop.executive.motion.repair import free_span, near_mask
from handloop.executive.planning import CLEARANCE, WorldStepPlanner
from handloop.executive.motion.planner import TrajectoryPlanner
from handloop.executive.rules import Roles
from handloop.executive.segment import CartesianPath
from handloop.sim.configurations import BLOCK, SINK, SOURCE, scene_for
from handloop.sim.session import reproduce
from handloop.skills.reproduce import LibraryProvider

from tests.taught import observed_world, taught_provider

TASK = "shelf_to_crate"
SKILL = "shelf_to_crate/shelf/crate/block_1"
STEPS = ["approach", "pickup", "move", "placedown", "leave", "safemove"]
# The shelf turned by 32 deg: move, taught for a square shelf, lifts the held block into the board's
# front edge as it sets off (refused as a collision before the repair).
TURNED = ((0.58, -0.263, 31.97), (0.603, 0.228, -2.528))


def _path(points: np.ndarray) -> np.ndarray:
    return np.array([g.transform(p=p) for p in points])


def test_the_kept_head_and_tail_are_where_the_tcp_is_near_a_container():
    scene = PlanningScene.from_scene(scene_for("crate_to_crate", 1))
    crate = scene.obstacle("source/floor").T[:3, 3]
    z = np.r_[np.linspace(0.03, 0.30, 10), np.linspace(0.30, 0.03, 10)]
    y = np.r_[np.zeros(10), np.linspace(0.0, 0.56, 10)]
    T = _path(np.c_[np.full(20, crate[0]), crate[1] + y, z])
    near = near_mask(T, scene)
    assert near[0] and near[-1] and not near[9]
    h, j = free_span(CartesianPath("p", np.arange(20.0), T), scene)
    assert 0 < h < 9 < j < 19  # from inside the source up out of it, then down into the sink
    assert not near[h + 1] and not near[j - 1] and near[j]


def test_a_path_near_containers_all_the_way_has_nothing_to_repair():
    scene = PlanningScene.from_scene(scene_for("crate_to_crate", 1))
    crate = scene.obstacle("source/floor").T[:3, 3]
    T = _path(np.c_[np.full(5, crate[0]), np.full(5, crate[1]), np.linspace(0.03, 0.06, 5)])
    assert free_span(CartesianPath("p", np.arange(5.0), T), scene) is None


@pytest.fixture(scope="module")
def provider(tmp_path_factory) -> LibraryProvider:
    return taught_provider(TASK, tmp_path_factory.mktemp("demo"))


@pytest.mark.slow
def test_a_move_into_the_turned_shelf_board_is_repaired_not_refused(provider):
    world = observed_world(scene_for(TASK, None, *TURNED))
    roles = Roles(SOURCE, SINK, BLOCK)
    plain = check_task(STEPS, world, provider, TrajectoryPlanner(clearance=CLEARANCE), roles, SKILL)
    assert not plain.ok and plain.failed.step == "move" and "source/board" in plain.failed.reason
    repaired = check_task(STEPS, world, provider, WorldStepPlanner().planner, roles, SKILL)
    assert repaired.ok, repaired.reason
    move = next(r for r in repaired.rules if r.step == "move")
    assert "joint-space join" in move.repair
    assert all(r.repair == "" for r in repaired.rules if r.step != "move")  # the rest plans as taught


@pytest.mark.slow
def test_the_repaired_move_succeeds_by_physics_and_the_report_says_what_changed(provider):
    r = reproduce(TASK, scene_for(TASK, None, *TURNED), provider, SKILL)
    assert r.success, r.reasons
    assert r.collisions == []
    assert "move: " in r.feasibility["rules"][2]["repair"]


# The shelf turned by 45 deg: approach, bent by the start offset the DMP spreads over the whole
# segment, still carries 8 cm of it where it enters the shelf, and its fingers pass the board at
# 2.7 mm; the demonstration itself kept 14 mm (refused before the repair kept the taught entry).
TURNED_45 = ((0.5393, -0.4206, 44.52), (0.4801, 0.338, 20.1))
# Turned by 47 deg with the sink beside it: no straight joint-space join lifts the held block out
# from under the board's edge to the sink; only a sampled one does (refused before it existed).
TURNED_47 = ((0.5898, 0.0409, 46.92), (0.5515, 0.4207, 48.24))


def _check(provider, placement, planner):
    world = observed_world(scene_for(TASK, None, *placement))
    return check_task(STEPS, world, provider, planner, Roles(SOURCE, SINK, BLOCK), SKILL)


@pytest.mark.slow
def test_an_approach_into_a_turned_shelf_keeps_the_taught_entry_not_the_bent_one(provider):
    plain = _check(provider, TURNED_45, TrajectoryPlanner(clearance=CLEARANCE))
    assert not plain.ok and plain.failed.step == "approach" and "source/board" in plain.failed.reason
    repaired = _check(provider, TURNED_45, WorldStepPlanner().planner)
    assert repaired.ok, repaired.reason
    approach = next(r for r in repaired.rules if r.step == "approach")
    assert "as taught from the entry on" in approach.repair


@pytest.mark.slow
def test_a_held_block_under_a_turned_shelf_board_gets_a_sampled_join(provider):
    repaired = _check(provider, TURNED_47, WorldStepPlanner().planner)
    assert repaired.ok, repaired.reason
    move = next(r for r in repaired.rules if r.step == "move")
    assert "sampled joint-space join (RRTConnect)" in move.repair
    again = _check(provider, TURNED_47, WorldStepPlanner().planner)
    assert [r.repair for r in again.rules] == [r.repair for r in repaired.rules]  # seeded: the same plan every time


def test_the_taught_path_must_match_the_adapted_one():
    T = np.repeat(np.eye(4)[None], 3, axis=0)
    with pytest.raises(ValueError, match="taught path"):
        CartesianPath("approach", np.arange(3.0), T, T[:2])


def test_without_ompl_the_sampled_join_is_skipped_with_a_warning(monkeypatch):
    import builtins

    from handloop.executive.motion.sampling import JointSampler

    real = builtins.__import__

    def no_ompl(name, *args, **kwargs):
        if name.startswith("ompl"):
            raise ImportError("no ompl here")
        return real(name, *args, **kwargs)

    planner = TrajectoryPlanner(clearance=CLEARANCE)
    sampler = JointSampler(planner.collision, planner.ik.lo, planner.ik.hi)
    monkeypatch.setattr(builtins, "__import__", no_ompl)
    monkeypatch.setattr("handloop.executive.motion.sampling._warned", [])
    with pytest.warns(UserWarning, match="ompl is not installed"):
        assert sampler.path(planner.ik.home, planner.ik.home, None, None) is None


@pytest.mark.parametrize("end", ["goal out of range", "goal in collision"])
def test_a_join_to_an_end_no_path_can_reach_gives_up_instead_of_waiting_for_ever(end):
    # OMPL waits for a valid goal while asking only its stop condition; counting checks alone,
    # a study's worker waited there for good (seen in an n = 200 study).
    import threading

    from handloop.executive.motion.allowed import AllowedContacts
    from handloop.executive.motion.kinematics import ArmKinematics
    from handloop.executive.motion.sampling import JointSampler
    from handloop.executive.scene import BoxPart

    planner = TrajectoryPlanner(clearance=CLEARANCE)
    sampler = JointSampler(planner.collision, planner.ik.lo, planner.ik.hi)
    q_a = planner.ik.home.copy()
    q_b = q_a.copy()
    obstacles = []
    if end == "goal out of range":
        q_b[3] = planner.ik.hi[3] + 0.2
    else:  # a box around the hand where the goal puts it
        T = np.eye(4)
        T[:3, 3] = ArmKinematics().fk(q_b)[:3, 3]
        obstacles = [BoxPart("wall", (0.05, 0.05, 0.05), T, "wall")]
        q_a[0] += 1.0  # start away from it
    got: list = []
    worker = threading.Thread(target=lambda: got.append(sampler.path(q_a, q_b, PlanningScene(obstacles), AllowedContacts())),
                              daemon=True)
    worker.start()
    worker.join(120.0)  # a bound on a hang, not a speed figure (it returns in well under a second)
    assert not worker.is_alive() and got == [None]


def test_a_join_from_a_start_a_hair_beyond_a_planning_limit_is_searched():
    # The arm tracks a plan ending on joint 7's planning limit to within a micro-radian either
    # side; OMPL refused such a start outright, and with it the repair of the next rule (a
    # box_to_box move at seed 2026, placement 398, stopped half-way).
    from handloop.executive.motion.allowed import AllowedContacts
    from handloop.executive.motion.sampling import JointSampler

    planner = TrajectoryPlanner(clearance=CLEARANCE)
    sampler = JointSampler(planner.collision, planner.ik.lo, planner.ik.hi)
    q_a = planner.ik.home.copy()
    q_a[6] = planner.ik.hi[6] + 8e-7
    q_b = planner.ik.home.copy()
    q_b[0] += 0.5
    path = sampler.path(q_a, q_b, PlanningScene([]), AllowedContacts())
    assert path is not None and np.allclose(path[0], q_a) and np.allclose(path[-1], q_b)
    lo, hi = sampler.bounds(q_a, q_b)
    assert hi[6] == q_a[6] and np.all(hi <= planner.ik.panda.q_max)
    q_a[3] = planner.ik.panda.q_max[3] + 0.1  # beyond the arm's own limit: never sampled into
    assert sampler.bounds(q_a, q_b)[1][3] == planner.ik.panda.q_max[3]
