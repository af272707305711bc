"""Perception: locate sources and sinks on the table from camera images of their ArUco markers.

Pipeline (docs/perception.md): :mod:`detect` finds markers and refines their corners
(:mod:`edges`); :mod:`estimate` solves each container's planar pose (x, y, yaw) over all its
markers' corners, using that it stands on the table; :mod:`checks` rejects estimates that
contradict that or each other; :mod:`trust` fuses several frames into located / not seen /
rejected; :mod:`locate` ties it together. Files: :mod:`camera` (camera model),
:mod:`registry` (marker registry); :mod:`layout` decides where markers sit on each container kind.
"""

from handloop.executive.perception.camera import CameraError, CameraModel
from handloop.executive.perception.limits import TrustLimits
from handloop.executive.perception.locate import PerceptionError, PerceptionSource, locate, not_located
from handloop.executive.perception.registry import MarkerEntry, MarkerRegistry, RegistryError
from handloop.executive.perception.trust import ContainerEstimate

__all__ = [
    "CameraError", "CameraModel", "ContainerEstimate", "MarkerEntry", "MarkerRegistry", "PerceptionError",
    "PerceptionSource", "RegistryError", "TrustLimits", "locate", "not_located",
]
