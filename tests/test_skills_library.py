"""The SQLite skill library: round trip, lookup, replacement, schema checks, atomic writes."""

from __future__ import annotations

import os
import signal
import sqlite3
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
from skills_synth import make_demo

from handloop.skills.learn import learn
from handloop.skills.library import SCHEMA_VERSION, LibraryError, NoSkill, SkillLibrary, default_library_path
from handloop.skills.rules import MotionPrimitive

# The repository (for the test helpers), not the installed package: CI installs non-editable.
ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def learned():
    return learn(make_demo("box_to_box"), demo_path="/demos/box.json", demo_sha256="ab" * 32)


def test_round_trip_keeps_everything(tmp_path: Path, learned):
    lib = SkillLibrary(tmp_path / "skills.db")
    sid, bid = lib.add(learned.skill, learned.baseline)
    assert learned.skill.id == sid and learned.baseline.id == bid
    back = SkillLibrary(tmp_path / "skills.db").get(sid)
    orig = learned.skill
    assert back.key == orig.key and back.variant == "segmented" and back.steps == orig.steps
    assert back.groups() == orig.groups()
    assert back.groups()["pick"] == ["pre_source", "approach", "pickup"]
    assert back.provenance == orig.provenance
    assert np.array_equal(back.T_world_source, orig.T_world_source)
    assert np.array_equal(back.start_pose, orig.start_pose) and np.array_equal(back.goal_pose, orig.goal_pose)
    assert back.timeline == orig.timeline
    for a, b in zip(orig.rules, back.rules):
        assert (a.step, a.frame, a.t_start, a.t_end) == (b.step, b.frame, b.t_start, b.t_end)
        assert len(a.parts) == len(b.parts)
        for pa, pb in zip(a.parts, b.parts):
            if isinstance(pa, MotionPrimitive):
                assert (pa.name, pa.samples, pa.error_mm) == (pb.name, pb.samples, pb.error_mm)
                goal = pa.goal.copy()
                goal[:3, 3] += 0.05
                assert np.array_equal(pa.rollout(goal=goal)[1], pb.rollout(goal=goal)[1])
            else:
                assert pa == pb


def test_schema_has_a_version_table(tmp_path: Path):
    SkillLibrary(tmp_path / "skills.db").close()
    db = sqlite3.connect(tmp_path / "skills.db")
    assert db.execute("SELECT version FROM schema_version").fetchall() == [(SCHEMA_VERSION,)]
    tables = {r[0] for r in db.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
    assert {"skills", "rules", "parts", "schema_version"} <= tables


def test_lookup_hit_and_miss(tmp_path: Path, learned):
    lib = SkillLibrary(tmp_path / "skills.db")
    lib.add(learned.skill, learned.baseline)
    hit = lib.lookup("box_to_box", "box", "box", "block_1")
    assert hit.id == learned.skill.id
    assert lib.lookup("box_to_box", "box", "box", "block_1", variant="unsegmented").id == learned.baseline.id
    with pytest.raises(NoSkill, match=r"^no skill for crate_to_crate \(crate -> box, object block_1\): teach-in needed$"):
        lib.lookup("crate_to_crate", "crate", "box", "block_1")
    with pytest.raises(NoSkill, match="no skill with id 999"):
        lib.get(999)


def test_learning_again_replaces_the_skill(tmp_path: Path, learned):
    lib = SkillLibrary(tmp_path / "skills.db")
    lib.add(learned.skill, learned.baseline)
    again = learn(make_demo("box_to_box", seed=3, uneven=0.2))
    lib.add(again.skill, again.baseline)
    rows = lib.summaries()
    assert len(rows) == 2 and {r.variant for r in rows} == {"segmented", "unsegmented"}
    assert lib.lookup("box_to_box", "box", "box", "block_1").id == again.skill.id
    assert rows[0].steps == tuple(again.skill.steps)


def test_remove(tmp_path: Path, learned):
    lib = SkillLibrary(tmp_path / "skills.db")
    sid, bid = lib.add(learned.skill, learned.baseline)
    lib.remove(sid)
    assert [r.id for r in lib.summaries()] == [bid]
    with pytest.raises(NoSkill):
        lib.remove(sid)
    db = sqlite3.connect(tmp_path / "skills.db")
    assert db.execute("SELECT COUNT(*) FROM parts WHERE skill_id = ?", (sid,)).fetchone() == (0,)


def test_bad_library_files(tmp_path: Path):
    junk = tmp_path / "junk.db"
    junk.write_bytes(b"this is not sqlite" * 100)
    with pytest.raises(LibraryError, match="junk.db: not an SQLite skill library"):
        SkillLibrary(junk)
    other = tmp_path / "other.db"
    sqlite3.connect(other).execute("CREATE TABLE people (name TEXT)")
    with pytest.raises(LibraryError, match="not a handloop skill library"):
        SkillLibrary(other)
    newer = tmp_path / "newer.db"
    SkillLibrary(newer).close()
    db = sqlite3.connect(newer)
    db.execute("UPDATE schema_version SET version = 99")
    db.commit()
    db.close()
    with pytest.raises(LibraryError, match="schema version 99, this handloop reads version 1"):
        SkillLibrary(newer)


def test_default_path_is_in_the_user_data_dir(monkeypatch: pytest.MonkeyPatch, tmp_path: Path):
    monkeypatch.delenv("HANDLOOP_LIBRARY", raising=False)
    path = default_library_path()
    assert path.name == "skills.db" and path.parent.name == "handloop"
    monkeypatch.setenv("HANDLOOP_LIBRARY", str(tmp_path / "x.db"))
    assert default_library_path() == tmp_path / "x.db"


_WRITER = textwrap.dedent("""
    import sys, time
    sys.path[:0] = [{root!r}, {tests!r}]
    from pathlib import Path
    from skills_synth import make_demo
    from handloop.skills.learn import learn
    from handloop.skills.library import SkillLibrary

    res = learn(make_demo("box_to_box", seed=7))
    lib = SkillLibrary({db!r})
    original = SkillLibrary._insert_part
    count = [0]

    def slow_insert(self, *args):
        original(self, *args)
        count[0] += 1
        if count[0] == 5:  # well inside the transaction: the skill row and some parts exist
            Path({marker!r}).write_text("mid-write")
            time.sleep(60)

    SkillLibrary._insert_part = slow_insert
    lib.add(res.skill, res.baseline)
    Path({marker!r}).write_text("finished")
""")


def test_a_writer_killed_mid_write_leaves_the_library_as_it_was(tmp_path: Path, learned):
    db = tmp_path / "skills.db"
    lib = SkillLibrary(db)
    lib.add(learned.skill)
    before = [r.to_dict() for r in lib.summaries()]
    lib.close()
    marker = tmp_path / "marker"
    script = _WRITER.format(root=str(ROOT), tests=str(ROOT / "tests"), db=str(db), marker=str(marker))
    child = subprocess.Popen([sys.executable, "-c", script], stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 60
        while not marker.exists():
            assert child.poll() is None, child.stderr.read().decode()
            assert time.monotonic() < deadline, "writer never reached the middle of its write"
            time.sleep(0.05)
        assert marker.read_text() == "mid-write"
        os.kill(child.pid, signal.SIGKILL)
        child.wait(10)
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
    assert child.returncode == -signal.SIGKILL
    after = SkillLibrary(db)
    assert [r.to_dict() for r in after.summaries()] == before
    assert after.get(learned.skill.id).steps == learned.skill.steps
    check = sqlite3.connect(db)
    assert check.execute("PRAGMA integrity_check").fetchone() == ("ok",)
    assert check.execute("SELECT COUNT(*) FROM skills").fetchone() == (1,)
    check.close()
    # ...and it is writable again.
    again = learn(make_demo("crate_to_crate"))
    after.add(again.skill)
    assert len(after.summaries()) == 2


def test_a_library_path_in_a_missing_folder_is_refused_and_no_folder_is_made(tmp_path):
    missing = tmp_path / "no" / "such"
    with pytest.raises(LibraryError, match="does not exist"):
        SkillLibrary(missing / "skills.db")
    assert not (tmp_path / "no").exists()
