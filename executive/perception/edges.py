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

Every marker of a frame is refined at once (:func:`refine_all`): one ``cv2.remap`` and a few
dozen numpy operations per pass over all edges of all markers, since on arrays this small the
cost is the number of calls, not the arithmetic. Markers of different sizes have different
profile lengths and sample counts; the shorter ones are padded and the padding weighs nothing.
"""

from __future__ import annotations

import math
from typing import Sequence

import cv2
import numpy as np

STEP = 0.25  # px between profile samples across an edge
REACH = 0.6  # how far profiles reach to either side of an edge, in modules
CONTOUR_SHRINK = 0.5  # px: where contour-based corners sit inside the true square
MIN_CONTRAST = 20.0  # grey levels between border and surround below which an edge is not trusted
MIN_EDGE_PX = 4.0  # a shorter edge is too short to fit a line to

_NEXT = np.array([1, 2, 3, 0])  # edge i runs from corner i to corner i + 1
_PREV = np.array([3, 0, 1, 2])  # corner i is where edge i - 1 meets edge i


def refine_corners(gray: np.ndarray, corners: np.ndarray, modules: int = 6, passes: int = 2,
                   origin: tuple[int, int] = (0, 0)) -> np.ndarray | None:
    """Corners (4, 2) of a detected marker refined on its edges, or None where an edge is unclear.

    ``gray`` is a float32 image; ``corners`` the detector's estimate in ArUco order; ``modules``
    the marker's side in modules (4x4 bits plus a one-module border). Profiles reach 0.6 module
    into the black border and out into the white surround, so the code bits and neighbouring
    objects stay out of view. The second pass centres the profiles on the edges the first found,
    so both ends of each profile sit on the plateaus that set the dark and light levels.
    ``gray`` may be a part of the image whose first pixel is the image's ``origin`` (x, y):
    corners stay in image pixels, and the samples are the same as in the whole image (as long as
    the part holds them all).
    """
    return refine_all(gray, [corners], modules, passes, origin)[0]


def refine_all(gray: np.ndarray, corners: Sequence[np.ndarray], modules: int = 6, passes: int = 2,
               origin: tuple[int, int] = (0, 0)) -> list[np.ndarray | None]:
    """:func:`refine_corners` for every marker of one image, all markers in each pass at once."""
    if not len(corners):
        return []
    c0 = np.array([np.asarray(c, float).reshape(4, 2) for c in corners])  # (M, 4, 2)
    c = c0.copy()
    ok = np.ones(len(c0), bool)
    for k in range(passes):
        # Contour corners sit about CONTOUR_SHRINK px inside the square: look that far further
        # out on the first pass, so the true edge lies mid-window even for small markers.
        idx = np.flatnonzero(ok)
        if not len(idx):
            break
        refined, good = _refine_once(gray, c[idx], modules, CONTOUR_SHRINK if k == 0 else 0.0, origin)
        c[idx] = refined
        ok[idx] = good
    side = np.sqrt(((c0 - c0[:, _NEXT]) ** 2).sum(axis=2)).mean(axis=1)
    moved = np.sqrt(((c - c0) ** 2).sum(axis=2)).max(axis=1)
    # Not a small correction of the detector's corners: something else is there.
    ok &= moved <= np.maximum(2.0, 0.1 * side)
    return [c[i] if ok[i] else None for i in range(len(c0))]


def _refine_once(gray: np.ndarray, c: np.ndarray, modules: int, shift: float = 0.0,
                 origin: tuple[int, int] = (0, 0)) -> tuple[np.ndarray, np.ndarray]:
    """One pass over markers ``c`` (M, 4, 2): sample every edge's profiles, fit lines, intersect
    neighbours. Returns the new corners and which markers gave them (the rest are garbage)."""
    m = len(c)
    a, b = c, c[:, _NEXT]
    d = b - a
    length = np.sqrt((d * d).sum(axis=2))  # (M, 4)
    good = length.min(axis=1) >= MIN_EDGE_PX
    d = d / np.maximum(length, 1e-9)[..., None]
    n = np.stack([-d[..., 1], d[..., 0]], axis=2)
    outward = (n * (0.5 * (a + b) - c.mean(axis=1)[:, None, :])).sum(axis=2) < 0
    n = np.where(outward[..., None], -n, n)  # normals point out of the square, towards the white surround
    reach = np.maximum(1.5, REACH * length.mean(axis=1) / modules)  # (M,)
    # Profile samples per marker: the length of np.arange(-r, r + 1e-9, STEP), without building it.
    n_off = np.array([math.ceil((r + 1e-9 + r) / STEP) for r in reach.tolist()])
    offsets = -reach[:, None] + np.arange(n_off.max())[None, :] * STEP + shift  # (M, K), padded past n_off
    first, last = offsets[:, 0], offsets[np.arange(m), n_off - 1]
    # Keep clear of the corners, where the other edge's blur bends the profile.
    margin = np.minimum(0.3 * length, reach[:, None] + 1.0)
    count = np.maximum(4, np.floor((length - 2 * margin).min(axis=1))).astype(int)  # profiles per edge, per marker
    j = np.arange(count.max())
    along = np.minimum(j[None, :] / (count[:, None] - 1.0), 1.0)  # (M, S): 0..1 along the edge, padded
    on_edge = j[None, :] < count[:, None]
    ts = margin[..., None] + along[:, None, :] * (length - 2 * margin)[..., None]  # (M, 4, S)
    base = a[:, :, None, :] + ts[..., None] * d[:, :, None, :]  # (M, 4, S, 2)
    # Sample points base + offset * normal, (M, 4, S, K) for x and for y, as remap's float32 maps
    # (summed in float64 and rounded once, straight into the float32 map: no float64 copy).
    shape = (m, 4, len(j), offsets.shape[1])
    x0, y0 = np.float32(origin[0]), np.float32(origin[1])
    maps = []
    for i, o in ((0, x0), (1, y0)):
        sample = np.empty(shape, np.float32)
        np.add(base[..., i, None], offsets[:, None, None, :] * n[:, :, None, None, i], out=sample, casting="unsafe")
        # Into the part's pixels after rounding to float32 (exact for a whole-pixel shift): the
        # same sample positions as in the whole image.
        np.subtract(sample, o, out=sample)
        maps.append(sample.reshape(-1, shape[3]))
    prof = cv2.remap(gray, maps[0], maps[1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE).reshape(shape)
    # Dark and light levels: each edge's median over its profiles' first and last three samples.
    # The first three are the same for every marker, the last three end at each one's own window:
    # both sets in one array, (2 M 4, S 3), for one row-wise median.
    last3 = np.take_along_axis(prof, (n_off[:, None] - 3 + np.arange(3)[None, :])[:, None, None, :], axis=3)
    levels = np.concatenate([prof[..., :3], last3]).reshape(2 * m * 4, -1).astype(float)
    mask = np.broadcast_to(on_edge[:, None, :, None], (m, 4, len(j), 3)).reshape(m * 4, -1)
    dark, light = _median(levels, np.concatenate([mask, mask])).reshape(2, m, 4)
    contrast = light - dark
    good &= contrast.min(axis=1) >= MIN_CONTRAST  # no contrast: occluded, overexposed, or not a marker edge
    # Edge position from the area under the normalized profile: a step at offset e in the
    # window [o0, o1] leaves (o1 - e) of brightness, whatever the blur, and unlike a half-level
    # crossing on interpolated samples it does not depend on where the edge falls between pixel
    # centres (which biases edges that run along the pixel grid by up to 0.15 px).
    # In one float64 array, in place (the samples are float32; float64 arithmetic as before).
    norm = np.subtract(prof, dark[..., None, None], dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        np.divide(norm, contrast[..., None, None], out=norm)
    np.clip(norm, -0.5, 1.5, out=norm)
    # Trapezoid rule within each marker's own window: weight 1/2 at its ends, 1 inside, 0 past it.
    k = np.arange(offsets.shape[1])[None, :]
    weight = np.where((k == 0) | (k == n_off[:, None] - 1), 0.5, 1.0) * (k < n_off[:, None])
    area = np.einsum("mesk,mk->mes", norm, weight) * STEP
    s = last[:, None, None] - area  # (M, 4, S) edge offset along the outward normal
    valid = (s > first[:, None, None]) & (s < last[:, None, None]) & on_edge[:, None, :]
    crossings = base + s[..., None] * n[:, :, None, :]
    p0, direction, fitted = _fit_lines(crossings.reshape(m * 4, -1, 2), valid.reshape(m * 4, -1))
    good &= fitted.reshape(m, 4).all(axis=1)
    corners, meet = _corners(p0.reshape(m, 4, 2), direction.reshape(m, 4, 2))
    return corners, good & meet


def _fit_lines(P: np.ndarray, valid: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(points, unit directions, fitted) of the total-least-squares lines through each row's valid
    points ``P[i][valid[i]]``, each refitted once without its far points; a row with fewer than
    three points is not fitted. The points a row does not use weigh zero."""
    use = valid
    fitted = np.ones(len(P), bool)
    for refit in (False, True):
        w = use.astype(float)
        count = w.sum(axis=1)
        fitted &= count >= 3
        p0 = np.einsum("es,esk->ek", w, P) / np.maximum(count, 1.0)[:, None]
        q = P - p0[:, None, :]
        qw = q * w[..., None]
        sxx = np.einsum("es,es->e", qw[..., 0], q[..., 0])
        syy = np.einsum("es,es->e", qw[..., 1], q[..., 1])
        sxy = np.einsum("es,es->e", qw[..., 0], q[..., 1])
        angle = 0.5 * np.arctan2(2.0 * sxy, sxx - syy)  # principal axis of each 2x2 scatter
        direction = np.stack([np.cos(angle), np.sin(angle)], axis=1)
        if refit:
            break
        dist = np.abs(q[..., 1] * direction[:, None, 0] - q[..., 0] * direction[:, None, 1])
        near = dist < np.maximum(0.3, 3.0 * _median(dist, valid))[:, None]  # a speck or scratch on the edge
        keep = valid & near
        if np.array_equal(keep, valid):
            break
        use = keep
    return p0, direction, fitted


def _median(x: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Each row's median over its ``mask``ed entries (NaN for a row with none)."""
    k = mask.sum(axis=1)
    srt = np.sort(np.where(mask, x, np.inf), axis=1)
    rows = np.arange(len(x))
    lo, hi = np.maximum((k - 1) // 2, 0), np.maximum(k // 2, 0)
    return np.where(k > 0, 0.5 * (srt[rows, lo] + srt[rows, hi]), np.nan)


def _corners(p: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Corner i of each marker where edge i - 1 meets edge i (lines as points ``p`` and
    directions ``d``, (M, 4, 2)), and which markers have no two neighbouring edges parallel."""
    p1, d1 = p[:, _PREV], d[:, _PREV]
    det = d1[..., 1] * d[..., 0] - d1[..., 0] * d[..., 1]  # of [d1, -d]
    meet = np.abs(det).min(axis=1) >= 1e-6
    r = p - p1
    with np.errstate(divide="ignore", invalid="ignore"):
        s = (r[..., 1] * d[..., 0] - r[..., 0] * d[..., 1]) / det
    return p1 + s[..., None] * d1, meet
