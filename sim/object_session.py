"""An object loop in the sim: empty the source crate with one taught transfer, judged by physics.

The sim's half around :func:`handloop.executive.task.run_task` for ``trees/empty_crate.xml``: the
scene with its blocks built in MuJoCo, the sim robot and clock, every block located from physics
at every tick (``perception="truth"``) or, with ``perception="camera"``, the containers and the
blocks located from rendered camera images at the start of every cycle (the tree's Observe; the
blocks' poses measured against physics each time, :class:`ObjectErrors`), the object loop
(:class:`executive.object_loop.ObjectLoop`) as the run's service,
and afterwards the judge, block by block: a moved block must be at rest inside the sink, on its
floor (never on another block), and out of the gripper, and no contact of the run may have been
one no step allows.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from handloop import trees
from handloop.executive import geometry as g
from handloop.executive.object_frames import OBJECTS, TaughtObject
from handloop.executive.object_loop import ObjectLoop, OpenBeforeApproach
from handloop.executive.planning import WorldStepPlanner
from handloop.executive.scene import Scene
from handloop.executive.segment import SegmentProvider
from handloop.executive.task import RATE_HZ, TaskReport, run_task
from handloop.sim.configurations import SINK, SOURCE
from handloop.sim.judge import BLOCK_REST_ROLES, Collision, collisions, judge
from handloop.sim.observe import observe
from handloop.sim.robot import SimClock, SimRobot

SETTLE_S = 0.3  # let the blocks come to rest before the judge looks
ON_FLOOR = 0.004  # m: a block's underside this close to the sink floor lies on it, not on another block


@dataclass
class LoopReport(TaskReport):
    """The executive's report of an object loop in the sim, with each object's fate and the judge's."""

    config: int | None = None
    objects: list[dict] = field(default_factory=list)  # per object: the loop's result and the judge's verdict
    moved: int = 0  # objects the judge found at rest on the sink's floor
    ended: str | None = None  # why the loop ended
    collisions: list[dict] = field(default_factory=list)
    camera: dict | None = None  # with the camera: its object pose errors against physics (ObjectErrors.summary)


class ObjectErrors:
    """An object locator that also measures: after every ``locate`` each located block's error
    against the sim's true pose (position mm, yaw deg), for the run's report."""

    def __init__(self, locator, sim) -> None:
        self.locator = locator
        self.sim = sim
        self.position_mm: list[float] = []
        self.yaw_deg: list[float] = []
        self.observations = 0

    def locate(self, containers):
        estimates = self.locator.locate(containers)
        truth = observe(self.sim).blocks
        self.observations += 1
        for e in estimates:
            if e.located:
                x, y, yaw = g.planar_of(truth[e.id])
                self.position_mm.append(1000.0 * float(np.hypot(e.pose[0] - x, e.pose[1] - y)))
                self.yaw_deg.append(float(np.degrees(abs(np.arctan2(np.sin(e.pose[2] - yaw), np.cos(e.pose[2] - yaw))))))
        return estimates

    def summary(self) -> dict:
        """Observations made and the located blocks' errors: median and max, position (mm) and yaw (deg)."""
        def stats(v: list[float]) -> list[float] | None:
            return [round(float(np.median(v)), 3), round(float(np.max(v)), 3)] if v else None

        return {"observations": self.observations, "estimates": len(self.position_mm),
                "position_mm": stats(self.position_mm), "yaw_deg": stats(self.yaw_deg)}


def camera_services(scene: Scene, sim, seed: int = 0) -> tuple[dict, ObjectErrors]:
    """The Observe node's services for a run with the camera: the containers from the scene
    camera's 640 x 480 frames, the blocks from frames of the same camera at
    :data:`~executive.perception.objects.OBJECT_SCALE` times the resolution."""
    from handloop.executive.perception.camera import CameraModel
    from handloop.executive.perception.objects import OBJECT_SCALE, ObjectLocator, object_camera
    from handloop.sim.camera import perception_source
    from handloop.sim.render import render

    camera = object_camera(CameraModel.from_spec(scene.camera), OBJECT_SCALE)
    locator = ObjectLocator(camera, scene, lambda: render(sim, width=camera.width, height=camera.height))
    errors = ObjectErrors(locator, sim)
    return {"perception": perception_source(scene, sim, seed=seed), "object_perception": errors}, errors


def resting(c: Collision, scene: Scene) -> bool:
    """Whether a contact is a block standing on (or leaning at) the floor or a wall of the source or
    the sink: the single-transfer judge allows it only in the steps around its one block, but in a
    loop the other blocks stand there throughout."""
    blocks = {b.id for b in scene.blocks}
    if c.a not in blocks:
        return False
    rest = {p.name for cid in (SOURCE, SINK) for p in scene.container(cid).parts() if p.role in BLOCK_REST_ROLES}
    return c.b in rest


def judge_block(sim, scene: Scene, block: str, intervals: list) -> list[str]:
    """Why ``block`` is not properly placed in the sink (empty: it is), collisions left out."""
    v = judge(sim, "empty_crate", scene, contacts_log=[], step_of_time=intervals, block=block)
    reasons = list(v.reasons)
    sink = scene.container(SINK)
    T_sink = observe(sim).containers[SINK]
    R = v.block_pose[:3, :3]
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * np.asarray(scene.block(block).size) / 2
    lowest = float((corners @ R.T + v.block_pose[:3, 3])[:, 2].min())
    floor = float((T_sink @ np.array([0.0, 0.0, sink.floor_z, 1.0]))[2])
    if not reasons and lowest - floor > ON_FLOOR:
        reasons.append(f"{block} does not lie on the floor of {SINK} (underside {(lowest - floor) * 1000:.0f} mm above it: on another block?)")
    return reasons


def empty_source(
    scene: Scene,
    segments: SegmentProvider,
    skill: str,
    taught: TaughtObject,
    *,
    config: int | None = None,
    log_path: str | Path | None = None,
    timeout_s: float = 600.0,
    planner: WorldStepPlanner | None = None,
    perception: str = "truth",
) -> LoopReport:
    """Run ``trees/empty_crate.xml`` against a fresh sim of ``scene`` until the loop ends; judge every block.

    ``perception`` is ``truth`` (containers and blocks from physics every tick) or ``camera``
    (both only from rendered images, at every cycle's Observe; the gripper's finger contacts are
    still sensed).
    """
    if perception not in ("truth", "camera"):
        raise ValueError(f"perception {perception!r}: the object loop runs with 'truth' or 'camera'")
    wall0 = time.perf_counter()
    sim = SimRobot.from_scene(scene)
    clock = SimClock(sim)
    loop = ObjectLoop(taught)
    use_truth = perception == "truth"
    services: dict = {OBJECTS: loop}
    errors = None
    if not use_truth:
        cameras, errors = camera_services(scene, sim, seed=config or 0)
        services |= cameras

    def sensors():
        obs = observe(sim).to_world()
        if not use_truth:
            obs.containers, obs.blocks = {}, {}  # poses come only from the Observe node's camera estimates
        return obs

    ran = run_task(trees.path("empty_crate"), sim, clock, sensors, OpenBeforeApproach(segments, loop),
                   planner or WorldStepPlanner(), scene=scene, inputs={"source": SOURCE, "sink": SINK, "skill": skill},
                   services=services, containers_known=use_truth, rate_hz=RATE_HZ, timeout_s=timeout_s, log_path=log_path)
    clock.sleep_until(clock.now() + SETTLE_S)
    intervals = [(r.t_start, r.t_end, r.name) for r in ran.records]
    found = [c for c in collisions(sim.contact_log.events, scene, intervals, SOURCE, SINK) if not resting(c, scene)]
    objects, moved = [], 0
    for b in scene.blocks:
        result = loop.result(b.id).as_dict()
        why = judge_block(sim, scene, b.id, intervals)
        result["judged"] = "in sink" if not why else "; ".join(why)
        moved += not why
        objects.append(result)
    fields = {f.name: getattr(ran, f.name) for f in dataclasses.fields(TaskReport)}
    reasons = list(ran.reasons) + [f"collision {c.a} - {c.b} during {c.step or 'no step'} at t={c.t_start:.3f} s ({c.force:.1f} N)"
                                   for c in found]
    fields |= {"task": "empty_crate", "success": ran.success and moved == len(scene.blocks) and not found,
               "reasons": reasons, "wall_s": round(time.perf_counter() - wall0, 2)}
    return LoopReport(**fields, config=config, objects=objects, moved=moved, ended=loop.ended,
                      camera=errors.summary() if errors is not None else None,
                      collisions=[{"bodies": [c.a, c.b], "step": c.step, "t": round(c.t_start, 3), "force_n": round(c.force, 1)}
                                  for c in found])
