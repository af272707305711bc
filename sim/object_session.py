"""An object loop in the sim: empty the source with one taught transfer, judged by physics.

The sim's half around :func:`handloop.executive.task.run_task` for a loop tree
(``trees/empty_crate.xml``, ``empty_box.xml``, ``empty_shelf.xml``): the scene with its blocks
built in MuJoCo, the sim robot and clock, every block located from physics at every tick
(``perception="truth"``) or, with ``perception="camera"``, the containers and the blocks located
from rendered camera images at the start of every cycle and after every recovery (the tree's
Observe: blocks in the containers and on the table; their poses measured against physics each
time, :class:`ObjectErrors`), the object loop
(:class:`executive.object_loop.ObjectLoop`) as the run's service, and afterwards the judge, block
by block: a moved block must be at rest inside the sink, on its floor (never on another block,
unless the loop stacked it there when asked: then upright and square on that block), and out of
the gripper; a box's lids must be closed again, and no contact of the run may have been one no
step allows.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from handloop import trees
from handloop.executive import geometry as g
from handloop.executive.loop_run import LoopRun
from handloop.executive.object_frames import TaughtObject
from handloop.executive.planning import WorldStepPlanner
from handloop.executive.robot import Robot
from handloop.executive.scene import Scene
from handloop.executive.segment import SegmentProvider
from handloop.executive.task import RATE_HZ, TaskReport, run_task
from handloop.sim.configurations import LOOP_TASKS, SINK, SOURCE
from handloop.sim.judge import BLOCK_REST_ROLES, REST_SPEED, REST_SPIN, VOLUME_MARGIN, Collision, collisions, judge
from handloop.sim.observe import observe
from handloop.sim.robot import SimClock, SimRobot

SETTLE_S = 0.3  # let the blocks come to rest before the judge looks
ON_FLOOR = 0.004  # m: a block's underside this close to the sink floor lies on it, not on another block
UPRIGHT = np.radians(10.0)  # a stacked block tilted more than this has fallen off (or leans)
SQUARE_ON = 0.01  # m: a stacked block's centre this close (horizontally) to its base's stands on it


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


def resting(c: Collision, scene: Scene, stacked: frozenset[frozenset[str]] = frozenset()) -> bool:
    """Whether a contact is a block standing on (or leaning at) the floor or a wall of the source or
    the sink, or a block standing on the one the loop stacked it on (``stacked``: the pairs): the
    single-transfer judge allows it only in the steps around its one block, but in a loop the
    other blocks stand there throughout."""
    if frozenset((c.a, c.b)) in stacked:
        return True
    blocks = {b.id for b in scene.blocks}
    if c.a not in blocks:
        return False
    rest = {p.name for cid in (SOURCE, SINK) for p in scene.container(cid).parts() if p.role in BLOCK_REST_ROLES}
    return c.b in rest


def _underside(T: np.ndarray, size) -> float:
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * np.asarray(size) / 2
    return float((corners @ T[:3, :3].T + T[:3, 3])[:, 2].min())


def judge_block(sim, scene: Scene, block: str, intervals: list, task: str = "crate_to_crate") -> list[str]:
    """Why ``block`` is not properly placed in the sink (empty: it is), collisions left out."""
    v = judge(sim, task, scene, contacts_log=[], step_of_time=intervals, block=block)
    reasons = list(v.reasons)
    sink = scene.container(SINK)
    T_sink = observe(sim).containers[SINK]
    lowest = _underside(v.block_pose, scene.block(block).size)
    floor = float((T_sink @ np.array([0.0, 0.0, sink.floor_z, 1.0]))[2])
    if not reasons and lowest - floor > ON_FLOOR:
        reasons.append(f"{block} does not lie on the floor of {SINK} (underside {(lowest - floor) * 1000:.0f} mm above it: on another block?)")
    return reasons


def judge_stacked(sim, scene: Scene, block: str, base: str) -> list[str]:
    """Why ``block``, stacked on ``base``, does not stand on it in the sink (empty: it does).

    At rest, out of the gripper, upright, its centre over the base's and its underside on the
    base's top, and within the sink's footprint (a stack may rise above the walls).
    """
    obs = observe(sim)
    T, U = obs.blocks[block], obs.blocks[base]
    size = scene.block(block).size
    reasons = []
    lin, ang = obs.block_speeds[block]
    if lin > REST_SPEED or ang > REST_SPIN:
        reasons.append(f"{block} is not at rest ({lin * 1000:.1f} mm/s, {ang:.2f} rad/s)")
    if obs.finger_contacts.get(block):
        reasons.append(f"gripper not empty: {', '.join(obs.finger_contacts[block])} still touch {block}")
    tilt = float(np.arccos(np.clip(abs(T[2, 2]), -1.0, 1.0)))
    if tilt > UPRIGHT:
        reasons.append(f"{block} has fallen: tilted {np.degrees(tilt):.0f} deg")
    off = float(np.hypot(*(T[:2, 3] - U[:2, 3])))
    gap = _underside(T, size) - (U[2, 3] + scene.block(base).size[2] / 2)
    if off > SQUARE_ON or abs(gap) > ON_FLOOR:
        reasons.append(f"{block} does not stand on {base} (centre {off * 1000:.0f} mm beside it, underside {gap * 1000:.0f} mm from its top)")
    T_sink_block = np.linalg.inv(obs.containers[SINK]) @ T
    sink = scene.container(SINK)
    if np.any(np.abs(T_sink_block[:2, 3]) + max(size[:2]) / 2 > np.asarray(sink.inner[:2]) / 2 + VOLUME_MARGIN):
        reasons.append(f"{block} is not over the floor of {SINK}")
    return reasons


def judge_blocks(sim, scene: Scene, task: str, intervals: list, on: dict[str, str] | None = None,
                 moved: frozenset[str] = frozenset()) -> tuple[dict[str, list[str]], list[Collision]]:
    """The judge of a loop task ``task`` after its run: per block why it is not properly placed
    in the sink (empty: it is), and the contacts of the run no step allows. ``on``: the block the
    loop set each block on (stacking; none without), judged standing on it if it was ``moved``."""
    on = on or {}
    stacked = frozenset(frozenset((b, base)) for b, base in on.items())
    found = [c for c in collisions(sim.contact_log.events, scene, intervals, SOURCE, SINK) if not resting(c, scene, stacked)]
    judged = {b.id: judge_stacked(sim, scene, b.id, on[b.id]) if b.id in on and b.id in moved
              else judge_block(sim, scene, b.id, intervals, LOOP_TASKS[task]) for b in scene.blocks}
    return judged, found


def empty_source(
    scene: Scene,
    segments: SegmentProvider,
    skill: str,
    taught: TaughtObject,
    *,
    task: str = "empty_crate",
    stack: str = "never",
    config: int | None = None,
    log_path: str | Path | None = None,
    timeout_s: float = 900.0,
    planner: WorldStepPlanner | None = None,
    perception: str = "truth",
    robot: Callable[[SimRobot], Robot] | None = None,
) -> LoopReport:
    """Run the loop tree of ``task`` (``trees/<task>.xml``) against a fresh sim of ``scene`` until
    the loop ends, stacking as ``stack`` says (the tree's ``stack`` key); judge every block.

    ``perception`` is ``truth`` (containers and blocks from physics every tick) or ``camera``
    (both only from rendered images, at every cycle's Observe; the gripper's finger contacts are
    still sensed). ``robot``: what the executive commands, wrapping the sim's robot (a test's
    fault of the real world, e.g. a block slipping out of the hand; default: the sim's robot).
    """
    if perception not in ("truth", "camera"):
        raise ValueError(f"perception {perception!r}: the object loop runs with 'truth' or 'camera'")
    wall0 = time.perf_counter()
    sim = SimRobot.from_scene(scene)
    clock = SimClock(sim)
    run = LoopRun.of(taught, segments)
    loop = run.loop
    use_truth = perception == "truth"
    services: dict = run.services
    errors = None
    if not use_truth:
        cameras, errors = camera_services(scene, sim, seed=config or 0)
        services |= cameras

    def sensors():
        obs = observe(sim).to_world()
        if not use_truth:
            obs.containers, obs.blocks = {}, {}  # poses come only from the Observe node's camera estimates
        return obs

    ran = run_task(trees.path(task), robot(sim) if robot else sim, clock, sensors, run.segments,
                   planner or WorldStepPlanner(), scene=scene, inputs=LoopRun.inputs(SOURCE, SINK, skill, stack),
                   services=services, containers_known=use_truth, rate_hz=RATE_HZ, timeout_s=timeout_s, log_path=log_path)
    clock.sleep_until(clock.now() + SETTLE_S)
    intervals = [(r.t_start, r.t_end, r.name) for r in ran.records]
    judged, found = judge_blocks(sim, scene, task, intervals, {r.object: r.on for r in loop.results.values() if r.on},
                                 frozenset(r.object for r in loop.results.values() if r.status == "moved"))
    objects, moved = [], 0
    for b in scene.blocks:
        result = loop.result(b.id).as_dict()
        on, why = result["on"] if result["status"] == "moved" else None, judged[b.id]
        result["judged"] = ("on " + on if on else "in sink") if not why else "; ".join(why)
        result["placed"] = not why
        moved += not why
        objects.append(result)
    fields = {f.name: getattr(ran, f.name) for f in dataclasses.fields(TaskReport)}
    reasons = list(ran.reasons) + [c.describe() for c in found]
    fields |= {"task": task, "success": ran.success and moved == len(scene.blocks) and not found,
               "reasons": reasons, "wall_s": round(time.perf_counter() - wall0, 2)}
    return LoopReport(**fields, config=config, objects=objects, moved=moved, ended=loop.ended,
                      camera=errors.summary() if errors is not None else None,
                      collisions=[{"bodies": [c.a, c.b], "step": c.step, "t": round(c.t_start, 3), "force_n": round(c.force, 1)}
                                  for c in found])
