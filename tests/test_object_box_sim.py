"""A block near the back of an open box, turned: held slid along the pads, it is moved (MuJoCo,
judged by physics). Held as taught the hand would meet the lid standing open behind the box."""

from __future__ import annotations

import numpy as np
import pytest

from handloop.executive import geometry as g
from handloop.executive.planning import WorldStepPlanner
from handloop.executive.scene import BlockSpec, Scene
from handloop.sim.configurations import BLOCK, SOURCE, objects_scene, scene_for
from handloop.sim.object_session import empty_source
from handloop.sim.teacher import teach
from handloop.skills.learn import learn_file
from handloop.skills.reproduce import LibraryProvider
from handloop.skills.taught_object import taught_object

pytestmark = pytest.mark.slow

NEAR_THE_BACK = (0.060, 0.0, np.radians(20.0))  # source frame: 6 cm behind the centre (the back wall at 10 cm), turned 20 deg


class Approaches(WorldStepPlanner):
    """The motion pipeline, keeping what it said to each approach: its parts' end and its refusal."""

    def __init__(self) -> None:
        super().__init__()
        self.seen: list[tuple[np.ndarray, str | None]] = []

    def _keep(self, step, parts, plan):
        if step != "approach":
            return plan()
        end = [p for p in parts if hasattr(p, "T")][-1].T[-1]
        try:
            out = plan()
        except Exception as e:
            self.seen.append((end, str(e)))
            raise
        self.seen.append((end, None))
        return out

    def plan_step(self, step, parts, q_start, world, roles):
        return self._keep(step, parts, lambda: super(Approaches, self).plan_step(step, parts, q_start, world, roles))

    def plan_from(self, step, parts, q_start, scene, roles):
        return self._keep(step, parts, lambda: super(Approaches, self).plan_from(step, parts, q_start, scene, roles))


def test_a_turned_block_near_the_open_lid_is_held_slid_and_moved(tmp_path):
    demo = tmp_path / "box.json"
    teach("box_to_box", config=1, seed=3, out=demo)
    skill = learn_file(demo).skill
    teaching = scene_for("box_to_box", 1)
    block = teaching.block(BLOCK)
    taught = taught_object(skill)  # where the demonstration grasped its block, as the skill records
    base = objects_scene(1, 1, 0, "empty_box")
    scene = Scene(base.containers, [BlockSpec("block_1", size=block.size, inside=SOURCE, offset=NEAR_THE_BACK)],
                  base.table, base.camera)
    planner = Approaches()
    r = empty_source(scene, LibraryProvider(skills=[skill]), "box_to_box/box/box/block_1", taught,
                     task="empty_box", config=1, planner=planner)
    assert r.success, (r.reasons, r.objects)  # the judge also finds both lids closed
    assert r.moved == 1 and r.objects[0]["judged"] == "in sink" and r.collisions == []
    refused = [why for _, why in planner.seen if why]
    assert refused and all("source/lid" in why for why in refused), refused  # as taught, the hand meets the lid
    T_block = scene.container(SOURCE).T_world @ g.planar(*NEAR_THE_BACK, 0.0)
    planned = [end for end, why in planner.seen if why is None]
    off = [float(np.hypot(*(end[:2, 3] - T_block[:2, 3]))) for end in planned]
    assert off and all(0.004 < d < 0.0085 for d in off), off  # held off its pads' centre, within them
