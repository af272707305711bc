"""The physical world around the robot: blocks at rest, lids on hinges, observations, the judge."""

import mujoco
import numpy as np
import pytest

from handloop.executive.container_kinds import container_kind
from handloop.executive.scene import BlockSpec
from handloop.sim import configurations as cfg
from handloop.sim.builder import LID_OPEN_MAX, lid_body
from handloop.sim.judge import Collision, allowed, collisions, judge, _Parts
from handloop.sim.observe import observe
from handloop.sim.robot import ContactEvent, SimClock, SimRobot


def test_block_rests_stable_in_a_crate():
    sim = SimRobot.from_scene(cfg.scene_for("crate_to_crate"))
    p0 = observe(sim).blocks[cfg.BLOCK][:3, 3].copy()
    SimClock(sim).sleep_until(2.0)
    obs = observe(sim)
    assert np.linalg.norm(obs.blocks[cfg.BLOCK][:3, 3] - p0) < 5e-4
    assert obs.block_speeds[cfg.BLOCK][0] < 1e-3
    floor = [c for c in obs.contacts if c.a == cfg.BLOCK]
    assert [c.b for c in floor] == ["source/floor"]
    assert floor[0].force == pytest.approx(0.1 * 9.81, rel=0.05)  # the block's weight


def test_block_rests_stable_on_the_raised_shelf_floor():
    sim = SimRobot.from_scene(cfg.scene_for("shelf_to_crate"))
    p0 = observe(sim).blocks[cfg.BLOCK][:3, 3].copy()
    sim.step(1000)
    p1 = observe(sim).blocks[cfg.BLOCK][:3, 3]
    assert np.linalg.norm(p1 - p0) < 5e-4
    assert p1[2] == pytest.approx(container_kind("shelf").elevation + 0.008 + 0.02, abs=1e-3)


def _push_handle(sim: SimRobot, cid: str, force: float, until) -> None:
    """Push the lid's handle along the lid's normal (N, + opens) until ``until(angle)`` holds."""
    body = sim.model.body(lid_body(cid)).id
    handle = sim.model.geom(f"{cid}/handle").id
    start = sim.time
    while not until(observe(sim).lid_angles[cid]):
        assert sim.time - start < 3.0, f"lid of {cid} did not move as pushed"
        mujoco.mj_kinematics(sim.model, sim.data)
        normal = sim.data.xmat[body].reshape(3, 3)[:, 2]
        sim.data.qfrc_applied[:] = 0.0
        mujoco.mj_applyFT(sim.model, sim.data, force * normal, np.zeros(3), sim.data.geom_xpos[handle], body, sim.data.qfrc_applied)
        sim.step()
    sim.data.qfrc_applied[:] = 0.0


def test_lid_opens_when_lifted_at_its_handle_and_rests_open_past_vertical():
    sim = SimRobot.from_scene(cfg.scene_for("box_to_box"))
    assert observe(sim).lid_angles[cfg.SOURCE] == pytest.approx(0.0, abs=0.01)
    # Lifted to just past vertical and let go, the lid falls onto its stop and stays open.
    _push_handle(sim, cfg.SOURCE, 2.5, lambda a: a > np.pi / 2 + 0.08)
    sim.step(2000)
    obs = observe(sim)
    assert obs.lid_angles[cfg.SOURCE] == pytest.approx(LID_OPEN_MAX, abs=0.02)
    assert obs.lid_angles[cfg.SINK] == pytest.approx(0.0, abs=0.01)
    # Pushed back over vertical it falls shut onto the walls.
    _push_handle(sim, cfg.SOURCE, -2.5, lambda a: a < np.pi / 2 - 0.08)
    sim.step(2000)
    assert abs(observe(sim).lid_angles[cfg.SOURCE]) < np.radians(1)
    # Lifted a little and let go, it closes again by its weight.
    _push_handle(sim, cfg.SOURCE, 2.5, lambda a: a > 0.5)
    sim.step(1500)
    assert abs(observe(sim).lid_angles[cfg.SOURCE]) < np.radians(1)


def test_observation_reports_the_world_from_the_sim():
    sim = SimRobot.from_scene(cfg.scene_for("box_to_box", 5))
    obs = observe(sim)
    scene = sim.scene
    for c in scene.containers:
        assert np.allclose(obs.containers[c.id], c.T_world, atol=1e-9)
    assert set(obs.lid_angles) == {cfg.SOURCE, cfg.SINK}
    assert obs.q.shape == (7,) and obs.dq.shape == (7,)
    assert obs.gripper_width == pytest.approx(0.08, abs=1e-3)
    assert np.allclose(obs.T_world_tcp, sim.tcp_pose())
    expect = scene.container(cfg.SOURCE).T_world @ scene.block(cfg.BLOCK).T_container(scene.container(cfg.SOURCE))
    assert np.linalg.norm(obs.blocks[cfg.BLOCK][:3, 3] - expect[:3, 3]) < 1e-3
    assert obs.finger_contacts == {} and not obs.holds(cfg.BLOCK)


def _sim_with_block_in(container: str, task: str = "crate_to_crate") -> SimRobot:
    scene = cfg.scene_for(task)
    scene.blocks = [BlockSpec(cfg.BLOCK, inside=container)]
    return SimRobot.from_scene(scene, settle=0.3)


def test_judge_succeeds_for_a_block_at_rest_in_the_sink_and_nothing_touched():
    sim = _sim_with_block_in(cfg.SINK)
    verdict = judge(sim, "crate_to_crate", sim.scene)
    assert verdict.success, verdict.reasons
    assert verdict.collisions == []
    sink = sim.scene.container(cfg.SINK)
    assert sink.contains_point(sink.T_world, verdict.block_pose[:3, 3])


def test_judge_fails_a_block_left_in_the_source():
    sim = _sim_with_block_in(cfg.SOURCE)
    verdict = judge(sim, "crate_to_crate", sim.scene)
    assert not verdict.success
    assert len(verdict.reasons) == 1 and "not inside sink" in verdict.reasons[0]


def test_judge_fails_an_open_lid_where_the_task_closes_it():
    sim = _sim_with_block_in(cfg.SINK, "box_to_box")
    sim.data.qpos[sim.index.lids[cfg.SOURCE][0]] = LID_OPEN_MAX
    sim.step(500)
    verdict = judge(sim, "box_to_box", sim.scene)
    assert not verdict.success
    assert any("lid of source is open" in r for r in verdict.reasons)
    assert judge(sim, "crate_to_crate", sim.scene).success  # that task has no lids to close


def test_contacts_are_judged_by_the_step_they_happened_in():
    scene = cfg.scene_for("box_to_box")
    parts = _Parts(scene)
    assert allowed("panda_leftfinger", cfg.BLOCK, "move", parts)
    assert not allowed("panda_hand", cfg.BLOCK, "pickup", parts)
    assert allowed(cfg.BLOCK, "source/floor", "pickup", parts)
    assert allowed(cfg.BLOCK, "source/floor", None, parts)
    assert not allowed(cfg.BLOCK, "source/wall_left", "move", parts)
    assert allowed(cfg.BLOCK, "sink/floor", "placedown", parts)
    assert not allowed(cfg.BLOCK, "table", None, parts)
    assert allowed("panda_rightfinger", "source/handle", "pre_source", parts)
    assert allowed("panda_rightfinger", "sink/lid", "post_sink", parts)
    assert not allowed("panda_rightfinger", "sink/lid", "pre_source", parts)
    assert not allowed("panda_link7", "source/lid", "pre_source", parts)
    assert not allowed("panda_hand", "sink/wall_back", "placedown", parts)

    log = [
        ContactEvent(cfg.BLOCK, "source/floor", 1.0, 0.0, 2.0),
        ContactEvent("panda_leftfinger", cfg.BLOCK, 20.0, 1.5, 3.0),
        ContactEvent(cfg.BLOCK, "source/wall_left", 3.0, 2.4, 2.5),  # scraped a wall while moving
        ContactEvent("panda_rightfinger", "sink/handle", 8.0, 0.2, 0.3),  # opening the sink: fine
        ContactEvent("panda_hand", "sink/lid", 8.0, 0.6, 0.7),  # the hand is no finger: a collision
        ContactEvent("panda_link6", "sink/wall_back", 8.0, 3.6, 3.7),
    ]
    intervals = [(0.0, 1.0, "pre_sink"), (1.0, 2.0, "pickup"), (2.0, 3.2, "move"), (3.2, 4.0, "placedown")]
    found = collisions(log, scene, intervals)
    assert [(c.a, c.b, c.step) for c in found] == [
        (cfg.BLOCK, "source/wall_left", "move"),
        ("panda_hand", "sink/lid", "pre_sink"),
        ("panda_link6", "sink/wall_back", "placedown"),
    ]
    # A callable gives the same attribution.
    step_at = lambda t: next((s for a, b, s in intervals if a <= t < b), None)  # noqa: E731
    assert {(c.a, c.b, c.step) for c in collisions(log, scene, step_at)} == {(c.a, c.b, c.step) for c in found}
    assert isinstance(found[0], Collision)


def test_observation_converts_to_the_executives_observation():
    sim = SimRobot.from_scene(cfg.scene_for("crate_to_crate"))
    obs = observe(sim)
    w = obs.to_world()
    assert w.finger_contacts == {cfg.BLOCK: 0}
    assert np.allclose(w.blocks[cfg.BLOCK], obs.blocks[cfg.BLOCK]) and w.gripper_width == obs.gripper_width
    assert set(w.containers) == {cfg.SOURCE, cfg.SINK}
