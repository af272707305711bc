"""The one place handloop reads ruckig's internals: a time-synchronised profile as its phases.

ruckig's public result is a trajectory sampled by time; the timing (:mod:`.timing`) needs the
profile's pieces themselves (each phase's duration and the position, velocity, acceleration and
jerk it starts with), which the Python bindings expose only as ``Trajectory.profiles`` and each
profile's ``brake`` pre-phases. Those attributes are not a documented API, so the supported
ruckig versions are pinned in pyproject.toml and nothing else touches them.
"""

from __future__ import annotations

import numpy as np
import ruckig

from handloop.executive.motion.limits import Limits


class ProfileError(Exception):
    """ruckig found no profile for the request (its message says why)."""


class SynchronisedProfiles:
    """ruckig calls for ``dofs`` joints within ``limits``: one time-synchronised profile per call."""

    def __init__(self, dofs: int, limits: Limits, dt: float) -> None:
        self.dofs = dofs
        self._otg = ruckig.Ruckig(dofs, dt)
        self._inp = ruckig.InputParameter(dofs)
        self._traj = ruckig.Trajectory(dofs)
        self._inp.max_velocity = limits.dq.tolist()
        self._inp.max_acceleration = limits.ddq.tolist()
        self._inp.max_jerk = limits.dddq.tolist()
        # Continuous durations: ruckig's discrete mode can jump to a far longer duration when
        # the rounded one falls into a DOF's blocked interval (measured: 27 ms -> 655 ms).
        self._inp.synchronization = ruckig.Synchronization.Time

    def phases(self, start: tuple, target: tuple, duration: float, braking: bool) -> tuple[float, np.ndarray]:
        """The profile from state ``start`` to ``target`` (each (q, dq, ddq)), no shorter than ``duration``.

        Returns its duration and (dofs, 5, K) per joint: phase durations, and the position,
        velocity, acceleration and jerk each phase starts with. ``braking``: include ruckig's
        brake pre-phases (only a start state outside the limits has them).
        """
        inp, traj = self._inp, self._traj
        inp.current_position, inp.current_velocity, inp.current_acceleration = (np.asarray(x, float).tolist() for x in start)
        inp.target_position, inp.target_velocity, inp.target_acceleration = (np.asarray(x, float).tolist() for x in target)
        inp.minimum_duration = float(duration)
        try:
            self._otg.calculate(inp, traj)
        except (ruckig.RuckigError, RuntimeError) as e:
            raise ProfileError(str(e).strip()) from None
        n = self.dofs
        if braking:
            rows = [(*b.t, *pr.t, *b.p, *pr.p[:n], *b.v, *pr.v[:n], *b.a, *pr.a[:n], *b.j, *pr.j)
                    for pr in traj.profiles[0] for b in (pr.brake,)]
        else:
            rows = [(*pr.t, *pr.p[:n], *pr.v[:n], *pr.a[:n], *pr.j) for pr in traj.profiles[0]]
        return float(traj.duration), np.array(rows).reshape(n, 5, -1)
