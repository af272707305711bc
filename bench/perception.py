"""``handloop bench perception``: time per camera frame and pose errors over every configuration.

One 640x480 frame of the sim camera per task and configuration is timed (detection and pose,
``repeat`` times) and each container's estimate is compared with the sim's ground truth.
Figures: ``{"name", "value", "unit", "spread", "target", "met"}``.

With camera conditions (:func:`condition_figures`; the sim's are :mod:`handloop.sim.realistic_camera`)
each task and configuration is located from ``frames`` degraded frames, as the Observe node does,
and every container counted as located, rejected or not seen; a located estimate farther from
the truth than the task tolerates (5 mm, 1 deg) is a *wrong pose accepted*, which must never happen.
What the table's reference markers said about the camera is reported too: the largest correction
of its pose, the largest reference residual and the scenes whose camera was not trusted.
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
from handloop.executive.perception.reference import ReferenceFit
from handloop.executive.perception.registry import MarkerRegistry
from handloop.executive.perception.trust import fuse
from handloop.executive.scene import Scene

SceneFrames = Callable[[str, int], tuple[Scene, Grab]]
"""(task, configuration) -> (the scene with its true poses, a camera grab); the sim's is
:func:`handloop.sim.camera.configuration_camera`."""
ConditionFrames = Callable[[str, int, str], tuple[Scene, Grab, CameraModel]]
"""(task, configuration, condition) -> (the scene with its true poses, a grab under the condition,
the camera model perception is given); the sim's is :func:`handloop.sim.camera.condition_camera`."""

FRAME_TIME_TARGET_MS = 5.0  # issue #13: ArUco detection + pose on a 640x480 frame, rendering excluded
POSITION_TARGET_M = 0.005
YAW_TARGET_DEG = 1.0


def figures(scene_frames: SceneFrames, tasks: list[str] | tuple[str, ...], configs: tuple[int, ...], repeat: int) -> list[dict]:
    """The benchmark's figures: ArUco frame time (a speed target, reported), position and yaw error (median, max), containers located."""
    limits = TrustLimits()
    detector = MarkerDetector()
    times, cpu, dpos, dyaw = [], [], [], []
    located = total = 0
    for task in tasks:
        for k in configs:
            scene, grab = scene_frames(task, k)
            camera, registry = CameraModel.from_spec(scene.camera), MarkerRegistry.from_scene(scene)
            frame = grab()
            if (camera.width, camera.height) != (640, 480):
                raise PerceptionError(f"the bench times 640x480 frames; {task} configuration {k} has a {camera.width}x{camera.height} camera")
            for _ in range(repeat):
                t0, c0 = time.perf_counter(), time.process_time()
                verdicts = judge_image(frame, camera, registry, detector, limits)
                times.append(time.perf_counter() - t0)
                cpu.append(time.process_time() - c0)
            for v in verdicts:
                total += 1
                e = fuse([v], limits)
                if not e.located:
                    continue
                located += 1
                p, y = planar_error(e.pose, scene.container(v.container).pose)
                dpos.append(p)
                dyaw.append(y)
    ms, cpu_ms = np.array(times) * 1000, np.array(cpu) * 1000
    mm = np.array(dpos or [np.inf]) * 1000
    deg = np.array(dyaw or [np.inf])

    def figure(name: str, value: float, unit: str, spread: float, target: float, higher_is_better: bool = False) -> dict:
        met = bool(value >= target) if higher_is_better else bool(value <= target)
        return {"name": name, "value": round(float(value), 4), "unit": unit, "spread": round(float(spread), 4), "target": target, "met": met}

    return [
        figure("aruco frame time, 640x480 (detection + pose), median", np.median(ms), "ms", np.std(ms), FRAME_TIME_TARGET_MS),
        # The process's CPU time for the same calls: on a loaded machine the wall clock also
        # counts the waits for a core (OpenCV's threads included, as they share the work).
        figure("aruco frame CPU time, 640x480 (detection + pose), median", np.median(cpu_ms), "ms", np.std(cpu_ms), FRAME_TIME_TARGET_MS),
        figure("position error, median", np.median(mm), "mm", np.std(mm), POSITION_TARGET_M * 1000),
        figure("position error, max", np.max(mm), "mm", np.std(mm), POSITION_TARGET_M * 1000),
        figure("yaw error, median", np.median(deg), "deg", np.std(deg), YAW_TARGET_DEG),
        figure("yaw error, max", np.max(deg), "deg", np.std(deg), YAW_TARGET_DEG),
        figure("containers located", 100.0 * located / max(total, 1), "%", 0.0, 100.0, higher_is_better=True),
    ]


def accuracy_missed(figures: list[dict]) -> bool:
    """Whether a pose-accuracy or located target of the clean camera, or the no-wrong-pose target of
    any condition, was missed in ``figures`` (frame time is a speed report; a degraded camera may
    lose accuracy and reject, but must not hand over a wrong pose)."""
    return any(f["met"] is False for f in figures
               if "aruco" not in f["name"] and ("/" not in f["name"] or f["name"].endswith(WRONG)))


WRONG = "wrong poses accepted"


def condition_figures(condition_frames: ConditionFrames, tasks: list[str] | tuple[str, ...], configs: tuple[int, ...],
                      conditions: list[str] | tuple[str, ...], frames: int = 5,
                      progress: Callable[[str], None] = lambda _: None) -> list[dict]:
    """Per condition: containers located, rejected and not seen (%), position and yaw error of the
    located ones (median, max) and the wrong poses accepted (count, target 0); names ``condition/...``."""
    from handloop.executive.perception.locate import locate

    out = []
    for cond in conditions:
        status: list[str] = []
        dpos, dyaw, wrong = [], [], []
        references: list[ReferenceFit] = []
        for task in tasks:
            for k in configs:
                scene, grab, camera = condition_frames(task, k, cond)
                for e in locate(grab, camera, MarkerRegistry.from_scene(scene), n_frames=frames, on_reference=references.append):
                    status.append(e.status)
                    if not e.located:
                        continue
                    p, y = planar_error(e.pose, scene.container(e.id).pose)
                    dpos.append(p * 1000)
                    dyaw.append(y)
                    if p > POSITION_TARGET_M or y > YAW_TARGET_DEG:
                        wrong.append(f"{task} {k} {e.id}: {p * 1000:.1f} mm, {y:.2f} deg")
        n = max(len(status), 1)
        mm, deg = np.array(dpos or [np.nan]), np.array(dyaw or [np.nan])

        def share(s: str) -> float:
            return round(100.0 * status.count(s) / n, 1)

        def fig(name: str, value: float, unit: str, target: float | None = None, note: str = "") -> dict:
            f = {"name": f"{cond}/{name}", "value": round(float(value), 3), "unit": unit, "spread": 0.0, "target": target,
                 "met": None if target is None else bool(value <= target)}
            return f | ({"note": note} if note else {})

        out += [fig("containers located", share("located"), "%"), fig("containers rejected", share("rejected"), "%"),
                fig("containers not seen", share("not_seen"), "%"),
                fig("position error, median", np.median(mm), "mm"), fig("position error, max", np.max(mm), "mm", POSITION_TARGET_M * 1000),
                fig("yaw error, max", np.max(deg), "deg", YAW_TARGET_DEG),
                fig(WRONG, len(wrong), "containers", 0, "; ".join(wrong)),
                fig("camera correction, max", max((r.correction_m * 1000 for r in references), default=np.nan), "mm"),
                fig("reference rms, max", max((max(r.rms_px.values(), default=np.nan) for r in references), default=np.nan), "px"),
                fig("camera not trusted", sum(1 for r in references if r.problem), "scenes")]
        progress(f"{cond}: {share('located')} % located, {share('rejected')} % rejected, {len(wrong)} wrong poses accepted")
    return out
