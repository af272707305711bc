"""Finding ArUco markers in an image: ids and sub-pixel corners, nothing about poses yet.

Corner refinement is what makes small markers usable: OpenCV leaves it off by default, and on
a 45 px marker contour refinement cuts the rotation error from 1.7 deg to 0.4 deg. The default
here, ``edge``, goes one step further: OpenCV's contour refinement finds the marker, then
:mod:`executive.perception.edges` moves each corner onto the intersection of the square's
half-intensity edges, which removes the half-pixel shrink of contour-based corners
(see docs/perception.md for the measurements).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from handloop.executive.perception.edges import refine_all
from handloop.executive.perception.registry import DICTIONARY

REFINEMENTS = {
    "edge": cv2.aruco.CORNER_REFINE_CONTOUR,
    "none": cv2.aruco.CORNER_REFINE_NONE,
    "subpix": cv2.aruco.CORNER_REFINE_SUBPIX,
    "contour": cv2.aruco.CORNER_REFINE_CONTOUR,
    "apriltag": cv2.aruco.CORNER_REFINE_APRILTAG,
}


@dataclass(frozen=True)
class Detection:
    """One decoded marker: its id and its corners (4, 2) in pixels, ArUco order.

    The order is clockwise from the printed image's top left (top left, top right, bottom right,
    bottom left), so a marker printed upside down shows up with its corners rotated, not mirrored.
    """

    id: int
    corners: np.ndarray
    edge_refined: bool = False


class MarkerDetector:
    """An ``ArucoDetector`` set up for small markers seen from above, with corner refinement."""

    def __init__(self, refinement: str = "edge", dictionary: str = DICTIONARY) -> None:
        if refinement not in REFINEMENTS:
            raise ValueError(f"unknown corner refinement {refinement!r} (choose from {', '.join(REFINEMENTS)})")
        params = cv2.aruco.DetectorParameters()
        params.cornerRefinementMethod = REFINEMENTS[refinement]
        # A marker's corners sit 1 module from its white surround; a small window keeps the
        # refinement on the marker's own edges at the 25-40 px sizes this setup produces.
        params.cornerRefinementWinSize = 3
        params.cornerRefinementMaxIterations = 50
        params.cornerRefinementMinAccuracy = 0.01
        self.refinement = refinement
        self._detector = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary)), params)

    def detect(self, image: np.ndarray) -> list[Detection]:
        """All decodable markers of the dictionary in a grey, BGR or RGB(A) image."""
        gray = to_gray(image)
        corners, ids, _ = self._detector.detectMarkers(gray)
        if ids is None:
            return []
        found = [Detection(int(i), np.asarray(c, float).reshape(4, 2)) for i, c in zip(ids.ravel(), corners)]
        if self.refinement != "edge" or not found:
            return found
        corners = [det.corners for det in found]
        x0, y0, x1, y1 = _around(corners, gray.shape)
        # Interpolate intensities without 8-bit rounding, in the part of the image the markers'
        # edge profiles can reach (a tenth to a third of a frame here): converting the whole
        # frame cost as much as refining.
        fine = gray[y0:y1, x0:x1].astype(np.float32)
        refined = refine_all(fine, corners, origin=(x0, y0))
        # An edge that cannot be fitted (a finger over it, glare) keeps the contour corners.
        return [det if c is None else Detection(det.id, c, edge_refined=True) for det, c in zip(found, refined)]


def _around(corners: list[np.ndarray], shape: tuple[int, ...]) -> tuple[int, int, int, int]:
    """The pixel box (x0, y0, x1, y1) that holds every sample the edge refinement can take.

    Profiles reach a tenth of a marker's side (0.6 of its six modules) plus half a pixel past
    its contour corners, and the second pass starts from corners moved by at most
    max(2 px, a tenth of the side) (:mod:`edges`); a quarter of the side plus 4 px covers that
    and the interpolation's neighbours. Where the box meets the image's border it is the border.
    """
    C = np.array(corners)  # (M, 4, 2)
    P = C.reshape(-1, 2)
    side = float(np.linalg.norm(C - C[:, [3, 0, 1, 2]], axis=2).max())
    pad = 0.25 * side + 4.0
    (x0, y0), (x1, y1) = np.floor(P.min(axis=0) - pad), np.ceil(P.max(axis=0) + pad) + 1
    h, w = shape[:2]
    return max(int(x0), 0), max(int(y0), 0), min(int(x1), w), min(int(y1), h)


def to_gray(image: np.ndarray) -> np.ndarray:
    """An 8-bit single-channel view of an image (grey, 3- or 4-channel, uint8 or float 0..1)."""
    img = np.asarray(image)
    if img.dtype != np.uint8:
        scale = 255.0 if img.dtype.kind == "f" and float(np.nanmax(img, initial=0.0)) <= 1.0 else 1.0
        img = np.clip(img.astype(float) * scale, 0, 255).astype(np.uint8)
    if img.ndim == 3 and img.shape[2] == 4:
        img = img[:, :, :3]
    if img.ndim == 3 and img.shape[2] == 3:
        # Channel order does not matter for black-and-white markers.
        img = cv2.cvtColor(np.ascontiguousarray(img), cv2.COLOR_RGB2GRAY)
    if img.ndim != 2:
        raise ValueError(f"expected a grey or colour image, got an array of shape {np.asarray(image).shape}")
    return np.ascontiguousarray(img)
