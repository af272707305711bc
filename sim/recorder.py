"""The demonstration recorder: samples what the sim robot actually did while the teacher guided it.

A teleoperated demonstration records the robot, not the teacher's hand: the TCP pose as the
sim's forward kinematics gives it for the measured joints, the joints themselves, the measured
finger opening and the commanded one, every :data:`RATE_HZ` (250 Hz, above the format's 100 Hz
minimum; a teacher's style may ask for 100 Hz-1 kHz, with uneven sampling intervals as a real
driver's time stamps have). The teacher's buttons are recorded as they are pressed: segment
marks (a rule starts now; a teacher who does not press them still lets the recorder keep the
rules' time spans for the success check) and gripper events (grasp, release). Where the object
stood when the grasp closed on it, and where it came to rest at the end, are read from physics
(the sim's ground truth, as a cell's perception would see them). At the end the task description and the source and
sink poses are taken from the scene the demonstration happened in, and everything goes into
a :class:`skills.demonstration.Demonstration` (format: ``docs/demonstration.md``).

The recorder also keeps the steps' time intervals (from mark to mark), which the teacher uses
to let :func:`sim.judge.judge` check that the demonstration really succeeded.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from handloop.executive.scene import Scene
from handloop.sim.configurations import BLOCK, SINK, SOURCE
from handloop.sim.observe import observe
from handloop.sim.robot import SimRobot
from handloop.skills.demonstration import Demonstration, DemonstrationRecorder, EventKind, ObjectPoses, TaskDescription

RATE_HZ = 250.0


class Recorder:
    """Samples ``sim`` at ``rate_hz`` of sim time; call :meth:`on_step` after every physics step.

    With ``jitter`` > 0 every sampling interval is the period times a factor drawn from
    1 +- ``jitter`` (seeded by ``seed``), never shorter than one physics step. With ``marks``
    false the segment marks are kept for :meth:`intervals` but not written into the demonstration.
    """

    def __init__(self, sim: SimRobot, rate_hz: float = RATE_HZ, jitter: float = 0.0, seed: int = 0,
                 marks: bool = True) -> None:
        if not 100.0 <= rate_hz <= 1000.0 or not 0.0 <= jitter < 1.0:
            raise ValueError(f"Recorder: rate_hz must be 100-1000 Hz and jitter in [0, 1), got {rate_hz}, {jitter}")
        self.sim = sim
        self.period = 1.0 / rate_hz
        self.jitter = jitter
        self.write_marks = marks
        self._rng = np.random.default_rng([seed, 0x2EC0])
        self.gripper_command = sim.gripper_width()  # the opening the gripper was last told to reach
        self._rec = DemonstrationRecorder()
        self._next = sim.time
        self._marks: list[tuple[float, str]] = []
        self._last = -np.inf
        self._grasped: dict[str, np.ndarray] = {}  # block id -> T_world_block when a grasp first closed on it
        self.sample()

    # --- what the robot does ---------------------------------------------------------------
    def sample(self) -> None:
        """Take one sample of the robot now (once per instant)."""
        sim = self.sim
        if sim.time <= self._last:
            return  # already sampled at this instant
        self._last = sim.time
        self._rec.sample(sim.time, sim.tcp_pose(), sim.joint_positions(), sim.gripper_width(), self.gripper_command)

    def on_step(self, t: float) -> None:
        """Sample if a sampling instant has come (``t`` is the sim time after the step)."""
        # Half a physics step of slack: sim time is a float sum of 1 ms steps.
        if t + 0.5 * self.sim.model.opt.timestep >= self._next + self.period:
            self._next += self.period
            if self.jitter > 0:
                # Uneven intervals: the next instant is drawn around its nominal place.
                self._next += self.period * float(self._rng.uniform(-self.jitter, self.jitter))
            self.sample()

    # --- the teacher's buttons -------------------------------------------------------------
    def mark(self, step: str) -> None:
        """The segment-mark button: rule ``step`` starts now."""
        if self.write_marks:
            self._rec.mark(self.sim.time, step)
        self._marks.append((self.sim.time, step))

    def event(self, t: float, kind: EventKind, width: float, force: float = 0.0) -> None:
        """A gripper event that the teacher's button started at sim time ``t``."""
        self._rec.event(t, kind, width, force)

    def grasping(self, what: str) -> None:
        """The teacher's grasp is about to close on ``what``: a block stands now where it was grasped
        (the first grasp of it counts; a lid's handle is no block)."""
        blocks = observe(self.sim).blocks
        if what in blocks:
            self._grasped.setdefault(what, blocks[what])

    @property
    def marks(self) -> list[tuple[float, str]]:
        return list(self._marks)

    def intervals(self, t_end: float | None = None) -> list[tuple[float, float, str]]:
        """``(t_start, t_end, step)`` of every marked rule: each lasts until the next mark."""
        end = self.sim.time if t_end is None else t_end
        starts = self._marks
        return [(t, starts[i + 1][0] if i + 1 < len(starts) else end, step) for i, (t, step) in enumerate(starts)]

    # --- the result ------------------------------------------------------------------------
    def finish(self, task_kind: str, scene: Scene, metadata: dict[str, Any] | None = None,
               source: str = SOURCE, sink: str = SINK, block: str = BLOCK) -> Demonstration:
        """The demonstration recorded so far, described by the scene it happened in."""
        self.sample()
        src, snk, obj = scene.container(source), scene.container(sink), scene.block(block)
        task = TaskDescription(
            kind=task_kind, object_id=obj.id, object_size=tuple(float(v) for v in obj.size),
            source_id=src.id, source_kind=src.kind, sink_id=snk.id, sink_kind=snk.kind,
        )
        grasp = self._grasped.get(block)
        poses = None if grasp is None else ObjectPoses(grasp, observe(self.sim).blocks[block], "sim truth")
        return self._rec.finish(task, np.array(src.T_world), np.array(snk.T_world), metadata, poses)
