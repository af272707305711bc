"""What the world believes about blocks only a camera sees: the hand's own state says what it
holds; a block that slips out unseen is lost (in no container, no obstacle) until a picture finds
it; Observe keeps a block hidden under one stacked on it or under a closed lid, rejects a block
seen stacked on nothing, says why it cannot see into a shelf, and reports a lost block it does
not find instead of failing on it."""

import numpy as np
from py_trees.common import Status

from handloop.executive import geometry as g
from handloop.executive.object_loop import lies
from handloop.executive.observe import Observe
from handloop.executive.planning import planning_scene
from handloop.executive.scene import BlockSpec, ContainerSpec, Scene
from handloop.executive.world import Observation, WorldState
from tests.cell import HOME, Cell, q_of
from tests.test_observe import ObjectEstimate as Seen, ObjectLocator as Camera, _containers_located

SOURCE, SINK = "crate_a", "crate_b"


def _world(kind: str = "crate") -> WorldState:
    source = ContainerSpec(SOURCE, kind, (0.5, -0.25, 0.0), capacity=4)
    sink = ContainerSpec(SINK, "crate", (0.5, 0.25, 0.0), capacity=4)
    blocks = [BlockSpec("block_1", inside=SOURCE, offset=(-0.05, 0.0, 0.0)), BlockSpec("block_2", inside=SOURCE, offset=(0.05, 0.0, 0.0))]
    return WorldState(Scene([source, sink], blocks), q_of(HOME))


def _seen_by_camera(world: WorldState, t: float, width: float, T_tcp: np.ndarray, touching: str | None) -> None:
    """One tick as a camera cell sees it: no block poses, the fingers' contacts sensed."""
    world.update(Observation(t, q_of(HOME), width, T_tcp, finger_contacts={b: 2 * (b == touching) for b in world.blocks}))


def _at(world: WorldState, bid: str, dz: float = 0.0) -> np.ndarray:
    return world.blocks[bid].T_world @ g.transform(p=[0.0, 0.0, dz])


def test_a_block_that_slips_out_unseen_is_lost_not_held():
    world = _world()
    grip = _at(world, "block_1")
    _seen_by_camera(world, 0.0, 0.04, grip, "block_1")
    assert world.robot.holding == "block_1"
    over_sink = world.containers[SINK].T_world @ g.transform(p=[0.0, 0.0, 0.2])
    _seen_by_camera(world, 1.0, 0.04, over_sink, "block_1")
    assert np.allclose(world.blocks["block_1"].T_world, over_sink)  # carried with the grip
    _seen_by_camera(world, 1.01, 0.0399, over_sink, None)  # the fingers lost it; not yet closed past it
    assert world.robot.holding is None and not world.blocks["block_1"].lost
    _seen_by_camera(world, 1.05, 0.001, over_sink, None)  # they closed on nothing: it slipped out
    b = world.blocks["block_1"]
    assert b.lost and lies(world, "block_1") == "unknown"
    assert all("block_1" not in c.contents for c in world.containers.values())  # over the sink, but not known there
    check = world.holding("block_1")
    assert not check and "left the hand without being let go, and where it lies is not known" in check.detail
    assert [o.name for o in planning_scene(world).blocks()] == ["block_2"]  # not where it was laid out either
    # A picture finds it on the table: no longer lost, where the picture saw it.
    on_table = g.planar(0.7, 0.0, 0.3, z=0.02)
    world.locate_block("block_1", on_table)
    world.update_derived()
    assert not world.blocks["block_1"].lost and lies(world, "block_1") == "table"


def test_a_block_let_go_by_opening_fingers_stays_where_the_grip_was():
    world = _world()
    _seen_by_camera(world, 0.0, 0.04, _at(world, "block_1"), "block_1")
    place = world.containers[SINK].T_world @ g.transform(p=[0.0, 0.0, 0.03])
    _seen_by_camera(world, 1.0, 0.04, place, "block_1")
    _seen_by_camera(world, 1.01, 0.041, place, None)  # opening: the fingers leave it at once
    _seen_by_camera(world, 1.1, 0.08, place, None)
    assert not world.blocks["block_1"].lost and "block_1" in world.containers[SINK].contents


def test_without_contact_sensing_a_lost_block_is_not_taken_for_held_by_the_width():
    world = _world()
    grip = _at(world, "block_1")
    world.update(Observation(0.0, q_of(HOME), 0.04, grip))
    assert world.robot.holding == "block_1"
    world.update(Observation(1.0, q_of(HOME), 0.0, grip))  # closed past it
    assert world.blocks["block_1"].lost and world.robot.holding is None
    world.update(Observation(2.0, q_of(HOME), 0.04, grip))
    assert world.robot.holding != "block_1"


def _observe(world: WorldState, estimates) -> Observe:
    cell = Cell()
    cell.ctx.world = world
    cell.ctx.services["perception"] = _containers_located()
    cell.ctx.services["object_perception"] = Camera(estimates)
    node = Observe(cell.args("observe", source=SOURCE, sink=SINK))
    node.tick_once()
    return node


def test_a_lost_block_not_found_is_reported_and_the_observation_goes_on():
    world = _world()
    world.blocks["block_1"].lost = True
    T2 = _at(world, "block_2")
    node = _observe(world, [Seen("block_1", "not_seen", None, "its marker 40 is not seen in crate_a, crate_b or on the table"),
                            Seen("block_2", "located", T2, container=SOURCE)])
    assert node.status == Status.SUCCESS
    assert "block_1 lost (it slipped out of the hand, and its marker 40 is not seen" in node.feedback_message
    assert world.blocks["block_1"].lost and "block_2" in world.containers[SOURCE].contents


def test_a_block_not_lost_and_not_seen_still_fails_the_observation():
    world = _world()
    node = _observe(world, [Seen("block_1", "not_seen", None, "its marker 40 is not seen"),
                            Seen("block_2", "located", _at(world, "block_2"), container=SOURCE)])
    assert node.status == Status.FAILURE and "block_1 not seen (its marker 40 is not seen)" in node.feedback_message


def test_a_block_hidden_under_one_stacked_on_it_keeps_its_pose():
    world = _world()
    below = _at(world, "block_1")
    node = _observe(world, [Seen("block_1", "not_seen", None, "its marker 40 is not seen"),
                            Seen("block_2", "located", below @ g.transform(p=[0.003, 0.0, 0.04]), container=SOURCE, level=1)])
    assert node.status == Status.SUCCESS and "block_1 hidden under block_2" in node.feedback_message
    assert np.allclose(world.blocks["block_1"].T_world, below)
    assert world.containers[SOURCE].contents == {"block_1", "block_2"}


def test_a_block_seen_stacked_on_nothing_is_rejected():
    world = _world()
    beside = _at(world, "block_1") @ g.transform(p=[0.0, 0.08, 0.04])  # one block high, over the empty floor
    node = _observe(world, [Seen("block_1", "located", _at(world, "block_1"), container=SOURCE),
                            Seen("block_2", "located", beside, container=SOURCE, level=1)])
    assert node.status == Status.FAILURE
    assert "block_2 rejected (seen 1 block high in crate_a, but no block is known under it" in node.feedback_message


def test_a_block_under_a_closed_lid_keeps_its_pose_and_one_in_a_shelf_is_not_seen_with_the_reason():
    box = _world("box")
    node = _observe(box, [Seen("block_1", "not_seen", None, "its marker 40 is not seen"),
                          Seen("block_2", "not_seen", None, "its marker 41 is not seen")])
    assert node.status == Status.SUCCESS and "block_1 hidden under the lid of crate_a" in node.feedback_message
    box.containers[SOURCE].lid_angle = np.radians(90)  # open: now it would be seen
    node = _observe(box, [Seen("block_1", "not_seen", None, "its marker 40 is not seen"),
                          Seen("block_2", "located", _at(box, "block_2"), container=SOURCE)])
    assert node.status == Status.FAILURE and "block_1 not seen (its marker 40 is not seen)" in node.feedback_message
    shelf = _world("shelf")
    node = _observe(shelf, [Seen("block_1", "not_seen", None, "its marker 40 is not seen"),
                            Seen("block_2", "not_seen", None, "its marker 41 is not seen")])
    assert node.status == Status.FAILURE
    assert "block_1 not seen (its marker 40 is not seen); the camera above does not see into crate_a: its board covers it" \
        in node.feedback_message


def test_an_open_box_not_seen_keeps_the_pose_the_picture_before_its_opening_gave_it():
    from tests.test_observe import Estimate, Locator

    box = _world("box")
    before = box.containers[SOURCE].T_world.copy()
    box.containers[SOURCE].lid_angle = box.containers[SINK].lid_angle = np.radians(103)
    cell = Cell()
    cell.ctx.world = box
    cell.ctx.services["perception"] = Locator([Estimate(SOURCE, "not_seen", None, "none of its markers (0, 1) seen"),
                                               Estimate(SINK, "located", (0.5, 0.25, 0.0))])
    node = Observe(cell.args("observe", source=SOURCE, sink=SINK))
    node.tick_once()
    assert node.status == Status.SUCCESS and box.containers[SOURCE].located
    assert "crate_a kept where the last picture located it (not seen with its lid open" in node.feedback_message
    assert np.allclose(box.containers[SOURCE].T_world, before)
    box.containers[SOURCE].lid_angle = 0.0  # closed: not seen is not seen
    node = Observe(cell.args("observe", source=SOURCE, sink=SINK))
    node.tick_once()
    assert node.status == Status.FAILURE and "crate_a not seen" in node.feedback_message
