"""The Observe node takes container poses from a locator and refuses untrusted ones."""

from dataclasses import dataclass

import numpy as np
from py_trees.common import Status

from handloop.executive import causes
from handloop.executive.observe import Observe
from handloop.executive.planning import planning_scene
from handloop.executive.steps import STEP_CLASSES
from tests.cell import Cell


@dataclass
class Estimate:
    id: str
    status: str
    pose: tuple | None
    reason: str = ""


class Locator:
    def __init__(self, estimates):
        self.estimates = estimates

    def locate(self):
        return self.estimates


def test_located_poses_enter_the_world_state():
    cell = Cell()
    cell.ctx.services["perception"] = Locator([Estimate("crate_a", "located", (0.52, -0.2, np.radians(30))),
                                                Estimate("crate_b", "located", (0.5, 0.25, 0.0))])
    node = Observe(cell.args("observe", source="crate_a", sink="crate_b"))
    node.tick_once()
    assert node.status == Status.SUCCESS
    T = cell.world.containers["crate_a"].T_world
    assert np.allclose(T[:2, 3], [0.52, -0.2]) and np.isclose(np.arctan2(T[1, 0], T[0, 0]), np.radians(30))
    assert "crate_a at (0.520, -0.200, 30.0 deg)" in node.feedback_message


def test_the_located_pose_is_the_one_pose_everything_reads():
    """Located once, read everywhere: planning scene, inside tests and step frames follow the world
    state; the scene's frozen spec keeps its laid-out pose."""
    cell = Cell()
    laid_out = cell.world.scene.container("crate_a").pose
    cell.ctx.services["perception"] = Locator([Estimate("crate_a", "located", (0.40, -0.10, np.radians(90))),
                                                Estimate("crate_b", "located", (0.5, 0.25, 0.0))])
    Observe(cell.args("observe", source="crate_a", sink="crate_b")).tick_once()
    assert cell.world.scene.container("crate_a").pose == laid_out
    floor = planning_scene(cell.world).obstacle("crate_a/floor")
    assert np.allclose(floor.T[:2, 3], [0.40, -0.10]) and np.isclose(floor.T[1, 0], 1.0)
    # The block was standing in the crate at its laid-out pose: it is outside the moved crate.
    assert "block_1" not in cell.world.containers["crate_a"].contents


def test_a_rejected_container_blocks_the_task_from_starting():
    cell = Cell()
    cell.ctx.services["perception"] = Locator([Estimate("crate_a", "rejected", None, "pose 4 cm above the table plane"),
                                                Estimate("crate_b", "located", (0.5, 0.25, 0.0))])
    node = Observe(cell.args("observe", source="crate_a", sink="crate_b"))
    node.tick_once()
    assert node.status == Status.FAILURE
    assert "crate_a rejected (pose 4 cm above the table plane)" in node.feedback_message
    approach = STEP_CLASSES["approach"](cell.args("approach", source="crate_a", object="block_1", skill="s"))
    cell.ctx.refresh()
    approach.tick_once()
    assert approach.status == Status.FAILURE
    assert "approach: located(crate_a) does not hold: crate crate_a is not reliably located" in approach.feedback_message
    assert cell.robot.sent == []


def test_an_unseen_container_is_reported():
    cell = Cell()
    cell.ctx.services["perception"] = Locator([Estimate("crate_a", "located", (0.5, -0.25, 0.0))])
    node = Observe(cell.args("observe", source="crate_a", sink="crate_b"))
    node.tick_once()
    assert node.status == Status.FAILURE and "crate_b not seen" in node.feedback_message


def test_an_unseen_block_in_the_gripper_is_placed_at_the_grip():
    from handloop.executive.world import Observation
    from tests.cell import HOME

    cell = Cell()
    w = cell.world
    T_tcp = HOME.copy()
    # Grasp width matches the block, no block pose seen, no contact sensing: a real cell's view.
    w.update(Observation(1.0, cell.robot.q, 0.04, T_tcp))
    assert w.robot.holding == "block_1"
    assert np.allclose(w.blocks["block_1"].T_world, T_tcp)
    assert not w.blocks["block_1"].observed


@dataclass
class ObjectEstimate:
    id: str
    status: str
    T_world: np.ndarray | None
    reason: str = ""
    container: str | None = None
    level: int = 0


class ObjectLocator:
    def __init__(self, estimates):
        self.estimates = estimates
        self.asked = []

    def locate(self, containers):
        self.asked.append(sorted(containers))
        return self.estimates


def _containers_located():
    return Locator([Estimate("crate_a", "located", (0.5, -0.25, 0.0)), Estimate("crate_b", "located", (0.5, 0.25, 0.0))])


def test_located_objects_enter_the_world_state():
    cell = Cell()
    cell.ctx.services["perception"] = _containers_located()
    T = np.eye(4)
    T[:3, 3] = [0.52, -0.23, 0.028]
    objects = ObjectLocator([ObjectEstimate("block_1", "located", T)])
    cell.ctx.services["object_perception"] = objects
    node = Observe(cell.args("observe", source="crate_a", sink="crate_b"))
    node.tick_once()
    assert node.status == Status.SUCCESS and "1 objects located" in node.feedback_message
    assert objects.asked == [["crate_a", "crate_b"]]
    assert np.allclose(cell.world.blocks["block_1"].T_world, T)
    assert "block_1" in cell.world.containers["crate_a"].contents


def test_an_object_not_located_fails_the_observation_with_its_reason():
    cell = Cell()
    cell.ctx.services["perception"] = _containers_located()
    before = cell.world.blocks["block_1"].T_world.copy()
    cell.ctx.services["object_perception"] = ObjectLocator(
        [ObjectEstimate("block_1", "rejected", None, "its marker looks 4.4 % larger than printed at crate_a's floor")])
    node = Observe(cell.args("observe", source="crate_a", sink="crate_b"))
    node.tick_once()
    assert node.status == Status.FAILURE
    assert "block_1 rejected (its marker looks 4.4 % larger" in node.feedback_message
    assert np.allclose(cell.world.blocks["block_1"].T_world, before)
    assert cell.ctx.records[-1].cause == causes.PERCEPTION_REJECTED
