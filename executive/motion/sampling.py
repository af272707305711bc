"""A sampling planner for the free-space part of a repaired segment: OMPL's RRTConnect in joint space.

:mod:`executive.motion.repair` first tries a straight joint-space join between the kept head and
the kept tail; where that sweeps the arm or the held block through something (a held block
lifted into the front edge of a turned shelf's board, a hand through an open lid), this module
searches a collision-free joint-space path with RRTConnect from OMPL (a maintained library, BSD,
installed as a wheel), with handloop's own collision check as the validity checker.

Why RRTConnect (docs/motion.md, "A sampling planner for the join"): it is bidirectional, so a
start and a goal that each sit in a narrow place (a block just out from under a shelf's board, a
hand above a crate) are both grown from; it needs no cost function, and a join needs none (the
path is shortened afterwards). On the study's placements where the straight join failed it
solved every query, in 1700-3700 validity checks (0.2-0.8 s on the loaded 2-core machine).

Determinism: a study must give the same rows for a seed whatever the parallelism, so every query
seeds OMPL's generator (:data:`SEED`) and stops after a number of validity checks
(:data:`CHECK_BUDGET`), not after a wall-clock time that depends on the machine's load.

What is returned is only a polyline of joint waypoints: the repair times it and checks the timed
trajectory against the planning clearance like any path, so nothing the sampler misses between
its own checks can reach the robot. The sampler checks with a wider clearance
(:data:`MARGIN` more) so the timed spline, which rounds the polyline's corners, keeps the planning
clearance.
"""

from __future__ import annotations

import itertools

import warnings

import numpy as np

from handloop.executive.motion.allowed import AllowedContacts
from handloop.executive.motion.collision import CollisionChecker, PlanningScene

SEED = 20261217  # OMPL's generator is reset to this before every query
CHECK_BUDGET = 10000  # validity checks per query before it gives up (about 1 s; solved queries took <= 3700)
SIMPLIFY_BUDGET = 2000  # and for shortening the path found
# OMPL also asks its stop condition while it waits for a valid goal (sleeping between asks, with
# no validity check in between), so a budget of checks alone would never end that wait; asks
# are counted too. A normal query asks about once per check, far below this.
ASK_BUDGET = 4 * CHECK_BUDGET
MARGIN = 0.004  # m: clearance the sampler keeps beyond the planning clearance
_warned: list[bool] = []  # the missing-ompl warning, once per process
RESOLUTION = 0.02  # rad: states checked along each sampled edge at most this far apart (largest joint)


class JointSampler:
    """RRTConnect between two joint configurations of one arm, against one planning scene."""

    def __init__(self, collision: CollisionChecker, lo: np.ndarray, hi: np.ndarray) -> None:
        self.collision = collision
        self.checker = CollisionChecker(collision.panda, clearance=collision.clearance + MARGIN)
        self.lo, self.hi = np.asarray(lo, float), np.asarray(hi, float)
        self.checks = 0  # validity checks of the last query

    def bounds(self, q_a: np.ndarray, q_b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The joint box a query samples in: the planning limits, widened to take in its two ends.

        An end is where the arm stands or where an already checked path ends; the arm tracks a plan
        that ends on a joint's planning limit to within a micro-radian or so either side (one
        box_to_box pickup ended 8e-7 rad beyond joint 7's), and OMPL refuses a start outside its
        box outright, which refused the repair of the rule after it. Only the ends widen it, and
        never beyond the arm's own hard limits.
        """
        q_min, q_max = np.asarray(self.collision.panda.q_min, float), np.asarray(self.collision.panda.q_max, float)
        ends = np.array([q_a, q_b], float)
        return np.maximum(np.minimum(self.lo, ends.min(axis=0)), q_min), np.minimum(np.maximum(self.hi, ends.max(axis=0)), q_max)

    def path(self, q_a: np.ndarray, q_b: np.ndarray, scene: PlanningScene, allowed: AllowedContacts) -> np.ndarray | None:
        """A collision-free polyline (K, 7) from ``q_a`` to ``q_b``, shortened; None if none was found."""
        try:
            from ompl import base as ob, geometric as og, util as ou
        except ImportError:  # a dependency (pyproject); an old environment plans without the sampled join
            if not _warned:
                _warned.append(True)
                warnings.warn("ompl is not installed (pip install -e . installs it): repairs try only the straight join")
            return None

        ou.setLogLevel(ou.LOG_NONE)
        ou.RNG.setSeed(SEED)
        world = self.checker.compile(scene, allowed)
        collision = self.collision
        space = ob.RealVectorStateSpace(7)
        bounds = ob.RealVectorBounds(7)
        lo, hi = self.bounds(q_a, q_b)
        for i in range(7):
            bounds.setLow(i, float(lo[i]))
            bounds.setHigh(i, float(hi[i]))
        space.setBounds(bounds)
        setup = og.SimpleSetup(space)
        self.checks = 0

        planner_world = collision.compile(scene, allowed)
        ends = (np.asarray(q_a, float), np.asarray(q_b, float))

        def valid(s) -> bool:
            self.checks += 1
            q = np.array([s[i] for i in range(7)])
            if any(np.array_equal(q, e) for e in ends):  # the kept path's own ends: its clearance, not the margin
                return not collision.check_config(q, planner_world)
            return not self.checker.check_config(q, world)

        setup.setStateValidityChecker(valid)
        si = setup.getSpaceInformation()
        si.setStateValidityCheckingResolution(RESOLUTION / space.getMaximumExtent())
        start, goal = si.allocState(), si.allocState()
        for i in range(7):
            start[i], goal[i] = float(q_a[i]), float(q_b[i])
        if not all(si.satisfiesBounds(s) and valid(s) for s in (start, goal)):
            return None  # no path can join an end in collision or out of the joints' range
        setup.setStartAndGoalStates(start, goal)
        setup.setPlanner(og.RRTConnect(si))
        asks = itertools.count()
        solved = setup.solve(ob.PlannerTerminationCondition(lambda: self.checks > CHECK_BUDGET or next(asks) > ASK_BUDGET))
        if not solved or not setup.haveExactSolutionPath():
            return None
        used = self.checks
        setup.simplifySolution(ob.PlannerTerminationCondition(lambda: self.checks > used + SIMPLIFY_BUDGET))
        p = setup.getSolutionPath()
        return np.array([[p.getState(k)[i] for i in range(7)] for k in range(p.getStateCount())])
