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
from handloop.executive.perception.registry import MarkerEntry, marker_corners

Pose2 = tuple[float, float, float]  # x, y (m), yaw (rad)


@dataclass(frozen=True)
class MarkerView:
    """A detected marker matched with its registry entry: corners in pixels and container frame."""

    entry: MarkerEntry
    pixels: np.ndarray  # (4, 2), ArUco order

    @functools.cached_property
    def points(self) -> np.ndarray:
        """The marker's corners (4, 3) in the container frame (computed once per view)."""
        return self.entry.corners()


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
    return np.vstack([v.points for v in views]), np.vstack([v.pixels for v in views])


def planar_guess(views: list[MarkerView], camera: CameraModel) -> Pose2 | None:
    """Closed-form (x, y, yaw): corner rays cut at their known heights, then 2D Kabsch."""
    Q, px = _stack(views)
    P = camera.intersect_heights(px, Q[:, 2])
    if not np.all(np.isfinite(P)):
        return None
    a, b = Q[:, :2], P[:, :2]
    am, bm = a.mean(axis=0), b.mean(axis=0)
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
    Q, px = _stack(views)
    obs = camera.normalize(px)
    f = camera.focal
    T_cw = camera.T_camera_world
    R_cw = T_cw[:3, :3]
    # What does not change with the pose, once per fit: the corners' height term in the camera
    # frame, and the matrices that turn the corners' rotated (x, y) into camera coordinates and
    # into their derivative with respect to yaw.
    fixed = (Q[:, 2:3] * R_cw[:, 2] + T_cw[:3, 3], R_cw[:, :2].T.copy(), np.array([R_cw[:, 1], -R_cw[:, 0]]), Q[:, :2])
    p = np.array(start, float)
    for _ in range(iterations):
        r, J = _residuals(p, obs, f, R_cw, *fixed)
        # Gauss-Newton by its normal equations: a 3x3 solve (J has full rank for two or more corners).
        step = _solve3(J.T @ J, -(J.T @ r))
        p += step
        if math.hypot(step[0], step[1]) < 1e-8 and abs(step[2]) < 1e-8:
            break
    r, J = _residuals(p, obs, f, R_cw, *fixed)
    n = r.size
    ss = float(r @ r)
    rms = float(np.sqrt(ss / n))
    s = max(float(np.sqrt(ss / max(n - 3, 1))), sigma_floor_px)
    cov = s**2 * _inverse(J.T @ J)
    p[2] = float(np.arctan2(np.sin(p[2]), np.cos(p[2])))
    return PlanarFit((float(p[0]), float(p[1]), float(p[2])), cov, r.reshape(-1, 2), rms)


def _solve3(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``A x = b`` for a 3x3 ``A`` by Cramer's rule in plain floats: each fit solves a few of
    them, and numpy's general solver costs ten times more in its checks than in the arithmetic.
    A singular system goes to numpy's, which says so."""
    (a, b_, c), (d, e, f), (g_, h, i) = A.tolist()
    x, y, z = b.tolist()
    m1, m2, m3 = e * i - f * h, d * i - f * g_, d * h - e * g_
    det = a * m1 - b_ * m2 + c * m3
    if det == 0.0 or not math.isfinite(det):
        return np.linalg.solve(A, b)
    return np.array([
        (x * m1 - b_ * (y * i - f * z) + c * (y * h - e * z)) / det,
        (a * (y * i - f * z) - x * m2 + c * (d * z - y * g_)) / det,
        (a * (e * z - y * h) - b_ * (d * z - y * g_) + x * m3) / det,
    ])


def _inverse(A: np.ndarray) -> np.ndarray:
    """``A^-1``, or the pseudo-inverse where ``A`` is singular (no corner constrains a direction)."""
    try:
        return np.linalg.inv(A)
    except np.linalg.LinAlgError:
        return np.linalg.pinv(A)


def _residuals(p: np.ndarray, obs: np.ndarray, f: float, R_cw: np.ndarray, height: np.ndarray, to_camera: np.ndarray,
               turn: np.ndarray, Qxy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixel residuals (2N,) of the corners at planar pose p, and d r / d p (2N, 3).

    The corners' container-frame (x, y) are ``Qxy``; ``height`` is their height's part of the
    camera-frame point (with the camera's translation), ``to_camera`` the world x and y axes in the
    camera frame (2, 3), ``turn`` the same for a corner's turning direction (-y, x) (2, 3).
    """
    x, y, yaw = p.tolist()
    c, s = math.cos(yaw), math.sin(yaw)
    rxy = Qxy @ np.array([[c, s], [-s, c]])  # the corners turned by yaw, (N, 2)
    Pc = (rxy + (x, y)) @ to_camera + height
    z = Pc[:, 2:3]
    uv = Pc[:, :2] / z
    r = (f * (uv - obs)).ravel()
    # d Pc / d (x, y, yaw) per corner: the world x and y axes, and the corner's turning direction.
    dPc = np.empty((len(Qxy), 3, 3))  # corner, camera axis, parameter
    dPc[:, :, :2] = R_cw[:, :2]
    dPc[:, :, 2] = rxy @ turn
    J = (f / z)[:, :, None] * (dPc[:, :2, :] - uv[:, :, None] * dPc[:, 2:3, :])
    return r, J.reshape(-1, 3)


def ippe_branches(view: MarkerView, camera: CameraModel, pose: Pose2) -> list[IppeBranch]:
    """Both IPPE_SQUARE solutions of one marker, with each one's tilt from the planar prediction."""
    ok, rvecs, tvecs, errors = cv2.solvePnPGeneric(
        marker_corners(view.entry.size), view.pixels.reshape(-1, 1, 2), camera.K, camera.dist, flags=cv2.SOLVEPNP_IPPE_SQUARE)
    if not ok:
        return []
    expected = (g.planar(*pose) @ view.entry.T)[:3, 2]
    out = []
    for rvec, tvec, err in zip(rvecs, tvecs, np.ravel(errors)):
        T_cm = g.transform(cv2.Rodrigues(rvec)[0], np.ravel(tvec))
        T_wm = camera.T_world @ T_cm
        tilt = float(np.degrees(np.arccos(np.clip(T_wm[:3, 2] @ expected, -1.0, 1.0))))
        out.append(IppeBranch(T_wm, float(err), tilt))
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
