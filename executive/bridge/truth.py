"""The sim's ground truth over zenoh (``sim/truth``), for ``--perception truth`` only.

A real cell has no such key; the executive subscribes to it only when told to take container
poses from the sim instead of the camera, exactly as an in-process sim run does.
"""

from __future__ import annotations

import numpy as np
import zenoh

from handloop.executive.bridge import messages as m
from handloop.executive.bridge.keys import Keys
from handloop.executive.bridge.latest import Latest


class ZenohTruth:
    """The newest ``Truth`` message of robot ``robot``."""

    def __init__(self, session: zenoh.Session, robot: str) -> None:
        self.keys = Keys(robot)
        self._latest = Latest()
        self._truth: m.Truth | None = None
        self.bad_messages: list[str] = []
        self._sub = session.declare_subscriber(self.keys.sim_truth, self._latest.put)

    def newest(self) -> m.Truth | None:
        new = self._latest.take_new()
        if new is not None:
            try:
                self._truth = m.decode(m.Truth, new[0])
            except m.MessageError as e:
                self.bad_messages.append(str(e))
                del self.bad_messages[:-20]
        return self._truth

    def wait(self, timeout: float = 5.0) -> m.Truth:
        """The first truth message (RuntimeError if none comes)."""
        got = self._latest.wait_newer(0, timeout)
        if got is None or self.newest() is None:
            raise RuntimeError(f"no ground truth on {self.keys.sim_truth} within {timeout:.1f} s (is the robot a sim?)")
        return self._truth

    def close(self) -> None:
        try:
            self._sub.undeclare()
        except Exception:  # already gone with a closed session
            pass


def poses(d: dict[str, list[float]]) -> dict[str, np.ndarray]:
    """Flattened row-major poses as 4x4 arrays."""
    return {k: np.reshape(v, (4, 4)) for k, v in d.items()}
