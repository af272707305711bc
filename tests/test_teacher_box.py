"""The scripted teacher demonstrates box_to_box: both lids opened by their handles, closed again."""

from __future__ import annotations

import numpy as np
import pytest

from handloop.sim.configurations import BLOCK, SINK, SOURCE
from handloop.sim.observe import observe
from handloop.sim.teacher import demonstrate
from handloop.skills.segmentation import TASK_RULES, segment

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def box():
    return demonstrate("box_to_box", config=1, seed=0)


def test_box_demonstration_marks_all_ten_rules_in_loop_order(box):
    demo = box.demo
    assert demo.rate_hz >= 100.0
    assert [m.step for m in demo.marks] == list(TASK_RULES["box_to_box"])
    seg = segment(demo)
    assert seg.method == "marked" and [r.step for r in seg.rules] == list(TASK_RULES["box_to_box"])


def test_each_lid_rule_grasps_and_releases_its_handle(box):
    demo = box.demo
    assert [e.kind for e in demo.events] == ["grasp", "release"] * 5
    marks = [(m.t, m.step) for m in demo.marks] + [(demo.t[-1], "end")]
    for (t0, step), (t1, _) in zip(marks, marks[1:]):
        inside = [e for e in demo.events if t0 <= e.t < t1]
        if step.startswith(("pre_", "post_")):
            assert [e.kind for e in inside] == ["grasp", "release"], step
            assert inside[0].width == pytest.approx(0.06, abs=0.002)  # pinched across the handle
            near = demo.T_world_sink if step.endswith("sink") else demo.T_world_source
            p = demo.position[demo.index_at(inside[0].t)]
            assert np.linalg.norm(p[:2] - near[:2, 3]) < 0.25, step
            # Between grasp and release the handle went along the hinge arc: up when opening
            # (past vertical: behind the hinge), down when closing.
            q = demo.position[demo.index_at(inside[1].t)]
            rise = q[2] - p[2]
            assert (rise > 0.12) if step.startswith("pre_") else (rise < -0.12), step
            hinge_x = (near @ np.array([0.108, 0.0, 0.0, 1.0]))[0]
            assert max(p[0], q[0]) > hinge_x, step


def test_lids_are_closed_again_and_the_block_is_in_the_sink(box):
    obs = observe(box.sim)
    assert abs(obs.lid_angles[SOURCE]) < np.radians(3.0) and abs(obs.lid_angles[SINK]) < np.radians(3.0)
    assert box.verdict.success and not box.verdict.collisions
    sink = box.scene.container(SINK)
    assert sink.contains_point(obs.containers[SINK], obs.blocks[BLOCK][:3, 3])
