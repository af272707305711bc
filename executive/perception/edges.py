"""Sub-pixel marker corners from the four edges of the marker's black square.

Why not OpenCV's refinements alone: contour and AprilTag refinement fit lines through the
thresholded contour, which runs along the centres of the outermost dark pixels, so every corner
lands about half a pixel inside the true square. That shrink leaves centre and yaw alone but makes
a 25 px marker look 4 % smaller, which reads as 4 % farther away, and it shows up as a residual
against the table plane that an off-plane check must then tolerate. Here each edge is sampled in
profiles across it; in each, the edge sits where the brightness between the black border's and the
white surround's levels puts it (the area under the normalized profile, which a symmetric blur
does not move); a line is fitted through those points, and neighbouring lines are intersected:
the corners are unbiased to a few hundredths of a pixel.
"""

from __future__ import annotations

import cv2
import numpy as np

STEP = 0.25  # px between profile samples across an edge
REACH = 0.6  # how far profiles reach to either side of an edge, in modules
CONTOUR_SHRINK = 0.5  # px: where contour-based corners sit inside the true square
MIN_CONTRAST = 20.0  # grey levels between border and surround below which an edge is not trusted


def refine_corners(gray: np.ndarray, corners: np.ndarray, modules: int = 6, passes: int = 2) -> np.ndarray | None:
    """Corners (4, 2) of a detected marker refined on its edges, or None where an edge is unclear.

    ``gray`` is a float32 image; ``corners`` the detector's estimate in ArUco order; ``modules``
    the marker's side in modules (4x4 bits plus a one-module border). Profiles reach 0.6 module
    into the black border and out into the white surround, so the code bits and neighbouring
    objects stay out of view. The second pass centres the profiles on the edges the first found,
    so both ends of each profile sit on the plateaus that set the dark and light levels.
    """
    c0 = np.asarray(corners, float).reshape(4, 2)
    c = c0
    for k in range(passes):
        # Contour corners sit about CONTOUR_SHRINK px inside the square: look that far further
        # out on the first pass, so the true edge lies mid-window even for small markers.
        c = _refine_once(gray, c, modules, shift=CONTOUR_SHRINK if k == 0 else 0.0)
        if c is None:
            return None
    side = float(np.mean(np.linalg.norm(c0 - np.roll(c0, -1, axis=0), axis=1)))
    if np.max(np.linalg.norm(c - c0, axis=1)) > max(2.0, 0.1 * side):
        return None  # not a small correction of the detector's corners: something else is there
    return c


def _refine_once(gray: np.ndarray, c: np.ndarray, modules: int, shift: float = 0.0) -> np.ndarray | None:
    """One pass: sample all four edges' profiles at once, fit lines, intersect neighbours."""
    a, b = c, np.roll(c, -1, axis=0)  # edge i runs from corner i to corner i + 1
    d = b - a
    length = np.linalg.norm(d, axis=1)
    if np.min(length) < 4.0:
        return None
    d /= length[:, None]
    n = np.column_stack([-d[:, 1], d[:, 0]])
    outward = np.sum(n * (0.5 * (a + b) - c.mean(axis=0)), axis=1) < 0
    n[outward] *= -1.0  # normals point out of the square, towards the white surround
    reach = max(1.5, REACH * float(np.mean(length)) / modules)
    offsets = np.arange(-reach, reach + 1e-9, STEP) + shift
    # Keep clear of the corners, where the other edge's blur bends the profile.
    margin = np.minimum(0.3 * length, reach + 1.0)
    count = max(4, int(np.min(length - 2 * margin)))
    ts = margin[:, None] + np.linspace(0.0, 1.0, count)[None, :] * (length - 2 * margin)[:, None]  # (4, S)
    base = a[:, None, :] + ts[:, :, None] * d[:, None, :]  # (4, S, 2)
    pts = base[:, :, None, :] + offsets[None, None, :, None] * n[:, None, None, :]  # (4, S, O, 2)
    maps = pts.reshape(-1, len(offsets), 2).astype(np.float32)
    prof = cv2.remap(gray, maps[..., 0], maps[..., 1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    prof = prof.reshape(4, count, len(offsets)).astype(float)
    dark = np.median(prof[:, :, :3].reshape(4, -1), axis=1)
    light = np.median(prof[:, :, -3:].reshape(4, -1), axis=1)
    if np.min(light - dark) < MIN_CONTRAST:
        return None  # no contrast: occluded, overexposed, or not a marker edge
    # Edge position from the area under the normalized profile: a step at offset e in the
    # window [o0, o1] leaves (o1 - e) of brightness, whatever the blur, and unlike a half-level
    # crossing on interpolated samples it does not depend on where the edge falls between pixel
    # centres (which biases edges that run along the pixel grid by up to 0.15 px).
    norm = np.clip((prof - dark[:, None, None]) / (light - dark)[:, None, None], -0.5, 1.5)
    area = np.sum(0.5 * (norm[..., 1:] + norm[..., :-1]), axis=2) * STEP
    s = offsets[-1] - area  # (4, S) edge offset along the outward normal
    valid = (s > offsets[0]) & (s < offsets[-1])
    crossings = base + s[..., None] * n[:, None, :]
    lines = []
    for i in range(4):
        line = _fit_line(crossings[i][valid[i]])
        if line is None:
            return None
        lines.append(line)
    out = np.empty((4, 2))
    for i in range(4):
        p = _intersect(lines[i - 1], lines[i])
        if p is None:
            return None
        out[i] = p
    return out


def _fit_line(P: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """(point, unit direction) of the total-least-squares line, refitted once without far points."""
    for _ in range(2):
        if len(P) < 3:
            return None
        p0 = P.mean(axis=0)
        q = P - p0
        sxx, syy, sxy = float(q[:, 0] @ q[:, 0]), float(q[:, 1] @ q[:, 1]), float(q[:, 0] @ q[:, 1])
        angle = 0.5 * np.arctan2(2.0 * sxy, sxx - syy)  # principal axis of the 2x2 scatter
        direction = np.array([np.cos(angle), np.sin(angle)])
        dist = np.abs(q @ np.array([-direction[1], direction[0]]))
        keep = dist < max(0.3, 3.0 * float(np.median(dist)))  # a speck or scratch on the edge
        if keep.all():
            break
        P = P[keep]
    return p0, direction


def _intersect(l1: tuple[np.ndarray, np.ndarray], l2: tuple[np.ndarray, np.ndarray]) -> np.ndarray | None:
    (p1, d1), (p2, d2) = l1, l2
    A = np.column_stack([d1, -d2])
    if abs(np.linalg.det(A)) < 1e-6:
        return None
    s = np.linalg.solve(A, p2 - p1)
    return p1 + s[0] * d1
