"""A joint motion as pieces of constant jerk, evaluated on demand for any times at once.

Both parts of a timed path have this form: the cubic spline through the waypoints (one piece per
waypoint interval, constant jerk each) and ruckig's profiles (seven constant-jerk phases per
joint, plus two for a brake pre-phase when the start state is outside the limits). Keeping the
pieces instead of 1 kHz arrays lets planning stop at the pieces: the robot's samples are
evaluated when the trajectory is executed (:meth:`executive.robot.JointTrajectory.lazy`), and the
collision check evaluates only the samples it needs.

Every joint has its own piece boundaries (ruckig's phases end at different times per joint), but
all joints have the same number of pieces and piece ``k`` of every joint belongs to the same
waypoint interval. Zero-length pieces are allowed (ruckig reports unused phases that way).
Every method is a handful of numpy calls over all joints and pieces at once: on the target
machine a numpy call costs 1-6 us whatever its size, so calls, not arithmetic, are the cost.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class JerkPieces:
    """Joint ``i``'s piece ``k`` runs from ``t[i, k]`` to ``t[i, k + 1]`` with start state
    ``p, v, a`` and jerk ``j`` (each (7, P)). ``end`` is the state from the last boundary on.
    """

    t: np.ndarray  # (7, P + 1) piece boundaries (s); t[:, 0] and t[:, -1] are the same for all joints
    p: np.ndarray  # (7, P)
    v: np.ndarray
    a: np.ndarray
    j: np.ndarray
    end: tuple[np.ndarray, np.ndarray, np.ndarray]
    _flat: tuple | None = field(default=None, repr=False)
    _cum: np.ndarray | None = field(default=None, repr=False)

    @property
    def duration(self) -> float:
        return float(self.t[0, -1] - self.t[0, 0])

    @property
    def n_pieces(self) -> int:
        return self.p.shape[1]

    @property
    def n_joints(self) -> int:
        return self.p.shape[0]

    def _lookup(self) -> tuple:
        """Piece starts of all joints in one sorted array (joint i shifted by i * span)."""
        if self._flat is None:
            span = float(self.t[0, -1] - self.t[0, 0]) + 1.0
            off = np.arange(self.n_joints)[:, None] * span
            starts = self.t[:, :-1]
            self._flat = ((starts + off).ravel(), off, starts.ravel(), self.p.ravel(), self.v.ravel(),
                          self.a.ravel(), self.j.ravel(), np.arange(self.n_joints) * self.n_pieces)
        return self._flat

    def evaluate(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Positions, velocities, accelerations (M, 7) at ``times`` (M,); the end state from the end on."""
        times = np.asarray(times, float)
        keys, off, starts, p, v, a, j, first = self._lookup()
        query = times[None, :] + off  # (7, M)
        # The last piece starting at or before each time: zero-length pieces share their start
        # with the next one and are skipped.
        k = np.searchsorted(keys, query.ravel(), side="right").reshape(self.n_joints, -1) - 1
        k = np.maximum(k, first[:, None])  # (times before the start evaluate the first piece)
        h = times[None, :] - starts[k]
        jk, ak, vk = j[k], a[k], v[k]
        hj = h * jk
        q = (p[k] + h * (vk + h * (0.5 * ak + hj / 6.0))).T
        dq = (vk + h * (ak + 0.5 * hj)).T
        ddq = (ak + hj).T
        after = times >= self.t[0, -1]
        if after.any():
            q[after], dq[after], ddq[after] = self.end
        return q, dq, ddq

    def travel(self) -> np.ndarray:
        """(7, P) each joint's total variation (distance travelled, back and forth) per piece: exact."""
        return _travel(self.v, self.a, self.j, self.t[:, 1:] - self.t[:, :-1])

    def cumulative_travel(self) -> np.ndarray:
        """(7, P + 1) each joint's total variation from the start to each piece boundary (cached)."""
        if self._cum is None:
            self._cum = np.zeros((self.n_joints, self.n_pieces + 1))
            np.cumsum(self.travel(), axis=1, out=self._cum[:, 1:])
        return self._cum

    def travel_to(self, times: np.ndarray) -> np.ndarray:
        """(M, 7) each joint's total variation from the start to ``times`` (M,): exact.

        The travel between two times is the difference of their values (travel adds up).
        """
        cum = self.cumulative_travel()
        times = np.minimum(np.asarray(times, float), self.t[0, -1])
        keys, off, starts, p, v, a, j, first = self._lookup()
        k = np.searchsorted(keys, (times[None, :] + off).ravel(), side="right").reshape(self.n_joints, -1) - 1
        k = np.maximum(k, first[:, None])
        s = np.maximum(times[None, :] - starts[k], 0.0)
        part = _travel(v[k], a[k], j[k], s)
        return (cum.ravel()[k + np.arange(self.n_joints)[:, None]] + part).T


def shared(t: np.ndarray, p: np.ndarray, v: np.ndarray, a: np.ndarray, j: np.ndarray,
           end: tuple[np.ndarray, np.ndarray, np.ndarray]) -> JerkPieces:
    """Pieces with the same boundaries ``t`` (P + 1,) for every joint; states and jerks (P, 7)."""
    return JerkPieces(np.broadcast_to(t, (p.shape[1], len(t))).copy(), p.T.copy(), v.T.copy(), a.T.copy(),
                      j.T.copy(), end)


def _travel(v: np.ndarray, a: np.ndarray, j: np.ndarray, h: np.ndarray) -> np.ndarray:
    """Total variation of p(s) = v s + a s^2 / 2 + j s^3 / 6 over s in [0, h], elementwise: exact.

    Between the turning points of the (quadratic) velocity the motion is monotone, so the
    travel is the sum of |delta p| between 0, the turning points inside and h.
    """
    # v(s) = v + a s + j s^2 / 2 = 0: s = (-a -+ sqrt(a^2 - 2 j v)) / j, or -v / a when j = 0.
    root = np.sqrt(np.maximum(a * a - 2.0 * j * v, 0.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        inv_j = 1.0 / j
        r1 = (-a - root) * inv_j
        r2 = (root - a) * inv_j
        linear = j == 0.0
        if linear.any():
            r0 = -v / a
            r1 = np.where(linear, r0, r1)
            r2 = np.where(linear, r0, r2)
    # Into [0, h]: fmax/fmin drop NaN (no root), infinities go to the ends; a spurious
    # candidate inside a monotone stretch adds nothing to the sum.
    s1 = np.fmin(np.fmax(np.minimum(r1, r2), 0.0), h)
    s2 = np.fmin(np.fmax(np.maximum(r1, r2), 0.0), h)
    a2, j6 = 0.5 * a, j * (1.0 / 6.0)
    x1 = s1 * (v + s1 * (a2 + s1 * j6))  # p(s) - p(0)
    x2 = s2 * (v + s2 * (a2 + s2 * j6))
    xh = h * (v + h * (a2 + h * j6))
    return np.abs(x1) + np.abs(x2 - x1) + np.abs(xh - x2)
