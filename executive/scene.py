"""The scene description: table, containers (sources and sinks), blocks, markers and camera.

One description feeds every consumer so that they cannot disagree about geometry: the MuJoCo
builder (``sim``), the collision model (``executive.motion.collision``), the world state, the
perception layer and the scripted teacher. The file format (``handloop.scene`` version 1, JSON)
is documented in ``docs/scene.md``.

Frames. World = robot base, z up, table top at z = 0. A container's frame sits at the centre of
its footprint on the table, z up, x pointing from its front (the side a robot reaches in from)
to its back. Every part below is an axis-aligned box in its container's frame.

What a container of each kind is made of (crate, shelf, box) comes from the registry of
container kinds, :mod:`executive.container_kinds`.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Mapping

import numpy as np

from handloop.executive import geometry as g
from handloop.executive.container_kinds import KINDS, ContainerKind, UnknownKind, container_kind
from handloop.executive.input_limits import parse_json, read_limited

TAB_THICKNESS = 0.003
FORMAT = "handloop.scene"
VERSION = 1


class SceneError(ValueError):
    """A scene description that cannot be used; the message names the field."""


@dataclass(frozen=True)
class BoxPart:
    """A box-shaped part: ``half`` extents (m) at ``T`` in its parent's frame.

    ``name`` is globally unique (``crate_a/wall_left``); ``role`` tells collision rules what
    it is (floor, wall, board, lip, base, lid, handle, table).
    """

    name: str
    half: tuple[float, float, float]
    T: np.ndarray
    role: str


@dataclass(frozen=True)
class MarkerSpec:
    """An ArUco marker (dictionary ``DICT_4X4_50`` ids) printed flat on a container part.

    ``T`` is the marker's centre frame in the container frame: z out of the printed face,
    x to the right of the printed image, y up the image. ``size`` is the black square's edge (m).
    """

    id: int
    size: float
    T: np.ndarray


# A marker lying face up with its printed image upright as the overhead camera sees it: image x
# (right) along world -y, image y (up) along +x, face normal +z.
R_MARKER_FACE_UP = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])


def default_references() -> list[MarkerSpec]:
    """The cell's surveyed reference markers: printed flat on the table, ``T`` in the world frame.

    Four, at the corners of the camera's view of the workspace, where no container of the
    paper's configurations (series 1 and 2) stands; the far two are 6 cm, the largest that keeps
    clear of a shelf shifted 10 cm back. Perception measures the camera's pose from them
    (docs/perception.md, "The surveyed reference"). Ids 30-33, clear of the containers' (0-3) and the blocks' (40-49).
    """
    near, far = ((0.22, 0.45), (0.22, -0.45)), ((0.94, 0.35), (0.94, -0.35))
    return [MarkerSpec(i, size, g.transform(R_MARKER_FACE_UP, [x, y, 0.0]))
            for i, ((x, y), size) in enumerate([(p, 0.08) for p in near] + [(p, 0.06) for p in far], start=30)]


@dataclass(frozen=True)
class ContainerSpec:
    """A source or sink: its kind, its inner dimensions, and where the scene lays it out.

    Frozen: the geometry never changes at run time. ``pose`` is the *laid-out* placement (the
    teaching pose or a configured one): the sim builds the container there and the world state
    starts from it. Where a container is found at run time lives once, in the world state
    (``executive.world.ContainerState.T_world``), and is passed to whatever needs it.
    """

    id: str
    kind: str  # a name in the registry of container kinds
    pose: tuple[float, float, float]  # x, y (m), yaw (rad) on the table
    inner: tuple[float, float, float] = (0.20, 0.16, 0.08)  # length x, width y, height z (m)
    wall: float = 0.008
    elevation: float = 0.0  # shelf: height of the compartment floor's underside above the table
    lip: float = 0.0  # shelf: height of the lip at the front edge of the compartment floor
    capacity: int = 1
    tab: float = 0.12  # depth of the flat marker tab at the back (+x), lying on the table; 0: none
    markers: list[MarkerSpec] = field(default_factory=list)

    def __post_init__(self) -> None:
        try:
            container_kind(self.kind)
        except UnknownKind as e:
            raise SceneError(f"container {self.id!r}: {e}") from None

    @property
    def kind_entry(self) -> ContainerKind:
        """This container's entry in the registry of container kinds."""
        return container_kind(self.kind)

    @property
    def T_world(self) -> np.ndarray:
        """The laid-out pose as a transform (not the observed one: see the class docstring)."""
        return g.planar(*self.pose)

    @property
    def floor_z(self) -> float:
        """Height of the inner floor surface in the container frame."""
        return self.elevation + self.wall

    @property
    def outer(self) -> tuple[float, float, float]:
        """Outer half extents (x, y) and total height of the static body (without lid)."""
        l, w, _ = self.inner
        top = max(T[2, 3] + half[2] for _, half, T, _ in self.kind_entry.body(self))
        return (l / 2 + self.wall, w / 2 + self.wall, float(top))

    def parts(self) -> list[BoxPart]:
        """The static parts in the container frame (a lid is :meth:`lid_parts`)."""
        parts = [BoxPart(f"{self.id}/{n}", half, T, role) for n, half, T, role in self.kind_entry.body(self)]
        ox, oy = self.inner[0] / 2 + self.wall, self.inner[1] / 2 + self.wall
        name = self.id
        if self.tab > 0:
            # A plate on the table behind the container: the camera sees it past the walls.
            parts.append(BoxPart(f"{name}/tab", (self.tab / 2, oy, TAB_THICKNESS / 2), g.transform(p=[ox + self.tab / 2, 0, TAB_THICKNESS / 2]), "tab"))
        return parts

    def T_tab_top(self) -> np.ndarray:
        """Frame on the upper face of the marker tab, at its centre (z up)."""
        l, w, h = self.inner
        return g.transform(p=[l / 2 + self.wall + self.tab / 2, 0.0, TAB_THICKNESS])

    # --- the lid (kinds that have one) --------------------------------------------------
    @property
    def has_lid(self) -> bool:
        return self.kind_entry.has_lid

    @property
    def T_hinge(self) -> np.ndarray:
        """The hinge frame in the container frame: on the back top edge, y along the hinge axis.

        A lid angle ``a`` >= 0 turns the lid about the hinge's y axis by ``+a``, which lifts its
        front edge (the lid extends towards -x from the hinge).
        """
        l, w, h = self.inner
        return g.transform(p=[l / 2 + self.wall, 0.0, self.floor_z + h])

    def lid_parts(self) -> list[BoxPart]:
        """Lid plate and handle, in the hinge frame (lid closed: angle 0)."""
        lid = self.kind_entry.lid
        return [] if lid is None else [BoxPart(f"{self.id}/{n}", half, T, role) for n, half, T, role in lid(self)]

    def T_hinge_lid(self, angle: float) -> np.ndarray:
        """The lid's frame in the hinge frame at a lid angle (rad, 0 = closed)."""
        c, s = np.cos(angle), np.sin(angle)
        return g.transform(np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]))

    # --- volumes ----------------------------------------------------------------------
    def inner_volume(self) -> tuple[np.ndarray, np.ndarray]:
        """(lower, upper) corners of the inner space in the container frame."""
        lo, hi = self._inner_bounds()
        return np.array(lo), np.array(hi)

    def _inner_bounds(self) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        l, w, h = self.inner
        z0 = self.floor_z
        return (-l / 2, -w / 2, z0), (l / 2, w / 2, z0 + h)

    def contains_point(self, T_world: np.ndarray, p_world: np.ndarray, margin: float = 0.0) -> bool:
        """Whether a world point lies in the inner space (grown by ``margin`` metres) of this
        container standing at ``T_world``."""
        # Called for every block and container at every tick: plain floats, no 4x4 inverse.
        (r00, r01, r02, tx), (r10, r11, r12, ty), (r20, r21, r22, tz) = T_world[:3].tolist()
        px, py, pz = np.asarray(p_world, float)[:3].tolist()
        dx, dy, dz = px - tx, py - ty, pz - tz
        x, y, z = r00 * dx + r10 * dy + r20 * dz, r01 * dx + r11 * dy + r21 * dz, r02 * dx + r12 * dy + r22 * dz
        (x0, y0, z0), (x1, y1, z1) = self._inner_bounds()
        return x0 - margin <= x <= x1 + margin and y0 - margin <= y <= y1 + margin and z0 - margin <= z <= z1 + margin


@dataclass
class BlockSpec:
    """An object to be handled: a box of ``size`` (m) standing in container ``inside``."""

    id: str
    size: tuple[float, float, float] = (0.04, 0.04, 0.04)
    mass: float = 0.1
    inside: str = ""
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0)  # x, y (m), yaw (rad) in the container

    def T_container(self, container: ContainerSpec) -> np.ndarray:
        """The block's resting pose in its container's frame."""
        x, y, yaw = self.offset
        return g.planar(x, y, yaw, z=container.floor_z + self.size[2] / 2)


@dataclass
class CameraSpec:
    """A pinhole camera: position, the point it looks at, vertical field of view, resolution."""

    pos: tuple[float, float, float] = (0.55, 0.0, 1.0)
    target: tuple[float, float, float] = (0.55, 0.0, 0.0)
    up: tuple[float, float, float] = (1.0, 0.0, 0.0)
    fovy_deg: float = 50.0
    width: int = 640
    height: int = 480

    @property
    def T_world(self) -> np.ndarray:
        """Camera frame in the world, OpenCV convention: z forward, x right, y down the image."""
        z = np.subtract(self.target, self.pos)
        z = z / np.linalg.norm(z)
        x = np.cross(z, self.up)
        if np.linalg.norm(x) < 1e-9:
            raise SceneError("camera.up is parallel to the viewing direction")
        x /= np.linalg.norm(x)
        y = np.cross(z, x)
        return g.transform(np.column_stack([x, y, z]), np.array(self.pos))

    @property
    def K(self) -> np.ndarray:
        """Intrinsic matrix of the ideal (distortion-free) camera."""
        f = 0.5 * self.height / np.tan(np.radians(self.fovy_deg) / 2)
        # Pixel centres are at integer coordinates, so the optical centre is at (n - 1) / 2.
        return np.array([[f, 0, (self.width - 1) / 2], [0, f, (self.height - 1) / 2], [0, 0, 1.0]])


@dataclass
class TableSpec:
    """The table top: a box whose upper face is the plane z = 0."""

    x: tuple[float, float] = (-0.35, 1.05)
    y: tuple[float, float] = (-0.85, 0.85)
    thickness: float = 0.04

    def part(self) -> BoxPart:
        cx, cy = sum(self.x) / 2, sum(self.y) / 2
        half = ((self.x[1] - self.x[0]) / 2, (self.y[1] - self.y[0]) / 2, self.thickness / 2)
        return BoxPart("table", half, g.transform(p=[cx, cy, -self.thickness / 2]), "table")


@dataclass
class Scene:
    """Everything on the table, as taught or as found at reproduction."""

    containers: list[ContainerSpec]
    blocks: list[BlockSpec]
    table: TableSpec = field(default_factory=TableSpec)
    camera: CameraSpec = field(default_factory=CameraSpec)
    references: list[MarkerSpec] = field(default_factory=default_references)  # in the world frame

    def container(self, cid: str) -> ContainerSpec:
        for c in self.containers:
            if c.id == cid:
                return c
        raise SceneError(f"no container {cid!r} in the scene (have: {', '.join(c.id for c in self.containers)})")

    def block(self, bid: str) -> BlockSpec:
        for b in self.blocks:
            if b.id == bid:
                return b
        raise SceneError(f"no block {bid!r} in the scene (have: {', '.join(b.id for b in self.blocks)})")

    def container_poses(self) -> dict[str, np.ndarray]:
        """Every container's laid-out pose, by id."""
        return {c.id: c.T_world for c in self.containers}

    def static_parts_world(self, poses: Mapping[str, np.ndarray] | None = None) -> list[BoxPart]:
        """Table and every container's static parts, posed in the world frame.

        ``poses``: where each container stands (container id -> ``T_world``); a container
        missing from it stands where the scene lays it out.
        """
        out = [self.table.part()]
        for c in self.containers:
            Tw = (poses or {}).get(c.id, c.T_world)
            out += [BoxPart(p.name, p.half, Tw @ p.T, p.role) for p in c.parts()]
        return out

    def lid_parts_world(self, angles: Mapping[str, float] | None = None,
                        poses: Mapping[str, np.ndarray] | None = None) -> list[BoxPart]:
        """Lids and handles posed in the world at the given lid angles (default closed), on
        containers standing at ``poses`` (as in :meth:`static_parts_world`)."""
        out = []
        for c in self.containers:
            if not c.has_lid:
                continue
            Tw = (poses or {}).get(c.id, c.T_world)
            T = Tw @ c.T_hinge @ c.T_hinge_lid((angles or {}).get(c.id, 0.0))
            out += [BoxPart(p.name, p.half, T @ p.T, p.role) for p in c.lid_parts()]
        return out

    # --- file format ------------------------------------------------------------------
    def to_dict(self) -> dict:
        def container(c: ContainerSpec) -> dict:
            d = asdict(c)
            d["pose"] = [c.pose[0], c.pose[1], float(np.degrees(c.pose[2]))]
            d["markers"] = [_marker(m) for m in c.markers]
            return d

        blocks = []
        for b in self.blocks:
            d = asdict(b)
            d["offset"] = [b.offset[0], b.offset[1], float(np.degrees(b.offset[2]))]
            blocks.append(d)
        return {
            "format": FORMAT, "version": VERSION,
            "table": asdict(self.table), "camera": asdict(self.camera),
            "containers": [container(c) for c in self.containers], "blocks": blocks,
            "references": [_marker(m) for m in self.references],
        }

    @classmethod
    def from_dict(cls, d: dict, where: str = "scene") -> "Scene":
        if d.get("format") != FORMAT:
            raise SceneError(f"{where}: format must be {FORMAT!r}, got {d.get('format')!r}")
        if d.get("version") != VERSION:
            raise SceneError(f"{where}: version {d.get('version')!r} not supported (this handloop reads {VERSION})")
        try:
            containers = []
            for i, c in enumerate(d["containers"]):
                if c.get("kind") not in KINDS:
                    raise SceneError(f"{where}: containers[{i}].kind must be one of {KINDS}, got {c.get('kind')!r}")
                c = dict(c)
                x, y, yaw = c.pop("pose")
                markers = [_read_marker(m) for m in c.pop("markers", [])]
                containers.append(ContainerSpec(pose=(float(x), float(y), float(np.radians(yaw))), markers=markers, **_tuples(c)))
            blocks = []
            for b in d["blocks"]:
                b = dict(b)
                ox, oy, oyaw = b.pop("offset", (0.0, 0.0, 0.0))
                blocks.append(BlockSpec(offset=(float(ox), float(oy), float(np.radians(oyaw))), **_tuples(b)))
            # A file without "references" describes the default cell (as without "camera"); [] is a cell without them.
            references = [_read_marker(m) for m in d["references"]] if "references" in d else default_references()
            return cls(containers, blocks, TableSpec(**_tuples(d.get("table", {}))), CameraSpec(**_tuples(d.get("camera", {}))), references)
        except KeyError as e:
            raise SceneError(f"{where}: missing field {e.args[0]!r}") from None
        except TypeError as e:
            raise SceneError(f"{where}: {e}") from None

    def save(self, path: str | Path) -> None:
        Path(path).write_text(json.dumps(self.to_dict(), indent=1))

    @classmethod
    def load(cls, path: str | Path) -> "Scene":
        d = parse_json(read_limited(path, "MAX_SMALL_JSON_BYTES", SceneError), SceneError, str(path))
        return cls.from_dict(d, where=str(path))


def _tuples(d: dict) -> dict:
    return {k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}


def _marker(m: MarkerSpec) -> dict:
    return {"id": m.id, "size": m.size, "T": np.asarray(m.T).tolist()}


def _read_marker(m: dict) -> MarkerSpec:
    return MarkerSpec(int(m["id"]), float(m["size"]), np.array(m["T"], float))
