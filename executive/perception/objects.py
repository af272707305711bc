"""Locating the objects (blocks) in the containers and on the table from camera images of the markers on their tops.

Every block carries one ArUco marker printed over its whole top face (:func:`object_markers`:
the black square three quarters of the top's edge, the rest its white quiet zone), id
:data:`FIRST_OBJECT_MARKER` + its index in the scene.

A block stands on a located surface: the floor of a container perception has already located
(on the floor itself, or stacked a block higher on another), or the table top around the
containers (fallen out of the hand). Its top therefore lies at one of a few known heights, and
its pose has three unknowns, as a container's: the same planar fit over the marker's four corners
(:mod:`executive.perception.estimate`) gives (x, y, yaw), the full yaw (the marker is not
symmetric) and the block's identity. Which of the heights it is at, the marker's apparent size
tells: seen at the wrong height, a 3 cm marker looks 4.4 % larger or smaller per block height.

A 4 cm top is about 16 px across in the scene camera's 640 x 480 image, too small to decode
reliably; objects are therefore looked for in a frame of the same camera at a higher resolution
(:data:`OBJECT_SCALE` times, 1280 x 960), all of it (docs/objects.md, "Blocks from the camera",
has the measurements behind both choices).

Per frame and object (:func:`judge_objects`) an estimate is rejected, with the reason, when its
marker is seen twice, lies tilted (the block is not standing on a face), looks larger or smaller
than printed at every height a block can stand at there (fallen, or a marker of another size),
the corners do not fit the planar model, or the block reaches out of the container's inner floor
(on the table: into a container's footprint). Over the frames
(:func:`executive.perception.trust.fuse`, the containers' fusion) it must be seen in most,
rejected in few, agree with itself and be seen at one height. Over the scene
(:class:`ObjectLocator`) every object must be found at most once, no unregistered object marker
may be in view, and no two located blocks at the same height may overlap. Whether a block that is
not seen is hidden under another, or gone, is for the world state to say
(:mod:`executive.observe`).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Callable, Mapping

import numpy as np

from handloop.executive import geometry as g
from handloop.executive.perception.camera import CameraModel
from handloop.executive.perception.checks import FrameVerdict
from handloop.executive.perception.detect import Detection, MarkerDetector
from handloop.executive.perception.estimate import MarkerView, ippe_branches, planar_fit, planar_guess
from handloop.executive.perception.layout import CELLS, QUIET_CELLS
from handloop.executive.perception.limits import TrustLimits
from handloop.executive.perception.registry import MarkerEntry
from handloop.executive.perception.trust import ContainerEstimate, fuse
from handloop.executive.scene import BlockSpec, ContainerSpec, MarkerSpec, Scene
from handloop.executive.sink_places import STACK_LEVELS

FIRST_OBJECT_MARKER = 40  # block k of a scene (0-based) carries marker 40 + k; containers use 0-3
MAX_OBJECT_MARKERS = 10  # DICT_4X4_50 has ids up to 49
OBJECT_SCALE = 2  # objects are located in a frame rendered at this multiple of the scene camera's resolution
OVERLAP_M = 0.002  # two located blocks overlapping by more than this cannot both be right
ON_WALL_M = 0.01  # a marker seen this close outside a container's outer footprint is not on the table
TABLE = "table"  # an estimate's ``container`` when the block lies on the table, outside every container

Grab = Callable[[], np.ndarray]


class ObjectPerceptionError(RuntimeError):
    """Object perception could not even look: no located container to look in, a frame of the wrong size."""


@dataclass(frozen=True)
class ObjectLimits:
    """When one frame's estimate of an object is rejected (over frames: :class:`TrustLimits`)."""

    # The marker's edge at the height a block can stand at, relative to its print: a block 4 cm higher
    # than assumed looks 4.4 % larger; overexposure shrinks the black square by up to 2.1 % (docs/objects.md).
    max_size_error: float = 0.03
    max_tilt_deg: float = 15.0  # IPPE's branch nearest the floor's normal (a block on its edge tilts 45 deg)
    max_rms_px: float = 0.35  # planar fit over the four corners
    outside_m: float = 0.003  # how far a block's top may reach beyond the inner floor (the walls stop it)


@dataclass(frozen=True)
class ObjectEstimate:
    """Perception's answer for one object: where it stands (``T_world``) and in which container.

    ``status``, ``pose`` (x, y, yaw of its centre; m, rad), ``sigma`` and ``reason`` are as for a
    container (:class:`~executive.perception.trust.ContainerEstimate`); ``container`` is where it
    was found (a container's id, or :data:`TABLE`), ``level`` how many blocks high it stands there
    (0: on the floor or the table, 1: on another block) and ``z`` its centre's height.
    """

    id: str
    status: str
    pose: tuple[float, float, float] | None = None
    sigma: tuple[float, float] | None = None
    reason: str = ""
    container: str | None = None
    z: float = 0.0
    frames: int = 0
    level: int = 0

    @property
    def located(self) -> bool:
        return self.status == "located"

    @property
    def T_world(self) -> np.ndarray | None:
        return None if self.pose is None else g.planar(*self.pose, z=self.z)


def object_marker(block: BlockSpec, index: int) -> MarkerSpec:
    """The marker printed on the top of the scene's ``index``-th block, ``T`` in the block's frame.

    Face up on the top face's centre, the printed image's axes along the block's x and y; the
    print (black square and quiet zone) covers the whole top, so the black square is
    ``CELLS / (CELLS + 2 QUIET_CELLS)`` of the top's shorter edge.
    """
    if not 0 <= index < MAX_OBJECT_MARKERS:
        raise ValueError(f"object {block.id!r}: at most {MAX_OBJECT_MARKERS} objects carry markers (index {index})")
    size = min(block.size[:2]) * CELLS / (CELLS + 2 * QUIET_CELLS)
    return MarkerSpec(FIRST_OBJECT_MARKER + index, float(size), g.transform(p=[0.0, 0.0, block.size[2] / 2]))


def object_markers(scene: Scene) -> dict[str, MarkerSpec]:
    """Every block's top marker (block id -> marker), the sim builder's and perception's one table."""
    return {b.id: object_marker(b, k) for k, b in enumerate(scene.blocks)}


def object_camera(camera: CameraModel, scale: int = OBJECT_SCALE) -> CameraModel:
    """The same camera rendered at ``scale`` times the resolution: same pose and field of view."""
    K = np.array(camera.K, float)
    K[:2, :2] *= scale
    # Pixel centres at integer coordinates: the optical centre moves from c to (c + 0.5) s - 0.5.
    K[:2, 2] = (K[:2, 2] + 0.5) * scale - 0.5
    return CameraModel(K=K, width=camera.width * scale, height=camera.height * scale, T_world=camera.T_world, dist=camera.dist)


@dataclass(frozen=True)
class Surface:
    """Where a block may stand, as located: a container's inner floor, or the table top around the containers.

    ``floor`` is the surface's world height; blocks stand on it up to ``levels`` high (on a
    container's floor as high as the loop stacks them, :data:`~executive.sink_places.STACK_LEVELS`;
    on the table one high).
    """

    id: str
    floor: float
    levels: int
    spec: ContainerSpec | None = None  # None: the table
    T_world: np.ndarray | None = None

    def centre_height(self, block: BlockSpec, level: int) -> float:
        """World height of a block's centre standing ``level`` blocks high (0: on the surface itself)."""
        return self.floor + block.size[2] * (0.5 + level)

    def where(self, level: int = 0) -> str:
        name = "the table" if self.spec is None else f"{self.id}'s floor"
        return name if level == 0 else f"{level} block{'s' * (level > 1)} above {name}"


def surfaces(scene: Scene, containers: Mapping[str, np.ndarray]) -> list[Surface]:
    """The located containers' floors (scene order of ``containers``), then the table top."""
    out = []
    for cid, T in containers.items():
        spec = scene.container(cid)
        out.append(Surface(cid, float((T @ np.array([0.0, 0.0, spec.floor_z, 1.0]))[2]), STACK_LEVELS, spec, T))
    return out + [Surface(TABLE, 0.0, 1)]


def _over_table(scene: Scene, places: list[Surface], p: np.ndarray) -> bool:
    """Whether a world point lies over the table top and over no located container's footprint."""
    t = scene.table
    if not (t.x[0] <= p[0] <= t.x[1] and t.y[0] <= p[1] <= t.y[1]):
        return False
    for s in places:
        if s.spec is not None:
            ox, oy, _ = s.spec.outer
            local = g.inverse(s.T_world) @ np.array([p[0], p[1], 0.0, 1.0])
            if abs(local[0]) <= ox + ON_WALL_M and abs(local[1]) <= oy + ON_WALL_M:
                return False
    return True


def judge_objects(detections: list[Detection], camera: CameraModel, scene: Scene, places: Mapping[str, np.ndarray],
                  limits: ObjectLimits = ObjectLimits(), sigma_floor_px: float = 0.1) -> list[FrameVerdict]:
    """One frame's verdict on every block of ``scene`` (``places``: located container id -> ``T_world``).

    A verdict's ``measures["level"]`` is how many blocks high it stands (0: on a floor or the table).
    """
    markers = object_markers(scene)
    by_id: dict[int, list[Detection]] = {}
    for d in detections:
        by_id.setdefault(d.id, []).append(d)
    located = surfaces(scene, places)
    verdicts = [_judge_object(b, markers[b.id], by_id.get(markers[b.id].id, []), camera, scene, located, limits, sigma_floor_px)
                for b in scene.blocks]
    return _overlaps(verdicts, scene)


def _judge_object(block: BlockSpec, marker: MarkerSpec, seen: list[Detection], camera: CameraModel, scene: Scene,
                  places: list[Surface], limits: ObjectLimits, sigma_floor_px: float) -> FrameVerdict:
    def verdict(status, reason: str = "", **kw) -> FrameVerdict:
        return FrameVerdict(block.id, "object", status, reason, **kw)

    if not seen:
        return verdict("not_seen", f"its marker {marker.id} is not seen in {', '.join(p.id for p in places if p.spec)} or on the table")
    if len(seen) > 1:
        return verdict("rejected", f"its marker {marker.id} is seen {len(seen)} times in one image (a second print of it in view?)")
    pixels = seen[0].corners
    place = _place_of(block, marker, pixels, camera, scene, places)
    if place is None:
        return verdict("rejected", f"its marker {marker.id} is seen where no located container's floor and no free table is "
                                   "(on a wall or a marker tab?)")
    # The marker's apparent size tells the height it is at: on the floor, or a block higher on another.
    views = [_view(block, marker, pixels, place.centre_height(block, k)) for k in range(place.levels)]
    ratios = [_size_ratio(v, camera) for v in views]
    level = int(np.argmin([abs(r - 1.0) for r in ratios]))
    view, ratio = views[level], ratios[level]
    start = planar_guess([view], camera)
    if start is None:
        return verdict("rejected", f"its marker {marker.id} is seen where no ray from the camera meets {place.where()}")
    fit = planar_fit([view], camera, start, sigma_floor_px)
    measures = {"rms_px": fit.rms_px, "level": float(level)}
    problems = []
    tilt = min((b.tilt_deg for b in ippe_branches(view, camera, fit.pose)), default=float("nan"))
    measures["tilt_deg"] = tilt
    if not tilt <= limits.max_tilt_deg:
        problems.append(f"its top tilts {tilt:.0f} deg (the block is not standing on a face)")
    measures["size_ratio"] = ratio
    if not abs(ratio - 1.0) <= limits.max_size_error:
        problems.append(_size_problem(ratios, place, limits))
    if fit.rms_px > limits.max_rms_px:
        problems.append(f"its corners miss the planar pose by {fit.rms_px:.2f} px RMS (limit {limits.max_rms_px} px)")
    out = _reach_out(block, fit.pose, place) if place.spec is not None else _reach_in(block, fit.pose, places)
    measures["outside_m"] = out
    if out > limits.outside_m:
        problems.append(f"it reaches {out * 1000:.0f} mm out of {place.id}'s inner floor" if place.spec is not None
                        else f"it reaches {out * 1000:.0f} mm into a container's footprint from the table")
    if problems:
        return verdict("rejected", "; ".join(problems), measures=measures)
    return verdict("ok", "", pose=fit.pose, cov=fit.cov, used=(marker.id,), measures=measures)


def _size_problem(ratios: list[float], place: Surface, limits: ObjectLimits) -> str:
    """Why a marker's size fits no height a block can stand at on ``place``: how far off it looks at each."""
    def off(r: float) -> str:
        return f"{abs(r - 1.0) * 100:.1f} % {'larger' if r > 1 else 'smaller'}"

    limit = f"(limit {limits.max_size_error * 100:.0f} %)"
    if len(ratios) == 1:
        return (f"its marker looks {off(ratios[0])} than printed at {place.where()} {limit}: it does not stand on "
                f"{place.where()} ({'on another block' if ratios[0] > 1 else 'below it'}?)")
    higher = ", ".join(f"{off(r)} {k} block{'s' * (k > 1)} above it" for k, r in enumerate(ratios) if k)
    why = f"higher than {len(ratios)} blocks" if ratios[-1] > 1 else "below the floor" if ratios[0] < 1 else "between two heights"
    return (f"its marker looks {off(ratios[0])} than printed at {place.where()}, {higher} {limit}: no block can stand at "
            f"its height in {place.id} ({why}, or a marker of another size?)")


def _view(block: BlockSpec, marker: MarkerSpec, pixels: np.ndarray, z: float) -> MarkerView:
    """The marker's corners as seen, registered on a block whose centre is at height ``z``."""
    return MarkerView(MarkerEntry(marker.id, block.id, "object", marker.size, g.transform(p=[0.0, 0.0, z]) @ marker.T), pixels)


def _place_of(block: BlockSpec, marker: MarkerSpec, pixels: np.ndarray, camera: CameraModel, scene: Scene,
              places: list[Surface]) -> Surface | None:
    """The surface the marker's centre is seen over: a located container's floor, else the table around them."""
    centre = pixels.mean(axis=0)[None]
    for place in places:
        z = place.centre_height(block, 0)
        p = camera.intersect_heights(centre, np.array([z + float(marker.T[2, 3])]))[0]
        if not np.all(np.isfinite(p)):
            continue
        if place.spec is not None and place.spec.contains_point(place.T_world, [p[0], p[1], z], margin=0.01):
            return place
        if place.spec is None and _over_table(scene, places, p):
            return place
    return None


def _size_ratio(view: MarkerView, camera: CameraModel) -> float:
    """The marker's mean edge where its corners' rays meet their registered height, over the printed edge."""
    P = camera.intersect_heights(view.pixels, view.points[:, 2])
    edges = np.linalg.norm(P - np.roll(P, 1, axis=0), axis=1)
    return float(np.mean(edges) / view.entry.size)


def _outline(block: BlockSpec, pose: tuple[float, float, float]) -> np.ndarray:
    """The block's four corners seen from above (4, 2), in the world."""
    hx, hy = block.size[0] / 2, block.size[1] / 2
    R = g.rot_z(pose[2])[:2, :2]
    return np.array([[sx * hx, sy * hy] for sx, sy in ((1, 1), (-1, 1), (-1, -1), (1, -1))]) @ R.T + pose[:2]


def _local(pts: np.ndarray, T_world: np.ndarray) -> np.ndarray:
    T = g.inverse(T_world)
    return pts @ T[:2, :2].T + T[:2, 3]


def _reach_out(block: BlockSpec, pose: tuple[float, float, float], place: Surface) -> float:
    """How far (m) the block's outline reaches beyond the container's inner floor (0 when inside)."""
    half = np.array(place.spec.inner[:2]) / 2
    return float(max(0.0, np.max(np.abs(_local(_outline(block, pose), place.T_world)) - half)))


def _reach_in(block: BlockSpec, pose: tuple[float, float, float], places: list[Surface]) -> float:
    """How far (m) a block on the table reaches into a located container's outer footprint (0 when clear of all)."""
    deepest = 0.0
    for place in places:
        if place.spec is not None:
            ox, oy, _ = place.spec.outer
            local = _local(_outline(block, pose), place.T_world)
            inside = np.minimum(ox - np.abs(local[:, 0]), oy - np.abs(local[:, 1]))
            deepest = max(deepest, float(inside.max()))
    return deepest


def _overlaps(verdicts: list[FrameVerdict], scene: Scene) -> list[FrameVerdict]:
    """Rejects both of two blocks whose located outlines overlap: two solid blocks cannot."""
    ok = [v for v in verdicts if v.status == "ok"]
    clash: dict[str, str] = {}
    for i, a in enumerate(ok):
        for b in ok[i + 1:]:
            # A block stacked on another covers it; only blocks at the same height cannot overlap.
            if a.measures["level"] == b.measures["level"] and not g.convex_apart(_outline(scene.block(a.container), a.pose), _outline(scene.block(b.container), b.pose), -OVERLAP_M):
                clash.setdefault(a.container, b.container)
                clash.setdefault(b.container, a.container)
    return [replace(v, status="rejected", pose=None, cov=None, reason=f"it overlaps {clash[v.container]} (a marker not on its block?)")
            if v.container in clash else v for v in verdicts]


def unknown_object_markers(detections: list[Detection], scene: Scene) -> list[int]:
    """Object marker ids in view that no block of the scene carries (a count that does not add up)."""
    mine = {m.id for m in object_markers(scene).values()}
    lo, hi = FIRST_OBJECT_MARKER, FIRST_OBJECT_MARKER + MAX_OBJECT_MARKERS
    return sorted({d.id for d in detections if lo <= d.id < hi and d.id not in mine})


class ObjectLocator:
    """The camera as the object loop sees it: ``locate(containers)`` grabs frames and finds every block.

    ``camera`` is the model of the frames ``grab`` returns (:func:`object_camera` of the scene
    camera, the higher resolution); the containers' poses come from the container perception
    just before (:class:`~executive.perception.locate.PerceptionSource`).
    """

    def __init__(self, camera: CameraModel, scene: Scene, grab: Grab, n_frames: int = 3,
                 limits: ObjectLimits | None = None, trust: TrustLimits | None = None,
                 detector: MarkerDetector | None = None) -> None:
        self.camera = camera
        self.scene = scene
        self.grab = grab
        self.n_frames = n_frames
        self.limits = limits or ObjectLimits()
        self.trust = trust or TrustLimits()
        self.detector = detector or MarkerDetector()
        self.last: list[ObjectEstimate] = []

    def locate(self, containers: Mapping[str, np.ndarray]) -> list[ObjectEstimate]:
        """Every block's estimate (scene order) from ``n_frames`` frames: in the located ``containers``,
        or on the table around them."""
        if not containers:
            raise ObjectPerceptionError("no located container to look for objects in")
        if self.n_frames < 1:
            raise ObjectPerceptionError(f"n_frames must be at least 1, got {self.n_frames}")
        frames: list[list[FrameVerdict]] = []
        unknown: set[int] = set()
        for i in range(self.n_frames):
            # The whole frame: a block may lie anywhere on the table (fallen out of the hand).
            detections = self.detector.detect(self._grab(i))
            unknown.update(unknown_object_markers(detections, self.scene))
            frames.append(judge_objects(detections, self.camera, self.scene, containers, self.limits, self.trust.sigma_floor_px))
        estimates = [self._estimate(fuse([f[k] for f in frames], self.trust), [f[k] for f in frames], containers)
                     for k in range(len(self.scene.blocks))]
        if unknown:
            # More object markers than objects: the count does not add up, so none of the picture is trusted.
            why = f"object marker(s) {', '.join(map(str, sorted(unknown)))} in view belong to no object of the scene"
            estimates = [replace(e, status="rejected", pose=None, sigma=None, reason=why) for e in estimates]
        self.last = estimates
        return estimates

    def _grab(self, i: int) -> np.ndarray:
        try:
            image = self.grab()
        except Exception as e:  # a camera driver fails in its own ways; say which frame
            raise ObjectPerceptionError(f"grabbing object frame {i + 1} of {self.n_frames} failed: {e}") from e
        h, w = np.asarray(image).shape[:2]
        if (w, h) != (self.camera.width, self.camera.height):
            raise ObjectPerceptionError(f"the object frame is {w}x{h} pixels but its camera model is {self.camera.width}x{self.camera.height}")
        return image

    def _estimate(self, fused: ContainerEstimate, verdicts: list[FrameVerdict], containers: Mapping[str, np.ndarray]) -> ObjectEstimate:
        """The fused estimate with the surface it stands on, how many blocks high, and its centre's height there."""
        block = self.scene.block(fused.id)
        if fused.pose is None:
            return ObjectEstimate(fused.id, fused.status, None, fused.sigma, fused.reason, None, 0.0, fused.frames)
        levels = sorted({int(v.measures["level"]) for v in verdicts if v.status == "ok"})
        if len(levels) > 1:
            return ObjectEstimate(fused.id, "rejected", None, None, f"it is seen at different heights in different frames "
                                  f"({' and '.join(f'{k} blocks high' for k in levels)})", None, 0.0, fused.frames)
        level = levels[0] if levels else 0
        place = next((s for s in surfaces(self.scene, containers) if s.spec is None or s.spec.contains_point(
            s.T_world, [fused.pose[0], fused.pose[1], s.centre_height(block, 0)], margin=0.01)))
        return ObjectEstimate(fused.id, fused.status, fused.pose, fused.sigma, fused.reason, place.id,
                              place.centre_height(block, level), fused.frames, level)


def not_located_objects(estimates: list[ObjectEstimate]) -> list[str]:
    """Why each object cannot be trusted (empty when all are located)."""
    return [f"{e.id} {e.status.replace('_', ' ')}: {e.reason}" for e in estimates if not e.located]
