"""The camera model: intrinsics, lens distortion and where the camera sits in the world.

Perception needs exactly three facts about a camera: how a point in the camera frame lands on a
pixel (``K`` and the OpenCV distortion coefficients ``dist``), the image size, and the camera's
pose in the world (``T_world``, OpenCV axes: z forward, x right, y down the image). The sim
writes one from its :class:`~executive.scene.CameraSpec`; a real camera gets one from a
calibration. File format ``handloop.camera`` version 1 (JSON), documented in docs/perception.md.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from handloop.executive import geometry as g
from handloop.executive import input_limits
from handloop.executive.perception.jsonfile import check_header, check_rigid, read_json, write_json
from handloop.executive.scene import CameraSpec

FORMAT = "handloop.camera"
VERSION = 1


class CameraError(ValueError):
    """A camera model that cannot be used; the message names the file and field."""


@dataclass(frozen=True)
class CameraModel:
    """A calibrated pinhole camera with OpenCV distortion, placed in the world frame."""

    K: np.ndarray
    width: int
    height: int
    T_world: np.ndarray
    dist: np.ndarray = field(default_factory=lambda: np.zeros(5))

    def __post_init__(self) -> None:
        object.__setattr__(self, "K", np.asarray(self.K, float).reshape(3, 3))
        object.__setattr__(self, "T_world", np.asarray(self.T_world, float).reshape(4, 4))
        object.__setattr__(self, "dist", np.asarray(self.dist, float).ravel())

    @classmethod
    def from_spec(cls, spec: CameraSpec) -> "CameraModel":
        """The ideal (distortion-free) camera a scene description places, as a renderer images it.

        OpenCV puts pixel centres at integer coordinates, so an image's optical centre is at
        ((width - 1) / 2, (height - 1) / 2). Taking width / 2 instead shifts every pose by half a
        pixel (about 1 mm at a metre), as measured on MuJoCo renders.
        """
        K = np.array(spec.K, float)
        K[0, 2] = (spec.width - 1) / 2
        K[1, 2] = (spec.height - 1) / 2
        return cls(K=K, width=spec.width, height=spec.height, T_world=spec.T_world)

    @functools.cached_property
    def T_camera_world(self) -> np.ndarray:
        """The world in the camera frame (read-only: computed once, every fit of a frame asks for it)."""
        return _read_only(g.inverse(self.T_world))

    @functools.cached_property
    def focal(self) -> float:
        """Mean focal length in pixels: converts normalized-image errors to pixel errors."""
        return float(0.5 * (self.K[0, 0] + self.K[1, 1]))

    def project(self, points_world: np.ndarray) -> np.ndarray:
        """Pixels (N, 2) of world points (N, 3), through the lens distortion."""
        P = np.asarray(points_world, float).reshape(-1, 3)
        T = self.T_camera_world
        rvec, _ = cv2.Rodrigues(T[:3, :3])
        pix, _ = cv2.projectPoints(P, rvec, T[:3, 3], self.K, self.dist)
        return pix.reshape(-1, 2)

    def normalize(self, pixels: np.ndarray) -> np.ndarray:
        """Undistorted normalized image coordinates (N, 2) (x/z, y/z in the camera frame)."""
        pts = np.asarray(pixels, float).reshape(-1, 1, 2)
        return cv2.undistortPoints(pts, self.K, self.dist).reshape(-1, 2)

    def rays_world(self, pixels: np.ndarray, normalized: np.ndarray | None = None) -> np.ndarray:
        """Unit viewing directions (N, 3) in the world frame through the given pixels (or through
        their ``normalized`` coordinates, where the caller has them already)."""
        n = self.normalize(pixels) if normalized is None else normalized
        d = np.column_stack([n, np.ones(len(n))]) @ self.T_world[:3, :3].T
        return d / np.linalg.norm(d, axis=1, keepdims=True)

    def intersect_heights(self, pixels: np.ndarray, z: np.ndarray, normalized: np.ndarray | None = None) -> np.ndarray:
        """World points (N, 3) where each pixel's ray meets the horizontal plane at height ``z[i]``.

        Rays that run parallel to or away from their plane give NaN rows.
        """
        d = self.rays_world(pixels, normalized)
        c = self.T_world[:3, 3]
        with np.errstate(divide="ignore", invalid="ignore"):
            s = (np.asarray(z, float) - c[2]) / d[:, 2]
        s = np.where(s > 0, s, np.nan)
        return c + s[:, None] * d

    # --- file format ------------------------------------------------------------------
    def to_dict(self) -> dict:
        return {
            "format": FORMAT, "version": VERSION,
            "width": self.width, "height": self.height,
            "K": self.K.tolist(), "dist": self.dist.tolist(),
            "T_world_camera": self.T_world.tolist(),
        }

    @classmethod
    def from_dict(cls, d: dict, where: str = "camera") -> "CameraModel":
        check_header(d, FORMAT, VERSION, CameraError, where)
        try:
            K = _matrix(d["K"], (3, 3), where, "K")
            T = _matrix(d["T_world_camera"], (4, 4), where, "T_world_camera")
            dist = np.asarray(d.get("dist", [0.0] * 5), float).ravel()
            width, height = int(d["width"]), int(d["height"])
        except KeyError as e:
            raise CameraError(f"{where}: missing field {e.args[0]!r}") from None
        except (TypeError, ValueError, OverflowError) as e:
            raise CameraError(f"{where}: {e}") from None
        if dist.size not in (4, 5, 8, 12, 14):
            raise CameraError(f"{where}: dist must have 4, 5, 8, 12 or 14 coefficients (OpenCV order), got {dist.size}")
        if not np.all(np.isfinite(dist)):
            raise CameraError(f"{where}: dist has a non-finite coefficient: {dist.tolist()}")
        if width <= 0 or height <= 0:
            raise CameraError(f"{where}: width and height must be positive, got {width} x {height}")
        if width * height > input_limits.MAX_IMAGE_PIXELS:
            raise CameraError(f"{where}: {input_limits.refusal(f'an image of {width} x {height} pixels', 'MAX_IMAGE_PIXELS')}")
        check_intrinsics(K, width, height, where)
        check_rigid(T, CameraError, f"{where}: T_world_camera")
        return cls(K=K, width=width, height=height, T_world=T, dist=dist)

    def save(self, path: str | Path) -> None:
        write_json(path, self.to_dict())

    @classmethod
    def load(cls, path: str | Path) -> "CameraModel":
        return cls.from_dict(read_json(path, CameraError), where=str(path))


def _read_only(a: np.ndarray) -> np.ndarray:
    a.flags.writeable = False
    return a


# A lens whose horizontal field of view lies outside these bounds is a typo in K, not a camera
# (a 2 deg telephoto is 29 image widths of focal length, a 170 deg fisheye 0.04).
MIN_FOV_DEG = 2.0
MAX_FOV_DEG = 170.0


def check_intrinsics(K: np.ndarray, width: int, height: int, where: str) -> None:
    """Refuse a camera matrix that is not finite, not invertible or not a plausible lens.

    ``K`` must have OpenCV's form ``[[fx, s, cx], [0, fy, cy], [0, 0, 1]]`` with focal lengths
    giving a field of view between MIN_FOV_DEG and MAX_FOV_DEG, a skew far below the focal
    length, and the principal point on the image.
    """
    if not np.all(np.isfinite(K)):
        raise CameraError(f"{where}: K has a non-finite entry: {K.tolist()}")
    if not (K[1, 0] == 0 and K[2, 0] == 0 and K[2, 1] == 0 and K[2, 2] == 1):
        raise CameraError(f"{where}: K must have the form [[fx, s, cx], [0, fy, cy], [0, 0, 1]], got {K.tolist()}")
    fx, fy = float(K[0, 0]), float(K[1, 1])
    if fx <= 0 or fy <= 0:
        raise CameraError(f"{where}: K must have positive focal lengths, got fx={fx}, fy={fy}")
    lo = width / (2 * np.tan(np.radians(MAX_FOV_DEG) / 2))
    hi = width / (2 * np.tan(np.radians(MIN_FOV_DEG) / 2))
    for name, f in (("fx", fx), ("fy", fy)):
        if not lo <= f <= hi:
            raise CameraError(f"{where}: K's {name}={f:g} px is no lens for a {width} px wide image "
                              f"(field of view {MIN_FOV_DEG:g}-{MAX_FOV_DEG:g} deg needs {lo:.1f}-{hi:.1f} px)")
    if not 0.5 <= fx / fy <= 2.0:
        raise CameraError(f"{where}: K's focal lengths fx={fx:g} and fy={fy:g} differ by more than a factor of 2")
    if abs(K[0, 1]) > 0.1 * fx:
        raise CameraError(f"{where}: K's skew {K[0, 1]:g} is implausibly large for fx={fx:g}")
    cx, cy = float(K[0, 2]), float(K[1, 2])
    if not (0 <= cx <= width and 0 <= cy <= height):
        raise CameraError(f"{where}: K's principal point ({cx:g}, {cy:g}) lies outside the {width} x {height} image")


def _matrix(value: object, shape: tuple[int, int], where: str, name: str) -> np.ndarray:
    a = np.asarray(value, float)
    if a.shape != shape:
        raise CameraError(f"{where}: {name} must be a {shape[0]}x{shape[1]} matrix, got shape {a.shape}")
    return a
