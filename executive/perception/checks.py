"""One frame's verdict on each container: a planar pose that passed every check, or why not.

Evidence that an estimate is wrong, in the order it is looked for:

1. duplicates: the same marker id twice in one image (a second print in view);
2. off-plane markers: a marker whose IPPE branch nearest the table's normal still tilts away
   from it (it lies on an opened lid, is propped up, or is not the registered marker);
3. disagreeing markers: two markers of one container that place it differently (one printed
   upside down shows up as a 180 deg disagreement); with three or more, a majority outvotes one;
4. edges moved: the black squares of all its markers look larger or smaller than registered by
   more than an image can explain (a marker printed at another size than registered);
5. off-plane board: the container's free 6-DoF pose over all its corners floats above or sinks
   below the table, or tilts (lifted or propped up), and the planar fit leaves a residual that a
   container standing on the table would not.

Before 5, the common shift of the markers' edges (4) is taken out of their corners: an
overexposed frame clips the white around a black square, the blurred clipped white eats into it,
and every edge moves inwards by the same fraction of a pixel. Left in, that shrink reads as the
markers being farther away (10-20 mm below the table at a gain of 1.6-1.9) while the planar pose
is still right. Taken out, the board's height rests on the distance between its markers' centres
and on their parallax, which a symmetric shrink does not change and a lift does (1 cm is 1 % of
the 1 m to the camera). A container seen by one marker has no such baseline and keeps its corners.

A container none of whose markers is decoded is ``not_seen``; its other verdicts are ``ok`` or
``rejected``, the reason saying which evidence and how much of it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from handloop.executive import geometry as g
from handloop.executive.perception.camera import CameraModel
from handloop.executive.perception.detect import Detection
from handloop.executive.perception.estimate import MarkerView, PlanarFit, Pose2, free_pose, ippe_branches, normalized, planar_fit, planar_guess
from handloop.executive.perception.limits import TrustLimits
from handloop.executive.perception.registry import MarkerEntry, MarkerRegistry

FrameStatus = Literal["ok", "not_seen", "rejected"]


@dataclass(frozen=True)
class FrameVerdict:
    """What one frame says about one container."""

    container: str
    kind: str
    status: FrameStatus
    reason: str = ""
    pose: Pose2 | None = None
    cov: np.ndarray | None = None
    used: tuple[int, ...] = ()  # marker ids the pose rests on
    missing: tuple[int, ...] = ()  # registered marker ids not seen, or outvoted
    measures: dict[str, float] = field(default_factory=dict)  # rms_px, height_m, tilt_deg


def judge_frame(detections: list[Detection], camera: CameraModel, registry: MarkerRegistry, limits: TrustLimits) -> list[FrameVerdict]:
    """A verdict for every registered container (markers of unknown ids are ignored)."""
    by_id: dict[int, list[Detection]] = {}
    for d in detections:
        by_id.setdefault(d.id, []).append(d)
    return [judge_container(cid, kind, registry.of(cid), by_id, camera, limits) for cid, kind in registry.containers.items()]


def judge_container(cid: str, kind: str, entries: list[MarkerEntry], by_id: dict[int, list[Detection]], camera: CameraModel, limits: TrustLimits) -> FrameVerdict:
    """The verdict on one container from the detections of its registered markers."""
    def verdict(status: FrameStatus, reason: str = "", **kw) -> FrameVerdict:
        return FrameVerdict(cid, kind, status, reason, **kw)

    if not entries:
        return verdict("not_seen", "no markers are registered on it")
    ids = [e.id for e in entries]
    twice = [i for i in ids if len(by_id.get(i, ())) > 1]
    if twice:
        return verdict("rejected", f"marker {twice[0]} seen {len(by_id[twice[0]])} times in one image (a second print of it in view?)")
    views = [MarkerView(e, by_id[e.id][0].corners) for e in entries if e.id in by_id]
    missing = tuple(i for i in ids if i not in by_id)
    if not views:
        return verdict("not_seen", f"none of its markers ({_ids(ids)}) seen", missing=missing)

    singles, problem = _single_fits(views, camera, limits)
    if problem:
        return verdict("rejected", problem, missing=missing)
    kept, outvoted, disagreement = _consensus(views, singles, limits)
    if disagreement:
        return verdict("rejected", disagreement, missing=missing)
    fit = planar_fit(kept, camera, singles[kept[0].entry.id].pose, limits.sigma_floor_px)
    lift = fit_lift(kept, camera, fit, limits.sigma_floor_px) if len(kept) >= 2 else None
    if lift is not None:
        kept = lift.views
        fit = planar_fit(kept, camera, fit.pose, limits.sigma_floor_px)
    problems, measures = _plane_problems(kept, camera, fit, limits, lift)
    if problems:
        return verdict("rejected", "; ".join(problems) + " (lifted, tilted, or a marker not where it is registered?)", missing=missing, measures=measures)
    notes = [f"marker {i} not seen" for i in missing] + [f"marker {i} outvoted by the others" for i in outvoted]
    return verdict("ok", "; ".join(notes), pose=fit.pose, cov=fit.cov, used=tuple(v.entry.id for v in kept),
                   missing=missing + outvoted, measures=measures)


def _single_fits(views: list[MarkerView], camera: CameraModel, limits: TrustLimits) -> tuple[dict[int, PlanarFit], str]:
    """Each marker's own planar pose of the container, or the reason one marker cannot be right."""
    singles: dict[int, PlanarFit] = {}
    for v in views:
        start = planar_guess([v], camera)
        if start is None:
            return singles, f"marker {v.entry.id} is seen where no ray from the camera meets the table"
        fit = planar_fit([v], camera, start, limits.sigma_floor_px)
        tilt = min((b.tilt_deg for b in ippe_branches(v, camera, fit.pose)), default=float("nan"))
        if not tilt <= limits.max_marker_tilt_deg:
            return singles, f"marker {v.entry.id} tilts {tilt:.0f} deg away from lying flat as registered (on an open lid? propped up?)"
        singles[v.entry.id] = fit
    return singles, ""


@dataclass(frozen=True)
class Lift:
    """A container's board fitted with two more unknowns than its planar pose: how far above its
    registered height it stands, and how far every marker's edges sit outside where its registered
    size puts them (one shift for all: what overexposure or blur does to a frame)."""

    height_m: float
    height_sigma_m: float  # one standard deviation, from the residuals (floored as the planar fit's)
    shift_px: float  # outward; overexposure gives an inward (negative) shift
    views: list[MarkerView]  # the views with the shift taken out of their corners


def fit_lift(views: list[MarkerView], camera: CameraModel, fit: PlanarFit, sigma_floor_px: float, iterations: int = 4) -> Lift:
    """Gauss-Newton over (x, y, yaw, height, relative size) on all corners, from the planar fit.

    A lift makes each marker look larger and their centres spread; a shifted edge changes only
    each marker's size. So the height rests on the markers' centres (their distance and their
    parallax), the size on each marker's own corners, and both are told apart.
    """
    Q = np.concatenate([v.points for v in views])
    centres = np.repeat(np.array([v.centre for v in views]), 4, axis=0)
    # As the planar fit: undistorted normalized coordinates, residuals in (undistorted) pixels.
    obs = normalized(views, camera)
    T_cw = camera.T_camera_world
    f = camera.focal
    R_cw, t_cw = T_cw[:3, :3], T_cw[:3, 3]

    offsets, centres_t, R_t = Q - centres, centres.T, R_cw.T.copy()
    # d Pc / d p per corner (corner, camera axis, parameter): x, y and height move every corner
    # along a world axis, the same for all; yaw and size are filled in per evaluation.
    dPc = np.empty((len(Q), 3, 5))
    dPc[:, :, 0], dPc[:, :, 1], dPc[:, :, 3] = R_cw[:, 0], R_cw[:, 1], R_cw[:, 2]

    def residuals(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixel residuals (2N,) at p = (x, y, yaw, height, relative size) and their Jacobian (2N, 5)."""
        x, y, yaw, height, size = p.tolist()
        Rz = g.rot_z(yaw)
        arm = Rz @ (offsets * (1.0 + size)).T  # (3, N): corner about its marker's centre, turned
        W = (Rz @ centres_t + arm).T + (x, y, height)  # world corners
        Pc = W @ R_t + t_cw
        uv = Pc[:, :2] / Pc[:, 2:3]
        dPc[:, :, 2] = np.column_stack([y - W[:, 1], W[:, 0] - x]) @ R_t[:2]  # turning about the z axis
        dPc[:, :, 4] = (arm.T / (1.0 + size)) @ R_t  # growing about the marker's centre
        J = (f / Pc[:, 2])[:, None, None] * (dPc[:, :2, :] - uv[:, :, None] * dPc[:, 2:3, :])
        return (f * (uv - obs)).ravel(), J.reshape(-1, 5)

    p = np.array([*fit.pose, 0.0, 0.0])
    for _ in range(iterations):  # from the planar pose, two or three steps converge
        r, J = residuals(p)
        step = np.linalg.solve(J.T @ J, -(J.T @ r))
        p += step
        if np.abs(step[:4]).max() < 1e-7:
            break
    r, J = residuals(p)
    s = max(float(np.sqrt(r @ r / max(r.size - 5, 1))), sigma_floor_px)
    cov = s ** 2 * np.linalg.pinv(J.T @ J)
    # The size change in pixels: half a marker's side times the relative change, per marker.
    sides = [v.side_px for v in views]
    shift = float(p[4] * np.mean(sides) / 2)
    unshifted = [MarkerView(v.entry, v.pixels - p[4] * (v.pixels - v.pixels.sum(axis=0) / len(v.pixels))) for v in views]
    return Lift(float(p[3]), float(np.sqrt(max(cov[3, 3], 0.0))), shift, unshifted)


def _plane_problems(views: list[MarkerView], camera: CameraModel, fit: PlanarFit, limits: TrustLimits,
                    lift: Lift | None) -> tuple[list[str], dict[str, float]]:
    """How the agreeing markers contradict a container standing on the table (none: ``[]``).

    With two or more markers the height is :func:`fit_lift`'s, else the free pose's (whose
    height rests on the marker's apparent size, so its tolerance grows for small markers).
    """
    free_height, tilt, normal = _off_plane(views, camera, fit)
    if lift is None:
        height, tolerance = free_height, max(limits.max_height_m, _height_resolution(views, camera, limits.corner_bias_px))
    else:
        height, tolerance = lift.height_m, max(limits.max_height_m, limits.height_sigmas * lift.height_sigma_m)
    measures = {"rms_px": fit.rms_px, "height_m": height, "tilt_deg": tilt, "height_tolerance_m": tolerance,
                "normal_x": float(normal[0]), "normal_y": float(normal[1]), "edge_shift_px": lift.shift_px if lift else 0.0}
    problems = []
    if abs(height) > tolerance:
        problems.append(f"its markers are {abs(height) * 1000:.0f} mm {'above' if height > 0 else 'below'} where a container standing on the table has them")
    if len(views) >= 2:
        # A tilt moves markers that sit high up sideways: 3 deg shifts a shelf's top by 13 mm.
        shift = float(np.mean([v.entry.T[2, 3] for v in views])) * np.sin(np.radians(tilt))
        if tilt > limits.max_tilt_deg or shift > limits.max_tilt_shift_m:
            problems.append(f"its markers tilt {tilt:.1f} deg off the table plane"
                            + (f", which moves them {shift * 1000:.1f} mm sideways" if shift > limits.max_tilt_shift_m else ""))
    if fit.rms_px > limits.max_rms_px:
        problems.append(f"its corners miss the table-plane pose by {fit.rms_px:.2f} px RMS (limit {limits.max_rms_px} px)")
    if lift is not None and abs(lift.shift_px) > limits.max_edge_shift_px:
        problems.append(f"its markers' edges lie {abs(lift.shift_px):.2f} px {'outside' if lift.shift_px > 0 else 'inside'} where the "
                        f"registered size puts them (limit {limits.max_edge_shift_px:g} px; a marker printed at another size than registered?)")
    return problems, measures


def _consensus(views: list[MarkerView], singles: dict[int, PlanarFit], limits: TrustLimits) -> tuple[list[MarkerView], tuple[int, ...], str]:
    """The markers that agree on the container's pose: (kept, outvoted ids, reason if none agree)."""
    if len(views) == 1:
        return views, (), ""
    n = len(views)
    agree = [[_agree(singles[a.entry.id].pose, singles[b.entry.id].pose, limits) for b in views] for a in views]
    votes = [sum(row) for row in agree]
    best = votes.index(max(votes))  # the first of the most agreed with
    if votes[best] == n:
        return views, (), ""
    if 2 * votes[best] > n:
        kept = [v for j, v in enumerate(views) if agree[best][j]]
        return kept, tuple(v.entry.id for j, v in enumerate(views) if not agree[best][j]), ""
    a, b = views[0], views[agree[0].index(False)]
    dpos, dyaw = _difference(singles[a.entry.id].pose, singles[b.entry.id].pose)
    return [], (), (f"markers {a.entry.id} and {b.entry.id} disagree by {dyaw:.1f} deg and {dpos * 1000:.0f} mm "
                    "on where the container stands (one printed upside down, moved, or registered wrong?)")


def _difference(p: Pose2, q: Pose2) -> tuple[float, float]:
    """(distance in m, |yaw difference| in degrees) between two planar poses."""
    dyaw = float(np.degrees(abs(np.arctan2(np.sin(p[2] - q[2]), np.cos(p[2] - q[2])))))
    return float(np.hypot(p[0] - q[0], p[1] - q[1])), dyaw


def _agree(p: Pose2, q: Pose2, limits: TrustLimits) -> bool:
    dpos, dyaw = _difference(p, q)
    return dpos <= limits.agree_pos_m and dyaw <= limits.agree_yaw_deg


def _off_plane(views: list[MarkerView], camera: CameraModel, fit: PlanarFit) -> tuple[float, float, np.ndarray]:
    """(mean height of the corners above their registered height in m, tilt in deg, the board's normal
    in the world) of the free pose."""
    T = free_pose(views, camera, fit.T_world)
    if T is None:
        return float("nan"), float("nan"), np.full(3, np.nan)
    Q = np.concatenate([v.points for v in views])
    z = Q @ T[2, :3] + T[2, 3]
    height = float((z - Q[:, 2]).sum() / len(Q))  # the mean
    tilt = math.degrees(math.acos(max(-1.0, min(1.0, float(T[2, 2])))))
    return height, tilt, T[:3, 2].copy()


def camera_tilt_deg(frames: list[list[FrameVerdict]]) -> tuple[float, int]:
    """How far the table plane looks tilted, over every container judged ok in every frame: (deg, boards).

    Containers stand on one flat table, so their boards' normals agree with the world's z; a
    camera whose calibrated rotation is off tilts all of them the same way (a board's own tilt
    is noise around that). The mean normal's tilt estimates the camera's rotation error about
    the horizontal axes, which moves every estimate by about the camera's height times it.
    """
    normals = [(v.measures["normal_x"], v.measures["normal_y"]) for frame in frames for v in frame
               if v.status == "ok" and np.isfinite(v.measures.get("normal_x", np.nan))]
    if not normals:
        return 0.0, 0
    nx, ny = np.mean(normals, axis=0)
    return float(np.degrees(np.arcsin(min(1.0, float(np.hypot(nx, ny)))))), len(normals)


def _height_resolution(views: list[MarkerView], camera: CameraModel, bias_px: float) -> float:
    """The height error a corner bias of ``bias_px`` causes in a free pose of these markers.

    A free pose reads height from the markers' apparent size: a marker ``side`` pixels across
    at depth ``Z`` whose corners all sit ``bias_px`` too far out looks ``Z * 2 bias / side``
    nearer (the tilt of the free pose absorbs little of it).
    """
    px = np.vstack([v.pixels for v in views])
    side = float(np.mean([v.side_px for v in views]))
    Q = np.vstack([v.points for v in views])
    T_cw = camera.T_camera_world
    depth = float(np.nanmean(camera.intersect_heights(px, Q[:, 2]) @ T_cw[2, :3] + T_cw[2, 3]))
    return depth * 2.0 * bias_px / max(side, 1.0)


def _ids(ids: list[int]) -> str:
    return ", ".join(str(i) for i in ids)
