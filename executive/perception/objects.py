"""Locating the objects (blocks) in the source and the sink from camera images of the markers on their tops.

Every block carries one ArUco marker printed over its whole top face (:func:`object_markers`:
the black square three quarters of the top's edge, the rest its white quiet zone), id
:data:`FIRST_OBJECT_MARKER` + its index in the scene. A block stands on the floor of a container
that perception has already located, so its top lies at a known height and its pose has three
unknowns, as a container's: the same planar fit over the marker's four corners
(:mod:`executive.perception.estimate`) gives (x, y, yaw), the full yaw (the marker is not
symmetric) and the block's identity.

A 4 cm top is about 16 px across in the scene camera's 640 x 480 image, too small to decode
reliably; objects are therefore looked for in a frame of the same camera at a higher resolution
(:data:`OBJECT_SCALE` times, 1280 x 960), and only inside the regions of interest where the
located source and sink appear (docs/objects.md, "Blocks from the camera", has the measurements
behind both choices).

Per frame and object (:func:`judge_objects`) an estimate is rejected, with the reason, when its
marker is seen twice, lies tilted (the block is not standing on a face), looks larger or smaller
than printed (it does not stand on the container's floor: on another block, or fallen), the
corners do not fit the planar model, or the block reaches out of the container's inner floor.
Over the frames (:func:`executive.perception.trust.fuse`, the containers' fusion) it must be seen
in most, rejected in few and agree with itself. Over the scene (:class:`ObjectLocator`) every
object must be found exactly once, no unregistered object marker may be in view, and no two
located blocks may overlap.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Callable, Iterable, Mapping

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

FIRST_OBJECT_MARKER = 40  # block k of a scene (0-based) carries marker 40 + k; containers use 0-3
MAX_OBJECT_MARKERS = 10  # DICT_4X4_50 has ids up to 49
OBJECT_SCALE = 2  # objects are located in a frame rendered at this multiple of the scene camera's resolution
ROI_MARGIN_PX = 12  # around the container's projected outline, in the object frame's pixels
OVERLAP_M = 0.002  # two located blocks overlapping by more than this cannot both be right

Grab = Callable[[], np.ndarray]


class ObjectPerceptionError(RuntimeError):
    """Object perception could not even look: no located container to look in, a frame of the wrong size."""


@dataclass(frozen=True)
class ObjectLimits:
    """When one frame's estimate of an object is rejected (over frames: :class:`TrustLimits`)."""

    # The marker's edge at the floor's height, relative to its print: a block 4 cm higher (on another)
    # looks 4.4 % larger; overexposure shrinks the black square by up to 2.1 % (docs/objects.md).
    max_size_error: float = 0.03
    max_tilt_deg: float = 15.0  # IPPE's branch nearest the floor's normal (a block on its edge tilts 45 deg)
    max_rms_px: float = 0.35  # planar fit over the four corners
    outside_m: float = 0.003  # how far a block's top may reach beyond the inner floor (the walls stop it)


@dataclass(frozen=True)
class ObjectEstimate:
    """Perception's answer for one object: where it stands (``T_world``) and in which container.

    ``status``, ``pose`` (x, y, yaw of its centre; m, rad), ``sigma`` and ``reason`` are as for a
    container (:class:`~executive.perception.trust.ContainerEstimate`); ``container`` is where it
    was found and ``z`` its centre's height (the container's floor plus half the block).
    """

    id: str
    status: str
    pose: tuple[float, float, float] | None = None
    sigma: tuple[float, float] | None = None
    reason: str = ""
    container: str | None = None
    z: float = 0.0
    frames: int = 0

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


def _top_height(container: ContainerSpec, T_world: np.ndarray, block: BlockSpec) -> float:
    """World height of a block's centre standing on the container's floor."""
    return float((T_world @ np.array([0.0, 0.0, container.floor_z + block.size[2] / 2, 1.0]))[2])


def region_of_interest(camera: CameraModel, container: ContainerSpec, T_world: np.ndarray, margin_px: int = ROI_MARGIN_PX) -> tuple[int, int, int, int]:
    """(x0, y0, x1, y1): the pixels where the container's inner space (floor to rim) is seen, plus a margin."""
    lo, hi = container.inner_volume()
    corners = np.array([[x, y, z, 1.0] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    px = camera.project(np.ascontiguousarray((corners @ T_world.T)[:, :3]))
    x0, y0 = np.floor(px.min(axis=0)).astype(int) - margin_px
    x1, y1 = np.ceil(px.max(axis=0)).astype(int) + margin_px + 1
    return max(0, int(x0)), max(0, int(y0)), min(camera.width, int(x1)), min(camera.height, int(y1))


def detect_in(image: np.ndarray, rois: Iterable[tuple[int, int, int, int]], detector: MarkerDetector) -> list[Detection]:
    """Markers found inside the regions of interest, corners in the whole image's pixels (each marker once)."""
    found: dict[tuple[int, tuple[int, int]], Detection] = {}
    for x0, y0, x1, y1 in rois:
        if x1 <= x0 or y1 <= y0:
            continue
        for d in detector.detect(image[y0:y1, x0:x1]):
            corners = d.corners + [x0, y0]
            # Overlapping regions see a marker twice at the same place: keep one.
            key = (d.id, tuple(np.round(corners.mean(axis=0)).astype(int)))
            found.setdefault(key, Detection(d.id, corners, d.edge_refined))
    return list(found.values())


@dataclass(frozen=True)
class _Place:
    """A located container objects may stand in: its geometry and where it is."""

    spec: ContainerSpec
    T_world: np.ndarray


def judge_objects(detections: list[Detection], camera: CameraModel, scene: Scene, places: Mapping[str, np.ndarray],
                  limits: ObjectLimits = ObjectLimits(), sigma_floor_px: float = 0.1) -> list[FrameVerdict]:
    """One frame's verdict on every block of ``scene`` (``places``: located container id -> ``T_world``)."""
    markers = object_markers(scene)
    by_id: dict[int, list[Detection]] = {}
    for d in detections:
        by_id.setdefault(d.id, []).append(d)
    located = [_Place(scene.container(cid), T) for cid, T in places.items()]
    verdicts = [_judge_object(b, markers[b.id], by_id.get(markers[b.id].id, []), camera, located, limits, sigma_floor_px)
                for b in scene.blocks]
    return _overlaps(verdicts, scene)


def _judge_object(block: BlockSpec, marker: MarkerSpec, seen: list[Detection], camera: CameraModel, places: list[_Place],
                  limits: ObjectLimits, sigma_floor_px: float) -> FrameVerdict:
    def verdict(status, reason: str = "", **kw) -> FrameVerdict:
        return FrameVerdict(block.id, "object", status, reason, **kw)

    if not seen:
        return verdict("not_seen", f"its marker {marker.id} is not seen in {' or '.join(p.spec.id for p in places)}")
    if len(seen) > 1:
        return verdict("rejected", f"its marker {marker.id} is seen {len(seen)} times in one image (a second print of it in view?)")
    pixels = seen[0].corners
    place, z = _place_of(block, marker, pixels, camera, places)
    if place is None:
        return verdict("rejected", f"its marker {marker.id} is seen where no located container's floor is (fallen out?)")
    entry = MarkerEntry(marker.id, block.id, "object", marker.size, g.transform(p=[0.0, 0.0, z]) @ marker.T)
    view = MarkerView(entry, pixels)
    start = planar_guess([view], camera)
    if start is None:
        return verdict("rejected", f"its marker {marker.id} is seen where no ray from the camera meets {place.spec.id}'s floor")
    fit = planar_fit([view], camera, start, sigma_floor_px)
    measures = {"rms_px": fit.rms_px}
    problems = []
    tilt = min((b.tilt_deg for b in ippe_branches(view, camera, fit.pose)), default=float("nan"))
    measures["tilt_deg"] = tilt
    if not tilt <= limits.max_tilt_deg:
        problems.append(f"its top tilts {tilt:.0f} deg (the block is not standing on a face)")
    ratio = _size_ratio(view, camera)
    measures["size_ratio"] = ratio
    if not abs(ratio - 1.0) <= limits.max_size_error:
        problems.append(f"its marker looks {abs(ratio - 1.0) * 100:.1f} % {'larger' if ratio > 1 else 'smaller'} than printed "
                        f"at {place.spec.id}'s floor (limit {limits.max_size_error * 100:.0f} %): it does not stand on that floor "
                        f"({'on another block' if ratio > 1 else 'below it'}?)")
    if fit.rms_px > limits.max_rms_px:
        problems.append(f"its corners miss the planar pose by {fit.rms_px:.2f} px RMS (limit {limits.max_rms_px} px)")
    out = _reach_out(block, fit.pose, place)
    measures["outside_m"] = out
    if out > limits.outside_m:
        problems.append(f"it reaches {out * 1000:.0f} mm out of {place.spec.id}'s inner floor")
    if problems:
        return verdict("rejected", "; ".join(problems), measures=measures)
    return verdict("ok", "", pose=fit.pose, cov=fit.cov, used=(marker.id,), measures=measures)


def _place_of(block: BlockSpec, marker: MarkerSpec, pixels: np.ndarray, camera: CameraModel,
              places: list[_Place]) -> tuple[_Place | None, float]:
    """The located container whose floor the marker's centre is seen over, and the block centre's height there."""
    for place in places:
        z = _top_height(place.spec, place.T_world, block)
        top = z + float(marker.T[2, 3])
        p = camera.intersect_heights(pixels.mean(axis=0)[None], np.array([top]))[0]
        if np.all(np.isfinite(p)) and place.spec.contains_point(place.T_world, [p[0], p[1], z], margin=0.01):
            return place, z
    return None, 0.0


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


def _reach_out(block: BlockSpec, pose: tuple[float, float, float], place: _Place) -> float:
    """How far (m) the block's outline reaches beyond the container's inner floor (0 when inside)."""
    pts = _outline(block, pose)
    T = g.inverse(place.T_world)
    local = pts @ T[:2, :2].T + T[:2, 3]
    half = np.array(place.spec.inner[:2]) / 2
    return float(max(0.0, np.max(np.abs(local) - half)))


def _overlaps(verdicts: list[FrameVerdict], scene: Scene) -> list[FrameVerdict]:
    """Rejects both of two blocks whose located outlines overlap: two solid blocks cannot."""
    ok = [v for v in verdicts if v.status == "ok"]
    clash: dict[str, str] = {}
    for i, a in enumerate(ok):
        for b in ok[i + 1:]:
            if not g.convex_apart(_outline(scene.block(a.container), a.pose), _outline(scene.block(b.container), b.pose), -OVERLAP_M):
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
        """Every block's estimate (scene order) from ``n_frames`` frames, looking in the located ``containers``."""
        if not containers:
            raise ObjectPerceptionError("no located container to look for objects in")
        if self.n_frames < 1:
            raise ObjectPerceptionError(f"n_frames must be at least 1, got {self.n_frames}")
        rois = [region_of_interest(self.camera, self.scene.container(cid), T) for cid, T in containers.items()]
        frames: list[list[FrameVerdict]] = []
        unknown: set[int] = set()
        for i in range(self.n_frames):
            image = self._grab(i)
            detections = detect_in(image, rois, self.detector)
            unknown.update(unknown_object_markers(detections, self.scene))
            frames.append(judge_objects(detections, self.camera, self.scene, containers, self.limits, self.trust.sigma_floor_px))
        estimates = [self._estimate(fuse([f[k] for f in frames], self.trust), containers)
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

    def _estimate(self, fused: ContainerEstimate, containers: Mapping[str, np.ndarray]) -> ObjectEstimate:
        """The fused estimate with the container it stands in and its centre's height there."""
        block = self.scene.block(fused.id)
        place = None if fused.pose is None else next(
            (cid for cid, T in containers.items()
             if self.scene.container(cid).contains_point(T, [fused.pose[0], fused.pose[1], _top_height(self.scene.container(cid), T, block)])),
            None)
        z = _top_height(self.scene.container(place), containers[place], block) if place else 0.0
        return ObjectEstimate(fused.id, fused.status, fused.pose, fused.sigma, fused.reason, place, z, fused.frames)


def not_located_objects(estimates: list[ObjectEstimate]) -> list[str]:
    """Why each object cannot be trusted (empty when all are located)."""
    return [f"{e.id} {e.status.replace('_', ' ')}: {e.reason}" for e in estimates if not e.located]
