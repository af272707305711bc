"""``handloop bench motion``: how long planning a whole task takes, stage by stage, on this machine.

Input: crate_to_crate at the sim's teaching layout (source crate at (0.55, -0.28), sink at
(0.55, 0.28), both square to the table, ``sim/configurations.py``). A synthetic teacher here
demonstrates it once (:func:`teaching_legs`: home, above the block, down around it, grasp, lift
clear of the walls, across, down into the sink, release, up, home; minimum-jerk reaches with
pauses, recorded at 100 Hz with the teacher's marks and gripper events), the skill library
learns it (``skills.learn``), and every repetition rolls each rule out from where the robot is
(``skills.reproduce.LibraryProvider``) and plans it. ``skills`` is imported only inside
:func:`dmp_parts` and :func:`demonstration` (the executive does not depend on it); without it
the recorded legs themselves stand in for the rollouts.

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

import argparse
import json
import os
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

from handloop.executive import geometry as g
from handloop.executive.motion.allowed import allowed_contacts
from handloop.executive.motion.collision import PlanningScene
from handloop.executive.motion.ik import rotation_matrices, rotation_vectors
from handloop.executive.motion.kinematics import HOME, Panda
from handloop.executive.motion.planner import STAGES, MotionPlan, TrajectoryPlanner
from handloop.executive.scene import BlockSpec, ContainerSpec, Scene
from handloop.executive.segment import CartesianPath, Frames, GripperAction, Part

TASK_TARGET_MS = 25.0
SOURCE, SINK, BLOCK = "source", "sink", "block_1"
TEACH_SOURCE = (0.55, -0.28, 0.0)  # x, y (m), yaw (rad): the sim's teaching configuration
TEACH_SINK = (0.55, 0.28, 0.0)
CRATE_INNER = (0.20, 0.16, 0.06)  # as in the sim: the hand stays above the 6 cm walls
BLOCK_SIZE = (0.04, 0.04, 0.04)
CLEARANCE = 0.003  # m, as the step nodes plan (executive.planning.CLEARANCE)
RATE = 100.0  # Hz of the synthetic demonstration
STEPS = ("approach", "pickup", "move", "placedown", "leave", "safemove")
OPEN, GRASP_FORCE = 0.08, 20.0
HAND_MARGIN = 0.0045  # m: the hand's underside above the walls while grasping (the sim teacher's)
ABOVE = 0.10  # m: where the hand stops above a grasp or a place
LIFT_CLEARANCE = 0.03  # m: a lifted block's underside above the walls
PLACE_DROP = 0.002  # m: the block is let go this far above the sink floor


# --- the task and its synthetic demonstration ----------------------------------------------
def bench_scene() -> Scene:
    """Two crates at the sim's teaching poses, the block in the source."""
    crates = [ContainerSpec(SOURCE, "crate", TEACH_SOURCE, inner=CRATE_INNER),
              ContainerSpec(SINK, "crate", TEACH_SINK, inner=CRATE_INNER)]
    return Scene(crates, [BlockSpec(BLOCK, size=BLOCK_SIZE, inside=SOURCE)])


@dataclass
class Leg:
    """One reach of the teacher: to ``goal`` in ``duration`` s, then ``pause`` s at rest.

    ``lift`` bows the reach upwards by that much in the middle (free-space reaches).
    """

    rule: str
    goal: np.ndarray
    duration: float
    pause: float = 0.0
    lift: float = 0.0


def hand_below_tcp(panda: Panda) -> float:
    """How far the hand's collision mesh reaches below the TCP along the approach axis (m)."""
    from handloop.executive.motion.collision import urdf_collision_geoms

    hand = urdf_collision_geoms(panda.urdf)["panda_hand"]
    j, T_j_hand = panda.frame_in_joint("panda_hand")
    T_tcp_hand = g.inverse(panda.T_joint7_tcp) @ T_j_hand
    z = [((T_tcp_hand @ gm.T_body)[:3, :3] @ gm.points.T + (T_tcp_hand @ gm.T_body)[:3, 3:]).T[:, 2] for gm in hand]
    return float(-np.concatenate(z).max())


def teaching_legs(panda: Panda, scene: Scene) -> tuple[np.ndarray, list[Leg]]:
    """Where the synthetic teacher moves the TCP: (home pose, legs in rule order)."""
    T_home = panda.fk(HOME)
    src, snk = scene.container(SOURCE), scene.container(SINK)
    block = scene.block(BLOCK)

    def down(c: ContainerSpec, p_local: np.ndarray) -> np.ndarray:
        # Hand pointing down, fingers closing along the container's y axis.
        return g.transform(c.T_world[:3, :3] @ np.diag([1.0, -1.0, -1.0]), (c.T_world @ np.append(p_local, 1.0))[:3])

    def up(T: np.ndarray, dz: float) -> np.ndarray:
        out = T.copy()
        out[2, 3] += dz
        return out

    wall_top = src.floor_z + src.inner[2]
    # Low on the block, the hand's underside HAND_MARGIN above the walls.
    z = max(src.floor_z + block.size[2] / 2, wall_top + HAND_MARGIN - hand_below_tcp(panda))
    grasp = down(src, np.array([0.0, 0.0, z]))
    hold = z - src.floor_z  # TCP above the block's underside
    lifted = up(grasp, wall_top + LIFT_CLEARANCE + hold - z)
    place = down(snk, np.array([0.0, 0.0, snk.floor_z + PLACE_DROP + hold]))
    above_sink = up(place, snk.floor_z + snk.inner[2] + LIFT_CLEARANCE + 0.02 - snk.floor_z - PLACE_DROP)
    legs = [
        Leg("approach", up(grasp, ABOVE), 1.8, lift=0.03), Leg("approach", grasp, 1.1, pause=0.55),
        Leg("pickup", lifted, 1.0),
        Leg("move", above_sink, 2.0, lift=0.05),
        Leg("placedown", place, 1.1, pause=0.4),
        Leg("leave", up(place, ABOVE), 0.9),
        Leg("safemove", T_home, 2.0, lift=0.05, pause=0.6),
    ]
    return T_home, legs


RULE_LEAD = {"approach": 0.3, "pickup": 0.25, "move": 0.2, "placedown": 0.25, "leave": 0.25, "safemove": 0.25}
"""s of rest at the start of each rule (the teacher presses the mark, or the gripper acts, then moves)."""


def _min_jerk(u: np.ndarray) -> np.ndarray:
    u = np.clip(u, 0.0, 1.0)
    return u ** 3 * (10 - 15 * u + 6 * u * u)


def _leg_poses(T0: np.ndarray, leg: Leg, n: int) -> np.ndarray:
    """``n`` poses along a leg (minimum-jerk in position and in the rotation angle)."""
    s = _min_jerk(np.linspace(0.0, 1.0, n))
    out = np.repeat(np.eye(4)[None], n, axis=0)
    out[:, :3, 3] = T0[:3, 3] + s[:, None] * (leg.goal[:3, 3] - T0[:3, 3])
    out[:, 2, 3] += leg.lift * np.sin(np.pi * s) ** 2
    w = rotation_vectors((T0[:3, :3].T @ leg.goal[:3, :3])[None])[0]
    out[:, :3, :3] = T0[:3, :3] @ rotation_matrices(s[:, None] * w)
    return out


@dataclass
class Recording:
    """The synthetic teacher's TCP at ``RATE``, with where each rule starts and the gripper events."""

    t: np.ndarray  # (N,)
    T: np.ndarray  # (N, 4, 4)
    width: np.ndarray  # (N,) finger opening
    starts: dict[str, float]  # rule -> start time (s)
    events: list[tuple[float, str, float, float]]  # (t, kind, width, force)


def record(panda: Panda, scene: Scene) -> Recording:
    """Play the legs: rest at home, then each rule's lead-in rest, its reaches and pauses."""
    T_home, legs = teaching_legs(panda, scene)
    dt = 1.0 / RATE
    poses, starts, events = [T_home] * int(0.5 * RATE), {}, []
    width = [OPEN] * len(poses)
    w = OPEN
    for leg in legs:
        if leg.rule not in starts:
            starts[leg.rule] = len(poses) * dt
            if leg.rule == "pickup":
                events.append((len(poses) * dt, "grasp", BLOCK_SIZE[1], GRASP_FORCE))
                w = BLOCK_SIZE[1]
            elif leg.rule == "leave":
                events.append((len(poses) * dt, "release", OPEN, 0.0))
                w = OPEN
            rest = int(round(RULE_LEAD[leg.rule] * RATE))
            poses += [poses[-1]] * rest
            width += [w] * rest
        n = int(round(leg.duration * RATE)) + 1
        poses += list(_leg_poses(poses[-1], leg, n))[1:]
        rest = int(round(leg.pause * RATE))
        poses += [leg.goal] * rest
        width += [w] * (n - 1 + rest)
    T = np.array(poses)
    return Recording(np.arange(len(T)) * dt, T, np.array(width), starts, events)


def demonstration(panda: Panda, scene: Scene):
    """The recording as a ``skills.demonstration.Demonstration`` (imports ``skills``)."""
    from handloop.skills.demonstration import Demonstration, GripperEvent, SegmentMark, TaskDescription

    rec = record(panda, scene)
    p, quat = g.transform_to_pose(rec.T)
    task = TaskDescription("crate_to_crate", BLOCK, BLOCK_SIZE, SOURCE, "crate", SINK, "crate")
    marks = [SegmentMark(t, step) for step, t in rec.starts.items() if step not in ("pickup", "leave")]
    return Demonstration(
        task=task, t=rec.t, position=p, quaternion=g.continuous_quats(quat),
        joints=np.repeat(HOME[None], len(rec.t), axis=0),  # not recorded by this synthetic teacher
        gripper_width=rec.width, gripper_command=rec.width.copy(),
        T_world_source=scene.container(SOURCE).T_world, T_world_sink=scene.container(SINK).T_world,
        events=[GripperEvent(t, k, w, f) for t, k, w, f in rec.events], marks=marks,
        metadata={"recorded_by": "executive.motion.bench (synthetic teacher)"},
    )


def crate_to_crate(panda: Panda, scene: Scene) -> dict[str, list[Part]]:
    """Each rule's parts as the recording itself (what a perfect DMP reproduction would give).

    The stand-in when ``skills`` is not available; also the tests' input.
    """
    rec = record(panda, scene)
    bounds = [rec.starts[s] for s in STEPS] + [rec.t[-1]]
    out: dict[str, list[Part]] = {}
    for k, step in enumerate(STEPS):
        sel = (rec.t >= bounds[k] - 1e-9) & (rec.t <= bounds[k + 1] + 1e-9)
        path = CartesianPath(step, rec.t[sel] - rec.t[sel][0], rec.T[sel])
        if step == "pickup":
            out[step] = [GripperAction("pickup.grasp", "grasp", BLOCK_SIZE[1], GRASP_FORCE), path]
        elif step == "leave":
            out[step] = [GripperAction("leave.release", "release", OPEN, 0.0), path]
        else:
            out[step] = [path]
    return out


PartsFor = Callable[[str, np.ndarray], list[Part]]
"""(step, TCP pose now) -> the rule's parts: a rollout, or a lookup of fixed parts."""


def dmp_parts(panda: Panda, scene: Scene) -> PartsFor | None:
    """Rollouts of the skill learned from the synthetic demonstration, or None without ``skills``."""
    try:
        from handloop.skills.learn import learn
        from handloop.skills.reproduce import LibraryProvider
    except ImportError:
        return None
    skill = learn(demonstration(panda, scene)).skill
    skill.id = 1
    provider = LibraryProvider(skills=[skill])
    frames = Frames(scene.container(SOURCE).T_world, scene.container(SINK).T_world)
    return lambda step, tcp: provider.parts("1", step, frames, tcp)


@dataclass
class TaskRun:
    plans: list[MotionPlan]
    ms: float  # wall clock
    cpu_ms: float  # this thread's CPU time: what the planning cost without other processes' share
    rollout_ms: list[float]  # per rule, wall clock
    rollout_cpu_ms: list[float]  # per rule, CPU time


def plan_task(planner: TrajectoryPlanner, scene: Scene, parts: dict[str, list[Part]] | PartsFor) -> TaskRun:
    """Roll out (if ``parts`` is a function) and plan every rule in order, each from where the previous ends."""
    t0, c0 = time.perf_counter(), time.thread_time()
    ps = PlanningScene.from_scene(scene)
    q = HOME.copy()
    plans, rollout, rollout_cpu = [], [], []
    for step in STEPS:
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
    q1 = HOME + 0.05
    planner.timing._ruckig(0, (HOME, np.full(7, 0.1), np.zeros(7)), (q1, np.full(7, 0.05), np.zeros(7)), 0.2, True)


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
    planner = TrajectoryPlanner(clearance=CLEARANCE)
    scene = bench_scene()
    rollouts = dmp_parts(planner.panda, scene)
    parts: dict[str, list[Part]] | PartsFor = rollouts if rollouts is not None else crate_to_crate(planner.panda, scene)
    load0 = os.getloadavg()[0]
    for _ in range(3):  # warm caches (FCL objects, finger bodies, rollout grids) before timing
        plan_task(planner, scene, parts)
    runs = [plan_task(planner, scene, parts) for _ in range(repeat)]
    load1 = os.getloadavg()[0]
    figs = [_fig("task_plan_ms", [r.ms for r in runs], "ms", TASK_TARGET_MS),
            _fig("task_plan_ms_p95", float(np.percentile([r.ms for r in runs], 95)), "ms"),
            _fig("task_plan_cpu_ms", [r.cpu_ms for r in runs], "ms"),
            _fig("task_input_dmp_rollouts", float(rollouts is not None), "bool"),
            _fig("load_average_1min", [load0, load1], "processes")]
    for k, step in enumerate(STEPS):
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
    for k, step in enumerate(STEPS):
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
    for where, q in (("grasp", q_grasp), ("home", HOME)):
        for name, rate in collision_rates(planner, scene, q).items():
            figs.append(_fig(f"collision_checks_per_s/{name}/{where}", rate, "checks/s"))
    return figs


def add_arguments(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Add ``motion [--json] [--repeat N]`` under the CLI's ``bench`` group."""
    p = subparsers.add_parser("motion", help="planning latency: rollout, IK, collision checks, ruckig, whole task")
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
