"""Where the ArUco markers sit on each kind of container (placeholder layout, refined by perception)."""

from __future__ import annotations

import numpy as np

from executive import geometry as g
from executive.scene import ContainerSpec, MarkerSpec

MARKER_SIZE = 0.05


def default_markers(container: ContainerSpec, first_id: int) -> list[MarkerSpec]:
    """Two markers side by side on the container's back tab, face up, image up along +x."""
    if container.tab <= 0:
        return []
    top = container.T_tab_top()
    oy = container.inner[1] / 2 + container.wall
    d = min(oy / 2, 0.045)
    # Image x (right) along -y, image y (up) along +x, face normal +z.
    R = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    return [MarkerSpec(first_id + i, MARKER_SIZE, top @ g.transform(R, [0.0, s * d, 0.0])) for i, s in enumerate((1, -1))]
