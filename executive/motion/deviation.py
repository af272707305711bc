"""How far a planned trajectory strays from the taught path: a report, not a check.

The collision check runs on the timed trajectory itself, so safety does not depend on these
figures; they say how faithfully the robot reproduces the demonstration. They are computed
when first asked for (:attr:`executive.motion.planner.MotionPlan.deviation`), not while planning.
"""

from __future__ import annotations

import numpy as np

from handloop.executive.motion.kinematics import ArmKinematics
from handloop.executive.motion.timing import TimedPath
from handloop.executive.segment import CartesianPath

TCP_CHECKS = 8  # intervals per path whose TCP deviation is measured by FK
FIGURES = ("max_joint_rad", "max_tcp_mm", "bound_mm")


def path_deviation(panda: ArmKinematics, part: CartesianPath, t_waypoints: np.ndarray, timed: TimedPath,
                   rho: np.ndarray) -> dict[str, float]:
    """Deviation figures of one timed path from its taught ``part``.

    ``max_joint_rad``: from the straight joint segments between waypoints. ``bound_mm``: the
    same as a bound on any robot point (sum_j dev_j * rho_j, ``rho`` from the collision model).
    ``max_tcp_mm``: the TCP's distance from the taught path at the same path time, by FK at the
    worst point of the ``TCP_CHECKS`` intervals with the largest bound (FK for every interval
    would cost more; the largest deviation is among them).
    """
    deviation, worst_time = timed.deviation()
    if len(deviation) == 0:
        return dict.fromkeys(FIGURES, 0.0)
    bound = deviation @ rho
    wt = timed.waypoint_times
    seg = np.argsort(bound)[-TCP_CHECKS:]
    ts = worst_time[seg]
    f = (ts - wt[seg]) / np.maximum(wt[seg + 1] - wt[seg], 1e-12)
    t_path = t_waypoints[seg] + f * (t_waypoints[seg + 1] - t_waypoints[seg])
    want = np.stack([np.interp(t_path, part.t, part.T[:, k, 3]) for k in range(3)], axis=1)
    got = np.array([panda.fk(x)[:3, 3] for x in timed.motion.evaluate(ts)[0]])
    return {"max_joint_rad": float(deviation.max()), "max_tcp_mm": float(np.linalg.norm(got - want, axis=1).max()) * 1e3,
            "bound_mm": float(bound.max()) * 1e3}


def worst(figures: list[dict[str, float]]) -> dict[str, float]:
    """The largest of each figure over several paths."""
    return {k: max((f[k] for f in figures), default=0.0) for k in FIGURES}
