"""The marker registry: which ArUco marker is printed where, on which container.

Perception turns a detected marker id into geometry through this table: the container it belongs
to (id and kind), the printed size, and the marker's centre frame in the container frame (z out
of the printed face, x to the right of the printed image, y up the image, as
:class:`~executive.scene.MarkerSpec`). Containers are listed even when none of their markers is
registered, so that perception can report them as not seen rather than forget them. The cell's
surveyed reference markers (``references``, ``T`` in the world frame) check the camera's
calibration (:mod:`executive.perception.reference`).
File format ``handloop.markers`` version 1 (JSON), documented in docs/perception.md.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from handloop.executive.perception.jsonfile import check_header, check_rigid, read_json, write_json
from handloop.executive.scene import KINDS, Scene

FORMAT = "handloop.markers"
VERSION = 1
DICTIONARY = "DICT_4X4_50"
REFERENCE = "reference"  # the "container" of a reference marker: the world (table) itself


class RegistryError(ValueError):
    """A marker registry that cannot be used; the message names the file and entry."""


@dataclass(frozen=True)
class MarkerEntry:
    """One registered marker: ``T`` is its centre frame in container ``container``'s frame."""

    id: int
    container: str
    kind: str
    size: float
    T: np.ndarray

    def corners(self) -> np.ndarray:
        """The printed square's corners (4, 3) in the container frame, in ArUco's order (read-only:
        computed once per entry, as every fit of every frame asks for them).

        ArUco reports corners clockwise from the printed image's top left: top left, top right,
        bottom right, bottom left, which is also what ``SOLVEPNP_IPPE_SQUARE`` expects.
        """
        return self._corners

    @functools.cached_property
    def _corners(self) -> np.ndarray:
        c = (self.T @ np.column_stack([self.square, np.ones(4)]).T).T[:, :3]
        c.flags.writeable = False
        return c

    @functools.cached_property
    def square(self) -> np.ndarray:
        """:func:`marker_corners` of the marker's size (read-only, computed once)."""
        c = marker_corners(self.size)
        c.flags.writeable = False
        return c


def marker_corners(size: float) -> np.ndarray:
    """Corners (4, 3) of a square of edge ``size`` in its own frame, ArUco order."""
    h = size / 2
    return np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])


@dataclass
class MarkerRegistry:
    """All markers of a scene, plus every container (id -> kind) they may belong to."""

    containers: dict[str, str]
    markers: list[MarkerEntry] = field(default_factory=list)
    dictionary: str = DICTIONARY
    references: list[MarkerEntry] = field(default_factory=list)  # container REFERENCE, T in the world

    def __post_init__(self) -> None:
        seen: dict[int, str] = {}
        for m in self.markers + self.references:
            if m.id in seen:
                raise RegistryError(f"marker {m.id} is registered twice (on {seen[m.id]!r} and {m.container!r})")
            if m.container not in self.containers and m.container != REFERENCE:
                raise RegistryError(f"marker {m.id} belongs to unknown container {m.container!r}")
            if not (np.isfinite(m.size) and m.size > 0):
                raise RegistryError(f"marker {m.id}: size must be a positive finite number, got {m.size}")
            seen[m.id] = m.container

    @classmethod
    def from_scene(cls, scene: Scene) -> "MarkerRegistry":
        """The registry a scene description implies (its containers' ``markers``)."""
        return cls(
            containers={c.id: c.kind for c in scene.containers},
            markers=[MarkerEntry(m.id, c.id, c.kind, float(m.size), np.asarray(m.T, float)) for c in scene.containers for m in c.markers],
            references=[MarkerEntry(m.id, REFERENCE, "", float(m.size), np.asarray(m.T, float)) for m in scene.references],
        )

    def entry(self, marker_id: int) -> MarkerEntry | None:
        """The entry of a marker id, or None for a marker this registry does not know."""
        for m in self.markers:
            if m.id == marker_id:
                return m
        return None

    def of(self, container: str) -> list[MarkerEntry]:
        """The markers registered on one container."""
        return [m for m in self.markers if m.container == container]

    # --- file format ------------------------------------------------------------------
    def to_dict(self) -> dict:
        return {
            "format": FORMAT, "version": VERSION, "dictionary": self.dictionary,
            "containers": [{"id": cid, "kind": kind} for cid, kind in self.containers.items()],
            "markers": [{"id": m.id, "container": m.container, "size": m.size, "T": np.asarray(m.T).tolist()} for m in self.markers],
            "references": [{"id": m.id, "size": m.size, "T": np.asarray(m.T).tolist()} for m in self.references],
        }

    @classmethod
    def from_dict(cls, d: dict, where: str = "markers") -> "MarkerRegistry":
        check_header(d, FORMAT, VERSION, RegistryError, where)
        if d.get("dictionary", DICTIONARY) != DICTIONARY:
            raise RegistryError(f"{where}: dictionary must be {DICTIONARY!r}, got {d.get('dictionary')!r}")
        for name in ("containers", "markers", "references"):
            if not isinstance(d.get(name, []), list):
                raise RegistryError(f"{where}: {name} must be a list")
        containers: dict[str, str] = {}
        for i, c in enumerate(d.get("containers", [])):
            if not isinstance(c, dict) or "id" not in c:
                raise RegistryError(f"{where}: containers[{i}] needs an 'id'")
            if not isinstance(c.get("kind"), str) or c["kind"] not in KINDS:
                raise RegistryError(f"{where}: containers[{i}].kind must be one of {KINDS}, got {c.get('kind')!r}")
            containers[str(c["id"])] = c["kind"]
        markers = [_entry(m, f"{where}: markers[{i}]", containers) for i, m in enumerate(d.get("markers", []))]
        references = [_entry({**m, "container": REFERENCE} if isinstance(m, dict) else m, f"{where}: references[{i}]", containers)
                      for i, m in enumerate(d.get("references", []))]
        try:
            return cls(containers, markers, references=references)
        except RegistryError as e:
            raise RegistryError(f"{where}: {e}") from None

    def save(self, path: str | Path) -> None:
        write_json(path, self.to_dict())

    @classmethod
    def load(cls, path: str | Path) -> "MarkerRegistry":
        return cls.from_dict(read_json(path, RegistryError), where=str(path))


def _entry(m: object, where: str, containers: dict[str, str]) -> MarkerEntry:
    """One marker of a registry file (``where`` names it in errors)."""
    try:
        cid = str(m["container"])  # type: ignore[index]
        T = np.asarray(m["T"], float)  # type: ignore[index]
        entry = MarkerEntry(int(m["id"]), cid, containers.get(cid, ""), float(m["size"]), T)  # type: ignore[index]
    except KeyError as e:
        raise RegistryError(f"{where} is missing field {e.args[0]!r}") from None
    except (TypeError, ValueError, OverflowError) as e:
        raise RegistryError(f"{where}: {e}") from None
    if T.shape != (4, 4):
        raise RegistryError(f"{where}.T must be a 4x4 matrix, got shape {T.shape}")
    check_rigid(T, RegistryError, f"{where}.T")
    return entry
