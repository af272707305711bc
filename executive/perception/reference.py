"""The surveyed reference: markers fixed on the table at known places re-measure where the camera is.

Every container's estimate rests on the camera's extrinsic calibration (where the camera is in
the robot's frame). An error in it moves every estimate by about its own size and leaves the
image self-consistent, so no check of a container's markers can see it. Markers printed on the
table at surveyed places can: their corners are known in the robot's frame, so the frames of one
Observe give the camera's pose directly (a perspective-n-point fit over every reference corner
of every frame, started from the calibrated pose).

That fit is used, not only compared (docs/perception.md, "The surveyed reference", has the
reasons): containers are located with the camera where the references put it, and the camera is
not trusted at all when

- fewer than three references are seen (two on the table leave the camera's tilt and its
  shift nearly interchangeable: measured, they put harsh's 4 mm calibration error at 7-15 mm);
- the references do not agree with one camera (a reference's corners miss the fitted camera by
  more than :attr:`TrustLimits.max_reference_rms_px`: moved, or re-stuck, since it was surveyed);
- the camera is farther from its calibrated pose than a calibration drifts
  (:attr:`TrustLimits.max_camera_correction_m`, ``_deg``): it was knocked or moved, and a camera
  that moved is recalibrated, not patched.

Like a container's board (:func:`checks.fit_lift`), the fit carries one more unknown, the
markers' apparent size, so that an overexposed frame's shrunken black squares do not read as a
camera farther away; the distances between the references fix the camera's height.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import cv2
import numpy as np

from handloop.executive import geometry as g
from handloop.executive.perception.camera import CameraModel
from handloop.executive.perception.detect import Detection
from handloop.executive.perception.limits import TrustLimits
from handloop.executive.perception.registry import MarkerEntry, MarkerRegistry

MIN_REFERENCES = 3
_CORNER_SIGMA_PX = 0.1  # a reference corner's noise (as the planar fit's floor)
# One sigma of the prior: camera rotation (rad, 3), position (m, 3), the prints' relative size.
_PRIOR = np.array([np.radians(1.0)] * 3 + [0.01] * 3 + [0.05])


@dataclass(frozen=True)
class ReferenceFit:
    """What the references said about the camera in one Observe.

    ``camera`` is the camera to locate containers with: the calibrated one moved by the
    correction, or the calibrated one unchanged when no references are registered. ``problem``
    is why nothing this camera sees may be trusted ("" when it may).
    """

    camera: CameraModel
    problem: str = ""
    correction_m: float = 0.0  # how far the references put the camera from its calibrated position
    correction_deg: float = 0.0  # ... and turned from its calibrated orientation
    rms_px: dict[int, float] = field(default_factory=dict)  # per reference seen: its corners' miss of the fitted camera
    shift_px: float = 0.0  # the references' edges outside (+) or inside (-) their registered size
    camera_off: bool = False  # the problem is evidence against the camera (not only references unseen)

    @property
    def checked(self) -> bool:
        return bool(self.rms_px)


def fit_camera(frames: list[list[Detection]], camera: CameraModel, registry: MarkerRegistry, limits: TrustLimits,
               iterations: int = 8) -> ReferenceFit:
    """The camera where the reference markers seen in ``frames`` put it, and whether to trust it."""
    if not registry.references:
        return ReferenceFit(camera)
    views = _views(frames, registry.references)
    n = len(frames)
    seen = {e.id: sum(1 for f in views if e.id in f) for e in registry.references}
    usable = [e for e in registry.references if seen[e.id] and seen[e.id] >= limits.min_seen_fraction * n]
    if len(usable) < MIN_REFERENCES:
        hidden = [f"{i} ({n - k} of {n} frames)" for i, k in seen.items() if not k or k < limits.min_seen_fraction * n]
        return ReferenceFit(camera, f"reference markers {', '.join(hidden)} not seen: with fewer than {MIN_REFERENCES}, the camera's "
                                    "calibrated pose cannot be checked (something on them?)")
    entries = {e.id: e for e in usable}
    ids = [i for f in views for i in f if i in entries]
    P = np.vstack([entries[i].corners() for f in views for i in f if i in entries])  # world (the references' T is in the world)
    C = np.vstack([np.repeat(entries[i].corners().mean(axis=0, keepdims=True), 4, axis=0) for f in views for i in f if i in entries])
    obs = camera.normalize(np.vstack([f[i] for f in views for i in f if i in entries]))  # undistorted, as the planar fit

    def moved(p: np.ndarray) -> CameraModel:
        return replace(camera, T_world=camera.T_world @ g.transform(cv2.Rodrigues(p[:3])[0], p[3:6]))

    def residuals(p: np.ndarray) -> np.ndarray:
        T = moved(p).T_camera_world
        Pc = (C + (P - C) * (1.0 + p[6])) @ T[:3, :3].T + T[:3, 3]
        return (camera.focal * (Pc[:, :2] / Pc[:, 2:3] - obs)).ravel()

    def weighted(p: np.ndarray) -> np.ndarray:
        # Seen from above, a table-level marker moves alike whether the camera shifts or tilts
        # (the two differ only by perspective), so the fit needs a prior: the calibration and
        # the prints are off by about _PRIOR at most, which keeps that direction near zero unless
        # the references' perspective asks for it.
        return np.concatenate([residuals(p) / _CORNER_SIGMA_PX, p / _PRIOR])

    p = np.zeros(7)
    for _ in range(iterations):
        r = weighted(p)
        J = np.column_stack([(weighted(p + np.eye(7)[k] * 1e-7) - r) / 1e-7 for k in range(7)])
        step = np.linalg.lstsq(J, -r, rcond=None)[0]
        p += step
        if np.abs(step[:6]).max() < 1e-9:
            break
    r = residuals(p).reshape(-1, 4, 2)
    rms = {i: float(np.sqrt(np.mean(np.square(r[[k for k, j in enumerate(ids) if j == i]])))) for i in entries}
    fitted = moved(p)
    sides = np.linalg.norm(P - np.roll(P.reshape(-1, 4, 3), 1, axis=1).reshape(-1, 3), axis=1).mean()
    depth = float(np.mean((fitted.T_camera_world[:3, :3] @ P.T + fitted.T_camera_world[:3, 3:])[2]))
    out = ReferenceFit(fitted, "", float(np.linalg.norm(p[3:6])), float(np.degrees(np.linalg.norm(p[:3]))), rms,
                       float(p[6] * sides * fitted.focal / depth / 2))
    worst = max(rms, key=rms.__getitem__)
    if rms[worst] > limits.max_reference_rms_px:
        return replace(out, camera=camera, camera_off=True, problem=(
            f"reference marker {worst} misses the camera the other references agree on by {rms[worst]:.2f} px RMS "
            f"(limit {limits.max_reference_rms_px:g} px): moved since it was surveyed?"))
    if out.correction_m > limits.max_camera_correction_m or out.correction_deg > limits.max_camera_correction_deg:
        return replace(out, camera=camera, camera_off=True, problem=(
            f"the reference markers put the camera {out.correction_m * 1000:.1f} mm and {out.correction_deg:.2f} deg from its "
            f"calibrated pose (limits {limits.max_camera_correction_m * 1000:.0f} mm, {limits.max_camera_correction_deg:g} deg): "
            "the camera's calibrated pose is off (camera moved? recalibrate its extrinsics)"))
    return out


def _views(frames: list[list[Detection]], references: list[MarkerEntry]) -> list[dict[int, np.ndarray]]:
    """Per frame, the corners of each reference seen exactly once (a second print of it says nothing)."""
    wanted = {e.id for e in references}
    out = []
    for detections in frames:
        found: dict[int, list[np.ndarray]] = {}
        for d in detections:
            if d.id in wanted:
                found.setdefault(d.id, []).append(d.corners)
        out.append({i: c[0] for i, c in found.items() if len(c) == 1})
    return out
