"""The skill records its taught object: where the demonstration grasped it, kept in the library,
read by every object loop; a skill (or a library) from before says clearly what it lacks."""

from __future__ import annotations

import contextlib
import io
import sqlite3

import numpy as np
import pytest

from handloop.cli import main
from handloop.executive import geometry as g
from handloop.skills.demonstration import Demonstration, DemonstrationError, ObjectPoses
from handloop.skills.learn import learn
from handloop.skills.library import SkillLibrary
from handloop.skills.rules import Skill, SkillError
from handloop.skills.taught_object import taught_object
from handloop.skills.teach_in import pose_at_grasp
from tests.skills_synth import make_demo

T_SOURCE = g.planar(0.55, -0.25, 0.0)
T_SINK = g.planar(0.55, 0.25, np.radians(30.0))
GRASP = T_SOURCE @ g.planar(0.012, -0.02, np.radians(20.0), 0.02)  # not the scene's constant: somewhere in the source
PLACED = T_SINK @ g.planar(0.0, 0.01, np.radians(5.0), 0.02)


def _demo(poses: ObjectPoses | None = ObjectPoses(GRASP, PLACED, "sim truth")) -> Demonstration:
    demo = make_demo("crate_to_crate", T_SOURCE, T_SINK)
    demo.object_poses = poses
    return demo


def test_the_object_pose_goes_from_the_demonstration_file_through_learning_and_the_library_to_the_loop(tmp_path):
    path = _demo().save(tmp_path / "d.json")
    demo = Demonstration.load(path)
    assert np.allclose(demo.object_poses.grasp, GRASP) and np.allclose(demo.object_poses.placed, PLACED)
    learned = learn(demo)
    with SkillLibrary(tmp_path / "skills.db") as lib:
        sid, _ = lib.add(learned.skill, learned.baseline)
    with SkillLibrary(tmp_path / "skills.db") as lib:  # a real file, opened again
        skill = lib.get(sid)
    pose = skill.taught_pose
    assert np.allclose(pose.T_source_object, g.inverse(T_SOURCE) @ GRASP, atol=1e-12)
    assert np.allclose(pose.T_sink_object, g.inverse(T_SINK) @ PLACED, atol=1e-12) and pose.seen_by == "sim truth"
    taught = taught_object(skill)
    assert np.allclose(taught.T_source_object, pose.T_source_object) and taught.size == demo.task.object_size
    # The grasp yaw is the hand's against the object as it stood, 20 deg turned here.
    approach = skill.rule("approach").goal
    assert taught.grasp_yaw == pytest.approx(g.planar_of(approach)[2] - np.radians(20.0))
    # skills show says where it was grasped.
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert main(["skills", "show", str(sid), "--library", str(tmp_path / "skills.db")]) == 0
    assert "taught object: grasped at x 12.0 y -20.0 z 20.0 mm, yaw 20.0 deg in the source (sim truth)" in out.getvalue()
    # The export (and a skill served over zenoh, sent as the export) carries it too.
    again = Skill.from_dict(skill.to_dict())
    assert np.allclose(again.taught_pose.T_source_object, pose.T_source_object)


def test_a_skill_without_its_object_pose_reproduces_but_a_loop_refuses_it_naming_the_skill(tmp_path):
    learned = learn(_demo(None))
    with SkillLibrary(tmp_path / "skills.db") as lib:
        sid, _ = lib.add(learned.skill, learned.baseline)
        skill = lib.get(sid)
    assert skill.taught_pose is None and skill.rule("approach") is not None
    with pytest.raises(SkillError) as e:
        taught_object(skill)
    assert f"skill {sid} (segmented) for crate_to_crate" in str(e.value)
    assert "records no taught object pose" in str(e.value) and "teach crate_to_crate again" in str(e.value)


def _old_library(path, skills: list[Skill]) -> None:
    """A library as a handloop before taught poses wrote it: the skills table without the column."""
    with SkillLibrary(path) as lib:
        lib.add(*skills)
    db = sqlite3.connect(path)
    db.execute("ALTER TABLE skills DROP COLUMN taught_pose")
    db.commit()
    db.close()


def test_a_library_written_before_gains_the_column_keeps_its_skills_and_its_version(tmp_path):
    path = tmp_path / "old.db"
    before = learn(_demo(None))
    _old_library(path, [before.skill, before.baseline])
    columns = lambda: {r[1] for r in sqlite3.connect(path).execute("PRAGMA table_info(skills)")}  # noqa: E731
    assert "taught_pose" not in columns()
    with SkillLibrary(path) as lib:
        old = lib.find(before.skill.key)
        assert old.taught_pose is None and [r.step for r in old.rules] == [r.step for r in before.skill.rules]
        with pytest.raises(SkillError, match="records no taught object pose"):
            taught_object(old)
        relearned = learn(_demo())  # taught again: the same key now with its object
        lib.add(relearned.skill)
        assert lib.find(before.skill.key).taught_pose is not None
    assert "taught_pose" in columns()
    # The version stays 1: an older handloop checks the version and the columns it reads, and both still hold.
    assert sqlite3.connect(path).execute("SELECT version FROM schema_version").fetchall() == [(1,)]


def test_several_processes_opening_an_old_library_at_once_add_the_column_once(tmp_path):
    import multiprocessing as mp

    path = tmp_path / "old.db"
    before = learn(_demo(None))
    _old_library(path, [before.skill])
    ctx = mp.get_context("spawn")
    with ctx.Pool(3) as pool:
        found = pool.map(_open_and_count, [str(path)] * 3)
    assert found == [1, 1, 1]


def _open_and_count(path: str) -> int:
    with SkillLibrary(path) as lib:
        return len(lib.summaries())


def test_a_bad_object_pose_in_a_demonstration_is_refused_naming_the_field(tmp_path):
    d = _demo().to_dict()
    d["object_pose"]["grasp"] = np.eye(3).tolist()
    with pytest.raises(DemonstrationError, match=r"object_pose.grasp has shape \(3, 3\), expected \(4, 4\)"):
        Demonstration.from_dict(d)
    d["object_pose"] = {"placed": np.eye(4).tolist()}
    with pytest.raises(DemonstrationError, match="missing field 'object_pose.grasp'"):
        Demonstration.from_dict(d)


def test_the_pose_at_the_grasp_is_the_one_before_the_grasp_that_took_the_object():
    still, lifted = g.planar(0.5, 0.1, 0.3, 0.02), g.planar(0.5, 0.1, 0.3, 0.10)
    nudged = g.planar(0.501, 0.1, 0.3, 0.02)  # the fingers closing centre it by a mm: still where it stood
    poses = [(0.0, still), (1.0, still), (2.0, nudged), (3.0, lifted), (4.0, lifted)]
    # A lid's handle grasped at 0.5 s does not count: the object was taken by the grasp at 1.5 s.
    assert np.allclose(pose_at_grasp(poses, [0.5, 1.5]), still)
    assert np.allclose(pose_at_grasp(poses, [2.5]), nudged)
    assert pose_at_grasp(poses, [3.5]) is None  # it had left before any grasp: not seen grasped
    assert pose_at_grasp([], [1.0]) is None


@pytest.mark.slow
def test_the_scripted_teacher_records_where_physics_has_the_block_at_the_grasp_and_after_the_release():
    from handloop.sim.configurations import BLOCK, SINK, SOURCE
    from handloop.sim.teacher import demonstrate

    lesson = demonstrate("crate_to_crate", config=3, seed=0)
    poses, scene = lesson.demo.object_poses, lesson.scene
    block, source, sink = scene.block(BLOCK), scene.container(SOURCE), scene.container(SINK)
    assert poses.seen_by == "sim truth"
    # Where it stood: the scene's layout to within its settling (a tenth of a millimetre), read from physics.
    laid = source.T_world @ block.T_container(source)
    assert np.linalg.norm(poses.grasp[:3, 3] - laid[:3, 3]) < 1e-3 and not np.allclose(poses.grasp, laid, atol=1e-6)
    # Where it came to rest: in the sink, on its floor.
    inside = g.inverse(sink.T_world) @ poses.placed
    assert np.all(np.abs(inside[:2, 3]) < np.asarray(sink.inner[:2]) / 2)
    assert inside[2, 3] == pytest.approx(sink.floor_z + block.size[2] / 2, abs=2e-3)
