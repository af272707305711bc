"""The object loops in the sim: one taught transfer empties a crate or a box, judged by physics;
a transfer that fails with the block in the hand, or loses it in transit, does not end the loop."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from handloop.executive.motion.planner import PlanningError
from handloop.executive.planning import WorldStepPlanner
from handloop.sim.observe import observe

from handloop.sim.configurations import objects_scene
from handloop.sim.object_session import empty_source
from handloop.sim.teacher import teach
from handloop.skills.learn import learn_file
from handloop.skills.reproduce import LibraryProvider
from handloop.skills.taught_object import taught_object

pytestmark = pytest.mark.slow


def _taught(task: str, tmp_path):
    demo = tmp_path / f"{task}.json"
    teach(task, config=1, seed=0, out=demo)
    skill = learn_file(demo).skill
    return skill, taught_object(skill)


@pytest.fixture(scope="module")
def crate_skill(tmp_path_factory):
    return _taught("crate_to_crate", tmp_path_factory.mktemp("crate"))


def test_three_blocks_are_moved_side_by_side_at_a_turned_source_and_sink(crate_skill):
    skill, taught = crate_skill
    assert taught.opening == pytest.approx(0.08) and abs(taught.grasp_yaw) < 0.01

    scene = objects_scene(8, 3, seed=2)
    r = empty_source(scene, LibraryProvider(skills=[skill]), "crate_to_crate/crate/crate/block_1",
                     taught, config=8)
    assert r.success, (r.reasons, r.objects)
    assert r.moved == 3 and [o["judged"] for o in r.objects] == ["in sink"] * 3
    assert r.ended.startswith("empty(source) holds") and r.collisions == []
    assert sorted(o["place"] for o in r.objects) == [0, 1, 2]
    assert all(o["cycle_s"] > 5.0 for o in r.objects)


def test_a_full_standard_crate_takes_a_fourth_block_on_top_when_stacking_is_asked_for(crate_skill):
    skill, taught = crate_skill
    scene = objects_scene(1, 4, seed=0, stack=True, sink_inner=(0.20, 0.16, 0.06))  # 3 places side by side
    assert scene.container("sink").capacity == 6
    r = empty_source(scene, LibraryProvider(skills=[skill]), "crate_to_crate/crate/crate/block_1",
                     taught, stack="when_full", config=1)
    assert r.success, (r.reasons, r.objects)
    on = [o for o in r.objects if o["on"]]
    assert len(on) == 1 and on[0]["judged"] == f"on {on[0]['on']}"  # at rest, upright, square on it
    assert sorted(o["place"] for o in r.objects if not o["on"]) == [0, 1, 2]
    assert r.moved == 4 and r.collisions == []


def test_a_box_is_opened_once_emptied_and_closed_at_the_end(tmp_path):
    skill, taught = _taught("box_to_box", tmp_path)
    scene = objects_scene(1, 2, seed=0, task="empty_box")
    r = empty_source(scene, LibraryProvider(skills=[skill]), "box_to_box/box/box/block_1", taught,
                     task="empty_box", config=1)
    assert r.success, (r.reasons, r.objects)  # the judge also finds both lids closed
    assert r.moved == 2 and r.collisions == []
    names = [s["name"] for s in r.steps]
    assert names.count("pre_sink") == names.count("post_source") == 1
    assert names.index("post_sink") > max(i for i, n in enumerate(names) if n == "leave")


class RefusedOnce(WorldStepPlanner):
    """The motion pipeline, refusing ``step`` the first time it is asked for it (before anything moves)."""

    def __init__(self, step: str) -> None:
        super().__init__()
        self.step, self.refused = step, False

    def plan_step(self, step, parts, q_start, world, roles):
        if step == self.step and not self.refused:
            self.refused = True
            raise PlanningError(step, step, "unreachable", f"{step}: refused once by the test")
        return super().plan_step(step, parts, q_start, world, roles)


class SlipsInTransit:
    """The sim's robot, whose held block turns slippery ``at[k]`` (a fraction) into the k-th move:
    its friction drops to 0.02 (and rules its contacts), so it slides out of the closed fingers
    under its own weight, a real slip in physics; once it lies at rest out of the hand its
    friction is as before."""

    def __init__(self, sim, at: list[float]) -> None:
        self.sim, self.at = sim, list(at)
        self._move: tuple[float, float] | None = None  # when the move to slip in began, and its duration
        self._slippery: tuple[str, int, np.ndarray, int] | None = None  # the block, its geom, friction, priority
        self.slipped: list[str] = []

    def __getattr__(self, name):
        return getattr(self.sim, name)

    def execute(self, trajectory):
        if trajectory.name == "move" and self.at:
            self._move = (self.sim.time, trajectory.duration * self.at.pop(0))
        return self.sim.execute(trajectory)

    def status(self):
        obs = observe(self.sim)
        m = self.sim.model
        if self._move is not None and self.sim.time >= sum(self._move):
            held = [b for b, fingers in obs.finger_contacts.items() if fingers]
            geom = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, held[0])
            self._slippery = (held[0], geom, m.geom_friction[geom].copy(), int(m.geom_priority[geom]))
            m.geom_friction[geom], m.geom_priority[geom] = [0.02, 0.0, 0.0], 10
            self.slipped.append(held[0])
            self._move = None
        elif self._slippery is not None:
            block, geom, friction, priority = self._slippery
            if not obs.finger_contacts.get(block) and obs.block_speeds[block][0] < 0.005:
                m.geom_friction[geom], m.geom_priority[geom] = friction, priority
                self._slippery = None
        return self.sim.status()


def _slipping(at: list[float]):
    hands: list[SlipsInTransit] = []

    def wrap(sim):
        hands.append(SlipsInTransit(sim, at))
        return hands[0]
    return hands, wrap


def test_a_move_refused_with_the_block_held_puts_it_back_and_the_loop_goes_on(crate_skill):
    skill, taught = crate_skill
    r = empty_source(objects_scene(1, 3, seed=2), LibraryProvider(skills=[skill]), "crate_to_crate/crate/crate/block_1",
                     taught, config=1, planner=RefusedOnce("move"))
    assert r.success, (r.reasons, r.objects)  # all three at rest on the sink's floor, no collision
    assert r.moved == 3 and r.collisions == []
    first = min(r.objects, key=lambda o: o["t_chosen"])
    assert first["attempts"] == 2 and first["failures"] == ["attempt 1: move: not planned: move: refused once by the test"]
    assert first["recovery"][0].startswith("put back into source where it was picked")
    names = [s["name"] for s in r.steps]
    assert names[:7] == ["approach", "pickup", "move", "put_back", "retreat", "safemove", "approach"]


def test_a_block_that_slips_out_in_transit_is_reported_and_the_loop_goes_on(crate_skill):
    skill, taught = crate_skill
    hands, slippery = _slipping([0.5])
    r = empty_source(objects_scene(1, 3, seed=2), LibraryProvider(skills=[skill]), "crate_to_crate/crate/crate/block_1",
                     taught, config=1, robot=slippery)
    lost = hands[0].slipped[0]
    objects = {o["object"]: o for o in r.objects}
    assert objects[lost]["status"] == "dropped" and objects[lost]["lies"] == "table"
    assert objects[lost]["reason"].startswith(f"move: end state R({lost}) does not hold: the gripper is empty")
    assert "it fell onto the table" in objects[lost]["reason"]
    # The loop went on: the other two in the sink, judged by physics; the lost one at rest on the table.
    assert r.moved == 2 and all(o["judged"] == "in sink" for b, o in objects.items() if b != lost)
    assert r.ended.startswith("empty(source) holds")
    obs = observe(hands[0].sim)
    assert all(lin < 0.005 for lin, _ in obs.block_speeds.values())  # every block at rest
    assert obs.blocks[lost][2, 3] == pytest.approx(0.02, abs=0.003)  # on the table top, not on another block
    assert [c["bodies"] for c in r.collisions] == [[lost, "table"]]  # its fall, and nothing else


def test_an_object_that_slips_in_transit_is_retried_then_reported_and_the_loop_goes_on(crate_skill):
    skill, taught = crate_skill
    hands, slippery = _slipping([0.0, 0.0])  # at the start of move, over the source: it falls back in
    r = empty_source(objects_scene(1, 2, seed=1), LibraryProvider(skills=[skill]), "crate_to_crate/crate/crate/block_1",
                     taught, config=1, robot=slippery)
    lost = hands[0].slipped
    assert len(lost) == 2 and lost[0] == lost[1]  # the same block, at its first and its second attempt
    objects = {o["object"]: o for o in r.objects}
    o = objects[lost[0]]
    assert o["status"] == "skipped" and o["attempts"] == 2 and o["lies"] == "source"
    assert o["reason"].startswith(f"move: end state R({lost[0]}) does not hold: the gripper is empty")
    assert [f.split(":")[0] for f in o["failures"]] == ["attempt 1", "attempt 2"]
    assert o["recovery"][1].startswith("still in source: its grasp chosen again")
    other = next(b for b in objects if b != lost[0])
    assert objects[other]["judged"] == "in sink" and r.moved == 1
    assert r.ended == f"empty(source) holds (given up on: {lost[0]})"
    assert all(lin < 0.005 for lin, _ in observe(hands[0].sim).block_speeds.values())  # every block at rest
    assert {c["bodies"][0] for c in r.collisions} <= {lost[0]}  # only its falls touched anything
