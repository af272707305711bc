"""The object loop with the camera in lidded boxes (``empty_box``), on real MuJoCo renders.

Right after PreSource the hand stands at the open lid, over the source box: the camera above sees
the arm, not the blocks. The arm's silhouette is known from the joints (the URDF's collision
meshes projected through the camera model), so a picture says what the arm covers; the tree
takes the arm out of the view before the loop's first picture; and with the arm out of the way
the picture of the open box locates every block within the stated error."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from py_trees.common import Status

from handloop.executive import geometry as g
from handloop.executive.motion.ik import PathIK
from handloop.executive.motion.kinematics import ArmKinematics
from handloop.executive.observe import Observe, ViewClear
from handloop.executive.perception.arm_view import arm_view, top_face
from handloop.executive.perception.camera import CameraModel
from handloop.executive.world import WorldState
from handloop.sim import panda
from handloop.sim.builder import ROBOT
from handloop.sim.configurations import SINK, SOURCE, objects_scene
from handloop.sim.object_session import camera_services, empty_source
from handloop.sim.observe import observe
from handloop.sim.robot import SimRobot
from handloop.sim.teacher import LID_OPEN_ANGLE
from handloop.skills.reproduce import LibraryProvider
from tests.cell import Cell
from tests.test_object_loop_sim import _taught
from tests.test_observe import ObjectEstimate as Seen, ObjectLocator as StandIn

pytestmark = pytest.mark.slow

POSITION_MM, YAW_DEG = 0.5, 0.2  # the stated error (docs/objects.md, "Blocks from the camera")
SKILL = "box_to_box/box/box/block_1"


def _over(scene, container: str, height: float = 0.25) -> np.ndarray:
    """Joints with the hand pointing down ``height`` m above ``container``'s centre."""
    ik = PathIK(ArmKinematics())
    T = ik.panda.fk(panda.HOME)
    T[:3, 3] = scene.container(container).T_world[:3, 3] + [0.0, 0.0, height]
    return ik.solve_pose(T)


def _pose(sim: SimRobot, q: np.ndarray, lids: float) -> None:
    """The arm still at ``q``, both lids at ``lids`` rad (the blocks where the scene laid them out)."""
    sim.reset(q)
    for qadr, _ in sim.index.lids.values():
        sim.data.qpos[qadr] = lids
    mujoco.mj_forward(sim.model, sim.data)


class BoxCell:
    """A camera cell of ``empty_box``: the sim's renders, its joints and lids sensed, poses only from pictures."""

    def __init__(self, config: int, n: int = 3, seed: int = 0) -> None:
        self.scene = objects_scene(config, n, seed, "empty_box")
        self.sim = SimRobot.from_scene(self.scene)
        services, self.errors = camera_services(self.scene, self.sim, seed=config)
        self.cell = Cell()
        self.cell.ctx.world = WorldState(self.scene, panda.HOME)
        self.cell.ctx.services = services
        for c in self.cell.ctx.world.containers.values():
            c.located = False  # only a picture locates them

    @property
    def world(self) -> WorldState:
        return self.cell.ctx.world

    def sense(self) -> None:
        obs = observe(self.sim).to_world()
        obs.containers, obs.blocks = {}, {}
        self.world.update(obs)

    def tick(self, node_class):
        self.sense()
        node = node_class(self.cell.args(node_class.__name__, source=SOURCE, sink=SINK))
        node.tick_once()
        return node

    def first_picture(self) -> None:
        """As the tree begins: lids closed, arm at home; the boxes are located, the blocks hidden under the lids."""
        _pose(self.sim, panda.HOME, 0.0)
        node = self.tick(Observe)
        assert node.status == Status.SUCCESS, node.feedback_message
        assert "block_1 hidden under the lid of source" in node.feedback_message


@pytest.mark.parametrize("config", [1, 6])
def test_with_the_arm_out_of_view_the_open_box_shows_every_block_within_the_stated_error(config):
    box = BoxCell(config)
    box.first_picture()
    _pose(box.sim, panda.HOME, LID_OPEN_ANGLE)
    clear = box.tick(ViewClear)
    assert clear.status == Status.SUCCESS, clear.feedback_message
    node = box.tick(Observe)
    assert node.status == Status.SUCCESS, node.feedback_message
    assert "3 objects located" in node.feedback_message and "source kept where the last picture located it" in node.feedback_message
    truth = observe(box.sim).blocks
    for b in box.scene.blocks:
        x, y, yaw = g.planar_of(box.world.blocks[b.id].T_world)
        tx, ty, tyaw = g.planar_of(truth[b.id])
        assert 1000 * np.hypot(x - tx, y - ty) < POSITION_MM, b.id
        assert abs(np.degrees(np.arctan2(np.sin(yaw - tyaw), np.cos(yaw - tyaw)))) < YAW_DEG, b.id
        assert b.id in box.world.containers[SOURCE].contents


def test_the_arm_over_the_open_box_is_seen_in_the_picture_and_named_as_what_hides_the_blocks():
    box = BoxCell(1)
    box.first_picture()
    q = _over(box.scene, SOURCE)
    _pose(box.sim, q, LID_OPEN_ANGLE)
    # The silhouette from the joints is where the render draws the arm: every robot pixel inside it.
    camera = CameraModel.from_spec(box.scene.camera)
    sil = arm_view().silhouette(camera, q, observe(box.sim).gripper_width)
    robot = _robot_pixels(box.sim, camera)
    assert robot.sum() > 20000
    assert np.count_nonzero(robot & ~sil.mask.astype(bool)) == 0
    assert np.count_nonzero(robot) / np.count_nonzero(sil.mask) > 0.85  # and not much more (the 3 px margin)
    clear = box.tick(ViewClear)
    assert clear.status == Status.FAILURE
    assert clear.feedback_message.startswith("view clear does not hold: the arm (")
    assert "of source's inside in the camera's picture" in clear.feedback_message and "sink" not in clear.feedback_message
    before = {b: box.world.blocks[b].T_world.copy() for b in box.world.blocks}
    truth = observe(box.sim).blocks
    hidden = [b.id for b in box.scene.blocks if sil.cover(top_face(b.size, truth[b.id]))]
    assert len(hidden) == 2  # the hand over the box's middle; the third block stands clear of it
    node = box.tick(Observe)
    assert node.status == Status.FAILURE  # never guessed: not seen, and the reason says what hides them
    for b in box.scene.blocks:
        reported = f"{b.id} not seen (its marker" in node.feedback_message
        assert reported == (b.id in hidden), (b.id, node.feedback_message)
    assert node.feedback_message.count("covers all of where it was last known in the picture") == len(hidden)
    assert all(np.array_equal(box.world.blocks[b].T_world, T) for b, T in before.items() if b in hidden)


def test_a_block_reported_located_where_the_arm_covers_its_marker_is_not_trusted():
    box = BoxCell(1)
    box.first_picture()
    _pose(box.sim, _over(box.scene, SOURCE), LID_OPEN_ANGLE)
    truth = observe(box.sim).blocks
    # A detector that answers "located" for every block: the arm stands over all of them.
    box.cell.ctx.services["object_perception"] = StandIn([Seen(b, "located", T, container=SOURCE) for b, T in truth.items()])
    node = box.tick(Observe)
    assert node.status == Status.FAILURE
    assert "block_1 rejected (the arm (" in node.feedback_message and "of its marker in the picture)" in node.feedback_message
    # With the arm at home the same answers are trusted.
    _pose(box.sim, panda.HOME, LID_OPEN_ANGLE)
    node = box.tick(Observe)
    assert node.status == Status.SUCCESS, node.feedback_message


def _robot_pixels(sim: SimRobot, camera: CameraModel) -> np.ndarray:
    """Where a segmentation render of the scene camera shows a robot geom."""
    r = mujoco.Renderer(sim.model, height=camera.height, width=camera.width)
    try:
        r.enable_segmentation_rendering()
        r.update_scene(sim.data, camera="scene_camera")
        seg = r.render()
    finally:
        r.close()
    ids, types = seg[..., 0], seg[..., 1]
    kinds = np.array(sim.index.geom_kind_list)
    return (types == int(mujoco.mjtObj.mjOBJ_GEOM)) & (ids >= 0) & (kinds[np.clip(ids, 0, None)] == ROBOT)


@pytest.fixture(scope="module")
def box_skill(tmp_path_factory):
    return _taught("box_to_box", tmp_path_factory.mktemp("box"))


def test_the_loop_with_the_camera_takes_the_arm_out_of_view_after_opening_and_empties_the_box(box_skill):
    skill, taught = box_skill
    scene = objects_scene(1, 2, seed=0, task="empty_box")
    r = empty_source(scene, LibraryProvider(skills=[skill]), SKILL, taught, task="empty_box", config=1, perception="camera")
    assert r.success, (r.reasons, r.objects)
    names = [s["name"] for s in r.steps]
    first = names.index("approach")
    assert names[names.index("pre_source") + 1:first] == ["safemove"]  # out of the camera's view, then the picture
    assert r.camera["observations"] >= 4 and r.camera["position_mm"][1] < POSITION_MM and r.camera["yaw_deg"][1] < YAW_DEG
    # With ground truth there is no picture to clear: the first approach starts where PreSource ended.
    g_r = empty_source(scene, LibraryProvider(skills=[skill]), SKILL, taught, task="empty_box", config=1)
    g_names = [s["name"] for s in g_r.steps]
    assert g_r.success and g_names[g_names.index("pre_source") + 1] == "approach"
