"""Learning a skill from a demonstration: rules in their frames, DMP accuracy, the baseline."""

from __future__ import annotations

import numpy as np
import pytest
from skills_synth import make_demo, rotated

from handloop.executive.geometry import inverse, planar, quat_angle, transform_to_pose
from handloop.executive.rules import STEP_FRAME
from handloop.skills.demonstration import GripperEvent
from handloop.skills.learn import learn
from handloop.skills.rules import TASK_STEP, MotionPrimitive
from handloop.skills.shape import smooth_motion


@pytest.fixture(scope="module")
def box():
    demo = make_demo("box_to_box")
    return demo, learn(demo)


def test_every_rule_is_learned_in_its_frame_within_tolerance(box):
    demo, res = box
    skill = res.skill
    assert skill.steps == list(res.segmentation.rules[i].step for i in range(10))
    for rule in skill.rules:
        assert rule.frame == STEP_FRAME[rule.step]
        assert rule.error_mm < 1.0 and rule.error_deg < 0.5, rule.step
        assert rule.samples > 50


def test_source_rules_are_expressed_in_the_source_frame(box):
    demo, res = box
    approach = res.skill.rule("approach")
    span = res.segmentation.rule("approach")
    taught_goal_world = demo.tcp()[span.end]
    assert np.allclose(approach.goal, inverse(demo.T_world_source) @ taught_goal_world, atol=1e-3)
    # The synthetic teacher grasps at (0, 0, 0.03) in the source frame, gripper pointing down.
    p, _ = transform_to_pose(approach.goal)
    assert np.allclose(p, [0.0, 0.0, 0.03], atol=1e-3)
    placedown = res.skill.rule("placedown")
    p, _ = transform_to_pose(placedown.goal)
    assert np.allclose(p, [0.0, 0.0, 0.05], atol=1e-3)  # release pose in the sink frame
    move = res.skill.rule("move")
    assert np.allclose(move.start, demo.tcp()[res.segmentation.rule("move").start], atol=1e-3)  # world


def test_the_same_task_elsewhere_teaches_the_same_frame_bound_rules():
    here = learn(make_demo("crate_to_crate")).skill
    turned = make_demo("crate_to_crate", T_source=rotated(planar(0.6, -0.15, 0.0), np.radians(45)),
                       T_sink=planar(0.5, 0.3, np.radians(-30)))
    there = learn(turned).skill
    for step in ("pickup", "placedown", "leave"):
        a, b = here.rule(step), there.rule(step)
        pa, qa = transform_to_pose(a.goal)
        pb, qb = transform_to_pose(b.goal)
        assert np.linalg.norm(pa - pb) < 1e-3 and np.degrees(quat_angle(qa, qb)) < 0.5, step


def test_parts_keep_gripper_events_with_width_and_force(box):
    _, res = box
    pre = res.skill.rule("pre_source")
    kinds = [p.kind if isinstance(p, GripperEvent) else "motion" for p in pre.parts]
    assert kinds == ["motion", "grasp", "motion", "release", "motion"]
    assert pre.part_names() == [f"pre_source.{i}" for i in range(1, 6)]
    grasp = res.skill.rule("pickup").parts[0]
    assert isinstance(grasp, GripperEvent) and grasp.width == pytest.approx(0.04) and grasp.force == pytest.approx(20.0)
    assert [m.name for m in pre.motions] == ["pre_source.1", "pre_source.3", "pre_source.5"]


def test_tremor_is_not_learned():
    demo = make_demo("shelf_to_crate", tremor_mm=0.4, uneven=0.3, seed=5)
    clean = make_demo("shelf_to_crate", tremor_mm=0.0, uneven=0.3, seed=5)
    res = learn(demo)
    rule = res.skill.rule("move")
    span = res.segmentation.rule("move")
    t, T = rule.motions[0].rollout(dt=0.01)
    truth = clean.position[span.start : span.end + 1]
    assert len(T) == len(truth)
    deviation = np.linalg.norm(T[:, :3, 3] - truth, axis=1)
    inner = slice(len(T) // 20, -len(T) // 20)
    # What is learned is the shape of the motion (skills.shape), the same with or without tremor.
    shape, _ = smooth_motion(clean.t[span.start : span.end + 1], truth, clean.quaternion[span.start : span.end + 1])
    assert np.linalg.norm(T[:, :3, 3] - shape, axis=1)[inner].max() < 0.4e-3  # tremor amplitude: up to ~0.7 mm
    assert np.linalg.norm(T[:, :3, 3] - shape, axis=1).max() < 1e-3
    assert deviation[[0, -1]].max() < 1e-3  # start and goal are recorded samples, tremor included
    assert rule.error_mm < 0.5  # measured against the motion's shape


def test_unsegmented_baseline_covers_the_whole_task(box):
    demo, res = box
    base = res.baseline
    assert base.variant == "unsegmented" and base.steps == [TASK_STEP]
    whole = base.rules[0]
    assert whole.frame == "world" and len(whole.parts) == 1 and isinstance(whole.parts[0], MotionPrimitive)
    seg = res.segmentation
    assert whole.duration == pytest.approx(demo.t[seg.rules[-1].end] - demo.t[seg.rules[0].start])
    assert [s.step for s in base.timeline] == res.skill.steps
    events = [e for s in base.timeline for e in s.events]
    assert [e.kind for e in events] == [e.kind for e in demo.events]
    assert whole.error_mm < 1.0
    assert np.allclose(base.start_pose, demo.tcp()[seg.rules[0].start])
    assert np.allclose(base.goal_pose, demo.tcp()[seg.rules[-1].end])


def _learned_world(res, step: str, demo) -> np.ndarray:
    """The first motion of ``step`` rolled out with its own start and goal, in the world (N, 3)."""
    rule = res.skill.rule(step)
    frame = {"source": demo.T_world_source, "sink": demo.T_world_sink}.get(rule.frame, np.eye(4))
    _, T = rule.motions[0].rollout(dt=0.01)
    return T[:, :3, 3] @ frame[:3, :3].T + frame[:3, 3]


@pytest.mark.parametrize("kind", ["crate_to_crate", "shelf_to_crate"])
def test_a_slow_strong_tremor_is_filtered_out_not_learned(kind):
    """A 1.2 mm RMS tremor at 3-7 Hz (a fast, shaky teacher): what the motions learn from the
    trembling demonstration differs from what they learn from the same motion without tremor by
    a small part of the tremor (the fit to the raw samples kept all of it)."""
    shaky = make_demo(kind, tremor_mm=1.2 * np.sqrt(3), tremor_hz=(3.0, 7.0), seed=3)
    clean = make_demo(kind, tremor_mm=0.0, seed=3)
    res_shaky, res_clean = learn(shaky), learn(clean)
    for step in ("approach", "move", "placedown"):  # cut by marks and events: the same samples
        span, other = res_shaky.segmentation.rule(step), res_clean.segmentation.rule(step)
        assert (span.start, span.end) == (other.start, other.end)
        a, b = _learned_world(res_shaky, step, shaky), _learned_world(res_clean, step, clean)
        sl = slice(span.start, span.start + len(a))
        noise = shaky.position[sl] - clean.position[sl]
        kept = np.sqrt(np.mean((a - b) ** 2)) / np.sqrt(np.mean(noise ** 2))
        assert kept < 0.25, (step, kept)


def test_the_lift_starts_when_the_fingers_have_closed():
    """The hand dips 4.5 mm (a tremor) while the fingers close: that dip happens before the block
    is held and must not become part of the lift, which is replayed with the block held."""
    demo = make_demo("crate_to_crate", seed=1)
    grasp = demo.events[0]
    press = demo.index_at(grasp.t)
    closing = (demo.t >= grasp.t) & (demo.t <= grasp.t + 0.25)
    u = (demo.t[closing] - grasp.t) / 0.25
    demo.gripper_width[closing] = 0.08 + (grasp.width - 0.08) * u  # the fingers take 0.25 s to close
    demo.position[closing, 2] -= 0.0045 * np.sin(np.pi * np.minimum(u / 0.8, 1.0))  # back up before they touch
    res = learn(demo)
    lift = res.skill.rule("pickup").motions[0]
    _, T = lift.rollout(dt=0.01)
    grasp_z = (inverse(demo.T_world_source) @ demo.tcp()[press])[2, 3]
    assert T[:, 2, 3].min() > grasp_z - 0.5e-3
    done = demo.index_at(grasp.t + 0.25)
    assert lift.samples <= res.segmentation.rule("pickup").end - done + 2
