"""Perception: locate sources and sinks on the table from camera images of their ArUco markers.

Pipeline (docs/perception.md): :mod:`detect` finds markers and refines their corners
(:mod:`edges`); :mod:`estimate` solves each container's planar pose (x, y, yaw) over all its
markers' corners, using that it stands on the table; :mod:`checks` rejects estimates that
contradict that or each other; :mod:`trust` fuses several frames into located / not seen /
rejected; :mod:`locate` ties it together. Files: :mod:`camera` (camera model),
:mod:`registry` (marker registry); :mod:`layout` decides where markers sit on each container kind.
"""

from __future__ import annotations

import importlib
from typing import Any

# The package's names, loaded on first use: importing a light part of it (``layout``, which the
# sim's configurations and the command line read) must not load OpenCV with ``camera``. The
# function ``locate`` is imported from its module (``perception.locate``), whose name it shares.
_EXPORTS = {
    "CameraError": "camera", "CameraModel": "camera", "TrustLimits": "limits", "PerceptionError": "locate",
    "PerceptionSource": "locate", "not_located": "locate", "MarkerEntry": "registry",
    "MarkerRegistry": "registry", "RegistryError": "registry", "ContainerEstimate": "trust",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(f"{__name__}.{module}"), name)
