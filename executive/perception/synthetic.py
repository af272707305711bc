"""Synthetic camera images of a scene's markers, for tests and benchmarks without MuJoCo.

Draws the table, each container's footprint and marker tab, its ArUco markers and the table's
reference markers through a
:class:`~executive.perception.camera.CameraModel`: every planar part is mapped into the image by
its homography at ``supersample`` times the resolution and area-averaged down (anti-aliased
edges as a real lens and sensor give), then blurred, lens-distorted and given sensor noise.
Faults can be planted: a container posed off its nominal pose (lifted, tilted), a marker
printed upside down, a marker hidden, an occluding plate.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from handloop.executive import geometry as g
from handloop.executive.perception.camera import CameraModel
from handloop.executive.perception.registry import DICTIONARY
from handloop.executive.scene import TAB_THICKNESS, ContainerSpec, MarkerSpec, Scene

TABLE_GREY = 120
FOOTPRINT_GREY = 70
TAB_GREY = 235
_MODULES = 6  # a 4x4 marker plus its one-module black border, per side


@dataclass
class Faults:
    """What to get wrong on purpose in a synthetic image."""

    T_world_container: dict[str, np.ndarray] = field(default_factory=dict)  # true pose overrides
    flipped: set[int] = field(default_factory=set)  # marker ids printed rotated by 180 deg
    hidden: set[int] = field(default_factory=set)  # marker ids not printed at all
    occluders: list[np.ndarray] = field(default_factory=list)  # world polygons (N, 3) drawn on top


def synthetic_image(
    scene: Scene,
    camera: CameraModel,
    faults: Faults | None = None,
    *,
    supersample: int = 4,
    blur_px: float = 0.5,
    noise: float = 2.0,
    seed: int = 0,
) -> np.ndarray:
    """A grey uint8 image (height, width) of the scene's markers as ``camera`` sees them."""
    faults = faults or Faults()
    s = supersample
    K = camera.K.copy()
    # Sub-pixel j of the fine canvas is centred on coarse pixel coordinate (j + 0.5) / s - 0.5.
    K[:2, :] *= s
    K[0, 2] = s * (camera.K[0, 2] + 0.5) - 0.5
    K[1, 2] = s * (camera.K[1, 2] + 0.5) - 0.5
    size = (camera.width * s, camera.height * s)
    canvas = np.full((size[1], size[0]), TABLE_GREY, np.uint8)
    T_cw = camera.T_camera_world
    dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, DICTIONARY))

    for m in scene.references:  # on the table, under whatever stands on it
        _print(canvas, K, T_cw, m, dictionary, faults)
    for c in scene.containers:
        T_wc = faults.T_world_container.get(c.id, c.T_world)
        ox, oy, height = c.outer
        _fill(canvas, K, T_cw @ T_wc, _rect(-ox, ox, -oy, oy, height), FOOTPRINT_GREY)
        if c.tab > 0:
            _fill(canvas, K, T_cw @ T_wc, _rect(ox, ox + c.tab, -oy, oy, TAB_THICKNESS), TAB_GREY)
        for m in c.markers:
            _print(canvas, K, T_cw @ T_wc, m, dictionary, faults)
    for poly in faults.occluders:
        _fill(canvas, K, T_cw, np.asarray(poly, float), 40)

    img = cv2.resize(canvas, (camera.width, camera.height), interpolation=cv2.INTER_AREA)
    if blur_px > 0:
        img = cv2.GaussianBlur(img, (0, 0), blur_px)
    if np.any(camera.dist):
        img = _distort(img, camera)
    if noise > 0:
        rng = np.random.default_rng(seed)
        img = np.clip(img + rng.normal(0.0, noise, img.shape), 0, 255).astype(np.uint8)
    return img


def _print(canvas: np.ndarray, K: np.ndarray, T_cam_owner: np.ndarray, m: MarkerSpec, dictionary, faults: Faults) -> None:
    """A marker printed with a one-module white surround on its owner (a container, or the world)."""
    if m.id in faults.hidden:
        return
    T_cm = T_cam_owner @ np.asarray(m.T)
    q = m.size / 2 + m.size / _MODULES
    _fill(canvas, K, T_cm, _rect(-q, q, -q, q, 0.0), TAB_GREY)
    _warp_marker(canvas, K, T_cm, dictionary, m.id, m.size, flipped=m.id in faults.flipped)


def _rect(x0: float, x1: float, y0: float, y1: float, z: float) -> np.ndarray:
    return np.array([[x0, y0, z], [x1, y0, z], [x1, y1, z], [x0, y1, z]])


def _fill(canvas: np.ndarray, K: np.ndarray, T_cam_obj: np.ndarray, poly: np.ndarray, value: int) -> None:
    """Fill a planar polygon given in the object frame (all its vertices in front of the camera)."""
    P = (T_cam_obj[:3, :3] @ poly.T).T + T_cam_obj[:3, 3]
    if np.any(P[:, 2] <= 1e-6):
        return
    uv = (K @ P.T).T
    uv = uv[:, :2] / uv[:, 2:]
    shift = 4  # fixed-point vertices: polygon edges land at sub-pixel positions
    cv2.fillPoly(canvas, [np.round(uv * (1 << shift)).astype(np.int32)], int(value), lineType=cv2.LINE_8, shift=shift)


def _warp_marker(canvas: np.ndarray, K: np.ndarray, T_cm: np.ndarray, dictionary, marker_id: int, size: float, flipped: bool) -> None:
    n = _MODULES * 20
    tex = cv2.aruco.generateImageMarker(dictionary, marker_id, n)
    if flipped:
        tex = cv2.rotate(tex, cv2.ROTATE_180)
    # Texture pixel (u, v), centres at integers, to the marker plane: x right, y up.
    A = np.array([[size / n, 0.0, -size / 2 + 0.5 * size / n], [0.0, -size / n, size / 2 - 0.5 * size / n], [0.0, 0.0, 1.0]])
    H = K @ np.column_stack([T_cm[:3, 0], T_cm[:3, 1], T_cm[:3, 3]]) @ A
    dsize = (canvas.shape[1], canvas.shape[0])
    warped = cv2.warpPerspective(tex, H, dsize, flags=cv2.INTER_NEAREST, borderValue=0)
    mask = cv2.warpPerspective(np.full_like(tex, 255), H, dsize, flags=cv2.INTER_NEAREST, borderValue=0)
    canvas[mask > 0] = warped[mask > 0]


def _distort(ideal: np.ndarray, camera: CameraModel) -> np.ndarray:
    """Resample an ideal-pinhole image as the camera's distorting lens would have taken it."""
    h, w = ideal.shape
    u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    n = camera.normalize(np.column_stack([u.ravel(), v.ravel()]))
    src = n @ camera.K[:2, :2].T + camera.K[:2, 2]
    maps = src.reshape(h, w, 2).astype(np.float32)
    return cv2.remap(ideal, maps[..., 0], maps[..., 1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)


def planted_pose(container: ContainerSpec, lift: float = 0.0, tilt_deg: float = 0.0) -> np.ndarray:
    """A container's true pose lifted off the table and/or tilted about its own y axis."""
    c, s = np.cos(np.radians(tilt_deg)), np.sin(np.radians(tilt_deg))
    R_tilt = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    return container.T_world @ g.transform(R_tilt, [0.0, 0.0, lift])
