"""Where the ArUco markers sit on each kind of container (its registry entry's ``markers``).

Two markers per container, side by side across its width, face up, the printed image's "up"
pointing to the container's back (+x), so one board of 8 corners fixes the container's planar
pose and the pair checks each other (a marker printed upside down contradicts its neighbour).

- ``"tab"`` (crate and box): on the marker tab, the flat plate on the table behind the back
  wall. Nothing stands on it and the robot never reaches there, so neither the arm nor a block
  covers it.
- ``"top"`` (shelf): on top of the shelf's board. The shelf is 26 cm tall, and an overhead
  camera looking at the tab behind it would see the tab's near half hidden by the back wall at
  many turns; the top board is in plain view from above and nearer the camera (larger in the
  image).

Marker size: the largest multiple of 5 mm whose print (black square plus a one-cell white quiet
zone, :data:`QUIET_CELLS`) fits the surface with two markers across. On the default tab (8 cm
deep, 17.6 cm wide) that is 6 cm: about 30 px in a 640x480 image from the default camera, the
size at which edge-refined corners reach a few hundredths of a pixel (docs/perception.md).
"""

from __future__ import annotations

import numpy as np

from handloop.executive import geometry as g
from handloop.executive.scene import R_MARKER_FACE_UP, ContainerSpec, MarkerSpec

CELLS = 6  # DICT_4X4: 4 data cells plus a one-cell black border on each side
QUIET_CELLS = 1  # white margin printed around the black square, in cells
GAP = 0.004  # m between the two prints (and from the surface's edges)
SIZE_STEP = 0.005  # marker sizes come in 5 mm steps, as printed labels do
MAX_SIZE = 0.08
# A camera looking over a container at 65 deg elevation or more (the default camera does, at every
# configuration) cannot see the strip of table behind a wall that is narrower than about half the
# wall's height; the marker's black square and the edge band around it must stay outside it.
WALL_CLEARANCE = 0.5


def printed_size(size: float) -> float:
    """Edge of a marker's print, quiet zone included, for a black square of edge ``size``."""
    return size * (CELLS + 2 * QUIET_CELLS) / CELLS


def _wall_height(container: ContainerSpec) -> float:
    """Height of the top of what stands in front of the tab: walls, and a closed lid on a box."""
    return container.outer[2] + (container.wall if container.has_lid else 0.0)


def marker_surface(container: ContainerSpec) -> tuple[np.ndarray, float, float] | None:
    """(frame on the surface's centre, depth along x, width along y) that carries the markers."""
    l, w, h = container.inner
    oy = w / 2 + container.wall
    if container.kind_entry.markers == "top":
        ox = l / 2 + container.wall
        return g.transform(p=[0.0, 0.0, container.outer[2]]), 2 * ox, 2 * oy
    if container.tab <= 0:
        return None
    return container.T_tab_top(), container.tab, 2 * oy


def default_markers(container: ContainerSpec, first_id: int) -> list[MarkerSpec]:
    """The two markers of a container, ids ``first_id`` and ``first_id + 1`` (left, right as seen
    from the robot), or none if the container has no surface to carry them."""
    surface = marker_surface(container)
    if surface is None:
        return []
    T_surface, depth, width = surface
    # Prints keep GAP from the surface's edges and from each other, so the white around a
    # black square is wider than its printed quiet zone alone.
    ratio = (CELLS + 2 * QUIET_CELLS) / CELLS
    fit = min(depth - 2 * GAP, (width - 3 * GAP) / 2) / ratio
    on_tab = container.kind_entry.markers == "tab"
    if on_tab:
        # Behind a wall the black square must start WALL_CLEARANCE wall heights from it:
        # depth - GAP - print + quiet zone = depth - GAP - size * (CELLS + QUIET_CELLS) / CELLS.
        fit = min(fit, (depth - GAP - WALL_CLEARANCE * _wall_height(container)) * CELLS / (CELLS + QUIET_CELLS))
    size = min(MAX_SIZE, np.floor(fit / SIZE_STEP + 1e-9) * SIZE_STEP)
    if size <= 0:
        return []
    # As far apart as the surface allows: a longer baseline fixes yaw better.
    d = width / 2 - GAP - printed_size(size) / 2
    # On a tab, as far back from the wall as it allows: the wall hides a strip of the tab next
    # to it from a camera that looks over the container.
    back = depth / 2 - GAP - printed_size(size) / 2 if on_tab else 0.0
    return [MarkerSpec(first_id + i, float(size), T_surface @ g.transform(R_MARKER_FACE_UP, [back, s * d, 0.0])) for i, s in enumerate((1, -1))]
