"""Offscreen images of the sim: camera frames for perception and video frames for ``--video``.

Rendering is headless. MuJoCo picks its OpenGL backend from ``MUJOCO_GL`` when ``mujoco`` is
first imported; if the variable was unset then, the first render here sets it to ``egl`` and
creates an EGL context itself, falling back to OSMesa (software) when EGL is not available.
Set ``MUJOCO_GL`` before anything imports mujoco to choose the backend yourself.
"""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import mujoco
import numpy as np

from handloop.sim.builder import CAMERA

_BACKENDS = ("egl", "osmesa")
_MAX_RENDERERS = 3  # a demo builds one model per configuration; old GL contexts are freed
_renderers: dict[tuple[int, int, int], tuple[mujoco.MjModel, mujoco.Renderer]] = {}


class RenderError(RuntimeError):
    """No OpenGL backend could render offscreen."""


def _context_class(backend: str):
    if backend == "egl":
        from mujoco.egl import GLContext
    elif backend == "osmesa":
        from mujoco.osmesa import GLContext
    else:
        raise RenderError(f"MUJOCO_GL={backend!r}: only egl and osmesa render headless here")
    return GLContext


def _select_backend() -> None:
    """Point MuJoCo's renderer at a headless GL context that actually works."""
    from mujoco.rendering.classic import gl_context

    chosen = getattr(gl_context, "_MUJOCO_GL", "")
    if chosen in _BACKENDS:
        return
    errors = []
    for backend in _BACKENDS:
        try:
            cls = _context_class(backend)
            probe = cls(16, 16)
            probe.free()
        except Exception as e:  # a missing library shows up as many different exception types
            errors.append(f"{backend}: {e}")
            continue
        os.environ["MUJOCO_GL"] = backend
        gl_context.GLContext = cls
        gl_context._MUJOCO_GL = backend
        return
    raise RenderError("no headless OpenGL backend works: " + "; ".join(errors))


def _renderer(model: mujoco.MjModel, width: int, height: int) -> mujoco.Renderer:
    key = (id(model), width, height)
    entry = _renderers.pop(key, None)
    if entry is None or entry[0] is not model:
        _select_backend()
        offw, offh = model.vis.global_.offwidth, model.vis.global_.offheight
        if width > offw or height > offh:
            raise RenderError(f"image {width}x{height} is larger than the model's offscreen buffer {offw}x{offh}")
        entry = (model, mujoco.Renderer(model, height=height, width=width))
    _renderers[key] = entry  # most recently used last
    while len(_renderers) > _MAX_RENDERERS:
        _, old = _renderers.pop(next(iter(_renderers)))
        old.close()
    return entry[1]


def render(sim, camera: str | int = CAMERA, width: int | None = None, height: int | None = None) -> np.ndarray:
    """An RGB image (H, W, 3 uint8) of the sim's current state seen by ``camera``.

    ``sim`` is anything with ``model`` and ``data`` (a ``SimRobot``). The size defaults to the
    camera's resolution from the scene.
    """
    model, data = sim.model, sim.data
    cam_id = camera if isinstance(camera, int) else mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
    if cam_id < 0:
        raise RenderError(f"no camera {camera!r} in the model")
    if width is None or height is None:
        res = model.cam_resolution[cam_id]
        width, height = int(width or res[0]), int(height or res[1])
    r = _renderer(model, width, height)
    r.update_scene(data, camera=cam_id)
    return r.render().copy()


class VideoWriter:
    """Frames of a run written as an mp4 (``mp4v``); frames are RGB as :func:`render` returns."""

    def __init__(self, path: str | Path, fps: float = 30.0, size: tuple[int, int] = (640, 480)) -> None:
        self.path = Path(path)
        self.size = size
        self.frames = 0
        self._writer = cv2.VideoWriter(str(self.path), cv2.VideoWriter_fourcc(*"mp4v"), fps, size)
        if not self._writer.isOpened():
            raise RenderError(f"cannot open {self.path} for writing an mp4 video")

    def add(self, frame: np.ndarray) -> None:
        if frame.shape[1::-1] != self.size:
            frame = cv2.resize(frame, self.size)
        self._writer.write(cv2.cvtColor(frame, cv2.COLOR_RGB2BGR))
        self.frames += 1

    def add_sim(self, sim, camera: str | int = CAMERA) -> None:
        """Render the sim and append the frame."""
        self.add(render(sim, camera, *self.size))

    def close(self) -> None:
        self._writer.release()

    def __enter__(self) -> "VideoWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
