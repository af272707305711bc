"""One frame, one container: its planar pose (x, y, yaw) from the corners of its markers.

A container stands on the table, so its pose has three unknowns, not six. Every registered
corner has a known height above the table (its z in the container frame does not change when the
container turns about z), so each detected corner's viewing ray meets its own horizontal plane
at one point: a closed-form 2D rigid alignment of those points with the registered corners gives
the first estimate, with no IPPE two-fold ambiguity to resolve. Gauss-Newton on the reprojection
error in the image then refines (x, y, yaw) over all corners of all the container's markers at
once (a marker board per container), and its normal matrix gives the covariance.

Per-marker IPPE_SQUARE solutions and a free 6-DoF board pose are computed only as evidence for
the trust checks (:mod:`executive.perception.checks`): a marker whose both IPPE branches tilt away
from the table, or a board whose free pose floats above or tilts off the table, contradicts the
planar model.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import cv2
import numpy as np

from handloop.executive import geometry as g
from handloop.executive.perception.camera import CameraModel
from handloop.executive.perception.registry import MarkerEntry

Pose2 = tuple[float, float, float]  # x, y (m), yaw (rad)
_PREVIOUS = [3, 0, 1, 2]  # corner i - 1 of each corner i (np.roll by one, without its overhead)


@dataclass(frozen=True)
class MarkerView:
    """A detected marker matched with its registry entry: corners in pixels and container frame."""

    entry: MarkerEntry
    pixels: np.ndarray  # (4, 2), ArUco order

    @property
    def points(self) -> np.ndarray:
        """The marker's corners (4, 3) in the container frame (the entry's, computed once)."""
        return self.entry.corners()

    @functools.cached_property
    def centre(self) -> np.ndarray:
        """The marker's centre (3,) in the container frame."""
        return self.points.sum(axis=0) / len(self.points)  # .mean(axis=0), without its overhead

    @functools.cached_property
    def side_px(self) -> float:
        """The mean length of the marker's four edges in the image, in pixels."""
        return float(np.linalg.norm(self.pixels - self.pixels[_PREVIOUS], axis=1).mean())

    def normalized(self, camera: CameraModel) -> np.ndarray:
        """The corners in ``camera``'s undistorted normalized coordinates (N, 2): kept for the last
        camera asked, since a frame's checks fit the same view several times."""
        kept = self.__dict__.get("_normalized")
        if kept is None or kept[0] is not camera:
            kept = (camera, camera.normalize(self.pixels))
            self.__dict__["_normalized"] = kept
        return kept[1]


@dataclass(frozen=True)
class PlanarFit:
    """The least-squares planar pose of a set of marker views and how well it explains them."""

    pose: Pose2
    cov: np.ndarray  # (3, 3) over (x, y, yaw), from the residuals (floored)
    residuals: np.ndarray  # (N, 2) pixels, projected minus detected
    rms_px: float

    @property
    def T_world(self) -> np.ndarray:
        return g.planar(*self.pose)


@dataclass(frozen=True)
class IppeBranch:
    """One of IPPE_SQUARE's two solutions for a marker, and how far it tilts from expectation."""

    T_world_marker: np.ndarray
    error_px: float  # IPPE's RMS reprojection error of this branch
    tilt_deg: float  # angle between this branch's face normal and the one the planar pose predicts


def _stack(views: list[MarkerView]) -> tuple[np.ndarray, np.ndarray]:
    if len(views) == 1:  # each marker alone, for every marker of every frame: no copies
        return views[0].points, views[0].pixels
    return np.concatenate([v.points for v in views]), np.concatenate([v.pixels for v in views])


def normalized(views: list[MarkerView], camera: CameraModel) -> np.ndarray:
    """All views' corners in ``camera``'s undistorted normalized coordinates (N, 2), stacked
    (each point is undistorted on its own, so stacking the views' own is the same)."""
    if len(views) == 1:
        return views[0].normalized(camera)
    return np.concatenate([v.normalized(camera) for v in views])


def planar_guess(views: list[MarkerView], camera: CameraModel) -> Pose2 | None:
    """Closed-form (x, y, yaw): corner rays cut at their known heights, then 2D Kabsch."""
    Q, px = _stack(views)
    P = camera.intersect_heights(px, Q[:, 2], normalized(views, camera))
    if not np.all(np.isfinite(P)):
        return None
    a, b = Q[:, :2], P[:, :2]
    am, bm = a.sum(axis=0) / len(a), b.sum(axis=0) / len(b)  # the means
    H = (a - am).T @ (b - bm)
    yaw = float(np.arctan2(H[0, 1] - H[1, 0], H[0, 0] + H[1, 1]))
    t = bm - g.rot_z(yaw)[:2, :2] @ am
    return float(t[0]), float(t[1]), yaw


def planar_fit(views: list[MarkerView], camera: CameraModel, start: Pose2, sigma_floor_px: float = 0.1, iterations: int = 10) -> PlanarFit:
    """Gauss-Newton over (x, y, yaw) on the reprojection error of all corners.

    Works in undistorted normalized coordinates scaled by the focal length, so residuals are in
    (undistorted) pixels. The covariance is ``s^2 (J^T J)^-1`` with ``s`` the residuals' RMS
    corrected for the three fitted parameters, but never below ``sigma_floor_px``: a perfect
    render must not claim a perfect pose.
    """
    Q = _stack(views)[0]
    obs = normalized(views, camera)
    f = camera.focal
    T_cw = camera.T_camera_world
    R_cw = T_cw[:3, :3]
    # What does not change with the pose, once per fit: the corners' height term in the camera
    # frame, and the matrices that turn the corners' rotated (x, y) into camera coordinates and
    # into their derivative with respect to yaw.
    # d Pc / d (x, y, yaw) per corner (corner, camera axis, parameter): the world x and y axes in
    # the camera frame, the same for every corner and pose; _residuals fills in the yaw column.
    dPc = np.empty((len(Q), 3, 3))
    dPc[:, :, :2] = R_cw[:, :2]
    fixed = (Q[:, 2:3] * R_cw[:, 2] + T_cw[:3, 3], R_cw[:, :2].T.copy(), np.array([R_cw[:, 1], -R_cw[:, 0]]), Q[:, :2], dPc)
    x, y, yaw = start
    for _ in range(iterations):
        r, J = _residuals(x, y, yaw, obs, f, *fixed)
        # Gauss-Newton by its normal equations: a 3x3 solve (J has full rank for two or more corners).
        dx, dy, dyaw = _solve3(J.T @ J, -(J.T @ r))
        x, y, yaw = x + dx, y + dy, yaw + dyaw
        if math.hypot(dx, dy) < 1e-8 and abs(dyaw) < 1e-8:
            break
    r, J = _residuals(x, y, yaw, obs, f, *fixed)
    n = r.size
    ss = float(r @ r)
    rms = math.sqrt(ss / n)
    s = max(math.sqrt(ss / max(n - 3, 1)), sigma_floor_px)
    cov = s**2 * _inverse(J.T @ J)
    return PlanarFit((float(x), float(y), float(np.arctan2(np.sin(yaw), np.cos(yaw)))), cov, r.reshape(-1, 2), rms)


def _solve3(A: np.ndarray, b: np.ndarray) -> tuple[float, float, float]:
    """``A x = b`` for a 3x3 ``A`` by Cramer's rule in plain floats: each fit solves a few of
    them, and numpy's general solver costs ten times more in its checks than in the arithmetic.
    A singular system goes to numpy's, which says so."""
    (a, b_, c), (d, e, f), (g_, h, i) = A.tolist()
    x, y, z = b.tolist()
    m1, m2, m3 = e * i - f * h, d * i - f * g_, d * h - e * g_
    det = a * m1 - b_ * m2 + c * m3
    if det == 0.0 or not math.isfinite(det):
        return tuple(np.linalg.solve(A, b).tolist())
    return (
        (x * m1 - b_ * (y * i - f * z) + c * (y * h - e * z)) / det,
        (a * (y * i - f * z) - x * m2 + c * (d * z - y * g_)) / det,
        (a * (e * z - y * h) - b_ * (d * z - y * g_) + x * m3) / det,
    )


def _inverse(A: np.ndarray) -> np.ndarray:
    """``A^-1`` of a symmetric 3x3 ``A`` by its adjugate in plain floats (as :func:`_solve3`), or
    the pseudo-inverse where ``A`` is singular (no corner constrains a direction)."""
    (a, b, c), (_, e, f), (_, _, i) = A.tolist()
    m1, m2, m3 = e * i - f * f, b * i - f * c, b * f - e * c
    det = a * m1 - b * m2 + c * m3
    if det == 0.0 or not math.isfinite(det):
        return np.linalg.pinv(A)
    m5, m6, m9 = a * i - c * c, a * f - b * c, a * e - b * b
    return np.array([[m1, -m2, m3], [-m2, m5, -m6], [m3, -m6, m9]]) / det


def _residuals(x: float, y: float, yaw: float, obs: np.ndarray, f: float, height: np.ndarray, to_camera: np.ndarray,
               turn: np.ndarray, Qxy: np.ndarray, dPc: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixel residuals (2N,) of the corners at planar pose (x, y, yaw), and d r / d p (2N, 3).

    The corners' container-frame (x, y) are ``Qxy``; ``height`` is their height's part of the
    camera-frame point (with the camera's translation), ``to_camera`` the world x and y axes in the
    camera frame (2, 3), ``turn`` the same for a corner's turning direction (-y, x) (2, 3).
    ``dPc`` (N, 3, 3) holds d Pc / d (x, y) per corner; its yaw column is written here.
    """
    c, s = math.cos(yaw), math.sin(yaw)
    rxy = Qxy @ np.array([[c, s], [-s, c]])  # the corners turned by yaw, (N, 2)
    Pc = (rxy + (x, y)) @ to_camera + height
    z = Pc[:, 2:3]
    uv = Pc[:, :2] / z
    r = (f * (uv - obs)).ravel()
    dPc[:, :, 2] = rxy @ turn  # d Pc / d yaw: the corner's turning direction
    J = (f / z)[:, :, None] * (dPc[:, :2, :] - uv[:, :, None] * dPc[:, 2:3, :])
    return r, J.reshape(-1, 3)


def ippe_branches(view: MarkerView, camera: CameraModel, pose: Pose2) -> list[IppeBranch]:
    """Both IPPE_SQUARE solutions of one marker, with each one's tilt from the planar prediction."""
    ok, rvecs, tvecs, errors = cv2.solvePnPGeneric(
        view.entry.square, view.pixels.reshape(-1, 1, 2), camera.K, camera.dist, flags=cv2.SOLVEPNP_IPPE_SQUARE)
    if not ok:
        return []
    expected = g.rot_z(pose[2]) @ view.entry.T[:3, 2]  # the marker's face normal, the container turned by the planar yaw
    out = []
    for rvec, tvec, err in zip(rvecs, tvecs, np.ravel(errors).tolist()):
        T_wm = camera.T_world @ g.transform(cv2.Rodrigues(rvec)[0], tvec.ravel())
        tilt = math.degrees(math.acos(max(-1.0, min(1.0, float(T_wm[:3, 2] @ expected)))))
        out.append(IppeBranch(T_wm, err, tilt))
    return out


def free_pose(views: list[MarkerView], camera: CameraModel, start: np.ndarray) -> np.ndarray | None:
    """The container's unconstrained 6-DoF pose in the world from all its corners (LM from ``start``)."""
    Q, px = _stack(views)
    T0 = camera.T_camera_world @ start
    rvec0, _ = cv2.Rodrigues(T0[:3, :3])
    ok, rvec, tvec = cv2.solvePnP(Q, px.reshape(-1, 1, 2), camera.K, camera.dist, rvec0.copy(), T0[:3, 3].copy(), useExtrinsicGuess=True, flags=cv2.SOLVEPNP_ITERATIVE)
    if not ok:
        return None
    return camera.T_world @ g.transform(cv2.Rodrigues(rvec)[0], np.ravel(tvec))
