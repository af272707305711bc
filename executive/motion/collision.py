"""Collision model: the robot model's arm (and what it holds) against the scene's boxes; python-fcl decides.

Robot geometry is the URDF's own collision geometry: each link's collision mesh as an FCL
convex shape of its vertices and triangles (the example-robot-data meshes are convex to within
1 mm) and the fingers' eight URDF boxes, placed at the gripper's opening; pinocchio's FK places
the links. The held object is a box attached to
the TCP. The scene is boxes (:class:`~executive.scene.BoxPart`): table, container parts, lids at
their angles, and free blocks named by their block id (role ``"block"``).

**A configuration** passes when every non-allowed (body, obstacle) pair is at least
``clearance`` apart. Lower bounds on the pair distances come from numpy, for all configurations
at once (:mod:`executive.motion.bounds`: one bounding sphere per body, then the body's vertices
projected on the box's axes, exact when the box's closest feature is a face); a pair whose bound
stays below the clearance gets python-fcl's exact distance, so only FCL reports a collision.

**The motion between** two checked configurations a and b: per body, with ``L`` its smallest
distance to a blocked obstacle, the motion keeps the clearance if
``L(a) + L(b) - 2 clearance >= delta``, where delta is the smallest of three rigorous bounds
(:mod:`executive.motion.bounds`): joint travel times worst-case lever arms; joint travel times
the body's actual distances from the joint axes (plus what the later joints can change them by);
and, for a timed trajectory, the chord bound: how far the body's points are apart at a and b
plus h^2/4 times a bound on their acceleration (from the joints' peak velocity and acceleration
in the interval). Where no bound proves an interval it is split at the trajectory's own control
samples (the configurations the robot will be sent, FK at each), breadth first, until every
piece is proven or a configuration collides; a motion through a wall thinner than the waypoint
spacing is caught. So every configuration the robot passes through keeps the clearance, except
between two consecutive 1 kHz samples that both keep it, where it may be undercut by at most half
of that step's bound (under 1 mm at the velocity limits), never down to contact.

Not modelled: self-collision of the arm, the held object against the arm, and a lid moving with
the hand.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass, field, replace
from functools import lru_cache
from typing import Callable
from pathlib import Path

import fcl
import numpy as np
import pinocchio as pin

from handloop.executive import geometry as g
from handloop.executive.motion import bounds
from handloop.executive.motion.allowed import GRIPPER, HELD, AllowedContacts
from handloop.executive.motion.kinematics import ArmKinematics, resolve_package_uri
from handloop.executive.motion.piecewise import JerkPieces
from handloop.executive.scene import BoxPart, ContainerSpec, Scene

MAX_CUTS = 16  # most pieces one step of the interval splitting cuts a piece into
FULLY_OPEN = float("inf")
"""A finger opening meaning "as wide as the gripper goes" (the robot model clips it)."""


# --- the planning scene ------------------------------------------------------------------
@dataclass(frozen=True)
class HeldObject:
    """The object in the gripper: a box of ``half`` extents at ``T_tcp_object``."""

    id: str
    half: tuple[float, float, float]
    T_tcp_object: np.ndarray


LID_SEARCH = np.radians(np.arange(0.0, 180.5, 0.5))  # lid angles tried when placing a let-go lid


@dataclass(frozen=True)
class Lid:
    """A box's hinged lid as the planner models it: the box ``spec`` standing at ``T_world``."""

    spec: ContainerSpec
    T_world: np.ndarray

    def parts(self, angle: float) -> list[BoxPart]:
        """Lid plate and handle in the world at lid ``angle`` (rad, 0 = closed)."""
        T = self.T_world @ self.spec.T_hinge @ self.spec.T_hinge_lid(angle)
        return [BoxPart(p.name, p.half, T @ p.T, p.role) for p in self.spec.lid_parts()]

    def let_go(self, p_tcp: np.ndarray) -> float:
        """The lid angle whose handle is nearest TCP position ``p_tcp``: where a lid stands when
        the hand that swung it by its handle lets go there."""
        handle = next(p for p in self.spec.lid_parts() if p.role == "handle")
        T = self.T_world @ self.spec.T_hinge
        d = [np.linalg.norm((T @ self.spec.T_hinge_lid(a) @ handle.T)[:3, 3] - p_tcp) for a in LID_SEARCH]
        return float(LID_SEARCH[int(np.argmin(d))])


@dataclass
class PlanningScene:
    """What the planner checks against: obstacle boxes in the world, the held object, fingers.

    ``lids``: the hinged lids among the obstacles, by container id, so that a lid swung by its
    handle can be put where the hand lets it go (:meth:`with_lid`); ``handle``: the container
    whose lid's handle the gripper holds (between a grasp of the handle and its release).
    """

    obstacles: list[BoxPart]
    held: HeldObject | None = None
    finger_opening: float = FULLY_OPEN
    lids: dict[str, Lid] = field(default_factory=dict)
    handle: str | None = None

    @classmethod
    def from_scene(
        cls,
        scene: Scene,
        lid_angles: dict[str, float] | None = None,
        block_poses: dict[str, np.ndarray] | None = None,
        held: HeldObject | None = None,
        finger_opening: float = FULLY_OPEN,
        container_poses: dict[str, np.ndarray] | None = None,
    ) -> "PlanningScene":
        """Table, containers at ``container_poses``, lids at ``lid_angles`` and the free blocks
        at ``block_poses``.

        Containers missing from ``container_poses`` stand where the scene lays them out; blocks
        missing from ``block_poses`` stand in their container; the held block is left out.
        """
        at = {**scene.container_poses(), **(container_poses or {})}
        obstacles = scene.static_parts_world(at) + scene.lid_parts_world(lid_angles, at)
        poses = dict(block_poses or {})
        for b in scene.blocks:
            if held is not None and b.id == held.id:
                continue
            T = poses.get(b.id)
            if T is None:
                if not b.inside:
                    continue  # a block that is nowhere (e.g. already in the gripper)
                c = scene.container(b.inside)
                T = at[c.id] @ b.T_container(c)
            obstacles.append(BoxPart(b.id, tuple(0.5 * s for s in b.size), np.asarray(T, float), "block"))
        lids = {c.id: Lid(c, at[c.id]) for c in scene.containers if c.has_lid}
        return cls(obstacles, held, finger_opening, lids)

    def obstacle(self, name: str) -> BoxPart:
        for o in self.obstacles:
            if o.name == name:
                return o
        raise KeyError(f"no obstacle {name!r} in the planning scene")

    def blocks(self) -> list[BoxPart]:
        return [o for o in self.obstacles if o.role == "block"]

    def grasp(self, block: str, T_world_tcp: np.ndarray, width: float) -> "PlanningScene":
        """The scene after closing on ``block``: it moves from the obstacles to the gripper."""
        b = self.obstacle(block)
        held = HeldObject(b.name, b.half, g.inverse(T_world_tcp) @ b.T)
        return replace(self, obstacles=[o for o in self.obstacles if o.name != block], held=held, finger_opening=width)

    def release(self, T_world_tcp: np.ndarray, width: float) -> "PlanningScene":
        """The scene after opening: the held object (if any) stays where the TCP put it, a lid
        swung by its handle stands where the TCP let the handle go."""
        obstacles = list(self.obstacles)
        if self.held is not None:
            h = self.held
            obstacles.append(BoxPart(h.id, h.half, T_world_tcp @ h.T_tcp_object, "block"))
        out = replace(self, obstacles=obstacles, held=None, finger_opening=width, handle=None)
        if self.handle is not None and self.handle in self.lids:
            out = out.with_lid(self.handle, self.lids[self.handle].let_go(T_world_tcp[:3, 3]))
        return out

    def grasp_handle(self, container: str, width: float) -> "PlanningScene":
        """The scene after closing on ``container``'s lid handle: the lid now moves with the hand."""
        return replace(self, handle=container, finger_opening=width)

    def with_lid(self, container: str, angle: float) -> "PlanningScene":
        """The scene with ``container``'s lid and handle at ``angle`` (rad, 0 = closed)."""
        mine = self.lids[container].parts(angle)
        names = {p.name for p in mine}
        return replace(self, obstacles=[o for o in self.obstacles if o.name not in names] + mine)


@dataclass(frozen=True)
class Hit:
    """Two bodies closer than the clearance at a waypoint (or on the way to the next one)."""

    sample: int  # waypoint index; for ``between``, the first waypoint of the segment
    between: bool
    body: str  # robot body (or the held object's id)
    obstacle: str
    distance: float  # m (<= 0: penetrating)


# --- robot geometry from the URDF --------------------------------------------------------
@dataclass
class _Geom:
    """One FCL primitive of a body and where it sits in the body's frame."""

    shape: object
    T_body: np.ndarray
    points: np.ndarray  # its vertices in its own frame (for bounds)
    edges: np.ndarray  # (E, 2) vertex index pairs of its edges


@dataclass
class _Body:
    name: str  # display name
    key: str  # name used by AllowedContacts (``held`` for the held object)
    joint: int
    T_joint_body: np.ndarray
    geoms: list[_Geom]
    objects: list[fcl.CollisionObject] = field(default_factory=list)
    T_joint_geoms: np.ndarray = field(default_factory=lambda: np.zeros((0, 4, 4)))
    centre: np.ndarray = field(default_factory=lambda: np.zeros(4))  # bounding sphere, joint frame
    radius: float = 0.0
    reach: float = 0.0  # farthest point from the joint's origin

    def finish(self) -> "_Body":
        pts = np.concatenate([(gm.T_body[:3, :3] @ gm.points.T).T + gm.T_body[:3, 3] for gm in self.geoms])
        lo, hi = pts.min(0), pts.max(0)
        c = 0.5 * (lo + hi)
        self.radius = float(np.linalg.norm(pts - c, axis=1).max())
        self.centre = self.T_joint_body @ np.append(c, 1.0)
        pj = (self.T_joint_body[:3, :3] @ pts.T).T + self.T_joint_body[:3, 3]
        self.reach = float(np.linalg.norm(pj, axis=1).max())
        self.T_joint_geoms = np.array([self.T_joint_body @ gm.T_body for gm in self.geoms])
        self.objects = [fcl.CollisionObject(gm.shape, fcl.Transform()) for gm in self.geoms]
        return self


def _origin(el: ET.Element | None) -> np.ndarray:
    if el is None:
        return np.eye(4)
    xyz = np.array([float(v) for v in el.get("xyz", "0 0 0").split()])
    r, p, y = (float(v) for v in el.get("rpy", "0 0 0").split())
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return g.transform(Rz @ Ry @ Rx, xyz)  # URDF rpy: fixed axes x, then y, then z


@lru_cache(maxsize=16)
def _stl(path: str) -> tuple[np.ndarray, np.ndarray]:
    """(unique vertices, triangle indices) of a binary or ASCII STL file."""
    data = Path(path).read_bytes()
    if data[:5] == b"solid" and b"facet" in data[:512]:
        v = np.array([[float(x) for x in line.split()[1:4]] for line in data.decode().splitlines() if line.strip().startswith("vertex")])
    else:
        n = int(np.frombuffer(data[80:84], "<u4")[0])
        rec = np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("attr", "<u2")])
        v = np.frombuffer(data[84:84 + rec.itemsize * n], rec)["v"].reshape(-1, 3).astype(float)
    verts, idx = np.unique(v.round(7), axis=0, return_inverse=True)
    return verts, idx.reshape(-1, 3)


def _geometry(el: ET.Element) -> tuple[object, np.ndarray]:
    """An FCL shape and its vertices for a URDF ``<geometry>`` element (mesh or box)."""
    mesh, box = el.find("mesh"), el.find("box")
    if mesh is not None:
        verts, tris = _stl(str(resolve_package_uri(mesh.get("filename", ""))))
        faces = np.hstack([np.full((len(tris), 1), 3), tris]).ravel()
        edges = np.unique(np.sort(np.concatenate([tris[:, [0, 1]], tris[:, [1, 2]], tris[:, [2, 0]]]), axis=1), axis=0)
        return fcl.Convex(verts, len(tris), faces), verts, edges
    if box is not None:
        size = np.array([float(v) for v in box.get("size", "").split()])
        return (fcl.Box(*size),) + _box_points(0.5 * size)
    raise ValueError(f"unsupported URDF collision geometry {[c.tag for c in el]}")


def _box_points(half: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Corners and edges of a box of half extents ``half`` centred at the origin."""
    corners = np.asarray(half, float) * np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    edges = np.array([(i, j) for i in range(8) for j in range(i + 1, 8) if bin(i ^ j).count("1") == 1])
    return corners, edges


def urdf_collision_geoms(urdf: Path) -> dict[str, list[_Geom]]:
    """Each link's collision primitives in the link frame, read from the URDF."""
    out: dict[str, list[_Geom]] = {}
    for link in ET.parse(urdf).getroot().iter("link"):
        geoms = []
        for col in link.findall("collision"):
            shape, pts, edges = _geometry(col.find("geometry"))
            geoms.append(_Geom(shape, _origin(col.find("origin")), pts, edges))
        if geoms:
            out[link.get("name")] = geoms
    return out


# --- the compiled world of one check ------------------------------------------------------
@dataclass
class _World:
    bodies: list[_Body]
    names: list[str]  # obstacle names
    objects: list[fcl.CollisionObject]
    R: np.ndarray  # (O, 3, 3)
    c: np.ndarray  # (O, 3)
    half: np.ndarray  # (O, 3)
    blocked: np.ndarray  # (B, O) True where a contact is not allowed
    joint_of: np.ndarray  # (B,) joint index per body
    centres: np.ndarray  # (B, 4) bounding spheres (joint frame)
    radii: np.ndarray  # (B,)
    rho: np.ndarray  # (7,) distance bound of anything from each joint (m/rad)
    rho_b: np.ndarray  # (B, 7) the same per body (0 for joints after the body's own)
    moves: np.ndarray  # (B, 7) whether joint j moves body b
    verts: np.ndarray  # (B, 3, V) every body's vertices as columns (joint frame), padded with repeats
    R_cols: np.ndarray = field(default_factory=lambda: np.zeros((3, 0)))  # (3, 3 O): x columns, y columns, z columns
    cR: np.ndarray = field(default_factory=lambda: np.zeros((3, 0)))  # (3, O): c_o R_o
    half_t: np.ndarray = field(default_factory=lambda: np.zeros((3, 0)))  # (3, O)
    free: np.ndarray = field(default_factory=lambda: np.zeros((0, 0), bool))  # (B, O) ~blocked

    def __post_init__(self) -> None:
        self.R_cols = self.R.transpose(1, 2, 0).reshape(3, -1)  # [row, (column, obstacle)]
        self.cR = np.einsum("oj,oji->io", self.c, self.R)
        self.half_t = np.ascontiguousarray(self.half.T)
        self.free = ~self.blocked


class CollisionChecker:
    """Checks joint-space paths of one arm (:class:`ArmKinematics`) against planning scenes."""

    def __init__(self, panda: ArmKinematics, clearance: float = 0.005) -> None:
        self.panda = panda
        robot = panda.robot
        self._gripper = frozenset(robot.gripper_bodies)
        # Contacts that are never collisions: the base stands on the table.
        self._mount = frozenset({(robot.base_link, "table")})
        self.clearance = clearance
        self._geoms = urdf_collision_geoms(panda.urdf)
        self._links = [self._link_body(name) for name in self._geoms if name not in panda.robot.finger_links]
        self._finger_cache: dict[float, list[_Body]] = {}
        self._box_cache: dict[bytes, fcl.CollisionObject] = {}
        self._worlds: dict[tuple, _World] = {}
        # Distance from each joint's origin to the next (pinocchio's joint placements).
        m = panda.model
        self._hops = np.array([np.linalg.norm(m.jointPlacements[j].translation) for j in range(1, m.njoints)])
        self.checks = 0  # FCL distance queries made (for the benchmark)

    def _link_body(self, link: str, T_joint_link: np.ndarray | None = None) -> _Body:
        joint, T = self.panda.frame_in_joint(link)
        return _Body(link, link, joint, T if T_joint_link is None else T_joint_link, self._geoms[link]).finish()

    def _fingers(self, opening: float) -> list[_Body]:
        key = round(float(opening), 4)
        if key not in self._finger_cache:
            self._finger_cache[key] = [self._link_body(ln, self.panda.T_joint7_finger(ln, key)) for ln in self.panda.robot.finger_links]
        return self._finger_cache[key]

    def _held_body(self, held: HeldObject) -> _Body:
        T = self.panda.T_joint7_tcp @ held.T_tcp_object
        half = np.asarray(held.half, float)
        return _Body(held.id, HELD, self.panda.nq, T, [_Geom(fcl.Box(*(2 * half)), np.eye(4), *_box_points(half))]).finish()

    def _box(self, part: BoxPart) -> fcl.CollisionObject:
        key = np.concatenate([np.asarray(part.half, float), np.asarray(part.T, float).ravel()]).tobytes()
        obj = self._box_cache.get(key)
        if obj is None:
            if len(self._box_cache) > 1024:  # blocks that moved leave stale entries behind
                self._box_cache.clear()
            T = np.asarray(part.T, float)
            obj = fcl.CollisionObject(fcl.Box(*(2 * np.asarray(part.half, float))), fcl.Transform(T[:3, :3], T[:3, 3]))
            self._box_cache[key] = obj
        return obj

    def compile(self, scene: PlanningScene, allowed: AllowedContacts) -> _World:
        """Bodies, obstacle objects and the allowed-contact mask for one scene (cached)."""
        obs = scene.obstacles
        h = scene.held
        key = (tuple((o.name, np.asarray(o.T, float).tobytes(), tuple(o.half)) for o in obs),
               None if h is None else (h.id, tuple(h.half), np.asarray(h.T_tcp_object, float).tobytes()),
               round(float(scene.finger_opening), 4), allowed.pairs)
        world = self._worlds.get(key)
        if world is None:
            if len(self._worlds) > 32:
                self._worlds.clear()
            world = self._worlds[key] = self._compile(scene, allowed)
        return world

    def _compile(self, scene: PlanningScene, allowed: AllowedContacts) -> _World:
        bodies = self._links + self._fingers(scene.finger_opening)
        if scene.held is not None:
            bodies = bodies + [self._held_body(scene.held)]
        obs = scene.obstacles
        names = [o.name for o in obs]
        Ts = np.array([np.asarray(o.T, float) for o in obs]).reshape(-1, 4, 4)
        blocked = np.ones((len(bodies), len(obs)), bool)
        col = {n: k for k, n in enumerate(names)}
        for b, body in enumerate(bodies):
            for key, name in allowed.pairs | self._mount:
                if (key == body.key or (key == GRIPPER and body.key in self._gripper)) and name in col:
                    blocked[b, col[name]] = False
        # rho: anything attached at joint k >= j is at most (hops j+1..k) + reach away from j.
        rho_b = np.zeros((len(bodies), self.panda.nq))
        for k, b in enumerate(bodies):
            for j in range(1, b.joint + 1):
                rho_b[k, j - 1] = self._hops[j:b.joint].sum() + b.reach
        pts = [np.concatenate([(T[:3, :3] @ gm.points.T).T + T[:3, 3] for gm, T in zip(b.geoms, b.T_joint_geoms)])
               for b in bodies]
        n_v = max(len(p) for p in pts)
        verts = np.array([np.concatenate([p, np.repeat(p[:1], n_v - len(p), axis=0)]).T for p in pts])
        joint_of = np.array([b.joint for b in bodies])
        return _World(
            bodies, names, [self._box(o) for o in obs], Ts[:, :3, :3], Ts[:, :3, 3],
            np.array([o.half for o in obs], float).reshape(-1, 3), blocked,
            joint_of, np.array([b.centre for b in bodies]), np.array([b.radius for b in bodies]),
            rho_b.max(axis=0), rho_b, (np.arange(1, 8)[None, :] <= joint_of[:, None]).astype(float), verts,
        )

    # --- checks -------------------------------------------------------------------------
    def check_path(self, motion: "SweptMotion", joints: np.ndarray | None, world: _World) -> Hit | None:
        """The first hit along a motion; ``joints`` are the frames at its waypoints (None: FK here).

        Per body b, the motion between waypoints a and b is free when
        ``L_b(a) + L_b(b) - 2 clearance >= delta_b``, ``L_b`` the body's smallest distance to a
        blocked obstacle and ``delta_b`` the bound on how far it moves (:func:`bounds.motion_bound`);
        where that fails the interval is split (:meth:`_split`).
        """
        if len(world.names) == 0 or len(motion.q) == 0:
            return None
        if joints is None:
            joints = self._frames(motion.q)
        P = self._centres(joints, world)
        # First the cheap bound (each joint's worst-case lever arm), refined below only where
        # it cannot prove an interval.
        delta = motion.seg_tv @ world.rho_b.T  # (N-1, B)
        side = np.zeros(P.shape[:2])
        if len(delta):
            side[:-1] = delta
            side[1:] = np.maximum(side[1:], delta)
        c = self.clearance
        L, near = self._clearance(joints, P, world, c + 0.5 * side)
        first_bad = np.flatnonzero(L.min(axis=1) < c)
        stop = int(first_bad[0]) if len(first_bad) else len(L)
        open_ = np.flatnonzero((L[:-1] + L[1:] - 2 * c < delta).any(axis=1))
        open_ = open_[open_ < stop]
        if len(open_):
            # The bounds from the bodies' actual distances from the joint axes at both ends,
            # and from how far they actually moved between them.
            ends = np.union1d(open_, open_ + 1)
            D = np.zeros((len(P), P.shape[1], 7))
            D[ends] = bounds.axis_distances(P[ends], world.radii, joints[ends], world.moves)
            R = np.zeros(P.shape + (3,))  # (N, B, 3, 3) body rotations, where needed
            R[ends] = joints[ends][:, world.joint_of, :3, :3]
            z = np.zeros(len(open_), int)
            delta[open_] = self._motion_bound(motion, open_, z, motion.steps(open_), motion.seg_tv[open_],
                                              (D[open_], D[open_ + 1]), (P[open_], P[open_ + 1]), (R[open_], R[open_ + 1]), world)
            open_ = open_[(L[open_] + L[open_ + 1] - 2 * c < delta[open_]).any(axis=1)]
            hit = self._split(motion, open_, (L, D, P, R), delta, world) if len(open_) else None
            if hit is not None:
                return hit
        if stop < len(L):
            b = int(L[stop].argmin())
            return self._hit(stop, False, b, int(near[stop, b]), float(L[stop, b]), world)
        return None

    @staticmethod
    def _motion_bound(motion: "SweptMotion", iv: np.ndarray, ka: np.ndarray, kb: np.ndarray, tv: np.ndarray,
                      D: tuple, P: tuple, R: tuple, world: _World) -> np.ndarray:
        """(K, B) the tighter of the two motion bounds of K pieces (see :mod:`executive.motion.bounds`).

        ``D``, ``P``, ``R``: (start, end) axis distances, sphere centres and body rotations.
        """
        axis = bounds.motion_bound(tv, D[0], D[1], world.rho_b)
        if not motion.has_peaks:
            return axis
        arm = bounds.reach(tv, D[0], D[1], world.rho_b)
        moved = bounds.moved(P[0], P[1], R[0], R[1], world.radii)
        chord = bounds.chord_bound(moved, motion.duration(iv, ka, kb), motion.speed[iv], motion.accel[iv], arm, world.rho_b)
        return np.minimum(axis, chord)

    def _split(self, motion: "SweptMotion", intervals: np.ndarray, at: tuple, delta: np.ndarray, world: _World) -> Hit | None:
        """Prove the motion through waypoint ``intervals`` free by splitting it, or find a hit.

        A piece of an interval runs between two grid configurations of the motion (its control
        samples) whose clearances are known. A piece the bound cannot prove free is cut into m
        pieces, m from how much its bound exceeds the clearance at its ends, at grid
        configurations; breadth first over all intervals at once (one clearance query per
        level), until every piece is proven free or some configuration collides; the hit in
        the earliest interval is reported. Two adjacent grid configurations are not split
        (see the module docstring). ``at``: (L, D, P, R) at the waypoints.
        """
        c = self.clearance
        iv = intervals
        # Pieces as parallel arrays: interval, grid indices at both ends, and at both ends what
        # the bounds need: L (B,), D (B, 7), P (B, 3), R (B, 3, 3).
        p_iv, p_a, p_b = iv, np.zeros(len(iv), int), motion.steps(iv)
        ends = [(x[iv], x[iv + 1]) for x in at]
        dl = delta[iv]  # (K, B) motion bounds of the pieces
        best: Hit | None = None
        while True:
            (la, lb) = ends[0]
            room = la + lb - 2 * c
            tight = (room < dl).any(axis=1) & (p_b - p_a >= 2)
            if best is not None:
                tight &= p_iv < best.sample
            sel = np.flatnonzero(tight)
            if len(sel) == 0:
                return best
            # Cuts per piece: enough for the bound to shrink below the room at the ends.
            with np.errstate(divide="ignore"):
                ratio = np.where(room[sel] > 0, dl[sel] / np.maximum(room[sel], 1e-12), np.inf).max(axis=1)
            m = np.maximum(np.minimum(np.minimum(np.ceil(1.5 * ratio), MAX_CUTS), p_b[sel] - p_a[sel]), 2).astype(int)
            # All configurations of a piece in order: its two ends and m - 1 cuts between.
            own = np.repeat(np.arange(len(sel)), m + 1)
            pos = np.arange(len(own)) - np.repeat(np.cumsum(m + 1) - (m + 1), m + 1)  # 0..m per piece
            a_, b_ = p_a[sel][own], p_b[sel][own]
            k = np.round(a_ + pos / np.repeat(m, m + 1) * (b_ - a_)).astype(int)
            inner = (pos > 0) & (pos < np.repeat(m, m + 1))
            cut_iv = p_iv[sel][own][inner]
            need = c + 0.5 * (dl[sel] / m[:, None])[own[inner]]
            frames = self._frames(motion.at(cut_iv, k[inner]))
            Pm = self._centres(frames, world)
            new = (self._clearance(frames, Pm, world, need), bounds.axis_distances(Pm, world.radii, frames, world.moves),
                   Pm, frames[:, world.joint_of, :3, :3])
            Lm, near = new[0]
            bad = np.flatnonzero(Lm.min(axis=1) < c)
            if len(bad):
                first = bad[np.argmin(cut_iv[bad])]
                if best is None or cut_iv[first] < best.sample:
                    bb = int(Lm[first].argmin())
                    best = self._hit(int(cut_iv[first]), True, bb, int(near[first, bb]), float(Lm[first, bb]), world)
            # The new pieces: consecutive configurations of each split piece (repeated cuts drop out).
            start, stop = pos == 0, ~inner & (pos > 0)
            nodes = []
            for (xa, xb), xm in zip(ends, (Lm, new[1], new[2], new[3])):
                x = np.empty((len(own),) + xm.shape[1:])
                x[start], x[stop], x[inner] = xa[sel], xb[sel], xm
                nodes.append(x)
            nxt = np.flatnonzero(~stop)  # each configuration but a piece's last starts a new piece
            nxt = nxt[k[nxt + 1] > k[nxt]]
            p_iv, p_a, p_b = p_iv[sel][own[nxt]], k[nxt], k[nxt + 1]
            ends = [(x[nxt], x[nxt + 1]) for x in nodes]
            if not motion.has_peaks:
                dl = self._motion_bound(motion, p_iv, p_a, p_b, motion.travel(p_iv, p_a, p_b), ends[1], ends[2], ends[3], world)
            else:
                # The chord bound only, with the whole interval's joint travel bounding the lever
                # arms (a piece travels no more than its interval): no travel query per level.
                arm = bounds.reach(motion.seg_tv[p_iv], ends[1][0], ends[1][1], world.rho_b)
                moved = bounds.moved(ends[2][0], ends[2][1], ends[3][0], ends[3][1], world.radii)
                dl = bounds.chord_bound(moved, motion.duration(p_iv, p_a, p_b), motion.speed[p_iv], motion.accel[p_iv],
                                        arm, world.rho_b)

    def check_config(self, q: np.ndarray, world: _World) -> list[Hit]:
        """Every pair closer than the clearance at one configuration."""
        joints = self.panda.joint_poses(q)[None]
        lb = self._bounds(joints, self._centres(joints, world), world)[0]
        hits = []
        for b, o in zip(*np.nonzero(lb < self.clearance)):
            d = self._distance(joints[0], world, int(b), int(o))
            if d < self.clearance:
                hits.append(Hit(0, False, world.bodies[b].name, world.names[o], d))
        return hits

    def _frames(self, q: np.ndarray) -> np.ndarray:
        """(M, 8, 4, 4) joint frames at configurations ``q`` (M, 7), by pinocchio's FK."""
        model, data = self.panda.model, self.panda.data
        oMi = data.oMi
        out = []
        for x in q:
            pin.forwardKinematics(model, data, x)
            out.append([o.homogeneous for o in oMi.tolist()])
        return np.array(out)

    @staticmethod
    def _centres(joints: np.ndarray, world: _World) -> np.ndarray:
        """(N, B, 3) the bodies' bounding-sphere centres in the world."""
        Tj = joints[:, world.joint_of]  # (N, B, 4, 4)
        return (Tj[..., :3, :3] @ world.centres[:, :3, None])[..., 0] + Tj[..., :3, 3]

    @staticmethod
    def _bounds(joints: np.ndarray, P: np.ndarray, world: _World) -> np.ndarray:
        """(N, B, O) lower bounds on body-obstacle distances (inf where allowed), one sphere per body."""
        n, nb = P.shape[:2]
        out = bounds.box_gaps(P.reshape(-1, 3), world.R_cols, world.cR, world.half_t).reshape(n, nb, -1)
        out -= world.radii[None, :, None]
        out[:, world.free] = np.inf
        return out

    def _clearance(self, joints: np.ndarray, P: np.ndarray, world: _World, need: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per configuration and body (M, B): a lower bound on its distance to the blocked
        obstacles, and which obstacle; exact (FCL) where it is below the clearance.

        Levels, each only for the pairs the previous one left below ``need`` (M, B) or (M,):
        one sphere per body (all pairs), then the body's vertices projected on the box's axes
        (:func:`bounds.separation`, exact when the box's closest feature is a face). Pairs still
        below the clearance get FCL's exact distance, so a collision is reported only when FCL
        confirms it. Above the clearance a lower bound is all the proofs need: a loose one costs
        at most a split, while the exact distance of those pairs cost 95-380 FCL queries (1.5 ms
        and more) per task and changed no decision on the benchmark.
        """
        lb = self._bounds(joints, P, world)
        if need.ndim == 1:
            need = np.broadcast_to(need[:, None], lb.shape[:2])
        ci, cb, co = np.nonzero(lb < need[:, :, None])
        if len(ci):
            sep = bounds.separation(world.verts[cb], joints[ci, world.joint_of[cb]], world.R[co], world.c[co], world.half[co])
            lb[ci, cb, co] = np.maximum(lb[ci, cb, co], sep)
            keep = sep < self.clearance  # FCL decides what the bounds cannot clear
            ci, cb, co = ci[keep], cb[keep], co[keep]
        last = (-1, -1)
        for i, b, o in zip(ci.tolist(), cb.tolist(), co.tolist()):
            if (i, b) != last:
                self._place(joints[i], world.bodies[b])
                last = (i, b)
            lb[i, b, o] = self._query(world.bodies[b], world.objects[o])
        return lb.min(axis=2), lb.argmin(axis=2)

    def _distance(self, joints_n: np.ndarray, world: _World, b: int, o: int) -> float:
        """FCL distance between body ``b`` (at joint frames ``joints_n``) and obstacle ``o``."""
        self._place(joints_n, world.bodies[b])
        return self._query(world.bodies[b], world.objects[o])

    @staticmethod
    def _place(joints_n: np.ndarray, body: _Body) -> None:
        """Move a body's FCL objects to where the joint frames put them."""
        T = joints_n[body.joint] @ body.T_joint_geoms
        for obj, Tg in zip(body.objects, T):
            # (setRotation + setTranslation: about half the cost of building an fcl.Transform)
            obj.setRotation(Tg[:3, :3])
            obj.setTranslation(Tg[:3, 3])

    def _query(self, body: _Body, obstacle: fcl.CollisionObject) -> float:
        """Smallest distance from a placed body to an obstacle (0 when they intersect)."""
        best = np.inf
        for obj in body.objects:
            self.checks += 1
            d = fcl.distance(obj, obstacle, _DIST_REQUEST, fcl.DistanceResult())
            if d <= 0.0:  # python-fcl returns -1 for intersecting objects
                return 0.0
            best = min(best, d)
        return best

    @staticmethod
    def _hit(i: int, between: bool, b: int, o: int, d: float, world: _World) -> Hit:
        return Hit(i, between, world.bodies[b].name, world.names[o], d)


class SweptMotion:
    """A motion through joint waypoints, as the collision check needs it.

    ``q`` (N, 7) are the waypoints, ``seg_tv`` (N-1, 7) a bound on each joint's total variation
    (the distance it travels, back and forth counted) between consecutive waypoints. Inside
    interval ``i`` the motion passes through configurations on a grid of :meth:`steps` steps
    (index 0 is waypoint i, ``steps`` is waypoint i+1): :meth:`at` gives them, :meth:`travel`
    bounds the joint travel between two of them. All three take arrays (one entry per query,
    any intervals), so one call serves a whole level of the check's splitting.
    """

    has_peaks = False  # whether speed and accel (bounds on |joint velocity| and |acceleration| per interval) exist

    def __init__(self, q: np.ndarray, seg_tv: np.ndarray) -> None:
        self.q = np.asarray(q, float)
        self.seg_tv = np.asarray(seg_tv, float)

    @classmethod
    def linear(cls, q: np.ndarray, steps: int = 1024) -> "SweptMotion":
        """Straight joint-space segments between waypoints ``q`` (N, 7), ``steps`` grid steps each."""
        return _Linear(q, np.abs(np.diff(np.asarray(q, float), axis=0)), steps)

    @classmethod
    def timed(cls, q: np.ndarray, seg_tv: np.ndarray, motion: JerkPieces, wp_times: np.ndarray, rate: float,
              peaks: Callable[[], tuple[np.ndarray, np.ndarray]] | None = None) -> "SweptMotion":
        """A timed trajectory through ``q`` at ``wp_times``: inside an interval, its samples at ``rate``.

        ``peaks()`` gives (N-1, 7) bounds on the joints' |velocity| and |acceleration| per
        interval (asked for only when needed, e.g. :meth:`executive.motion.timing.TimedPath.peaks`);
        with them the check can also use the chord bound (:func:`bounds.chord_bound`).
        """
        return _Timed(q, seg_tv, motion, wp_times, rate, peaks)

    def duration(self, iv: np.ndarray, ka: np.ndarray, kb: np.ndarray) -> np.ndarray:
        """(M,) time from grid index ``ka`` to ``kb`` of intervals ``iv`` (timed motions only)."""
        raise NotImplementedError

    def steps(self, iv: np.ndarray) -> np.ndarray:
        """Grid steps of intervals ``iv``."""
        raise NotImplementedError

    def at(self, iv: np.ndarray, k: np.ndarray) -> np.ndarray:
        """(M, 7) configurations at grid indices ``k`` of intervals ``iv``."""
        raise NotImplementedError

    def travel(self, iv: np.ndarray, ka: np.ndarray, kb: np.ndarray) -> np.ndarray:
        """(M, 7) bound on each joint's travel from grid index ``ka`` to ``kb`` of intervals ``iv``."""
        raise NotImplementedError


class _Linear(SweptMotion):
    def __init__(self, q: np.ndarray, seg_tv: np.ndarray, steps: int) -> None:
        super().__init__(q, seg_tv)
        self.n = int(steps)

    def steps(self, iv: np.ndarray) -> np.ndarray:
        return np.full(len(iv), self.n)

    def at(self, iv: np.ndarray, k: np.ndarray) -> np.ndarray:
        f = (np.asarray(k, float) / self.n)[:, None]
        return self.q[iv] + f * (self.q[iv + 1] - self.q[iv])

    def travel(self, iv: np.ndarray, ka: np.ndarray, kb: np.ndarray) -> np.ndarray:
        return (np.abs(kb - ka) / self.n)[:, None] * self.seg_tv[iv]


class _Timed(SweptMotion):
    """Waypoints of a timed trajectory; inside an interval, the control samples the robot will get.

    Grid index k of interval i is its k-th control sample after waypoint i (times that are
    multiples of 1/rate, the same samples as the robot's), the last index waypoint i+1.
    Configurations are evaluated from the trajectory's pieces only where the check needs them,
    and the travel between two of them is the pieces' exact total variation.
    """

    def __init__(self, q, seg_tv, motion: JerkPieces, wp_times, rate: float, peaks=None) -> None:
        super().__init__(q, seg_tv)
        self._peaks = peaks
        self.has_peaks = peaks is not None
        self.motion = motion
        self.wt = np.asarray(wp_times, float)
        self.dt = 1.0 / rate
        # First sample strictly after each waypoint, and how many lie strictly inside each interval.
        first = np.floor((self.wt + 1e-9) / self.dt).astype(int) + 1
        last = np.ceil((self.wt - 1e-9) / self.dt).astype(int) - 1  # last sample strictly before
        self.first = first[:-1]
        self.n = np.maximum(last[1:] - self.first + 1, 0) + 1

    def _times(self, iv: np.ndarray, k: np.ndarray) -> np.ndarray:
        t = (self.first[iv] + k - 1) * self.dt
        t = np.where(k <= 0, self.wt[iv], t)
        return np.where(k >= self.n[iv], self.wt[iv + 1], t)

    def steps(self, iv: np.ndarray) -> np.ndarray:
        return self.n[iv]

    def at(self, iv: np.ndarray, k: np.ndarray) -> np.ndarray:
        return self.motion.evaluate(self._times(iv, k))[0]

    def travel(self, iv: np.ndarray, ka: np.ndarray, kb: np.ndarray) -> np.ndarray:
        c = self.motion.travel_to(np.concatenate([self._times(iv, ka), self._times(iv, kb)]))
        return np.abs(c[len(iv):] - c[:len(iv)])

    def duration(self, iv: np.ndarray, ka: np.ndarray, kb: np.ndarray) -> np.ndarray:
        return np.abs(self._times(iv, kb) - self._times(iv, ka))

    @property
    def speed(self) -> np.ndarray:
        return self._peaks()[0]

    @property
    def accel(self) -> np.ndarray:
        return self._peaks()[1]


_DIST_REQUEST = fcl.DistanceRequest()
