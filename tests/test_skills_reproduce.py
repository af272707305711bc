"""Reproduction: the parts of each step from the library, adapted to moved and turned frames."""

from __future__ import annotations

import numpy as np
import pytest
from skills_synth import make_demo, rotated

from handloop.executive.geometry import inverse, planar, quat_angle, transform_to_pose
from handloop.executive.segment import CartesianPath, Frames, GripperAction, NoSegment, SegmentProvider
from handloop.skills.learn import learn
from handloop.skills.library import SkillLibrary
from handloop.skills.reproduce import LibraryProvider
from handloop.skills.unsegmented import UnsegmentedProvider
from handloop.skills.shape import smooth_motion


def _close(A: np.ndarray, B: np.ndarray, mm: float = 1.0, deg: float = 0.5) -> bool:
    pa, qa = transform_to_pose(A)
    pb, qb = transform_to_pose(B)
    return bool(np.linalg.norm(pa - pb) * 1000 < mm and np.degrees(quat_angle(qa, qb)) < deg)


@pytest.fixture(scope="module")
def taught():
    demo = make_demo("box_to_box")
    res = learn(demo)
    res.skill.id, res.baseline.id = 1, 2
    return demo, res


@pytest.fixture
def moved() -> Frames:
    """Source turned +45 deg and shifted, sink turned -45 deg (the paper's configuration 8, and more)."""
    return Frames(rotated(planar(0.6, -0.2, 0.0), np.radians(45)), planar(0.5, 0.3, np.radians(-45)))


def _run(provider: SegmentProvider, skill: str, steps: list[str], frames: Frames, tcp: np.ndarray):
    """Execute steps as a perfect robot would: each path ends where the next step starts."""
    out = {}
    for step in steps:
        parts = provider.parts(skill, step, frames, tcp)
        out[step] = (tcp, parts)
        for p in parts:
            if isinstance(p, CartesianPath):
                tcp = p.T[-1]
    return out


def test_provider_implements_the_protocol(taught):
    _, res = taught
    provider: SegmentProvider = LibraryProvider(skills=[res.skill])
    assert callable(provider.parts)


def test_every_segment_starts_at_the_robot_and_ends_at_the_taught_goal_in_the_new_frames(taught, moved):
    demo, res = taught
    skill = res.skill
    provider = LibraryProvider(skills=[skill])
    start = planar(0.3, 0.05, 0.2, 0.5) @ np.diag([1.0, -1.0, -1.0, 1.0])  # somewhere else entirely
    executed = _run(provider, "1", skill.steps, moved, start)
    for step, (tcp_now, parts) in executed.items():
        rule = skill.rule(step)
        paths = [p for p in parts if isinstance(p, CartesianPath)]
        assert np.allclose(paths[0].T[0], tcp_now, atol=1e-9), step
        for prev, nxt in zip(paths, paths[1:]):
            assert np.allclose(prev.T[-1], nxt.T[0], atol=1e-9), step  # after a gripper action
        for path, motion in zip(paths, rule.motions):
            assert path.duration == pytest.approx(motion.duration, abs=0.011)
            assert path.name == motion.name
        T_frame = {"source": moved.T_world_source, "sink": moved.T_world_sink, "world": np.eye(4)}[rule.frame]
        if step == "move":
            goal = moved.T_world_sink @ skill.rule("placedown").start
        else:
            goal = T_frame @ rule.goal
        assert _close(paths[-1].T[-1], goal), step


def test_frame_bound_motions_keep_their_shape_in_the_new_frame(taught, moved):
    """Within a rule the later sub-segments (lid arc, retreat) follow the taught path in the frame."""
    demo, res = taught
    provider = LibraryProvider(skills=[res.skill])
    span = res.segmentation.rule("pre_source")
    taught_world = demo.tcp()[span.start : span.end + 1]
    in_source = inverse(demo.T_world_source) @ taught_world
    tcp_now = moved.T_world_source @ in_source[0]  # the robot where the rule starts, in the new frame
    parts = provider.parts("1", "pre_source", moved, tcp_now)
    arc = parts[2]
    assert isinstance(arc, CartesianPath) and arc.name == "pre_source.3"
    expected = moved.T_world_source @ res.skill.rule("pre_source").motions[1].rollout(dt=0.01)[1]
    assert len(arc.T) == len(expected)
    assert max(np.linalg.norm(a[:3, 3] - b[:3, 3]) for a, b in zip(arc.T, expected)) < 1e-3


def test_in_the_taught_frames_the_demonstration_is_reproduced(taught):
    demo, res = taught
    frames = Frames(demo.T_world_source, demo.T_world_sink)
    provider = LibraryProvider(skills=[res.skill])
    for span in res.segmentation.rules:
        parts = provider.parts("1", span.step, frames, demo.tcp()[span.start])
        path = next(p for p in parts if isinstance(p, CartesianPath))
        first = span.pieces()[0] if isinstance(span.pieces()[0], tuple) else span.pieces()[1]
        sl = slice(first[0], first[1] + 1)
        recorded, _ = smooth_motion(demo.t[sl], demo.position[sl], demo.quaternion[sl])  # the shape that was learned
        assert len(path.T) == len(recorded)
        assert np.linalg.norm(path.T[:, :3, 3] - recorded, axis=1).max() < 1e-3, span.step


def test_gripper_actions_and_names(taught, moved):
    _, res = taught
    parts = LibraryProvider(skills=[res.skill]).parts("1", "pickup", moved, np.eye(4))
    assert isinstance(parts[0], GripperAction)
    assert (parts[0].name, parts[0].kind, parts[0].width, parts[0].force) == ("pickup.1", "grasp", 0.04, 20.0)
    assert isinstance(parts[1], CartesianPath) and parts[1].name == "pickup.2"
    lid = LibraryProvider(skills=[res.skill]).parts("1", "post_sink", moved, np.eye(4))
    assert [type(p).__name__ for p in lid] == ["CartesianPath", "GripperAction", "CartesianPath", "GripperAction", "CartesianPath"]
    assert [p.kind for p in lid if isinstance(p, GripperAction)] == ["grasp", "release"]


def test_skill_references_and_missing_steps(tmp_path, taught, moved):
    _, res = taught
    lib = SkillLibrary(tmp_path / "skills.db")
    crate = learn(make_demo("crate_to_crate"))
    sid, _ = lib.add(crate.skill, crate.baseline)
    provider = LibraryProvider(lib)
    assert provider.parts(str(sid), "approach", moved, np.eye(4))
    assert provider.parts("crate_to_crate/crate/crate/block_1", "approach", moved, np.eye(4))
    with pytest.raises(NoSegment, match=r"has no rule 'pre_sink' \(its rules: approach, pickup"):
        provider.parts(str(sid), "pre_sink", moved, np.eye(4))
    with pytest.raises(NoSegment, match="no skill with id 77"):
        provider.parts("77", "approach", moved, np.eye(4))
    with pytest.raises(NoSegment, match=r"no skill for shelf_to_crate \(shelf -> crate, object block_1\): teach-in needed"):
        provider.parts("shelf_to_crate/shelf/crate/block_1", "approach", moved, np.eye(4))
    with pytest.raises(NoSegment, match="not task_kind/source_kind/sink_kind/object"):
        provider.parts("crate", "approach", moved, np.eye(4))


def test_unsegmented_baseline_shifts_its_goal_with_the_sink():
    demo = make_demo("crate_to_crate")
    base = learn(demo).baseline
    base.id = 5
    provider = UnsegmentedProvider(skills=[base])
    shift = np.array([0.0, 0.1, 0.0])
    frames = Frames(demo.T_world_source.copy(), demo.T_world_sink.copy())
    frames.T_world_sink[:3, 3] += shift
    steps = [s.step for s in base.timeline]
    executed = _run(provider, "5", steps, frames, base.start_pose)
    paths = [p for _, parts in executed.values() for p in parts if isinstance(p, CartesianPath)]
    assert not any(p.name.endswith("lead_in") for p in paths)  # the source did not move
    assert np.allclose(paths[0].T[0], base.start_pose, atol=1e-9)
    assert np.allclose(paths[-1].T[-1][:3, 3], base.goal_pose[:3, 3] + shift, atol=1e-3)
    for a, b in zip(paths, paths[1:]):
        assert np.allclose(a.T[-1], b.T[0])  # slices of one rollout
    kinds = [p.kind for _, parts in executed.values() for p in parts if isinstance(p, GripperAction)]
    assert kinds == [e.kind for e in demo.events]


def test_unsegmented_baseline_cannot_turn(taught):
    demo, res = taught
    provider = UnsegmentedProvider(skills=[res.baseline])
    frames = Frames(rotated(demo.T_world_source, np.radians(45)), rotated(demo.T_world_sink, np.radians(45)))
    t, T = provider.plan(res.baseline, frames)
    _, taught_T = res.baseline.rules[0].motions[0].rollout(dt=0.01)
    _, q = transform_to_pose(T[::40])
    _, q_taught = transform_to_pose(taught_T[::40])
    assert np.degrees(quat_angle(q, q_taught)).max() < 1e-4  # arccos resolution
    assert np.allclose(T[:, :3, 3], taught_T[:, :3, 3])  # turned in place: nothing moved for it
    # ...while the segmented skill turns its source and sink rules with the frames.
    seg = LibraryProvider(skills=[res.skill]).parts("1", "approach", frames, T[0])
    goal = seg[-1].T[-1]
    _, q_goal = transform_to_pose(goal)
    _, q_expected = transform_to_pose(frames.T_world_source @ res.skill.rule("approach").goal)
    assert np.degrees(quat_angle(q_goal, q_expected)) < 0.5


def test_unsegmented_baseline_leads_in_when_the_robot_is_elsewhere(taught):
    demo, res = taught
    provider = UnsegmentedProvider(skills=[res.baseline])
    frames = Frames(demo.T_world_source, demo.T_world_sink)
    away = res.baseline.start_pose.copy()
    away[:3, 3] += [0.0, 0.0, 0.1]
    parts = provider.parts("2", "pre_sink", frames, away)
    assert parts[0].name == "pre_sink.lead_in"
    assert np.allclose(parts[0].T[0], away) and _close(parts[0].T[-1], parts[1].T[0], mm=1e-6, deg=1e-6)
    assert parts[0].duration == pytest.approx(1.0)


def test_unsegmented_provider_finds_the_baseline_of_a_segmented_id(tmp_path, taught):
    demo, res = taught
    lib = SkillLibrary(tmp_path / "skills.db")
    sid, bid = lib.add(res.skill, res.baseline)
    provider = UnsegmentedProvider(lib)
    assert provider.skill(str(sid)).id == bid
    assert provider.skill("box_to_box/box/box/block_1").id == bid
    with pytest.raises(NoSegment, match="has no rule 'dance'"):
        provider.parts(str(bid), "dance", Frames(demo.T_world_source, demo.T_world_sink), np.eye(4))
