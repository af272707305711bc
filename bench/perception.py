"""``handloop bench perception``: time per camera frame and pose errors over every configuration.

One 640x480 frame of the sim camera per task and configuration is timed (detection and pose,
``repeat`` times) and each container's estimate is compared with the sim's ground truth.
Figures: ``{"name", "value", "unit", "spread", "target", "met"}``.
"""

from __future__ import annotations

import time
from typing import Callable

import numpy as np

from handloop.executive.geometry import planar_error
from handloop.executive.perception.camera import CameraModel
from handloop.executive.perception.detect import MarkerDetector
from handloop.executive.perception.limits import TrustLimits
from handloop.executive.perception.locate import Grab, PerceptionError, judge_image
from handloop.executive.perception.registry import MarkerRegistry
from handloop.executive.perception.trust import fuse
from handloop.executive.scene import Scene

SceneFrames = Callable[[str, int], tuple[Scene, Grab]]
"""(task, configuration) -> (the scene with its true poses, a camera grab); the sim's is
:func:`handloop.sim.camera.configuration_camera`."""

FRAME_TIME_TARGET_MS = 5.0  # issue #13: ArUco detection + pose on a 640x480 frame, rendering excluded
POSITION_TARGET_M = 0.005
YAW_TARGET_DEG = 1.0


def figures(scene_frames: SceneFrames, tasks: list[str] | tuple[str, ...], configs: tuple[int, ...], repeat: int) -> list[dict]:
    """The benchmark's figures: ArUco frame time (a speed target, reported), position and yaw error (median, max), containers located."""
    limits = TrustLimits()
    detector = MarkerDetector()
    times, dpos, dyaw = [], [], []
    located = total = 0
    for task in tasks:
        for k in configs:
            scene, grab = scene_frames(task, k)
            camera, registry = CameraModel.from_spec(scene.camera), MarkerRegistry.from_scene(scene)
            frame = grab()
            if (camera.width, camera.height) != (640, 480):
                raise PerceptionError(f"the bench times 640x480 frames; {task} configuration {k} has a {camera.width}x{camera.height} camera")
            for _ in range(repeat):
                t0 = time.perf_counter()
                verdicts = judge_image(frame, camera, registry, detector, limits)
                times.append(time.perf_counter() - t0)
            for v in verdicts:
                total += 1
                e = fuse([v], limits)
                if not e.located:
                    continue
                located += 1
                p, y = planar_error(e.pose, scene.container(v.container).pose)
                dpos.append(p)
                dyaw.append(y)
    ms = np.array(times) * 1000
    mm = np.array(dpos or [np.inf]) * 1000
    deg = np.array(dyaw or [np.inf])

    def figure(name: str, value: float, unit: str, spread: float, target: float, higher_is_better: bool = False) -> dict:
        met = bool(value >= target) if higher_is_better else bool(value <= target)
        return {"name": name, "value": round(float(value), 4), "unit": unit, "spread": round(float(spread), 4), "target": target, "met": met}

    return [
        figure("aruco frame time, 640x480 (detection + pose), median", np.median(ms), "ms", np.std(ms), FRAME_TIME_TARGET_MS),
        figure("position error, median", np.median(mm), "mm", np.std(mm), POSITION_TARGET_M * 1000),
        figure("position error, max", np.max(mm), "mm", np.std(mm), POSITION_TARGET_M * 1000),
        figure("yaw error, median", np.median(deg), "deg", np.std(deg), YAW_TARGET_DEG),
        figure("yaw error, max", np.max(deg), "deg", np.std(deg), YAW_TARGET_DEG),
        figure("containers located", 100.0 * located / max(total, 1), "%", 0.0, 100.0, higher_is_better=True),
    ]


def accuracy_missed(figures: list[dict]) -> bool:
    """Whether a pose-accuracy or located target in ``figures`` was missed (frame time is a speed report)."""
    return any(f["met"] is False for f in figures if "aruco" not in f["name"])
