"""Collision model: the Panda (and what it holds) against the scene's boxes, with python-fcl.

Robot geometry is the URDF's own collision geometry: each link's collision mesh as an FCL
convex hull (the example-robot-data meshes are convex to within 1 mm, so the hull is the mesh)
and the fingers' eight URDF boxes, placed by pinocchio's FK. The held object is a box attached to
the TCP. The scene is boxes (:class:`~executive.scene.BoxPart`): table, container parts, lids at
their angles, and free blocks named by their block id (role ``"block"``).

A configuration passes when every non-allowed (body, obstacle) pair is at least ``clearance``
apart. Motion between two checked configurations ``a``, ``b`` is covered by a distance bound: no
robot point moves farther than ``delta = sum_j TV_j * rho_j``, where ``TV_j`` is joint j's total
variation between them along the motion actually executed (the timed trajectory, or a straight
joint segment) and ``rho_j`` bounds the distance of anything distal from joint j's axis
(computed from the model). The motion is therefore free if ``L_a + L_b - 2 clearance >= delta``,
with ``L`` the smallest robot-scene distance at a configuration. Where the bound fails, the
motion is split at configurations it passes through (FK at each) until every piece is proven
free or a configuration collides; a motion through a wall thinner than the waypoint spacing is
caught. Between two consecutive 1 kHz samples that both keep the clearance the clearance may
be undercut by at most half of that sample step's bound (under 1 mm at the velocity limits), but
never down to contact.

Speed: plain python-fcl costs 55-85 us per configuration, mostly setting transforms from Python.
Here a vectorised numpy broadphase (one bounding sphere per body against every box's OBB, all
configurations at once, then 2-10 finer spheres per body for the pairs left) gives lower bounds
on the pair distances, and FCL distance queries run only for the pairs whose bound is too small
to prove the configuration (and its share of the adjacent motion) free. Not modelled:
self-collision of the arm, the held object against the arm, and a lid moving with the hand.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass, field, replace
from functools import lru_cache
from pathlib import Path

import fcl
import numpy as np

from executive import geometry as g
from executive.motion.allowed import HELD, AllowedContacts
from executive.motion.kinematics import FINGER_LINKS, MAX_OPENING, Panda, resolve_package_uri
from executive.scene import BoxPart, Scene

MOUNT: frozenset[tuple[str, str]] = frozenset({("panda_link0", "table")})
"""Contacts that are never collisions: the base stands on the table."""


# --- the planning scene ------------------------------------------------------------------
@dataclass(frozen=True)
class HeldObject:
    """The object in the gripper: a box of ``half`` extents at ``T_tcp_object``."""

    id: str
    half: tuple[float, float, float]
    T_tcp_object: np.ndarray


@dataclass
class PlanningScene:
    """What the planner checks against: obstacle boxes in the world, the held object, fingers."""

    obstacles: list[BoxPart]
    held: HeldObject | None = None
    finger_opening: float = MAX_OPENING

    @classmethod
    def from_scene(
        cls,
        scene: Scene,
        lid_angles: dict[str, float] | None = None,
        block_poses: dict[str, np.ndarray] | None = None,
        held: HeldObject | None = None,
        finger_opening: float = MAX_OPENING,
    ) -> "PlanningScene":
        """Table, containers, lids at ``lid_angles`` and the free blocks at ``block_poses``.

        Blocks missing from ``block_poses`` stand where the scene puts them (in their
        container); the held block is left out of the obstacles.
        """
        obstacles = scene.static_parts_world() + scene.lid_parts_world(lid_angles)
        poses = dict(block_poses or {})
        for b in scene.blocks:
            if held is not None and b.id == held.id:
                continue
            T = poses.get(b.id)
            if T is None:
                if not b.inside:
                    continue  # a block that is nowhere (e.g. already in the gripper)
                c = scene.container(b.inside)
                T = c.T_world @ b.T_container(c)
            obstacles.append(BoxPart(b.id, tuple(0.5 * s for s in b.size), np.asarray(T, float), "block"))
        return cls(obstacles, held, finger_opening)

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
        """The scene after opening: the held object (if any) stays where the TCP put it."""
        obstacles = list(self.obstacles)
        if self.held is not None:
            h = self.held
            obstacles.append(BoxPart(h.id, h.half, T_world_tcp @ h.T_tcp_object, "block"))
        return replace(self, obstacles=obstacles, held=None, finger_opening=width)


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

    def spheres(self) -> list[tuple[np.ndarray, float]]:
        """Spheres (centre in the body frame, radius) whose union contains this convex piece.

        The piece is cut into slabs along its longest axis; each slab's part of the convex
        piece is the hull of the vertices inside the slab and of the edges' crossings with the
        slab's two planes, so a sphere around those points contains it.
        """
        pts = (self.T_body[:3, :3] @ self.points.T).T + self.T_body[:3, 3]
        ext = pts.max(0) - pts.min(0)
        order = np.argsort(ext)[::-1]
        k = int(np.clip(np.round(1.5 * ext[order[0]] / max(ext[order[1]], 1e-6)), 1, 4))
        u = pts[:, order[0]]
        cuts = np.linspace(u.min(), u.max(), k + 1)
        a, b = pts[self.edges[:, 0]], pts[self.edges[:, 1]]
        ua, ub = u[self.edges[:, 0]], u[self.edges[:, 1]]
        out = []
        for m in range(k):
            lo, hi = cuts[m], cuts[m + 1]
            sel = [pts[(u >= lo - 1e-12) & (u <= hi + 1e-12)]]
            for plane in (lo, hi):
                cross = (ua - plane) * (ub - plane) < 0
                f = (plane - ua[cross]) / (ub[cross] - ua[cross])
                sel.append(a[cross] + f[:, None] * (b[cross] - a[cross]))
            ps = np.concatenate(sel)
            c = 0.5 * (ps.min(0) + ps.max(0))
            out.append((c, float(np.linalg.norm(ps - c, axis=1).max())))
        return out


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
    sphere_c: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))  # finer spheres, joint frame
    sphere_r: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def finish(self) -> "_Body":
        pts = np.concatenate([(gm.T_body[:3, :3] @ gm.points.T).T + gm.T_body[:3, 3] for gm in self.geoms])
        lo, hi = pts.min(0), pts.max(0)
        c = 0.5 * (lo + hi)
        self.radius = float(np.linalg.norm(pts - c, axis=1).max())
        self.centre = self.T_joint_body @ np.append(c, 1.0)
        fine = [sp for gm in self.geoms for sp in gm.spheres()]
        self.sphere_c = np.array([self.T_joint_body @ np.append(cc, 1.0) for cc, _ in fine])
        self.sphere_r = np.array([r for _, r in fine])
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
    centres: np.ndarray  # (B, 4)
    radii: np.ndarray  # (B,)
    rho: np.ndarray  # (7,) distance bound per joint (m/rad)
    sphere_c: np.ndarray  # (B, S, 4) finer spheres per body (joint frame), padded
    sphere_r: np.ndarray  # (B, S) their radii; padding is -inf (never a candidate)
    R_cat: np.ndarray = field(default_factory=lambda: np.zeros((3, 0)))  # (3, 3 O): R_o side by side
    cR: np.ndarray = field(default_factory=lambda: np.zeros(0))  # (3 O,): c_o R_o

    def __post_init__(self) -> None:
        self.R_cat = self.R.transpose(1, 0, 2).reshape(3, -1)
        self.cR = np.einsum("oj,oji->oi", self.c, self.R).ravel()


class CollisionChecker:
    """Checks joint-space paths of one :class:`Panda` against planning scenes."""

    def __init__(self, panda: Panda, clearance: float = 0.005, min_segment: float = 5e-4) -> None:
        self.panda = panda
        self.clearance = clearance
        self.min_segment = min_segment
        self._geoms = urdf_collision_geoms(panda.urdf)
        self._links = [self._link_body(name) for name in self._geoms if name not in FINGER_LINKS]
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
            self._finger_cache[key] = [self._link_body(ln, self.panda.T_joint7_finger(ln, key)) for ln in FINGER_LINKS]
        return self._finger_cache[key]

    def _held_body(self, held: HeldObject) -> _Body:
        T = self.panda.T_joint7_tcp @ held.T_tcp_object
        half = np.asarray(held.half, float)
        return _Body(held.id, HELD, 7, T, [_Geom(fcl.Box(*(2 * half)), np.eye(4), *_box_points(half))]).finish()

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
            for key, name in allowed.pairs | MOUNT:
                if key == body.key and name in col:
                    blocked[b, col[name]] = False
        # rho_j: anything attached at joint k >= j is at most (hops j+1..k) + reach away from j.
        rho = np.zeros(7)
        for b in bodies:
            for j in range(1, b.joint + 1):
                rho[j - 1] = max(rho[j - 1], self._hops[j:b.joint].sum() + b.reach)
        n_s = max(len(b.sphere_r) for b in bodies)
        sc = np.zeros((len(bodies), n_s, 4))
        sc[..., 3] = 1.0
        sr = np.full((len(bodies), n_s), -np.inf)
        for k, b in enumerate(bodies):
            sc[k, :len(b.sphere_r)] = b.sphere_c
            sr[k, :len(b.sphere_r)] = b.sphere_r
        return _World(
            bodies, names, [self._box(o) for o in obs], Ts[:, :3, :3], Ts[:, :3, 3],
            np.array([o.half for o in obs], float).reshape(-1, 3), blocked,
            np.array([b.joint for b in bodies]), np.array([b.centre for b in bodies]),
            np.array([b.radius for b in bodies]), rho, sc, sr,
        )

    # --- checks -------------------------------------------------------------------------
    def check_path(self, motion: "Motion", joints: np.ndarray, world: _World) -> Hit | None:
        """The first hit along a motion; ``joints`` are the frames at its waypoints."""
        if len(world.names) == 0 or len(motion.q) == 0:
            return None
        delta = motion.seg_tv @ world.rho  # (N-1,) motion bound per waypoint interval
        side = np.zeros(len(motion.q))
        if len(delta):
            side[:-1] = delta
            side[1:] = np.maximum(side[1:], delta)
        L, pair = self._clearance(joints, world, self.clearance + 0.5 * side)
        first_bad = np.flatnonzero(L < self.clearance)
        stop = int(first_bad[0]) if len(first_bad) else len(L)
        open_ = [int(i) for i in np.flatnonzero(L[:-1] + L[1:] - 2 * self.clearance < delta) if i < stop]
        hit = self._split(motion, open_, L, world) if open_ else None
        if hit is not None:
            return hit
        return self._hit(stop, False, pair[stop], L[stop], world) if stop < len(L) else None

    def _split(self, motion: "Motion", intervals: list[int], L: np.ndarray, world: _World) -> Hit | None:
        """Prove the motion through waypoint ``intervals`` free by splitting it, or find a hit.

        Each interval is represented by the configurations the motion passes through between
        its two waypoints (with their cumulative total variation). Pieces the bound cannot
        prove free are split at three configurations inside them, breadth first over all
        intervals at once (one clearance query per level), until every piece is proven free
        or some configuration collides; the hit in the earliest interval is reported.
        """
        rho = world.rho
        local = {i: motion.inside(i, float(motion.seg_tv[i] @ rho), self.min_segment) for i in intervals}
        pieces = [(i, 0, len(local[i][0]) - 1, float(L[i]), float(L[i + 1])) for i in intervals]
        best: Hit | None = None
        while pieces:
            todo, picks = [], []
            for i, a, b, la, lb in pieces:
                if best is not None and i >= best.sample:
                    continue
                cum = local[i][1]
                dl = float((cum[b] - cum[a]) @ rho)
                if la + lb - 2 * self.clearance >= dl or b - a < 2:
                    continue  # proven free, or adjacent configurations: see the module docstring
                mid = np.unique(np.linspace(a, b, 5).round().astype(int)[1:-1])
                mid = mid[(mid > a) & (mid < b)]
                todo.append((i, a, b, la, lb, dl, mid))
                picks.extend(local[i][0][m] for m in mid)
            if not todo:
                break
            joints = np.array([self.panda.joint_poses(x) for x in picks])
            need = np.concatenate([np.full(len(t[6]), self.clearance + t[5] / 8) for t in todo])
            Ls, pair = self._clearance(joints, world, need)
            pieces, k = [], 0
            for i, a, b, la, lb, dl, mid in todo:
                Lm, pm = Ls[k:k + len(mid)], pair[k:k + len(mid)]
                k += len(mid)
                bad = np.flatnonzero(Lm < self.clearance)
                if len(bad):
                    if best is None or i < best.sample:
                        best = self._hit(i, True, pm[bad[0]], Lm[bad[0]], world)
                    continue
                ends = [a, *mid.tolist(), b]
                Le = [la, *Lm.tolist(), lb]
                pieces.extend((i, ends[j], ends[j + 1], Le[j], Le[j + 1]) for j in range(len(ends) - 1))
        return best

    def check_config(self, q: np.ndarray, world: _World) -> list[Hit]:
        """Every pair closer than the clearance at one configuration."""
        joints = self.panda.joint_poses(q)[None]
        lb = self._bounds(joints, world)[0]
        hits = []
        for b, o in zip(*np.nonzero(lb < self.clearance)):
            d = self._distance(joints[0], world, int(b), int(o))
            if d < self.clearance:
                hits.append(Hit(0, False, world.bodies[b].name, world.names[o], d))
        return hits

    def min_distance(self, q: np.ndarray, world: _World) -> tuple[float, str, str]:
        """Exact smallest (distance, body, obstacle) over the non-allowed pairs at ``q``."""
        joints = self.panda.joint_poses(q)
        best = (np.inf, "", "")
        for b in range(len(world.bodies)):
            for o in np.flatnonzero(world.blocked[b]):
                d = self._distance(joints, world, b, int(o))
                if d < best[0]:
                    best = (d, world.bodies[b].name, world.names[o])
        return best

    def _bounds(self, joints: np.ndarray, world: _World) -> np.ndarray:
        """(N, B, O) lower bounds on body-obstacle distances (inf where allowed)."""
        Tj = joints[:, world.joint_of]  # (N, B, 4, 4)
        P = (Tj[..., :3, :3] * world.centres[None, :, None, :3]).sum(-1) + Tj[..., :3, 3]  # (N, B, 3)
        out = self._box_gap(P.reshape(-1, 3), world).reshape(P.shape[0], P.shape[1], -1) - world.radii[None, :, None]
        out[:, ~world.blocked] = np.inf
        return out

    @staticmethod
    def _box_gap(P: np.ndarray, world: _World) -> np.ndarray:
        """(M, O) distance from points (M, 3) to every obstacle box (0 inside).

        One matrix product takes every point into every box's frame: R_o^T (p - c_o) is
        (p R_o) - (c_o R_o), with the R_o side by side in one (3, 3 O) matrix.
        """
        local = (P @ world.R_cat - world.cR).reshape(len(P), -1, 3)
        return np.linalg.norm(np.maximum(np.abs(local) - world.half, 0.0), axis=-1)

    def _clearance(self, joints: np.ndarray, world: _World, need: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per configuration: smallest distance (exact where the bounds are below ``need``), pair.

        Three levels, each only for what the previous one could not clear: one sphere per body
        (all pairs), a few finer spheres per body (those pairs), FCL's exact distance (the rest).
        """
        lb = self._bounds(joints, world)
        n = lb.shape[0]
        ci, cb, co = np.nonzero(lb < need[:, None, None])
        if len(ci):
            fine = self._fine_bounds(joints, world, ci, cb, co)
            lb[ci, cb, co] = np.maximum(lb[ci, cb, co], fine)
            keep = fine < need[ci]
            ci, cb, co = ci[keep], cb[keep], co[keep]
        last = (-1, -1)
        for i, b, o in zip(ci.tolist(), cb.tolist(), co.tolist()):
            if (i, b) != last:
                self._place(joints[i], world.bodies[b])
                last = (i, b)
            lb[i, b, o] = self._query(world.bodies[b], world.objects[o])
        flat = lb.reshape(n, -1)
        arg = flat.argmin(axis=1)
        no = lb.shape[2]
        return flat[np.arange(n), arg], np.stack([arg // no, arg % no], axis=1)

    def _fine_bounds(self, joints: np.ndarray, world: _World, ci, cb, co) -> np.ndarray:
        """Lower bounds on the distance of candidate pairs from the bodies' finer spheres."""
        Tj = joints[ci, world.joint_of[cb]]  # (K, 4, 4)
        P = (Tj[:, None, :3, :3] * world.sphere_c[cb][:, :, None, :3]).sum(-1) + Tj[:, None, :3, 3]  # (K, S, 3)
        d = P - world.c[co][:, None]  # each candidate against its own obstacle only
        local = (d[..., :, None] * world.R[co][:, None]).sum(axis=-2)  # R^T d
        gap = np.linalg.norm(np.maximum(np.abs(local) - world.half[co][:, None], 0.0), axis=-1)  # (K, S)
        return (gap - world.sphere_r[cb]).min(axis=1)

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
    def _hit(i: int, between: bool, pair: np.ndarray, d: float, world: _World) -> Hit:
        return Hit(i, between, world.bodies[int(pair[0])].name, world.names[int(pair[1])], float(d))


class Motion:
    """A motion through joint waypoints, as the collision check needs it.

    ``q`` (N, 7) are the waypoints, ``seg_tv`` (N-1, 7) a bound on each joint's total variation
    (the distance it travels, back and forth counted) between consecutive waypoints, and
    :meth:`inside` lists configurations the motion passes through inside an interval.
    """

    def __init__(self, q: np.ndarray, seg_tv: np.ndarray) -> None:
        self.q = np.asarray(q, float)
        self.seg_tv = np.asarray(seg_tv, float)

    @classmethod
    def linear(cls, q: np.ndarray) -> "Motion":
        """Straight joint-space segments between waypoints ``q`` (N, 7)."""
        return _Linear(q, np.abs(np.diff(np.asarray(q, float), axis=0)))

    @classmethod
    def sampled(cls, q: np.ndarray, seg_tv: np.ndarray, t: np.ndarray, Q: np.ndarray, dQ: np.ndarray,
                wp_times: np.ndarray, a_max: np.ndarray) -> "Motion":
        """A timed trajectory (samples ``t``, ``Q``, ``dQ``) through ``q`` at ``wp_times``."""
        return _Sampled(q, seg_tv, t, Q, dQ, wp_times, a_max)

    def inside(self, i: int, delta: float, resolution: float) -> tuple[np.ndarray, np.ndarray]:
        """(configurations, cumulative total variation from waypoint i) from waypoint i to i+1.

        Both arrays include the two waypoints as their first and last rows. Consecutive rows are
        close enough (``resolution`` m of motion bound, or one control sample) not to be split.
        """
        raise NotImplementedError


class _Linear(Motion):
    def inside(self, i: int, delta: float, resolution: float) -> tuple[np.ndarray, np.ndarray]:
        m = int(min(max(np.ceil(delta / resolution), 2), 1024))
        f = np.linspace(0.0, 1.0, m + 1)[:, None]
        return self.q[i] + f * (self.q[i + 1] - self.q[i]), f * self.seg_tv[i]


class _Sampled(Motion):
    """Waypoints of a timed trajectory; inside an interval, the trajectory's own 1 kHz samples.

    Total variation between samples is that of the samples plus, per joint, a_max dt^2 / 4 for
    each sign change of its velocity (what a reversal inside one sample step can hide).
    """

    def __init__(self, q, seg_tv, t, Q, dQ, wp_times, a_max) -> None:
        super().__init__(q, seg_tv)
        self.t, self.Q, self.dQ = t, Q, dQ
        self.wt = np.asarray(wp_times, float)
        dt = float(t[1] - t[0]) if len(t) > 1 else 0.0
        self.eps = np.asarray(a_max, float) * dt * dt / 4

    def inside(self, i: int, delta: float, resolution: float) -> tuple[np.ndarray, np.ndarray]:
        lo, hi = np.searchsorted(self.t, [self.wt[i] + 1e-9, self.wt[i + 1] - 1e-9])
        pts = np.vstack([self.q[i], self.Q[lo:hi], self.q[i + 1]])
        steps = np.abs(np.diff(pts, axis=0))
        steps[[0, -1]] += self.eps  # partial steps at the waypoints: allow for a reversal
        if hi > lo:
            flips = np.diff(np.sign(self.dQ[lo:hi]), axis=0) != 0
            steps[1:-1] += flips * self.eps
        return pts, np.vstack([np.zeros((1, pts.shape[1])), np.cumsum(steps, axis=0)])


_DIST_REQUEST = fcl.DistanceRequest()
