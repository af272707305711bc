"""Locating the registered containers in camera images: the entry point of perception.

:func:`locate` takes a few frames (a list of images, or a function that grabs one), detects the
markers in each, judges every container per frame (:mod:`executive.perception.checks`) and fuses
the frames (:mod:`executive.perception.trust`), then checks the whole scene: the table plane
(:func:`checks.camera_tilt_deg`) and, first of all, the surveyed reference markers, which say
where the camera really is (:mod:`executive.perception.reference`). :class:`PerceptionSource` wraps a camera, a
registry and a grab function into the ``locate()`` service the Observe node asks
(``executive.observe.Locator``).
"""

from __future__ import annotations

from dataclasses import replace
from typing import Callable, Iterable

import numpy as np

from handloop.executive.perception.camera import CameraModel
from handloop.executive.perception.checks import FrameVerdict, camera_tilt_deg, judge_frame
from handloop.executive.perception.detect import MarkerDetector
from handloop.executive.perception.limits import TrustLimits
from handloop.executive.perception.detect import Detection
from handloop.executive.perception.reference import ReferenceFit, fit_camera
from handloop.executive.perception.registry import MarkerRegistry
from handloop.executive.perception.trust import ContainerEstimate, fuse
from handloop.executive.scene import Scene

Grab = Callable[[], np.ndarray]


class PerceptionError(RuntimeError):
    """Perception could not even look: no frames, a camera that fails, an image of the wrong size."""


def judge_image(image: np.ndarray, camera: CameraModel, registry: MarkerRegistry, detector: MarkerDetector, limits: TrustLimits) -> list[FrameVerdict]:
    """One frame: detect the markers, then a verdict on every registered container (the camera as given)."""
    return judge_frame(detect(image, camera, detector), camera, registry, limits)


def detect(image: np.ndarray, camera: CameraModel, detector: MarkerDetector) -> list[Detection]:
    """The markers in one frame of ``camera`` (an image of another size is refused)."""
    h, w = np.asarray(image).shape[:2]
    if (w, h) != (camera.width, camera.height):
        raise PerceptionError(f"the image is {w}x{h} pixels but the camera model is {camera.width}x{camera.height}")
    return detector.detect(image)


def locate(
    images: Iterable[np.ndarray] | Grab,
    camera: CameraModel,
    registry: MarkerRegistry,
    n_frames: int = 5,
    limits: TrustLimits | None = None,
    detector: MarkerDetector | None = None,
    on_reference: Callable[[ReferenceFit], None] | None = None,
) -> list[ContainerEstimate]:
    """Every registered container's estimate from up to ``n_frames`` frames, in registry order.

    ``on_reference`` is told what the surveyed reference markers said about the camera.
    """
    limits = limits or TrustLimits()
    detector = detector or MarkerDetector()
    frames = [detect(img, camera, detector) for img in _frames(images, n_frames)]
    if not frames:
        raise PerceptionError("no camera frames to locate containers in")
    # The camera where the references put it (as calibrated when none are registered).
    reference = fit_camera(frames, camera, registry, limits)
    per_frame = [judge_frame(d, reference.camera, registry, limits) for d in frames]
    estimates = [fuse([frame[i] for frame in per_frame], limits) for i in range(len(registry.containers))]
    # Evidence against the camera itself, not against a container: nothing it sees can be trusted.
    why, camera_off = reference.problem, reference.camera_off
    tilt, boards = camera_tilt_deg(per_frame)
    if not registry.references and tilt > limits.max_camera_tilt_deg:
        # Without references, one tilt shared by every board is the best sign of a camera that moved
        # (with them its pose is measured directly; the boards' tilt also carries their corners' biases).
        why, camera_off = (f"the table looks tilted {tilt:.2f} deg in all {boards} boards seen (limit {limits.max_camera_tilt_deg:g} deg): "
                           "the camera's calibrated pose is off (camera moved?)"), True
    if why:
        # A camera shown off also explains a rejected container; references not seen only leave the located ones unchecked.
        hit = ("located", "rejected") if camera_off else ("located",)
        estimates = [replace(e, status="rejected", pose=None, sigma=None, reason=why) if e.status in hit else e for e in estimates]
    if on_reference:
        on_reference(reference)
    return estimates


def _frames(images: Iterable[np.ndarray] | Grab, n_frames: int) -> Iterable[np.ndarray]:
    if n_frames < 1:
        raise PerceptionError(f"n_frames must be at least 1, got {n_frames}")
    if callable(images):
        for i in range(n_frames):
            try:
                frame = images()
            except Exception as e:  # a camera driver fails in its own ways; say which frame
                raise PerceptionError(f"grabbing camera frame {i + 1} of {n_frames} failed: {e}") from e
            if frame is None:
                raise PerceptionError(f"the camera returned no image for frame {i + 1} of {n_frames}")
            yield frame
        return
    for i, frame in enumerate(images):
        if i >= n_frames:
            return
        yield frame


class PerceptionSource:
    """The camera as the Observe node sees it: ``locate()`` grabs ``n_frames`` frames and answers."""

    def __init__(self, camera: CameraModel, registry: MarkerRegistry, grab: Grab, n_frames: int = 5,
                 limits: TrustLimits | None = None, detector: MarkerDetector | None = None) -> None:
        self.camera = camera
        self.registry = registry
        self.grab = grab
        self.n_frames = n_frames
        self.limits = limits or TrustLimits()
        self.detector = detector or MarkerDetector()
        self.last: list[ContainerEstimate] = []
        self.reference: ReferenceFit | None = None  # what the references said at the last locate()

    @classmethod
    def for_scene(cls, scene: Scene, grab: Grab, n_frames: int = 5, limits: TrustLimits | None = None) -> "PerceptionSource":
        """The camera and markers a scene description places (the sim's own), grabbing with ``grab``."""
        return cls(CameraModel.from_spec(scene.camera), MarkerRegistry.from_scene(scene), grab, n_frames, limits)

    def locate(self) -> list[ContainerEstimate]:
        self.last = locate(self.grab, self.camera, self.registry, self.n_frames, self.limits, self.detector,
                           on_reference=lambda fit: setattr(self, "reference", fit))
        return self.last


def not_located(estimates: list[ContainerEstimate], wanted: Iterable[str]) -> list[str]:
    """Why each wanted container cannot be trusted (empty when all are located): the start gate of a task."""
    by_id = {e.id: e for e in estimates}
    problems = []
    for cid in wanted:
        e = by_id.get(cid)
        if e is None:
            problems.append(f"{cid}: not in the marker registry")
        elif not e.located:
            problems.append(f"{cid} {e.status.replace('_', ' ')}: {e.reason}")
    return problems
