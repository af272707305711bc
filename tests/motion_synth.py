"""Synthetic crate_to_crate demonstration for the motion planner tests (no sim, no skills).

A stand-in teacher moves the TCP through the task in minimum-jerk reaches with pauses (home,
above the block, down around it, grasp, lift clear of the walls, across, down into the sink,
release, up, home), recorded at 100 Hz; :func:`crate_to_crate` cuts the recording into each
rule's parts as a perfect DMP reproduction would give them, so the planner tests plan real task
paths without learning. The benchmark (``handloop bench motion``) uses the sim's scripted
teacher instead.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from handloop.executive import geometry as g
from handloop.executive.motion.ik import rotation_matrices, rotation_vectors
from handloop.executive.motion.kinematics import ArmKinematics
from handloop.executive.robot_model import PANDA
from handloop.executive.scene import BlockSpec, ContainerSpec, Scene
from handloop.executive.segment import CartesianPath, GripperAction, Part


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


def hand_below_tcp(panda: ArmKinematics) -> float:
    """How far the hand's collision mesh reaches below the TCP along the approach axis (m)."""
    from handloop.executive.motion.collision import urdf_collision_geoms

    hand = urdf_collision_geoms(panda.urdf)["panda_hand"]
    j, T_j_hand = panda.frame_in_joint("panda_hand")
    T_tcp_hand = g.inverse(panda.T_joint7_tcp) @ T_j_hand
    z = [((T_tcp_hand @ gm.T_body)[:3, :3] @ gm.points.T + (T_tcp_hand @ gm.T_body)[:3, 3:]).T[:, 2] for gm in hand]
    return float(-np.concatenate(z).max())


def teaching_legs(panda: ArmKinematics, scene: Scene) -> tuple[np.ndarray, list[Leg]]:
    """Where the synthetic teacher moves the TCP: (home pose, legs in rule order)."""
    T_home = panda.fk(PANDA.home)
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


def record(panda: ArmKinematics, scene: Scene) -> Recording:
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


def crate_to_crate(panda: ArmKinematics, scene: Scene) -> dict[str, list[Part]]:
    """Each rule's parts as the recording itself (what a perfect DMP reproduction would give)."""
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
