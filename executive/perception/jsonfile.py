"""Reading and writing perception's JSON files, with errors that name the file, line and field."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from handloop.executive.input_limits import parse_json, read_limited


def read_json(path: str | Path, error: type[ValueError]) -> dict:
    """A JSON file's content, or ``error`` naming the file (and line) that is missing, broken or
    beyond the limits of :mod:`executive.limits`."""
    d = parse_json(read_limited(path, "MAX_SMALL_JSON_BYTES", error), error, str(path))
    if not isinstance(d, dict):
        raise error(f"{path}: expected a JSON object at the top level")
    return d


def write_json(path: str | Path, d: dict) -> None:
    """Write one of perception's files (indented, so that a person can read and edit it)."""
    Path(path).write_text(json.dumps(d, indent=1))


def check_header(d: dict, fmt: str, version: int, error: type[ValueError], where: str) -> None:
    """Refuse a file of another format or of a version this handloop does not read."""
    if d.get("format") != fmt:
        raise error(f"{where}: format must be {fmt!r}, got {d.get('format')!r}")
    if d.get("version") != version:
        raise error(f"{where}: version {d.get('version')!r} not supported (this handloop reads {version})")


def check_rigid(T: np.ndarray, error: type[ValueError], what: str) -> None:
    """Refuse a 4x4 transform whose rotation part is not a proper rotation."""
    if not np.all(np.isfinite(T)):
        raise error(f"{what} has a non-finite entry")
    R = T[:3, :3]
    if not np.allclose(R.T @ R, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
        raise error(f"{what}'s rotation is not a proper rotation matrix")
    if not np.array_equal(T[3], [0.0, 0.0, 0.0, 1.0]):
        raise error(f"{what}'s last row must be [0, 0, 0, 1], got {T[3].tolist()}")
