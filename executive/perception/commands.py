"""``handloop perceive`` and ``handloop bench perception``: perception from the command line.

- ``perceive IMAGE... --camera CAM --markers MARKERS [--json]`` locates the registered containers
  in image files (several images are several frames of one scene).
- ``perceive --task T --config K [--json] [--save DIR]`` renders the sim camera in a configuration
  and prints each estimate next to the ground truth; ``--save`` also writes the frame and the
  camera and marker files the sim implies, so the file path can be tried on them.
- ``bench perception [--json]`` times one 640x480 frame (detection and pose) and measures the
  position and yaw errors against ground truth over every task and configuration.

This module does not import the sim (``executive`` never does): the composition root
(``executive/cli.py``) hands the sim's renderer in as ``scene_frames``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Callable

import cv2
import numpy as np

from handloop.executive.perception.camera import CameraError, CameraModel
from handloop.executive.perception.detect import MarkerDetector
from handloop.executive.perception.limits import TrustLimits
from handloop.executive.perception.locate import Grab, PerceptionError, judge_image, locate
from handloop.executive.perception.registry import MarkerRegistry, RegistryError
from handloop.executive.perception.trust import ContainerEstimate, fuse
from handloop.executive.scene import Scene, SceneError

SceneFrames = Callable[[str, int], tuple[Scene, Grab]]
"""The sim's renderer: (task, configuration) -> (the scene with its true poses, a camera grab)."""

TASKS = ("crate_to_crate", "shelf_to_crate", "box_to_box")
CONFIGS = tuple(range(1, 9))
FRAME_TIME_TARGET_MS = 33.0  # keep up with a 30 Hz camera
POSITION_TARGET_M = 0.005
YAW_TARGET_DEG = 1.0


# --- perceive ------------------------------------------------------------------------------
def add_perceive_arguments(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = subparsers.add_parser("perceive", help="locate sources and sinks from camera images",
                              description="Locate the registered containers from camera images (files, or the sim's camera with --task).")
    p.add_argument("images", nargs="*", metavar="IMAGE", help="image file(s); several are several frames of one scene")
    p.add_argument("--camera", metavar="CAM", help="camera model file (handloop.camera JSON)")
    p.add_argument("--markers", metavar="MARKERS", help="marker registry file (handloop.markers JSON)")
    p.add_argument("--task", choices=TASKS, help="render the sim camera in this task's scene instead of reading images")
    p.add_argument("--config", type=int, default=1, choices=CONFIGS, metavar="K", help="configuration 1-8 (with --task; default 1)")
    p.add_argument("--frames", type=int, default=5, metavar="N", help="frames to fuse (with --task; default 5)")
    p.add_argument("--save", metavar="DIR", help="with --task: also write frame.png, camera.json and markers.json to DIR")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    return p


def run_perceive(args: argparse.Namespace, scene_frames: SceneFrames | None = None) -> int:
    """0 when every registered container is located, 1 when one is not, 2 on a usage or file error."""
    try:
        if args.task:
            if args.images:
                raise _Usage("give either image files or --task, not both")
            if scene_frames is None:
                raise _Usage("perceive --task needs the sim's camera, and none is wired in (executive/cli.py passes scene_frames to run_perceive)")
            scene, grab = scene_frames(args.task, args.config)
            camera, registry = CameraModel.from_spec(scene.camera), MarkerRegistry.from_scene(scene)
            frames = [grab() for _ in range(max(1, args.frames))]
            if args.save:
                _save(Path(args.save), frames[0], camera, registry)
            truth = {c.id: c.pose for c in scene.containers}
        else:
            if not args.images or not args.camera or not args.markers:
                raise _Usage("give IMAGE... with --camera CAM and --markers MARKERS, or --task T")
            camera, registry = CameraModel.load(args.camera), MarkerRegistry.load(args.markers)
            frames = [_read_image(path) for path in args.images]
            truth = {}
        estimates = locate(frames, camera, registry, n_frames=len(frames))
    except (_Usage, CameraError, RegistryError, SceneError, PerceptionError, OSError) as e:
        print(f"handloop perceive: {e}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps({"containers": [e.to_json(truth.get(e.id)) for e in estimates], "frames": len(frames)}, indent=1))
    else:
        print(format_estimates(estimates, truth))
    return 0 if all(e.located for e in estimates) else 1


class _Usage(ValueError):
    pass


def _read_image(path: str) -> np.ndarray:
    if not Path(path).is_file():
        raise _Usage(f"{path}: no such image file")
    img = cv2.imread(path, cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise _Usage(f"{path}: not an image OpenCV can read")
    return img


def _save(directory: Path, frame: np.ndarray, camera: CameraModel, registry: MarkerRegistry) -> None:
    directory.mkdir(parents=True, exist_ok=True)
    img = frame if frame.ndim == 2 else cv2.cvtColor(frame, cv2.COLOR_RGB2BGR)
    cv2.imwrite(str(directory / "frame.png"), img)
    camera.save(directory / "camera.json")
    registry.save(directory / "markers.json")


def format_estimates(estimates: list[ContainerEstimate], truth: dict[str, tuple[float, float, float]] | None = None) -> str:
    """A readable table: one line per container, the truth and the error when known."""
    truth = truth or {}
    lines = []
    for e in estimates:
        line = f"{e.id:<10} {e.kind:<6} {e.status:<9}"
        if e.pose is not None and e.sigma is not None:
            x, y, yaw = e.pose
            line += f" x {x:+.4f} m  y {y:+.4f} m  yaw {np.degrees(yaw):+8.3f} deg  (sigma {e.sigma[0] * 1000:.2f} mm, {np.degrees(e.sigma[1]):.3f} deg)"
            t = truth.get(e.id)
            if t is not None:
                dpos, dyaw = pose_error(e.pose, t)
                line += f"  error {dpos * 1000:.2f} mm, {dyaw:.3f} deg"
        if e.reason:
            line += f"  - {e.reason}"
        lines.append(line)
    return "\n".join(lines)


def pose_error(estimate: tuple[float, float, float], truth: tuple[float, float, float]) -> tuple[float, float]:
    """(position error m, |yaw error| deg) of a planar estimate."""
    dyaw = np.arctan2(np.sin(estimate[2] - truth[2]), np.cos(estimate[2] - truth[2]))
    return float(np.hypot(estimate[0] - truth[0], estimate[1] - truth[1])), float(abs(np.degrees(dyaw)))


# --- bench perception -------------------------------------------------------------------------
def add_bench_arguments(bench_subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = bench_subparsers.add_parser("perception", help="perception speed and accuracy over all configurations",
                                    description="Time per 640x480 frame (detection + pose) and the position / yaw error "
                                                "against ground truth over every task and configuration, median and max.")
    p.add_argument("--tasks", nargs="+", choices=TASKS, default=list(TASKS), help="tasks to cover (default: all)")
    p.add_argument("--repeat", type=int, default=5, metavar="N", help="timed runs per frame (default 5)")
    p.add_argument("--json", action="store_true", help='print {"figures": [...]}')
    return p


def run_bench(args: argparse.Namespace, scene_frames: SceneFrames | None = None) -> int:
    if scene_frames is None:
        print("handloop bench perception: needs the sim's camera, and none is wired in (executive/cli.py passes scene_frames to run_bench)", file=sys.stderr)
        return 2
    try:
        figures = bench_figures(scene_frames, args.tasks, CONFIGS, max(1, args.repeat))
    except (SceneError, PerceptionError) as e:
        print(f"handloop bench perception: {e}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps({"figures": figures}, indent=1))
    else:
        for f in figures:
            print(f"{f['name']:<44} {f['value']:>9.3f} {f['unit']:<4} (spread {f['spread']:.3f}, target {f['target']:g}) {'met' if f['met'] else 'NOT MET'}")
    return 0 if all(f["met"] for f in figures) else 1


def bench_figures(scene_frames: SceneFrames, tasks: list[str] | tuple[str, ...], configs: tuple[int, ...], repeat: int) -> list[dict]:
    """The benchmark's figures: frame time, position and yaw error (median, max), containers located."""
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
                p, y = pose_error(e.pose, scene.container(v.container).pose)
                dpos.append(p)
                dyaw.append(y)
    ms = np.array(times) * 1000
    mm = np.array(dpos or [np.inf]) * 1000
    deg = np.array(dyaw or [np.inf])

    def figure(name: str, value: float, unit: str, spread: float, target: float, higher_is_better: bool = False) -> dict:
        met = bool(value >= target) if higher_is_better else bool(value <= target)
        return {"name": name, "value": round(float(value), 4), "unit": unit, "spread": round(float(spread), 4), "target": target, "met": met}

    return [
        figure("frame time, 640x480 (detection + pose), median", np.median(ms), "ms", np.std(ms), FRAME_TIME_TARGET_MS),
        figure("position error, median", np.median(mm), "mm", np.std(mm), POSITION_TARGET_M * 1000),
        figure("position error, max", np.max(mm), "mm", np.std(mm), POSITION_TARGET_M * 1000),
        figure("yaw error, median", np.median(deg), "deg", np.std(deg), YAW_TARGET_DEG),
        figure("yaw error, max", np.max(deg), "deg", np.std(deg), YAW_TARGET_DEG),
        figure("containers located", 100.0 * located / max(total, 1), "%", 0.0, 100.0, higher_is_better=True),
    ]
