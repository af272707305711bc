"""Blocks out of a shelf compartment: anywhere in the row the scene generator puts them, they come
out when the taught one did (docs/objects.md, "Out of a shelf").

The taught pickup of shelf_to_crate (scripted teacher, seed 1: the seed whose empty_shelf moved
10 of 24 blocks) is mapped to blocks deeper, nearer the front and turned in the row; the way out
must keep the planner's 3 mm from the lip and the board, and NextObject must not choose a block
whose pickup cannot plan.
"""

from __future__ import annotations

import numpy as np
import pytest

from handloop.executive import geometry as g
from handloop.executive.context import Context
from handloop.executive.object_frames import OBJECTS, Assignment, grasp_yaws, pick_frame, step_frames
from handloop.executive.object_loop import LoopSegments, NextObject, ObjectLoop
from handloop.executive.place_check import PlaceCheck
from handloop.executive.planning import WorldStepPlanner
from handloop.executive.registry import NodeArgs
from handloop.executive.robot_model import PANDA
from handloop.executive.rules import Roles
from handloop.executive.scene import BlockSpec, Scene
from handloop.executive.world import WorldState
from handloop.sim.configurations import SCENE_SLACK, SINK, SOURCE, WALL_GAP, objects_scene
from handloop.sim.observe import observe
from handloop.sim.robot import SimClock, SimRobot
from handloop.sim.teacher import teach
from handloop.skills.learn import learn_file
from handloop.skills.reproduce import LibraryProvider
from handloop.skills.taught_object import taught_object
from tests.cell import Literal

SKILL = "shelf_to_crate/shelf/crate/block_1"
# Blocks in the row (source frame: x, y m, yaw rad). The taught one stood at x = -72 mm, square.
DEEP_TURNED = (-0.062, -0.110, np.radians(5.0))  # as deep and turned as the row's jitter goes: the hand met the board
# Where the generator put two of seed 1's blocks before it kept them off the lip:
AT_THE_LIP = (-0.0759, -0.0113, np.radians(-3.66))  # 2.8 mm from the lip: it cannot be lifted with 3 mm
BESIDE = (-0.0710, -0.1153, np.radians(2.54))


@pytest.fixture(scope="module")
def taught_shelf(tmp_path_factory):
    demo = tmp_path_factory.mktemp("shelf") / "shelf.json"
    teach("shelf_to_crate", config=1, seed=1, out=demo)
    skill = learn_file(demo).skill
    return skill, taught_object(skill)


def _ctx(offsets: dict[str, tuple[float, float, float]], taught_shelf, config: int = 1) -> tuple[Context, ObjectLoop]:
    """The loop's shelf and crate in ``config`` with blocks at ``offsets``, as the world state sees them."""
    skill, taught = taught_shelf
    base = objects_scene(config, 1, 0, "empty_shelf")
    blocks = [BlockSpec(b, size=base.blocks[0].size, inside=SOURCE, offset=o) for b, o in offsets.items()]
    scene = Scene(base.containers, blocks, base.table, base.camera)
    sim = SimRobot.from_scene(scene)
    world = WorldState(scene, sim.joint_positions(), robot=PANDA)
    world.update(observe(sim).to_world())
    loop = ObjectLoop(taught)
    ctx = Context(world, sim, SimClock(sim), lambda: observe(sim).to_world(), WorldStepPlanner(),
                  LoopSegments(LibraryProvider(skills=[skill]), loop))
    ctx.services[OBJECTS] = loop
    return ctx, loop


def _pick(ctx: Context, loop: ObjectLoop, obj: str) -> str | None:
    """Why approach and pickup of ``obj`` do not plan from where the robot is (None: they do)."""
    src = ctx.world.containers[SOURCE]
    yaw = g.planar_of(g.inverse(src.T_world) @ ctx.world.blocks[obj].T_world)[2]
    loop.assignments[obj] = Assignment(obj, grasp_yaws(loop.taught, yaw)[0])
    return PlaceCheck(ctx, Roles(SOURCE, SINK, obj), SKILL).pick()


def test_a_block_deeper_and_turned_in_the_row_comes_out_past_the_board(taught_shelf):
    ctx, loop = _ctx({"block_1": DEEP_TURNED}, taught_shelf)
    assert _pick(ctx, loop, "block_1") is None  # was: pickup: sample 81 of pickup.2: ... panda_hand and source/board
    roles = Roles(SOURCE, SINK, "block_1")
    source = ctx.world.containers[SOURCE].T_world
    grasp_frame = step_frames(ctx, "approach", roles).T_world_source
    T_now = g.inverse(source) @ ctx.world.blocks["block_1"].T_world
    assert np.allclose(grasp_frame, pick_frame(source, g.planar(*g.planar_of(T_now)), loop.taught))  # the grasp follows it
    # The way out is the shelf's: its frame only moved along the opening, by the block's offset across it.
    out = g.inverse(source) @ step_frames(ctx, "pickup", roles).T_world_source
    assert np.allclose(out, g.planar(0.0, T_now[1, 3] - loop.taught.T_source_object[1, 3], 0.0))


def test_next_object_passes_over_a_block_whose_pickup_does_not_plan_naming_the_lip(taught_shelf):
    # A person set block_2 down 2.8 mm from the lip: its approach plans, its pickup cannot (sample 0
    # already undercuts the 3 mm). Nearest the entry, it used to be chosen, tried twice and skipped.
    ctx, loop = _ctx({"block_1": BESIDE, "block_2": AT_THE_LIP}, taught_shelf)
    out = Literal(None)
    ports = {"source": Literal(SOURCE), "sink": Literal(SINK), "object": out, "skill": Literal(SKILL)}
    node = NextObject(NodeArgs("", ports, [], ctx))
    node.tick_once()
    assert out.value == "block_1", node.feedback_message
    assert "passed over block_2: at -4 deg not reachable: pickup: sample 0 of pickup.2: collision between block_2 and source/lip" \
        in node.feedback_message
    assert loop.result("block_2").status == "waiting"  # passed over, not given up: the loop comes back to it


@pytest.mark.parametrize("seed", range(30))
def test_generated_shelf_blocks_keep_the_walls_gap_from_the_lip(seed):
    scene = objects_scene(1, 3, seed, "empty_shelf")
    source = scene.container(SOURCE)
    for b in scene.blocks:
        x, y, yaw = b.offset
        front = x - (b.size[0] / 2) * (np.cos(yaw) + abs(np.sin(yaw)))  # its outline's nearest corner to the lip
        assert front + source.inner[0] / 2 >= WALL_GAP + SCENE_SLACK - 1e-9, (b.id, b.offset)


def test_a_crate_pickup_still_runs_in_the_object_frame(taught_shelf):
    _, taught = taught_shelf
    scene = objects_scene(1, 1, 0, "empty_crate")
    world = WorldState(scene, np.asarray(PANDA.home), robot=PANDA)
    world.update(observe(SimRobot.from_scene(scene)).to_world())
    ctx = Context(world, None, None, None)
    loop = ObjectLoop(taught)
    ctx.services[OBJECTS] = loop
    loop.assignments["block_1"] = Assignment("block_1", grasp_yaws(taught, scene.blocks[0].offset[2])[0])
    roles = Roles(SOURCE, SINK, "block_1")
    assert np.allclose(step_frames(ctx, "pickup", roles).T_world_source, step_frames(ctx, "approach", roles).T_world_source)
