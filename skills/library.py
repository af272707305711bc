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

from .demonstration import DemonstrationError, TaskDescription
from .rules import Provenance, LearnedSegment, Skill, SkillError, TaskKey, TimelineStep, Variant, part_from_dict, part_to_dict, pi_group

SCHEMA_VERSION = 1
ENV_LIBRARY = "HANDLOOP_LIBRARY"

_SCHEMA = """
CREATE TABLE schema_version (version INTEGER NOT NULL);
CREATE TABLE skills (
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
    UNIQUE (task_kind, source_kind, sink_kind, object, variant)
);
CREATE TABLE rules (
    skill_id INTEGER NOT NULL REFERENCES skills(id) ON DELETE CASCADE,
    seq INTEGER NOT NULL,
    step TEXT NOT NULL,
    frame TEXT NOT NULL CHECK (frame IN ('source', 'sink', 'world')),
    pi_group TEXT NOT NULL,
    t_start REAL NOT NULL,
    t_end REAL NOT NULL,
    PRIMARY KEY (skill_id, step)
);
CREATE TABLE parts (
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
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._db = sqlite3.connect(self.path, timeout=10.0, isolation_level=None)
        except (OSError, sqlite3.Error) as e:
            raise LibraryError(f"{self.path}: cannot open: {e}") from None
        self._db.execute("PRAGMA foreign_keys = ON")
        self._check_schema()

    # ------------------------------------------------------------ schema

    def _check_schema(self) -> None:
        try:
            tables = {r[0] for r in self._db.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
        except sqlite3.DatabaseError as e:
            raise LibraryError(f"{self.path}: not an SQLite skill library ({e})") from None
        if not tables:
            self._create()
            return
        if "schema_version" not in tables:
            raise LibraryError(f"{self.path}: not a handloop skill library (no schema_version table)")
        row = self._db.execute("SELECT version FROM schema_version").fetchone()
        if row is None or row[0] != SCHEMA_VERSION:
            found = None if row is None else row[0]
            raise LibraryError(f"{self.path}: skill library schema version {found}, this handloop reads version {SCHEMA_VERSION}")

    def _create(self) -> None:
        with self._transaction():
            # executescript would commit on its own; run the statements inside our transaction.
            for statement in filter(str.strip, _SCHEMA.split(";")):
                self._db.execute(statement)
            self._db.execute("INSERT INTO schema_version (version) VALUES (?)", (SCHEMA_VERSION,))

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
            " T_world_sink, start_pose, goal_pose, timeline, demo_path, demo_sha256, learned_at, segmentation)"
            " VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
            (key.task_kind, key.source_kind, key.sink_kind, key.object, skill.variant,
             _js(skill.task.to_dict()), _js(skill.T_world_source.tolist()), _js(skill.T_world_sink.tolist()),
             _js(skill.start_pose.tolist()), _js(skill.goal_pose.tolist()),
             _js([s.to_dict() for s in skill.timeline]), p.demo_path, p.demo_sha256, p.learned_at, p.segmentation),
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
        row = self._db.execute(
            "SELECT id, variant, task, T_world_source, T_world_sink, start_pose, goal_pose, timeline,"
            " demo_path, demo_sha256, learned_at, segmentation FROM skills WHERE id = ?", (skill_id,)
        ).fetchone()
        if row is None:
            raise NoSkill(f"no skill with id {skill_id} in {self.path}")
        return self._skill(row)

    def lookup(self, task_kind: str, source_kind: str, sink_kind: str, object: str,
               variant: Variant = "segmented") -> Skill:
        """The skill for a task description, or :class:`NoSkill` ("teach-in needed")."""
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
        try:
            rules = []
            for step, frame, t_start, t_end in self._db.execute(
                "SELECT step, frame, t_start, t_end FROM rules WHERE skill_id = ? ORDER BY seq", (sid,)
            ).fetchall():
                parts = [
                    part_from_dict({kind: json.loads(params)})
                    for kind, params in self._db.execute(
                        "SELECT kind, params FROM parts WHERE skill_id = ? AND step = ? ORDER BY seq", (sid, step)
                    )
                ]
                rules.append(LearnedSegment(step, frame, parts, float(t_start), float(t_end)))
            return Skill(
                task=TaskDescription.from_dict(json.loads(row[2])),
                variant=row[1],
                rules=rules,
                T_world_source=np.asarray(json.loads(row[3]), float),
                T_world_sink=np.asarray(json.loads(row[4]), float),
                start_pose=np.asarray(json.loads(row[5]), float),
                goal_pose=np.asarray(json.loads(row[6]), float),
                timeline=[TimelineStep.from_dict(s) for s in json.loads(row[7])],
                provenance=Provenance(row[8], row[9], row[10], row[11]),
                id=sid,
            )
        except (SkillError, DemonstrationError, ValueError, KeyError, TypeError) as e:
            raise LibraryError(f"{self.path}: skill {sid} is malformed: {e}") from None

    def skills(self, ids: Iterable[int] | None = None) -> list[Skill]:
        return [self.get(i) for i in (ids if ids is not None else [s.id for s in self.summaries()])]


class _Transaction:
    """``BEGIN IMMEDIATE`` ... ``COMMIT``, or ``ROLLBACK`` on any exception."""

    def __init__(self, db: sqlite3.Connection, path: Path) -> None:
        self._db = db
        self._path = path

    def __enter__(self) -> None:
        try:
            self._db.execute("BEGIN IMMEDIATE")
        except sqlite3.OperationalError as e:
            raise LibraryError(f"{self._path}: cannot write ({e})") from None

    def __exit__(self, exc_type: type | None, exc: BaseException | None, tb: object) -> None:
        if exc_type is None:
            try:
                self._db.execute("COMMIT")
            except sqlite3.Error as e:
                self._db.execute("ROLLBACK")
                raise LibraryError(f"{self._path}: write failed ({e})") from None
        else:
            self._db.execute("ROLLBACK")
            if isinstance(exc, sqlite3.Error):
                raise LibraryError(f"{self._path}: write failed ({exc})") from exc


def _js(v: Any) -> str:
    return json.dumps(v, separators=(",", ":"))
