"""Skill libraries that are not what they claim, fail mid-write or are created by several writers
at once: each ends in a LibraryError naming the file and the reason, or in an intact library."""

from __future__ import annotations

import pickle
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
from handloop.skills.library import LibraryError, SkillLibrary
from handloop.skills.rules import SkillError


@pytest.fixture(scope="module")
def learned():
    return learn(make_demo("crate_to_crate"), demo_path="/demos/crate.json", demo_sha256="cd" * 32)


@pytest.fixture()
def library(tmp_path: Path, learned) -> tuple[Path, int]:
    path = tmp_path / "skills.db"
    with SkillLibrary(path) as lib:
        sid = lib.add(learned.skill)[0]
    return path, sid


def _sql(path: Path, *statements: str) -> None:
    db = sqlite3.connect(path)
    for s in statements:
        db.execute(s)
    db.commit()
    db.close()


def test_a_library_of_another_schema_is_refused(tmp_path: Path):
    other = tmp_path / "other.db"
    _sql(other, "CREATE TABLE schema_version (v TEXT)", "INSERT INTO schema_version VALUES ('x')")
    with pytest.raises(LibraryError, match="other.db: not a handloop skill library .*no such column: version"):
        SkillLibrary(other)
    two = tmp_path / "two.db"
    _sql(two, "CREATE TABLE schema_version (version INTEGER)", "INSERT INTO schema_version VALUES (1), (1)")
    with pytest.raises(LibraryError, match="two.db: skill library schema version None"):
        SkillLibrary(two)


def test_a_library_with_wrong_columns_is_refused_when_opened(library):
    path, _ = library
    _sql(path, "ALTER TABLE skills DROP COLUMN goal_pose")
    with pytest.raises(LibraryError, match="skills.db: not a handloop skill library of version 1 "
                                           r"\(table 'skills' lacks column 'goal_pose'\)"):
        SkillLibrary(path)
    _sql(path, "DROP TABLE parts")
    with pytest.raises(LibraryError, match=r"\(no table 'parts'\)|lacks column"):
        SkillLibrary(path)


def test_a_corrupt_page_is_a_library_error(library):
    path, sid = library
    data = bytearray(path.read_bytes())
    page = 4096 if len(data) % 4096 == 0 else 1024
    rng = np.random.default_rng(1)
    data[2 * page:] = rng.integers(0, 256, len(data) - 2 * page, dtype=np.uint8).tobytes()  # keep the schema page
    path.write_bytes(bytes(data))
    with pytest.raises(LibraryError, match="skills.db: "):
        lib = SkillLibrary(path)
        lib.summaries()
        lib.get(sid)


@pytest.mark.parametrize("statement, reason", [
    ("UPDATE parts SET params = '{\"a\": NaN}'", r"NaN is not a finite number"),
    ("UPDATE parts SET params = '" + "[" * 5000 + "'", "MAX_JSON_DEPTH"),
    ("UPDATE parts SET params = '5'", "part is a JSON int, not an object"),
    ("UPDATE parts SET params = X'00ff'", "part is bytes, not JSON text"),
    ("UPDATE skills SET T_world_source = '[[1, 0], [0, 1]]'", r"T_world_source has shape \(2, 2\)"),
    ("UPDATE skills SET start_pose = '[[1e999]]'", "too large for a float"),
    ("UPDATE skills SET timeline = '5'", "timeline is not a list"),
    ("UPDATE skills SET timeline = '[5]'", r"timeline\[0\] is a JSON int, not an object"),
    ("UPDATE skills SET task = '{\"kind\": " + "9" * 400 + "}'", "MAX_INTEGER_DIGITS"),
    ("UPDATE rules SET t_start = 'soon'", "t_start is 'soon', not a finite number"),
    ("UPDATE skills SET demo_path = X'00'", "demo_path is bytes, not text"),
])
def test_a_malformed_skill_is_a_library_error_naming_the_skill(library, statement: str, reason: str):
    path, sid = library
    _sql(path, statement)
    with pytest.raises(LibraryError, match=f"skills.db: skill {sid} is malformed: .*{reason}"):
        SkillLibrary(path).get(sid)


def test_a_skill_with_nan_is_not_stored(tmp_path: Path, learned):
    skill = pickle.loads(pickle.dumps(learned.skill))
    skill.start_pose = skill.start_pose.copy()
    skill.start_pose[0, 3] = np.nan
    lib = SkillLibrary(tmp_path / "skills.db")
    with pytest.raises(SkillError, match="non-finite"):
        lib.add(skill)
    assert lib.summaries() == []


def test_a_write_that_fills_the_disk_is_reported_as_such(tmp_path: Path, learned):
    """SQLite rolls back on its own when the disk is full; the ROLLBACK after it must not raise."""
    lib = SkillLibrary(tmp_path / "skills.db")
    pages = lib._db.execute("PRAGMA page_count").fetchone()[0]
    lib._db.execute(f"PRAGMA max_page_count = {pages + 3}")  # a disk with three pages left
    with pytest.raises(LibraryError, match="skills.db: write failed \\(database or disk is full\\)"):
        lib.add(learned.skill)
    assert lib.summaries() == [] and not lib._db.in_transaction


_FIRST_WRITER = textwrap.dedent("""
    import pickle, sys, time
    sys.path[:0] = [{tests!r}]
    from handloop.skills.library import SkillLibrary

    skill = pickle.loads(open({skill!r}, "rb").read())
    skill.task = type(skill.task)(**{{**vars(skill.task), "object_id": "block_" + sys.argv[1]}})
    create = SkillLibrary._create

    def slow_create(self):  # widen the window between finding the file empty and creating the schema
        time.sleep(0.5)
        create(self)

    SkillLibrary._create = slow_create
    while time.time() < {start!r}:  # all writers open the new file at the same moment
        time.sleep(0.001)
    SkillLibrary({db!r}).add(skill)
""")


def test_several_first_writers_on_a_new_library_all_keep_their_skill(tmp_path: Path, learned):
    skill_file = tmp_path / "skill.pickle"
    skill_file.write_bytes(pickle.dumps(learned.skill))
    db = tmp_path / "new.db"
    n = 4
    script = _FIRST_WRITER.format(tests=str(Path(__file__).parent), skill=str(skill_file), db=str(db),
                                  start=time.time() + 3.0)
    writers = [subprocess.Popen([sys.executable, "-c", script, str(i)], stderr=subprocess.PIPE) for i in range(n)]
    errors = []
    for w in writers:
        _, err = w.communicate(timeout=120)
        if w.returncode != 0:
            errors.append(err.decode())
    assert errors == []
    lib = SkillLibrary(db)
    assert sorted(s.key.object for s in lib.summaries()) == [f"block_{i}" for i in range(n)]
    check = sqlite3.connect(db)
    assert check.execute("SELECT version FROM schema_version").fetchall() == [(1,)]
    check.close()
