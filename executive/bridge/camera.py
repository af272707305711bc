"""A camera over zenoh: the frames and calibration a robot side publishes, for perception.

:class:`ZenohCamera` asks ``camera/<name>/info`` once for the camera model and keeps the newest
frame of ``camera/<name>/image``; :meth:`ZenohCamera.grab` waits for a frame newer than the one it
returned last, so the several frames perception fuses are really different frames. Perception
then runs in the executive exactly as on a real cell
(:class:`~handloop.executive.perception.locate.PerceptionSource`).
"""

from __future__ import annotations

import numpy as np
import zenoh

from handloop.executive.bridge import messages as m
from handloop.executive.bridge.keys import Keys
from handloop.executive.bridge.latest import Latest
from handloop.executive.perception.camera import CameraModel

FRAME_TIMEOUT = 2.0  # s to wait for a new frame


class CameraLost(RuntimeError):
    """No camera info or no new frame in time; the text says which camera and what is missing."""


def camera_info(model: CameraModel, name: str) -> m.CameraInfo:
    """The message that describes ``model`` (the robot side answers ``camera/<name>/info`` with it)."""
    return m.CameraInfo(version=m.VERSION, camera=name, width=model.width, height=model.height,
                        K=model.K.ravel().tolist(), dist=model.dist.tolist(), T_world=model.T_world.ravel().tolist())


def camera_model(info: m.CameraInfo) -> CameraModel:
    """The camera model a ``CameraInfo`` message describes."""
    return CameraModel(K=np.reshape(info.K, (3, 3)), width=info.width, height=info.height,
                       T_world=np.reshape(info.T_world, (4, 4)), dist=np.array(info.dist or [0.0] * 5))


class ZenohCamera:
    """Camera ``camera`` of robot ``robot`` on ``session``."""

    def __init__(self, session: zenoh.Session, robot: str, camera: str = "scene", frame_timeout: float = FRAME_TIMEOUT) -> None:
        self.keys = Keys(robot)
        self.camera = camera
        self.frame_timeout = frame_timeout
        self._session = session
        self._latest = Latest()
        self._seen = 0
        self._sub = session.declare_subscriber(self.keys.camera_image(camera), self._latest.put)

    def model(self, timeout: float = 5.0) -> CameraModel:
        """The camera's intrinsics and pose, asked from the robot side."""
        key = self.keys.camera_info(self.camera)
        for reply in self._session.get(key, timeout=timeout):
            if reply.ok is not None:
                try:
                    return camera_model(m.decode(m.CameraInfo, reply.ok.payload.to_bytes()))
                except m.MessageError as e:
                    raise CameraLost(f"camera {self.camera!r}: bad info on {key}: {e}") from e
        raise CameraLost(f"camera {self.camera!r}: no reply on {key} within {timeout:.1f} s")

    def grab(self) -> np.ndarray:
        """The next frame newer than the last one grabbed (H, W, 3 uint8, RGB)."""
        got = self._latest.wait_newer(self._seen, self.frame_timeout)
        if got is None:
            raise CameraLost(f"camera {self.camera!r}: no new frame on {self.keys.camera_image(self.camera)} "
                             f"within {self.frame_timeout:.1f} s")
        payload, _, self._seen = got
        img = m.decode(m.CameraImage, payload)
        return np.frombuffer(img.data, np.uint8).reshape(img.height, img.width, 3)

    def close(self) -> None:
        try:
            self._sub.undeclare()
        except Exception:  # already gone with a closed session
            pass
