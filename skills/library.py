"""The skill library: learned skills in one SQLite file, shared by teach-in and reproduction.

Per skill it holds the task description (task kind, source kind, sink kind, object), the rules
with their frames, Pi groups, sub-segments (DMP parameters) and gripper events, the original start
and goal poses, and the provenance (demonstration file and hash, time). Skills are looked up by
``(task kind, source kind, sink kind, object)`` and variant; a miss raises :class:`NoSkill`
("teach-in needed", paper 3.3). Every write is one transaction, so a process killed mid-write
leaves the library as it was. Schema: docs/skills.md.
"""

from __future__ import annotations

import json
import os
import sqlite3
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable

import numpy as np
import platformdirs

from handloop.executive.input_limits import parse_json

from .demonstration import DemonstrationError, TaskDescription
from .rules import (Provenance, LearnedSegment, Skill, SkillError, TaskKey, TaughtPose, TimelineStep, Variant, part_from_dict,
                    part_to_dict, pi_group)

SCHEMA_VERSION = 1
# A column added to version 1 since, nullable: a library written before gains it when it is first
# opened, and older handloops read a library with it as before (so the version stays 1).
ADDED_COLUMN = "taught_pose"
ENV_LIBRARY = "HANDLOOP_LIBRARY"

_SCHEMA = """
CREATE TABLE IF NOT EXISTS schema_version (version INTEGER NOT NULL);
CREATE TABLE IF NOT EXISTS skills (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    task_kind TEXT NOT NULL,
    source_kind TEXT NOT NULL,
    sink_kind TEXT NOT NULL,
    object TEXT NOT NULL,
    variant TEXT NOT NULL CHECK (variant IN ('segmented', 'unsegmented')),
    task TEXT NOT NULL,
    T_world_source TEXT NOT NULL,
    T_world_sink TEXT NOT NULL,
    start_pose TEXT NOT NULL,
    goal_pose TEXT NOT NULL,
    timeline TEXT NOT NULL,
    demo_path TEXT NOT NULL,
    demo_sha256 TEXT NOT NULL,
    learned_at TEXT NOT NULL,
    segmentation TEXT NOT NULL,
    taught_pose TEXT,
    UNIQUE (task_kind, source_kind, sink_kind, object, variant)
);
CREATE TABLE IF NOT EXISTS rules (
    skill_id INTEGER NOT NULL REFERENCES skills(id) ON DELETE CASCADE,
    seq INTEGER NOT NULL,
    step TEXT NOT NULL,
    frame TEXT NOT NULL CHECK (frame IN ('source', 'sink', 'world')),
    pi_group TEXT NOT NULL,
    t_start REAL NOT NULL,
    t_end REAL NOT NULL,
    PRIMARY KEY (skill_id, step)
);
CREATE TABLE IF NOT EXISTS parts (
    skill_id INTEGER NOT NULL,
    step TEXT NOT NULL,
    seq INTEGER NOT NULL,
    kind TEXT NOT NULL CHECK (kind IN ('motion', 'gripper')),
    name TEXT NOT NULL,
    params TEXT NOT NULL,
    PRIMARY KEY (skill_id, step, seq),
    FOREIGN KEY (skill_id, step) REFERENCES rules(skill_id, step) ON DELETE CASCADE
);
"""


class LibraryError(RuntimeError):
    """The library file cannot be used (not SQLite, other schema version, locked, ...)."""


class NoSkill(LookupError):
    """No skill for a task description: a teach-in is needed (paper 3.3)."""


def default_library_path() -> Path:
    """``$HANDLOOP_LIBRARY`` if set, else ``skills.db`` in the user's data dir for handloop."""
    env = os.environ.get(ENV_LIBRARY)
    if env:
        return Path(env)
    return platformdirs.user_data_path("handloop") / "skills.db"


@dataclass(frozen=True)
class SkillSummary:
    """One row of ``skills list``."""

    id: int
    key: TaskKey
    variant: str
    steps: tuple[str, ...]
    learned_at: str
    demo_path: str
    segmentation: str

    def to_dict(self) -> dict[str, Any]:
        return {"id": self.id, "key": str(self.key), "task_kind": self.key.task_kind,
                "source_kind": self.key.source_kind, "sink_kind": self.key.sink_kind,
                "object": self.key.object, "variant": self.variant, "rules": list(self.steps),
                "learned_at": self.learned_at, "demo_path": self.demo_path,
                "segmentation": self.segmentation}


class SkillLibrary:
    """A skill library file (created with its schema on first use)."""

    def __init__(self, path: str | os.PathLike[str] | None = None) -> None:
        self.path = Path(path) if path is not None else default_library_path()
        if path is None:
            # Only the default place is made on first use: a mistyped --library must not create
            # folders, it must say that its folder is not there.
            try:
                self.path.parent.mkdir(parents=True, exist_ok=True)
            except OSError as e:
                raise LibraryError(f"{self.path}: cannot open: {e}") from None
        elif not self.path.parent.is_dir():
            raise LibraryError(f"{self.path}: cannot open: folder {self.path.parent} does not exist")
        try:
            self._db = sqlite3.connect(self.path, timeout=10.0, isolation_level=None)
        except (OSError, sqlite3.Error) as e:
            raise LibraryError(f"{self.path}: cannot open: {e}") from None
        self._db.execute("PRAGMA foreign_keys = ON")
        self._check_schema()

    # ------------------------------------------------------------ schema

    def _check_schema(self) -> None:
        with self._reading("not an SQLite skill library"):
            tables = self._tables()
        if not tables:
            self._create()
            with self._reading("not an SQLite skill library"):
                tables = self._tables()
        if "schema_version" not in tables:
            raise LibraryError(f"{self.path}: not a handloop skill library (no schema_version table)")
        with self._reading("not a handloop skill library"):
            rows = self._db.execute("SELECT version FROM schema_version").fetchall()
        found = rows[0][0] if len(rows) == 1 else None
        if found != SCHEMA_VERSION:
            raise LibraryError(f"{self.path}: skill library schema version {found}, this handloop reads version {SCHEMA_VERSION}")
        with self._reading("not a handloop skill library"):
            for table, columns in _COLUMNS.items():
                have = {r[1] for r in self._db.execute(f"PRAGMA table_info({table})")}
                missing = [c for c in columns if c not in have]
                if missing:
                    what = f"no table {table!r}" if not have else f"table {table!r} lacks column {missing[0]!r}"
                    raise LibraryError(f"{self.path}: not a handloop skill library of version {SCHEMA_VERSION} ({what})")
        self._add_column()

    def _add_column(self) -> None:
        """Give a library written before the column added since (``taught_pose``, nullable): its
        skills then record no taught object pose. A library that cannot be written is read as it is."""
        def has() -> bool:
            with self._reading("not a handloop skill library"):
                return ADDED_COLUMN in {r[1] for r in self._db.execute("PRAGMA table_info(skills)")}

        if not has():
            try:
                with self._transaction():
                    if not has():  # (another process may have been first)
                        self._db.execute(f"ALTER TABLE skills ADD COLUMN {ADDED_COLUMN} TEXT")
            except LibraryError:  # read-only: its skills are read without what they could not record
                pass
        self._taught_pose = ADDED_COLUMN if has() else "NULL"

    def _tables(self) -> set[str]:
        return {r[0] for r in self._db.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}

    def _create(self) -> None:
        # Several processes may find the same new file empty at once: the first to hold the
        # write lock creates the schema, the others then find it there (IF NOT EXISTS) and
        # must not add a second version row.
        with self._transaction():
            if "schema_version" in self._tables():
                return
            # executescript would commit on its own; run the statements inside our transaction.
            for statement in filter(str.strip, _SCHEMA.split(";")):
                self._db.execute(statement)
            self._db.execute("INSERT INTO schema_version (version) VALUES (?)", (SCHEMA_VERSION,))

    def _reading(self, what: str = "cannot read the skill library") -> _Reading:
        return _Reading(self.path, what)

    def _transaction(self) -> _Transaction:
        return _Transaction(self._db, self.path)

    def close(self) -> None:
        self._db.close()

    def __enter__(self) -> SkillLibrary:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------ writes

    def add(self, *skills: Skill) -> list[int]:
        """Store skills in one transaction, replacing any with the same key and variant.

        Returns their ids (also set on the skill objects once the transaction has committed).
        """
        ids: list[int] = []
        with self._transaction():
            for skill in skills:
                ids.append(self._insert(skill))
        for skill, i in zip(skills, ids):
            skill.id = i
        return ids

    def _insert(self, skill: Skill) -> int:
        key = skill.key
        self._db.execute(
            "DELETE FROM skills WHERE task_kind = ? AND source_kind = ? AND sink_kind = ? AND object = ? AND variant = ?",
            (key.task_kind, key.source_kind, key.sink_kind, key.object, skill.variant),
        )
        p = skill.provenance
        cur = self._db.execute(
            "INSERT INTO skills (task_kind, source_kind, sink_kind, object, variant, task, T_world_source,"
            " T_world_sink, start_pose, goal_pose, timeline, demo_path, demo_sha256, learned_at, segmentation, taught_pose)"
            " VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
            (key.task_kind, key.source_kind, key.sink_kind, key.object, skill.variant,
             _js(skill.task.to_dict()), _js(skill.T_world_source.tolist()), _js(skill.T_world_sink.tolist()),
             _js(skill.start_pose.tolist()), _js(skill.goal_pose.tolist()),
             _js([s.to_dict() for s in skill.timeline]), p.demo_path, p.demo_sha256, p.learned_at, p.segmentation,
             None if skill.taught_pose is None else _js(skill.taught_pose.to_dict())),
        )
        skill_id = int(cur.lastrowid)
        for seq, rule in enumerate(skill.rules):
            self._db.execute(
                "INSERT INTO rules (skill_id, seq, step, frame, pi_group, t_start, t_end) VALUES (?, ?, ?, ?, ?, ?, ?)",
                (skill_id, seq, rule.step, rule.frame, pi_group(rule.step), rule.t_start, rule.t_end),
            )
            for k, (name, part) in enumerate(zip(rule.part_names(), rule.parts)):
                self._insert_part(skill_id, rule.step, k, name, part_to_dict(part))
        return skill_id

    def _insert_part(self, skill_id: int, step: str, seq: int, name: str, part: dict[str, Any]) -> None:
        kind, params = next(iter(part.items()))
        self._db.execute(
            "INSERT INTO parts (skill_id, step, seq, kind, name, params) VALUES (?, ?, ?, ?, ?, ?)",
            (skill_id, step, seq, kind, name, _js(params)),
        )

    def remove(self, skill_id: int) -> None:
        with self._transaction():
            cur = self._db.execute("DELETE FROM skills WHERE id = ?", (skill_id,))
            if cur.rowcount == 0:
                raise NoSkill(f"no skill with id {skill_id} in {self.path}")

    # ------------------------------------------------------------ reads

    def summaries(self) -> list[SkillSummary]:
        with self._reading():
            return self._summaries()

    def _summaries(self) -> list[SkillSummary]:
        rows = self._db.execute(
            "SELECT id, task_kind, source_kind, sink_kind, object, variant, learned_at, demo_path, segmentation"
            " FROM skills ORDER BY id"
        ).fetchall()
        steps: dict[int, list[str]] = {}
        for sid, step in self._db.execute("SELECT skill_id, step FROM rules ORDER BY skill_id, seq"):
            steps.setdefault(sid, []).append(step)
        return [
            SkillSummary(r[0], TaskKey(r[1], r[2], r[3], r[4]), r[5], tuple(steps.get(r[0], ())), r[6], r[7], r[8])
            for r in rows
        ]

    def get(self, skill_id: int) -> Skill:
        with self._reading():
            return self._get(skill_id)

    def _get(self, skill_id: int) -> Skill:
        row = self._db.execute(
            "SELECT id, variant, task, T_world_source, T_world_sink, start_pose, goal_pose, timeline,"
            f" demo_path, demo_sha256, learned_at, segmentation, {self._taught_pose} FROM skills WHERE id = ?", (skill_id,)
        ).fetchone()
        if row is None:
            raise NoSkill(f"no skill with id {skill_id} in {self.path}")
        return self._skill(row)

    def lookup(self, task_kind: str, source_kind: str, sink_kind: str, object: str,
               variant: Variant = "segmented") -> Skill:
        """The skill for a task description, or :class:`NoSkill` ("teach-in needed")."""
        with self._reading():
            row = self._db.execute(
                "SELECT id FROM skills WHERE task_kind = ? AND source_kind = ? AND sink_kind = ? AND object = ?"
                " AND variant = ?", (task_kind, source_kind, sink_kind, object, variant),
            ).fetchone()
        if row is None:
            what = TaskKey(task_kind, source_kind, sink_kind, object).describe()
            extra = "" if variant == "segmented" else f" ({variant})"
            raise NoSkill(f"no skill for {what}{extra}: teach-in needed")
        return self.get(int(row[0]))

    def find(self, key: TaskKey, variant: Variant = "segmented") -> Skill:
        return self.lookup(key.task_kind, key.source_kind, key.sink_kind, key.object, variant)

    def _skill(self, row: tuple[Any, ...]) -> Skill:
        sid = int(row[0])
        where = f"{self.path}: skill {sid}"
        try:
            rules = []
            for step, frame, t_start, t_end in self._db.execute(
                "SELECT step, frame, t_start, t_end FROM rules WHERE skill_id = ? ORDER BY seq", (sid,)
            ).fetchall():
                parts = [
                    part_from_dict({kind: _object(_json(params, f"{step} part"), f"{step} part")})
                    for kind, params in self._db.execute(
                        "SELECT kind, params FROM parts WHERE skill_id = ? AND step = ? ORDER BY seq", (sid, step)
                    )
                ]
                rules.append(LearnedSegment(step, frame, parts, _finite(t_start, f"rule {step} t_start"),
                                  _finite(t_end, f"rule {step} t_end")))
            timeline = _json(row[7], "timeline")
            if not isinstance(timeline, list):
                raise SkillError("timeline is not a list")
            return Skill(
                task=TaskDescription.from_dict(_json(row[2], "task")),
                variant=row[1],
                rules=rules,
                T_world_source=_pose(_json(row[3], "T_world_source"), "T_world_source"),
                T_world_sink=_pose(_json(row[4], "T_world_sink"), "T_world_sink"),
                start_pose=_pose(_json(row[5], "start_pose"), "start_pose"),
                goal_pose=_pose(_json(row[6], "goal_pose"), "goal_pose"),
                timeline=[TimelineStep.from_dict(_object(s, f"timeline[{i}]")) for i, s in enumerate(timeline)],
                provenance=Provenance(*(_text(v, n) for v, n in zip(row[8:12], _PROVENANCE))),
                id=sid,
                taught_pose=None if row[12] is None else TaughtPose.from_dict(_object(_json(row[12], "taught_pose"), "taught_pose")),
            )
        # The rows are data from a file: any shape error in them is a malformed skill, not a bug.
        except (SkillError, DemonstrationError, ValueError, KeyError, TypeError, IndexError, AttributeError,
                OverflowError) as e:
            raise LibraryError(f"{where} is malformed: {e}") from None

    def skills(self, ids: Iterable[int] | None = None) -> list[Skill]:
        return [self.get(i) for i in (ids if ids is not None else [s.id for s in self.summaries()])]


class _Reading:
    """Turns any SQLite error while reading (a corrupt page, a foreign schema) into LibraryError."""

    def __init__(self, path: Path, what: str) -> None:
        self._path = path
        self._what = what

    def __enter__(self) -> None:
        return None

    def __exit__(self, exc_type: type | None, exc: BaseException | None, tb: object) -> None:
        if isinstance(exc, sqlite3.Error):
            raise LibraryError(f"{self._path}: {self._what} ({exc})") from None


class _Transaction:
    """``BEGIN IMMEDIATE`` ... ``COMMIT``, or ``ROLLBACK`` on any exception."""

    def __init__(self, db: sqlite3.Connection, path: Path) -> None:
        self._db = db
        self._path = path

    def __enter__(self) -> None:
        try:
            self._db.execute("BEGIN IMMEDIATE")
        except sqlite3.Error as e:
            raise LibraryError(f"{self._path}: cannot write ({e})") from None

    def __exit__(self, exc_type: type | None, exc: BaseException | None, tb: object) -> None:
        if exc_type is None:
            try:
                self._db.execute("COMMIT")
            except sqlite3.Error as e:
                self._rollback()
                raise LibraryError(f"{self._path}: write failed ({e})") from None
        else:
            self._rollback()
            if isinstance(exc, sqlite3.Error):
                raise LibraryError(f"{self._path}: write failed ({exc})") from exc

    def _rollback(self) -> None:
        # A failed COMMIT may already have rolled back (SQLite does so on some errors); then
        # there is nothing to undo, and the error that matters is the one being reported.
        if self._db.in_transaction:
            try:
                self._db.execute("ROLLBACK")
            except sqlite3.Error:
                pass


_PROVENANCE = ("demo_path", "demo_sha256", "learned_at", "segmentation")

# The columns this version reads, per table (a library of another schema lacks some).
_COLUMNS = {
    "skills": ("id", "task_kind", "source_kind", "sink_kind", "object", "variant", "task", "T_world_source",
               "T_world_sink", "start_pose", "goal_pose", "timeline", "demo_path", "demo_sha256",
               "learned_at", "segmentation"),
    "rules": ("skill_id", "seq", "step", "frame", "pi_group", "t_start", "t_end"),
    "parts": ("skill_id", "step", "seq", "kind", "name", "params"),
}


def _js(v: Any) -> str:
    try:
        return json.dumps(v, separators=(",", ":"), allow_nan=False)
    except ValueError:  # NaN or infinity: a skill that could only drive the robot astray
        raise SkillError("refusing to store a skill with a non-finite number") from None


def _json(value: Any, column: str) -> Any:
    """A JSON column's value; anything but finite JSON text within the limits is malformed."""
    if not isinstance(value, str):
        raise SkillError(f"{column} is {type(value).__name__}, not JSON text")
    return parse_json(value, SkillError, column, finite=True)


def _object(value: Any, name: str) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise SkillError(f"{name} is a JSON {type(value).__name__}, not an object")
    return value


def _finite(value: Any, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value):
        raise SkillError(f"{name} is {value!r}, not a finite number")
    return float(value)


def _pose(value: Any, name: str) -> np.ndarray:
    T = np.asarray(value, float)
    if T.shape != (4, 4):
        raise SkillError(f"{name} has shape {T.shape}, expected (4, 4)")
    return T


def _text(value: Any, name: str) -> str:
    if not isinstance(value, str):
        raise SkillError(f"{name} is {type(value).__name__}, not text")
    return value
