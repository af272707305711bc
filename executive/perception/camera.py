"""The camera model: intrinsics, lens distortion and where the camera sits in the world.

Perception needs exactly three facts about a camera: how a point in the camera frame lands on a
pixel (``K`` and the OpenCV distortion coefficients ``dist``), the image size, and the camera's
pose in the world (``T_world``, OpenCV axes: z forward, x right, y down the image). The sim
writes one from its :class:`~executive.scene.CameraSpec`; a real camera gets one from a
calibration. File format ``handloop.camera`` version 1 (JSON), documented in docs/perception.md.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from handloop.executive import geometry as g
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

    @property
    def T_camera_world(self) -> np.ndarray:
        return g.inverse(self.T_world)

    @property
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

    def rays_world(self, pixels: np.ndarray) -> np.ndarray:
        """Unit viewing directions (N, 3) in the world frame through the given pixels."""
        n = self.normalize(pixels)
        d = np.column_stack([n, np.ones(len(n))]) @ self.T_world[:3, :3].T
        return d / np.linalg.norm(d, axis=1, keepdims=True)

    def intersect_heights(self, pixels: np.ndarray, z: np.ndarray) -> np.ndarray:
        """World points (N, 3) where each pixel's ray meets the horizontal plane at height ``z[i]``.

        Rays that run parallel to or away from their plane give NaN rows.
        """
        d = self.rays_world(pixels)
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
        except (TypeError, ValueError) as e:
            raise CameraError(f"{where}: {e}") from None
        if dist.size not in (4, 5, 8, 12, 14):
            raise CameraError(f"{where}: dist must have 4, 5, 8, 12 or 14 coefficients (OpenCV order), got {dist.size}")
        if width <= 0 or height <= 0:
            raise CameraError(f"{where}: width and height must be positive, got {width} x {height}")
        if K[0, 0] <= 0 or K[1, 1] <= 0:
            raise CameraError(f"{where}: K must have positive focal lengths, got fx={K[0, 0]}, fy={K[1, 1]}")
        check_rigid(T, CameraError, f"{where}: T_world_camera")
        return cls(K=K, width=width, height=height, T_world=T, dist=dist)

    def save(self, path: str | Path) -> None:
        write_json(path, self.to_dict())

    @classmethod
    def load(cls, path: str | Path) -> "CameraModel":
        return cls.from_dict(read_json(path, CameraError), where=str(path))


def _matrix(value: object, shape: tuple[int, int], where: str, name: str) -> np.ndarray:
    a = np.asarray(value, float)
    if a.shape != shape:
        raise CameraError(f"{where}: {name} must be a {shape[0]}x{shape[1]} matrix, got shape {a.shape}")
    return a
