"""``handloop bench motion``: how long planning a whole task takes, stage by stage, on this machine.

Input: crate_to_crate in the sim's teaching configuration (``handloop.sim.configurations``,
configuration 1). The sim's scripted teacher demonstrates it once (:func:`taught_skill`), the
skill is learned as ``handloop learn`` learns it, and every repetition rolls each rule out from
where the robot is (``skills.reproduce.LibraryProvider``) and plans it, each rule from where the
previous one ends.

Figures (``--json``: ``{"figures": [{"name", "value", "unit", "spread", "target", "met"}]}``):
whole-task and per-rule latency (rollout + planning; median; spread = p95 - median; wall clock,
and the planning thread's CPU time, which other processes on the machine inflate less), time per
stage (wall and CPU), IK time per waypoint, timing per rule, ruckig calls per task and the time
of one call, collision checks per second for one configuration (handloop's checker, plain
python-fcl with a broadphase manager, coal through pinocchio; inside the source crate and at
home), and the trajectories' deviation from the taught paths (computed after the timing: it is
a report), and what sampling the 1 kHz arrays costs at execution.
"""

from __future__ import annotations

import functools
import os
import time
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from handloop.executive.motion.allowed import allowed_contacts
from handloop.executive.motion.collision import PlanningScene
from handloop.executive.motion.kinematics import ArmKinematics
from handloop.executive.robot_model import PANDA
from handloop.executive.motion.planner import STAGES, MotionPlan, TrajectoryPlanner
from handloop.executive.planning import CLEARANCE
from handloop.executive.scene import Scene
from handloop.executive.segment import Frames, Part
from handloop.sim.configurations import BLOCK, SINK, SOURCE, scene_for
from handloop.skills.rules import Skill

TASK = "crate_to_crate"
TASK_TARGET_MS = 25.0

PartsFor = Callable[[str, np.ndarray], list[Part]]
"""(step, TCP pose now) -> the rule's parts: a rollout, or a lookup of fixed parts."""


@functools.lru_cache(maxsize=None)  # one demonstration per task serves every group of `bench all`
def taught_skill(task: str = TASK, seed: int = 0) -> tuple[Scene, Skill]:
    """The teaching scene of ``task`` and the skill learned from one demonstration by the sim's scripted teacher."""
    from handloop.sim.teacher import demonstrate
    from handloop.skills.learn import learn

    lesson = demonstrate(task, config=1, seed=seed)
    skill = learn(lesson.demo).skill
    skill.id = 1
    return scene_for(task, 1), skill


def rollouts(skill: Skill, scene: Scene) -> PartsFor:
    """Each rule rolled out from the TCP pose it starts at, in the scene's source and sink frames."""
    from handloop.skills.reproduce import LibraryProvider

    provider = LibraryProvider(skills=[skill])
    frames = Frames(scene.container(SOURCE).T_world, scene.container(SINK).T_world)
    return lambda step, tcp: provider.parts(str(skill.id), step, frames, tcp)


@dataclass
class TaskRun:
    plans: list[MotionPlan]
    ms: float  # wall clock
    cpu_ms: float  # this thread's CPU time: what the planning cost without other processes' share
    rollout_ms: list[float]  # per rule, wall clock
    rollout_cpu_ms: list[float]  # per rule, CPU time


def plan_task(planner: TrajectoryPlanner, scene: Scene, parts: dict[str, list[Part]] | PartsFor,
              steps: Sequence[str] | None = None) -> TaskRun:
    """Roll out (if ``parts`` is a function) and plan every rule in order, each from where the previous ends.

    ``steps`` are the rules in task order (default: the keys of ``parts``).
    """
    steps = list(steps if steps is not None else parts)
    t0, c0 = time.perf_counter(), time.thread_time()
    ps = PlanningScene.from_scene(scene)
    q = PANDA.home.copy()
    plans, rollout, rollout_cpu = [], [], []
    for step in steps:
        r0, rc0 = time.perf_counter(), time.thread_time()
        rule = parts(step, planner.panda.fk(q)) if callable(parts) else parts[step]
        rollout.append((time.perf_counter() - r0) * 1e3)
        rollout_cpu.append((time.thread_time() - rc0) * 1e3)
        plan = planner.plan(step, rule, q, ps, allowed_contacts(step, SOURCE, SINK, BLOCK))
        plans.append(plan)
        q, ps = plan.q_end, plan.scene
    return TaskRun(plans, (time.perf_counter() - t0) * 1e3, (time.thread_time() - c0) * 1e3, rollout, rollout_cpu)


# --- collision check rates -----------------------------------------------------------------
def _rate(fn, seconds: float = 0.3) -> float:
    """Calls per second of ``fn`` over about ``seconds`` (best of three blocks)."""
    fn()
    best = np.inf
    n = 1
    while True:
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        dt = time.perf_counter() - t0
        if dt > seconds / 3:
            break
        n *= 2
    for _ in range(3):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        best = min(best, (time.perf_counter() - t0) / n)
    return 1.0 / best


def _ruckig_call(planner: TrajectoryPlanner) -> None:
    """One time-synchronised ruckig call as the timing makes it for a start that is not at rest."""
    q1 = PANDA.home + 0.05
    planner.timing.profiles.phases((PANDA.home, np.full(7, 0.1), np.zeros(7)), (q1, np.full(7, 0.05), np.zeros(7)), 0.2, True)


def collision_rates(planner: TrajectoryPlanner, scene: Scene, q: np.ndarray) -> dict[str, float]:
    """Checks per second of one configuration against the bench scene, three ways."""
    import fcl

    ps = PlanningScene.from_scene(scene)
    cc = planner.collision
    world = cc.compile(ps, allowed_contacts("move", SOURCE, SINK, BLOCK))
    out = {"handloop": _rate(lambda: cc.check_config(q, world))}

    # Plain python-fcl: every body's transform set from Python, one broadphase collide.
    robot = [(b, obj) for b in world.bodies for obj in b.objects]
    rmgr = fcl.DynamicAABBTreeCollisionManager()
    rmgr.registerObjects([obj for _, obj in robot])
    rmgr.setup()
    smgr = fcl.DynamicAABBTreeCollisionManager()
    smgr.registerObjects(list(world.objects))
    smgr.setup()

    def plain() -> None:
        joints = cc.panda.joint_poses(q)
        for b in world.bodies:
            T = joints[b.joint] @ b.T_joint_geoms
            for obj, Tg in zip(b.objects, T):
                obj.setTransform(fcl.Transform(Tg[:3, :3], Tg[:3, 3]))
        rmgr.update()
        data = fcl.CollisionData(request=fcl.CollisionRequest(num_max_contacts=1))
        rmgr.collide(smgr, data, fcl.defaultCollisionCallback)

    out["python_fcl_manager"] = _rate(plain)
    coal_rate = _coal_rate(cc.panda, ps, q)
    if coal_rate is not None:
        out["coal_pinocchio"] = coal_rate
    return out


def _coal_rate(panda: ArmKinematics, ps: PlanningScene, q: np.ndarray) -> float | None:
    """coal (shipped with pinocchio): URDF collision geometry + scene boxes, broadphase in C++."""
    try:
        import coal
        import pinocchio as pin
    except ImportError:
        return None
    pkg = str(panda.urdf.parents[4])
    full_geom = pin.buildGeomFromUrdf(panda.full, str(panda.urdf), pin.COLLISION, package_dirs=[pkg])
    lock = [panda.full.getJointId(n) for n in ("panda_finger_joint1", "panda_finger_joint2")]
    model, geom = pin.buildReducedModel(panda.full, full_geom, lock, pin.neutral(panda.full))
    n_robot = len(geom.geometryObjects)
    for o in ps.obstacles:
        obj = pin.GeometryObject(o.name, 0, pin.SE3(np.asarray(o.T, float)), coal.Box(*(2 * np.asarray(o.half))))
        geom.addGeometryObject(obj)
    for i in range(n_robot):
        for j in range(n_robot, len(geom.geometryObjects)):
            if not (geom.geometryObjects[i].name.startswith("panda_link0") and geom.geometryObjects[j].name == "table"):
                geom.addCollisionPair(pin.CollisionPair(i, j))
    data, gdata = model.createData(), geom.createData()
    manager = pin.BroadPhaseManager_DynamicAABBTreeCollisionManager(model, geom, gdata)

    def check() -> None:
        pin.computeCollisions(model, data, manager, q, True)

    return _rate(check)


# --- statistics and output ---------------------------------------------------------------------
def _fig(name: str, values: list[float] | float, unit: str, target: float | None = None) -> dict:
    v = np.atleast_1d(np.asarray(values, float))
    med = float(np.median(v))
    spread = float(np.percentile(v, 95) - med) if len(v) > 1 else 0.0
    return {"name": name, "value": round(med, 4), "unit": unit, "spread": round(spread, 4),
            "target": target, "met": None if target is None else bool(med <= target)}


def measure(repeat: int = 30) -> list[dict]:
    """Run the benchmark and return its figures."""
    planner = TrajectoryPlanner(clearance=CLEARANCE)
    scene, skill = taught_skill()
    parts = rollouts(skill, scene)
    steps = [r.step for r in skill.rules]
    load0 = os.getloadavg()[0]
    for _ in range(3):  # warm caches (FCL objects, finger bodies, rollout grids) before timing
        plan_task(planner, scene, parts, steps)
    runs = [plan_task(planner, scene, parts, steps) for _ in range(repeat)]
    load1 = os.getloadavg()[0]
    figs = [_fig("task_plan_ms", [r.ms for r in runs], "ms", TASK_TARGET_MS),
            _fig("task_plan_ms_p95", float(np.percentile([r.ms for r in runs], 95)), "ms"),
            _fig("task_plan_cpu_ms", [r.cpu_ms for r in runs], "ms"),
            _fig("load_average_1min", [load0, load1], "processes")]
    for k, step in enumerate(steps):
        per_rule = [r.plans[k].ms["total"] + r.rollout_ms[k] for r in runs]
        figs.append(_fig(f"rule_plan_ms/{step}", per_rule, "ms"))
        figs.append(_fig(f"rule_plan_ms_p95/{step}", float(np.percentile(per_rule, 95)), "ms"))
    ik_us = [sum(p.ms["ik"] for p in r.plans) * 1e3 / sum(p.counts["waypoints"] for p in r.plans) for r in runs]
    figs.append(_fig("ik_us_per_waypoint", ik_us, "us"))
    figs.append(_fig("task_stage_ms/rollout", [sum(r.rollout_ms) for r in runs], "ms"))
    for stage in STAGES:
        figs.append(_fig(f"task_stage_ms/{stage}", [sum(p.ms[stage] for p in r.plans) for r in runs], "ms"))
    figs.append(_fig("task_stage_cpu_ms/rollout", [sum(r.rollout_cpu_ms) for r in runs], "ms"))
    for stage in STAGES:
        figs.append(_fig(f"task_stage_cpu_ms/{stage}", [sum(p.ms["cpu/" + stage] for p in r.plans) for r in runs], "ms"))
    for k, step in enumerate(steps):
        figs.append(_fig(f"timing_ms/{step}", [r.plans[k].ms["timing"] for r in runs], "ms"))
    figs.append(_fig("ruckig_calls_per_task", sum(p.counts["ruckig_calls"] for p in runs[-1].plans), "calls"))
    figs.append(_fig("ruckig_us_per_call", 1e6 / _rate(lambda: _ruckig_call(planner)), "us"))
    last = runs[-1].plans
    figs.append(_fig("task_waypoints", sum(p.counts["waypoints"] for p in last), "waypoints"))
    figs.append(_fig("task_samples_1khz", sum(p.counts["samples"] for p in last), "samples"))
    figs.append(_fig("task_fcl_queries", sum(p.counts["fcl_queries"] for p in last), "queries"))
    figs.append(_fig("task_duration_s", sum(p.duration for p in last), "s"))
    t0 = time.perf_counter()
    dev = [p.deviation for p in last]  # computed on request, after the timed runs
    figs.append(_fig("deviation_report_ms", (time.perf_counter() - t0) * 1e3, "ms"))
    figs.append(_fig("max_joint_deviation_rad", max(d["max_joint_rad"] for d in dev), "rad"))
    figs.append(_fig("max_tcp_deviation_mm", max(d["max_tcp_mm"] for d in dev), "mm"))
    figs.append(_fig("deviation_bound_mm", max(d["bound_mm"] for d in dev), "mm"))
    t0 = time.perf_counter()
    samples = sum(len(tr.q) for p in last for tr in p.trajectories)  # what execution pays for the 1 kHz arrays
    figs.append(_fig("sampling_1khz_at_execution_ms", (time.perf_counter() - t0) * 1e3, "ms"))
    figs.append(_fig("task_samples_sampled", samples, "samples"))
    # At the grasp (inside the source crate, the narrowphase has work to do) and at home (free space).
    q_grasp = last[0].trajectories[-1].q[-1]
    for where, q in (("grasp", q_grasp), ("home", PANDA.home)):
        for name, rate in collision_rates(planner, scene, q).items():
            figs.append(_fig(f"collision_checks_per_s/{name}/{where}", rate, "checks/s"))
    return figs
