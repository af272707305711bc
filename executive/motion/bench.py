"""``handloop bench motion``: how long planning takes, stage by stage, on this machine.

Input: a synthetic but plausible crate_to_crate task generated here (world-frame TCP paths with
the TCP pointing down): approach into crate_a at (0.5, -0.25), pickup, move across to crate_b at
(0.5, 0.25) turned by 20 deg, placedown, leave, safemove home. Minimum-jerk profiles sampled at
100 Hz stand in for DMP rollouts until the skill library supplies real ones.

Figures (``--json``: ``{"figures": [{"name", "value", "unit", "spread", "target", "met"}]}``):
whole-task and per-rule planning latency (median; spread = p95 - median; wall clock, and the
planning thread's CPU time, which other processes on the machine do not inflate as much), IK time
per waypoint, time per planning stage, collision checks per second for one configuration against
the scene (handloop's checker, plain python-fcl with a broadphase manager, and coal through
pinocchio for comparison; inside a crate and at home), ruckig time per rule, and the smoothed
trajectories' deviation from the taught paths.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from dataclasses import dataclass

import numpy as np

from executive import geometry as g
from executive.motion.allowed import allowed_contacts
from executive.motion.collision import PlanningScene
from executive.motion.kinematics import HOME, Panda
from executive.motion.planner import Plan, Planner
from executive.scene import BlockSpec, ContainerSpec, Scene
from executive.segment import CartesianPath, GripperAction, Part

TASK_TARGET_MS = 25.0
SOURCE, SINK, BLOCK = "crate_a", "crate_b", "block_1"
RATE = 100.0  # Hz of the synthetic rollouts
SAFE_Z = 0.20  # m, TCP height for moving between the crates
STEPS = ("approach", "pickup", "move", "placedown", "leave", "safemove")


# --- the synthetic task ------------------------------------------------------------------
def bench_scene() -> Scene:
    """Two crates on the table, turned so that the fingers close along their long side.

    The crates are 6 cm deep, as in the sim: the Panda hand is 20.4 cm across its fingers' axis,
    more than a crate is long, so it stays above the walls while the pads hold a 4 cm block.
    """
    inner = (0.20, 0.16, 0.06)
    crates = [
        ContainerSpec(SOURCE, "crate", (0.5, -0.25, np.pi / 2), inner=inner),
        ContainerSpec(SINK, "crate", (0.5, 0.25, np.pi / 2 + np.radians(20)), inner=inner),
    ]
    return Scene(crates, [BlockSpec(BLOCK, inside=SOURCE)])


def _min_jerk(u: np.ndarray) -> np.ndarray:
    u = np.clip(u, 0.0, 1.0)
    return u ** 3 * (10 - 15 * u + 6 * u * u)


def _path(name: str, p0: np.ndarray, p1: np.ndarray, R0: np.ndarray, yaw: float, duration: float,
          lift: float = 0.0, xy_end: float = 1.0, z_start: float = 0.0) -> CartesianPath:
    """A TCP path from p0 to p1: x/y finish at ``xy_end`` of the time, z starts at ``z_start``.

    ``lift`` adds a bump in z (m) in the middle; the TCP turns by ``yaw`` about world z.
    """
    t = np.arange(int(round(duration * RATE)) + 1) / RATE
    u = t / duration
    sxy = _min_jerk(u / xy_end)
    sz = _min_jerk((u - z_start) / (1.0 - z_start))
    T = np.repeat(np.eye(4)[None], len(t), axis=0)
    T[:, :2, 3] = p0[:2] + sxy[:, None] * (p1[:2] - p0[:2])
    T[:, 2, 3] = p0[2] + sz * (p1[2] - p0[2]) + lift * np.sin(np.pi * _min_jerk(u)) ** 2
    for i, s in enumerate(_min_jerk(u)):
        T[i, :3, :3] = g.rot_z(yaw * s) @ R0
    return CartesianPath(name, t, T)


def crate_to_crate(panda: Panda, scene: Scene) -> dict[str, list[Part]]:
    """The parts of each rule of a crate_to_crate task, in the world frame."""
    T_home = panda.fk(HOME)
    R0 = T_home[:3, :3]
    src, snk = scene.container(SOURCE), scene.container(SINK)
    block = scene.block(BLOCK)
    # Pads centred 1 cm above the block's middle: the hand's lower face (37 mm above the TCP)
    # then clears the 6 cm walls by more than the 5 mm clearance.
    grasp_z = src.floor_z + block.size[2] / 2 + 0.010
    p_home = T_home[:3, 3]
    above_src = np.array([*src.pose[:2], SAFE_Z])
    at_src = np.array([*src.pose[:2], grasp_z])
    above_snk = np.array([*snk.pose[:2], SAFE_Z])
    at_snk = np.array([*snk.pose[:2], grasp_z + 0.001])
    turn = snk.pose[2] - src.pose[2]
    R1 = g.rot_z(turn) @ R0
    return {
        "approach": [_path("approach", p_home, at_src, R0, 0.0, 2.5, xy_end=0.65, z_start=0.2)],
        "pickup": [GripperAction("pickup.grasp", "grasp", block.size[0], 20.0), _path("pickup", at_src, above_src, R0, 0.0, 1.2)],
        "move": [_path("move", above_src, above_snk, R0, turn, 2.5, lift=0.05)],
        "placedown": [_path("placedown", above_snk, at_snk, R1, 0.0, 1.2), GripperAction("placedown.release", "release", 0.08)],
        "leave": [_path("leave", at_snk, above_snk, R1, 0.0, 1.0)],
        "safemove": [_path("safemove", above_snk, p_home, R1, -turn, 2.0, lift=0.05)],
    }


@dataclass
class TaskRun:
    plans: list[Plan]
    ms: float  # wall clock
    cpu_ms: float  # this thread's CPU time: what the planning cost without other processes' share


def plan_task(planner: Planner, scene: Scene, parts: dict[str, list[Part]]) -> TaskRun:
    """Plan every rule in order, each from where the previous one ends."""
    t0, c0 = time.perf_counter(), time.thread_time()
    ps = PlanningScene.from_scene(scene)
    q = HOME.copy()
    plans = []
    for step in STEPS:
        plan = planner.plan(step, parts[step], q, ps, allowed_contacts(step, SOURCE, SINK, BLOCK))
        plans.append(plan)
        q, ps = plan.q_end, plan.scene
    return TaskRun(plans, (time.perf_counter() - t0) * 1e3, (time.thread_time() - c0) * 1e3)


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


def collision_rates(planner: Planner, scene: Scene, q: np.ndarray) -> dict[str, float]:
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


def _coal_rate(panda: Panda, ps: PlanningScene, q: np.ndarray) -> float | None:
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
    planner = Planner()
    scene = bench_scene()
    parts = crate_to_crate(planner.panda, scene)
    for _ in range(3):  # warm caches (FCL objects, finger bodies) before timing
        plan_task(planner, scene, parts)
    runs = [plan_task(planner, scene, parts) for _ in range(repeat)]
    figs = [_fig("task_plan_ms", [r.ms for r in runs], "ms", TASK_TARGET_MS),
            _fig("task_plan_ms_p95", float(np.percentile([r.ms for r in runs], 95)), "ms"),
            _fig("task_plan_cpu_ms", [r.cpu_ms for r in runs], "ms"),
            _fig("load_average_1min", os.getloadavg()[0], "processes")]
    for k, step in enumerate(STEPS):
        per_rule = [r.plans[k].ms["total"] for r in runs]
        figs.append(_fig(f"rule_plan_ms/{step}", per_rule, "ms"))
        figs.append(_fig(f"rule_plan_ms_p95/{step}", float(np.percentile(per_rule, 95)), "ms"))
    ik_us = [sum(p.ms["ik"] for p in r.plans) * 1e3 / sum(p.counts["waypoints"] for p in r.plans) for r in runs]
    figs.append(_fig("ik_us_per_waypoint", ik_us, "us"))
    for stage in ("waypoints", "ik", "collision", "timing", "deviation"):
        figs.append(_fig(f"task_stage_ms/{stage}", [sum(p.ms[stage] for p in r.plans) for r in runs], "ms"))
    for k, step in enumerate(STEPS):
        figs.append(_fig(f"ruckig_ms/{step}", [r.plans[k].ms["timing"] for r in runs], "ms"))
    last = runs[-1].plans
    figs.append(_fig("task_waypoints", sum(p.counts["waypoints"] for p in last), "waypoints"))
    figs.append(_fig("task_samples_1khz", sum(p.counts["samples"] for p in last), "samples"))
    figs.append(_fig("task_fcl_queries", sum(p.counts["fcl_queries"] for p in last), "queries"))
    figs.append(_fig("task_duration_s", sum(p.duration for p in last), "s"))
    figs.append(_fig("max_joint_deviation_rad", max(p.deviation["max_joint_rad"] for p in last), "rad"))
    figs.append(_fig("max_tcp_deviation_mm", max(p.deviation["max_tcp_mm"] for p in last), "mm"))
    figs.append(_fig("deviation_bound_mm", max(p.deviation["bound_mm"] for p in last), "mm"))
    # At the grasp (inside crate_a, the narrowphase has work to do) and at home (free space).
    q_grasp = last[0].trajectories[-1].q[-1]
    for where, q in (("grasp", q_grasp), ("home", HOME)):
        for name, rate in collision_rates(planner, scene, q).items():
            figs.append(_fig(f"collision_checks_per_s/{name}/{where}", rate, "checks/s"))
    return figs


def add_arguments(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Add ``motion [--json] [--repeat N]`` under the CLI's ``bench`` group."""
    p = subparsers.add_parser("motion", help="planning latency: IK, collision checks, ruckig, whole task")
    p.add_argument("--json", action="store_true", help="print the figures as JSON")
    p.add_argument("--repeat", type=int, default=30, help="whole-task repetitions (default 30)")
    return p


def run(args: argparse.Namespace) -> int:
    if args.repeat < 1:
        print("bench motion: --repeat must be at least 1")
        return 2
    figs = measure(args.repeat)
    if args.json:
        print(json.dumps({"figures": figs}, indent=1))
        return 0
    for f in figs:
        target = "" if f["target"] is None else f"  target <= {f['target']} {'met' if f['met'] else 'MISSED'}"
        print(f"{f['name']:<42} {f['value']:>12.4g} {f['unit']:<10} (+{f['spread']:.3g} p95){target}")
    return 0


if __name__ == "__main__":
    parser = argparse.ArgumentParser(prog="python -m executive.motion.bench")
    sub = parser.add_subparsers(dest="what", required=True)
    add_arguments(sub)
    raise SystemExit(run(parser.parse_args()))
