"""Reproduce a learned task in the sim: the task's tree, ticked against physics, then judged.

This is where the layers meet for ``handloop run`` and ``handloop demo``: the scene of a
configuration, the MuJoCo robot and clock, the world state refreshed from sim observations (or
from the camera), the skill library's segments, the motion planner, the tree from ``trees/``,
the tick loop with its transition log, and the physics judge.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np
from py_trees.common import Status

from handloop import trees
from handloop.executive import geometry as g
from handloop.executive.context import Context
from handloop.executive.log import TransitionLog
from handloop.executive.loop import TickLoop
from handloop.executive.nodes import default_registry
from handloop.executive.planning import WorldStepPlanner
from handloop.executive.scene import Scene
from handloop.executive.segment import SegmentProvider
from handloop.executive.trees import load_tree
from handloop.executive.world import WorldState
from handloop.sim.configurations import BLOCK, SINK, SOURCE
from handloop.sim.judge import judge
from handloop.sim.observe import observe
from handloop.sim.robot import SimClock, SimRobot

RATE_HZ = 100.0
VIDEO_FPS = 25.0


@dataclass
class RunReport:
    """The outcome of one reproduction, in the shape ``handloop run --json`` prints."""

    task: str
    config: int | None
    success: bool
    source_pose: list[float]
    sink_pose: list[float]
    steps: list[dict]
    collisions: list[dict]
    plan_ms: float
    duration_s: float
    block_pose: list[float]
    reasons: list[str] = field(default_factory=list)
    tree_status: str = ""
    ticks: int = 0
    overruns: int = 0
    wall_s: float = 0.0
    joint_travel_rad: float = 0.0  # summed joint motion of the arm over the run (0: nothing moved)
    log: str | None = None

    def as_dict(self) -> dict:
        return dict(self.__dict__)


def _planar_deg(T: np.ndarray) -> list[float]:
    x, y, yaw = g.planar_of(T)
    return [round(x, 4), round(y, 4), round(float(np.degrees(yaw)), 2)]


class _Watch:
    """Redraws the live tree with statuses in the terminal, a few times per wall second."""

    def __init__(self, built, every_s: float = 0.2) -> None:
        from handloop.executive.trees.render import unicode_tree

        self.render = lambda: unicode_tree(built, show_status=True)
        self.every = every_s
        self.last = 0.0

    def __call__(self, tick: int) -> None:
        now = time.perf_counter()
        if now - self.last >= self.every:
            self.last = now
            sys.stderr.write("\x1b[H\x1b[J" + self.render())  # stdout stays clean for --json
            sys.stderr.flush()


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
) -> RunReport:
    """Tick ``task``'s tree against a fresh sim of ``scene`` until it ends; judge the result."""
    wall0 = time.perf_counter()
    sim = SimRobot.from_scene(scene)
    clock = SimClock(sim)
    world = WorldState(scene, sim.joint_positions())
    use_truth = perception == "truth"

    def observation():
        obs = observe(sim).to_world()
        if not use_truth:
            obs.containers = {}  # container poses come only from the Observe node's camera estimates
        return obs

    ctx = Context(world, sim, clock, observation, planner or WorldStepPlanner(), segments)
    if not use_truth:
        for cid in world.containers:  # nothing is known about the containers until Observe locates them
            world.set_located(cid, False)
        from handloop.executive.perception.locate import PerceptionSource
        from handloop.sim.render import render

        ctx.services["perception"] = PerceptionSource.for_scene(scene, lambda: render(sim))
    ctx.refresh()
    built = load_tree(trees.path(task), default_registry(), ctx,
                      inputs={"source": SOURCE, "sink": SINK, "object": BLOCK, "skill": skill})
    log = TransitionLog(log_path)  # callers check that the path is writable
    travel = [0.0, sim.joint_positions()]

    def measure_travel(_: int) -> None:
        q = sim.joint_positions()
        travel[0] += float(np.sum(np.abs(q - travel[1])))
        travel[1] = q

    hooks: list[Callable[[int], None]] = [measure_travel] + [h for h in (on_tick,) if h]
    watcher = _Watch(built) if watch else None
    if watcher is not None:
        hooks.append(watcher)
    writer = None
    if video:
        from handloop.sim.render import VideoWriter

        writer = VideoWriter(video, fps=VIDEO_FPS)
        every = max(1, int(round(RATE_HZ / VIDEO_FPS)))
        hooks.append(lambda k: writer.add_sim(sim) if k % every == 0 else None)
    try:
        result = TickLoop(built.root, ctx, RATE_HZ, log=log,
                          on_tick=lambda k: [h(k) for h in hooks]).run(timeout_s=timeout_s)
        # Let the block come to rest before the judge looks.
        clock.sleep_until(clock.now() + 0.3)
        if watcher is not None:
            watcher.last = 0.0
            watcher(result.ticks)
    finally:
        log.close()
        if writer is not None:
            writer.close()
        built.release()
    intervals = [(r.t_start, r.t_end, r.name) for r in ctx.records]
    verdict = judge(sim, task, scene, step_of_time=intervals)
    reasons = list(verdict.reasons)
    if result.status != Status.SUCCESS:
        failed = [r for r in ctx.records if r.status in ("FAILURE", "HALTED")]
        why = (f"timed out after {timeout_s:.0f} s" if result.timed_out
               else failed[-1].reason if failed else result.status.name)
        reasons.insert(0, f"tree ended {result.status.name}: {why}")
    obs = observe(sim)
    return RunReport(
        task=task, config=config, success=verdict.success and result.status == Status.SUCCESS,
        source_pose=_planar_deg(scene.container(SOURCE).T_world), sink_pose=_planar_deg(scene.container(SINK).T_world),
        steps=[r.as_dict() for r in ctx.records],
        collisions=[{"bodies": [c.a, c.b], "step": c.step, "t": round(c.t_start, 3), "force_n": round(c.force, 1)}
                    for c in verdict.collisions],
        plan_ms=round(sum(r.plan_ms for r in ctx.records), 2),
        duration_s=round(result.duration_s, 3),
        block_pose=[round(float(v), 4) for v in obs.blocks[BLOCK][:3, 3]] + [round(float(np.degrees(g.planar_of(obs.blocks[BLOCK])[2])), 1)],
        reasons=reasons, tree_status=result.status.name, ticks=result.ticks, overruns=result.overruns,
        wall_s=round(time.perf_counter() - wall0, 2), joint_travel_rad=round(travel[0], 4), log=str(log_path) if log_path else None,
    )
