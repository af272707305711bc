"""The tick loop: refresh the world, tick the tree, wait for the next period, repeat.

The loop runs at a fixed rate on the robot's clock (:class:`executive.robot.Clock`): in the sim,
waiting advances the physics, so a run is reproducible and as fast as the machine allows; on a
real robot it is wall time. It stops when the root returns SUCCESS or FAILURE, on a timeout, or
on cancel; a cancel halts the running nodes (which stop the robot) and keeps observing until the
arm is at rest, so the world state left behind is consistent with the robot. An error while
stopping (the robot's ``stop()`` raising) is recorded in the result, the step record and the
log, and the loop still ends.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable

import numpy as np
import py_trees
from py_trees.common import Status

from handloop.executive.context import Context
from handloop.executive.log import TransitionLog
from handloop.executive.robot import Action

REST_SPEED = 0.01  # rad/s: below this on every joint the arm counts as at rest


@dataclass
class LoopResult:
    """How a run of the loop ended."""

    status: Status
    ticks: int
    overruns: int  # ticks whose work took longer than one period of wall time
    duration_s: float  # on the robot's clock
    max_tick_ms: float
    cancelled: bool = False
    timed_out: bool = False
    stop_error: str = ""  # what went wrong while the loop stopped the robot, if anything


class TickLoop:
    """Ticks ``root`` at ``rate_hz`` against the robot and world in ``context``."""

    def __init__(
        self,
        root: py_trees.behaviour.Behaviour,
        context: Context,
        rate_hz: float = 100.0,
        log: TransitionLog | None = None,
        on_tick: Callable[[int], None] | None = None,
    ) -> None:
        if rate_hz <= 0:
            raise ValueError("rate_hz must be positive")
        self.root = root
        self.ctx = context
        self.period = 1.0 / rate_hz
        self.log = log
        self.on_tick = on_tick
        self._cancel = False

    def cancel(self) -> None:
        """Ask the loop to halt the tree at the next tick (safe from another thread)."""
        self._cancel = True

    def run(self, timeout_s: float | None = None, cancel: Callable[[], bool] | None = None) -> LoopResult:
        clock = self.ctx.clock
        t0 = clock.now()
        ticks = overruns = 0
        max_tick = 0.0
        status = Status.INVALID
        first_stop_error = len(self.ctx.stop_errors)  # the steps' own, from failing or halting
        while True:
            if self._cancel or (cancel is not None and cancel()):
                stop_error = self._halt("cancelled", first_stop_error)
                return LoopResult(status, ticks, overruns, clock.now() - t0, max_tick * 1e3, cancelled=True,
                                  stop_error=stop_error)
            if timeout_s is not None and clock.now() - t0 >= timeout_s:
                stop_error = self._halt("timed out", first_stop_error)
                return LoopResult(status, ticks, overruns, clock.now() - t0, max_tick * 1e3, timed_out=True,
                                  stop_error=stop_error)
            deadline = t0 + (ticks + 1) * self.period
            w0 = time.perf_counter()
            try:
                self.ctx.refresh()
                self.root.tick_once()
                status = self.root.status
                blending = self.ctx.blending
                if blending is not None and blending.unclaimed() is not None:
                    # A blended motion no step carried on (a pause, another node ticked next): stop it.
                    self.ctx.stop_robot()
                if self.log is not None:
                    self.log.record(self.root, clock.now(), self.ctx.world)
                work = time.perf_counter() - w0
                max_tick = max(max_tick, work)
                overruns += work > self.period
                ticks += 1
                if self.on_tick is not None:
                    self.on_tick(ticks)
                if status in (Status.SUCCESS, Status.FAILURE):
                    return LoopResult(status, ticks, overruns, clock.now() - t0, max_tick * 1e3,
                                      stop_error="; ".join(self.ctx.stop_errors[first_stop_error:]))
                clock.sleep_until(deadline)
            except BaseException:
                # Whatever broke (a bug, Ctrl-C during a tick or while waiting for the next one),
                # the robot must not keep moving on its own.
                self._halt("aborted by an error", first_stop_error)
                raise

    def _halt(self, note: str, first_stop_error: int = 0, settle_s: float = 2.0) -> str:
        """Halt every running node (each stops the robot) and wait until the arm is at rest.

        Never raises: what went wrong while stopping, since ``ctx.stop_errors[first_stop_error]``,
        is returned (and logged), so the caller still ends with a consistent record.
        """
        errors: list[str] = []
        robot, clock = self.ctx.robot, self.ctx.clock
        try:
            self.root.stop(Status.INVALID)
        except Exception as e:
            errors.append(f"halting the tree failed: {type(e).__name__}: {e}")
        try:
            if robot.status().arm is Action.RUNNING:  # e.g. an error struck between steps
                self.ctx.stop_robot()
            t_end = clock.now() + settle_s
            # A stopped command may read failed while the arm still brakes (the sim's and the
            # bridge's do): wait for the joints too.
            while (robot.status().arm is Action.RUNNING or float(np.max(np.abs(robot.joint_velocities()))) > REST_SPEED) \
                    and clock.now() < t_end:
                clock.sleep_until(clock.now() + self.period)
        except Exception as e:
            errors.append(f"waiting for the robot to stop failed: {type(e).__name__}: {e}")
        try:
            self.ctx.refresh()
        except Exception as e:
            errors.append(f"observing after the stop failed: {type(e).__name__}: {e}")
        errors = self.ctx.stop_errors[first_stop_error:] + errors
        stop_error = "; ".join(dict.fromkeys(errors))
        if self.log is not None:
            self.log.record(self.root, clock.now(), self.ctx.world, note=f"{note}; {stop_error}" if stop_error else note)
        return stop_error
