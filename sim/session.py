"""Reproduce a learned task in the sim: the sim's half of a task run, around the executive's.

:func:`handloop.executive.task.run_task` ticks the task's tree; this module supplies what is the
sim's: the scene of a configuration built in MuJoCo, the sim robot and its clock, observations
read from physics (or container poses from the rendered camera), the video, and afterwards the
physics judge, whose verdict joins the executive's report.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from handloop import trees
from handloop.executive import causes
from handloop.executive import geometry as g
from handloop.executive.planning import WorldStepPlanner
from handloop.executive.scene import Scene
from handloop.executive.segment import SegmentProvider
from handloop.executive.task import RATE_HZ, TaskReport, run_task
from handloop.sim.configurations import BLOCK, SINK, SOURCE
from handloop.sim.judge import judge
from handloop.sim.observe import observe
from handloop.sim.robot import SimClock, SimRobot

VIDEO_FPS = 25.0
SETTLE_S = 0.3  # let the block come to rest before the judge looks


@dataclass
class RunReport(TaskReport):
    """The executive's report of a run in the sim, with where things stood and the judge's verdict."""

    config: int | None = None
    source_pose: list[float] = field(default_factory=list)  # x, y, yaw (deg) where the sim placed them
    sink_pose: list[float] = field(default_factory=list)
    collisions: list[dict] = field(default_factory=list)
    block_pose: list[float] = field(default_factory=list)  # x, y, z, yaw (deg) after the run
    cpu_s: float = 0.0  # this process's CPU time for the run (wall_s also counts waiting for a core)


def _planar_deg(T: np.ndarray) -> list[float]:
    x, y, yaw = g.planar_of(T)
    return [round(x, 4), round(y, 4), round(float(np.degrees(yaw)), 2)]


def _cause(executive: str, judged: str) -> str:
    """The run's cause: the executive's where it knows one (it failed first), else the judge's (a
    robot that stopped for an unexplained reason often stopped because physics saw a collision)."""
    if executive and executive != causes.OTHER:
        return executive
    return judged or executive


def reproduce(
    task: str,
    scene: Scene,
    segments: SegmentProvider,
    skill: str,
    *,
    config: int | None = None,
    perception: str = "truth",
    log_path: str | Path | None = None,
    watch: bool = False,
    video: str | Path | None = None,
    timeout_s: float = 120.0,
    planner: WorldStepPlanner | None = None,
    on_tick: Callable[[int], None] | None = None,
    plan: str | None = None,
) -> RunReport:
    """Run ``task``'s tree against a fresh sim of ``scene`` until it ends; judge the result."""
    wall0, cpu0 = time.perf_counter(), time.process_time()
    sim = SimRobot.from_scene(scene)
    clock = SimClock(sim)
    use_truth = perception == "truth"

    def sensors():
        obs = observe(sim).to_world()
        if not use_truth:
            obs.containers = {}  # container poses come only from the Observe node's camera estimates
        return obs

    services = {}
    if not use_truth:
        from handloop.sim.camera import camera_condition, perception_source

        services["perception"] = perception_source(scene, sim, camera_condition(perception), seed=config or 0)
    hooks = [h for h in (on_tick,) if h]
    writer = None
    if video:
        from handloop.sim.render import VideoWriter

        writer = VideoWriter(video, fps=VIDEO_FPS)
        every = max(1, int(round(RATE_HZ / VIDEO_FPS)))
        hooks.append(lambda k: writer.add_sim(sim) if k % every == 0 else None)
    steps: list[tuple[float, float, str]] = []  # the video labels its frames with them
    try:
        ran = run_task(trees.path(task), sim, clock, sensors, segments, planner or WorldStepPlanner(),
                       scene=scene, inputs={"source": SOURCE, "sink": SINK, "object": BLOCK, "skill": skill},
                       services=services, containers_known=use_truth, rate_hz=RATE_HZ, timeout_s=timeout_s,
                       log_path=log_path, watch=watch, on_tick=(lambda k: [h(k) for h in hooks]) if hooks else None,
                       plan=plan)
        steps = [(r.t_start, r.t_end, r.name) for r in ran.records]
        clock.sleep_until(clock.now() + SETTLE_S)
    finally:
        if writer is not None:
            writer.close(steps)
    intervals = [(r.t_start, r.t_end, r.name) for r in ran.records]
    verdict = judge(sim, task, scene, step_of_time=intervals)
    block = observe(sim).blocks[BLOCK]
    fields = {f.name: getattr(ran, f.name) for f in dataclasses.fields(TaskReport)} | {
        "task": task, "success": verdict.success and ran.success, "reasons": ran.reasons + list(verdict.reasons),
        "cause": _cause(ran.cause, verdict.cause),
        "wall_s": round(time.perf_counter() - wall0, 2),
    }
    return RunReport(
        **fields, config=config,
        source_pose=_planar_deg(scene.container(SOURCE).T_world), sink_pose=_planar_deg(scene.container(SINK).T_world),
        collisions=[{"bodies": [c.a, c.b], "step": c.step, "t": round(c.t_start, 3), "force_n": round(c.force, 1)}
                    for c in verdict.collisions],
        block_pose=[round(float(v), 4) for v in block[:3, 3]] + [round(float(np.degrees(g.planar_of(block)[2])), 1)],
        cpu_s=round(time.process_time() - cpu0, 3),
    )
