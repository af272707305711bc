"""Collision model: planted collisions are found, clear paths pass, thin walls between samples are caught."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pinocchio as pin
import pytest

from handloop.executive import geometry as g
from handloop.executive.motion import bounds
from handloop.executive.motion.allowed import GRIPPER, NONE, AllowedContacts, allowed_contacts
from handloop.executive.motion.collision import CollisionChecker, HeldObject, SweptMotion, PlanningScene, urdf_collision_geoms
from handloop.executive.motion.ik import PathIK, waypoints
from handloop.executive.motion.kinematics import ArmKinematics
from handloop.executive.robot_model import PANDA
from handloop.executive.motion.timing import TimeParametrizer
from handloop.executive.scene import BlockSpec, BoxPart, ContainerSpec, Scene


@pytest.fixture(scope="module")
def panda() -> ArmKinematics:
    return ArmKinematics()


@pytest.fixture(scope="module")
def checker(panda) -> CollisionChecker:
    return CollisionChecker(panda)


@pytest.fixture(scope="module")
def ik(panda) -> PathIK:
    return PathIK(panda)


def tcp_down(panda: ArmKinematics, p) -> np.ndarray:
    return g.transform(panda.fk(PANDA.home)[:3, :3], np.asarray(p, float))


def test_geometry_is_placed_like_pinocchios_geometry_model(panda, checker):
    # pinocchio reads the same URDF collision elements independently: placements must agree.
    gm = pin.buildGeomFromUrdf(panda.full, str(panda.urdf), pin.COLLISION, package_dirs=[str(panda.urdf.parents[4])])
    gd = gm.createData()
    data = panda.full.createData()
    world = checker.compile(PlanningScene([], finger_opening=0.05), NONE)
    q = PANDA.home + np.array([0.3, -0.2, 0.1, 0.3, -0.4, 0.2, 0.5])
    pin.forwardKinematics(panda.full, data, np.concatenate([q, [0.025, 0.025]]))
    pin.updateGeometryPlacements(panda.full, data, gm, gd)
    joints = panda.joint_poses(q)
    ours = {}
    for b in world.bodies:
        for k, Tg in enumerate(joints[b.joint] @ b.T_joint_geoms):
            ours[f"{b.name}_{k}"] = Tg
    for i, obj in enumerate(gm.geometryObjects):
        assert np.allclose(ours[obj.name], gd.oMg[i].homogeneous, atol=1e-9), obj.name


def test_bounds_see_all_of_the_geometry(panda, checker):
    world = checker.compile(PlanningScene([], held=HeldObject("b", (0.02, 0.03, 0.05), np.eye(4))), NONE)
    for k, b in enumerate(world.bodies):
        for gm, Tg in zip(b.geoms, b.T_joint_geoms):
            pts = (Tg[:3, :3] @ gm.points.T).T + Tg[:3, 3]
            assert np.all(np.linalg.norm(pts - b.centre[:3], axis=1) <= b.radius + 1e-9), b.name
            # The separating-axis bound projects exactly these vertices (joint frame).
            have = world.verts[k].T
            assert np.all(np.abs(pts[:, None] - have[None]).max(axis=2).min(axis=1) < 1e-12), b.name


def test_separation_bound_is_below_fcl_and_exact_over_a_face(panda, checker):
    # Random configurations near a thin wall: the numpy lower bound never exceeds FCL's distance.
    rng = np.random.default_rng(1)
    wall = BoxPart("wall/w", (0.1, 0.004, 0.1), g.transform(p=[0.45, 0.0, 0.25]), "wall")
    world = checker.compile(PlanningScene([wall]), NONE)
    worst_gap = 0.0
    for _ in range(30):
        q = PANDA.home + rng.uniform(-0.4, 0.4, 7)
        joints = panda.joint_poses(q)
        for k in range(len(world.bodies)):
            sep = bounds.separation(world.verts[k][None], joints[world.joint_of[k]][None], world.R, world.c, world.half)[0]
            d = checker._distance(joints, world, k, 0)
            assert sep <= d + 1e-5, world.bodies[k].name  # (FCL's GJK stops within microns)
            worst_gap = max(worst_gap, d - sep)
    assert worst_gap > 0.0  # it is a bound, not the distance
    # The hand right above a wide table-like box: the bound is the exact distance.
    floor = BoxPart("floor", (0.5, 0.5, 0.01), g.transform(p=[0.4, 0.0, 0.1]), "wall")
    world = checker.compile(PlanningScene([floor]), NONE)
    q = PANDA.home
    joints = panda.joint_poses(q)
    k = [b.name for b in world.bodies].index("panda_hand")
    sep = bounds.separation(world.verts[k][None], joints[7][None], world.R, world.c, world.half)[0]
    assert sep == pytest.approx(checker._distance(joints, world, k, 0), abs=1e-5)


def test_urdf_meshes_become_convex_hulls_and_fingers_boxes(panda):
    geoms = urdf_collision_geoms(panda.urdf)
    assert len(geoms["panda_link3"]) == 1 and len(geoms["panda_leftfinger"]) == 4
    assert type(geoms["panda_link3"][0].shape).__name__ == "Convex"
    assert type(geoms["panda_leftfinger"][0].shape).__name__ == "Box"


def wall_through(point: np.ndarray, height: float = 1.2) -> Scene:
    """A tall crate whose left wall's centre is at ``point`` (x, y); the wall spans z 0..height."""
    c = ContainerSpec("crate_a", "crate", (0.0, 0.0, 0.0), inner=(0.2, 0.16, height), tab=0.0)
    wall = next(p for p in c.parts() if p.name == "crate_a/wall_left")
    off = wall.T[:3, 3]
    c = replace(c, pose=(float(point[0] - off[0]), float(point[1] - off[1]), 0.0))
    return Scene([c], [])


def test_planted_link_against_crate_wall_is_found(panda, checker):
    q = PANDA.home + np.array([0.0, 0.3, 0.0, 0.4, 0.0, 0.0, 0.0])
    p6 = panda.joint_poses(q)[6][:3, 3]  # panda_link6's origin (the wrist), inside the wall's height
    world = checker.compile(PlanningScene.from_scene(wall_through(p6)), NONE)
    hits = checker.check_config(q, world)
    pairs = {(h.body, h.obstacle) for h in hits}
    assert ("panda_link6", "crate_a/wall_left") in pairs
    assert all(h.distance < checker.clearance for h in hits)
    # And the same configuration away from the wall is clear.
    far = checker.compile(PlanningScene.from_scene(wall_through(p6 + np.array([0.0, 0.6, 0.0]))), NONE)
    assert checker.check_config(q, far) == []


def test_planted_held_object_against_shelf_board_is_found(panda, checker, ik):
    shelf = ContainerSpec("shelf_a", "shelf", (0.55, 0.0, 0.0), inner=(0.2, 0.26, 0.14), elevation=0.1, lip=0.015)
    board = next(p for p in shelf.parts() if p.role == "board")
    top = (shelf.T_world @ board.T)[2, 3] + board.half[2]
    # The TCP 3 cm above the board, holding a 12 cm tall block by its middle: the block's lower
    # half reaches through the board, the fingertips (9.5 mm below the TCP) stay clear of it.
    q = ik.solve_pose(tcp_down(panda, [0.55, 0.0, top + 0.03]), PANDA.home)
    held = HeldObject("block_1", (0.02, 0.02, 0.06), np.eye(4))
    world = checker.compile(PlanningScene.from_scene(Scene([shelf], []), held=held), NONE)
    hits = checker.check_config(q, world)
    assert ("block_1", "shelf_a/board") in {(h.body, h.obstacle) for h in hits}
    assert not any(h.body.startswith("panda_") for h in hits)
    # Without the held object the same configuration is clear.
    empty = checker.compile(PlanningScene.from_scene(Scene([shelf], [])), NONE)
    assert checker.check_config(q, empty) == []


def crate_scene() -> Scene:
    return Scene([ContainerSpec("crate_a", "crate", (0.5, -0.25, np.pi / 2), inner=(0.2, 0.16, 0.06))],
                 [BlockSpec("block_1", inside="crate_a")])


def approach_path(panda: ArmKinematics, scene: Scene) -> tuple[np.ndarray, np.ndarray]:
    c = scene.container("crate_a")
    T_home = panda.fk(PANDA.home)
    t = np.arange(251) / 100.0
    u = t / 2.5
    T = np.repeat(T_home[None], len(t), axis=0)
    sxy = np.clip(u / 0.65, 0, 1) ** 3 * (10 - 15 * np.clip(u / 0.65, 0, 1) + 6 * np.clip(u / 0.65, 0, 1) ** 2)
    uz = np.clip((u - 0.2) / 0.8, 0, 1)
    sz = uz ** 3 * (10 - 15 * uz + 6 * uz * uz)
    goal = np.array([c.pose[0], c.pose[1], c.floor_z + 0.03])
    T[:, :2, 3] = T_home[:2, 3] + sxy[:, None] * (goal[:2] - T_home[:2, 3])
    T[:, 2, 3] = T_home[2, 3] + sz * (goal[2] - T_home[2, 3])
    return t, T


def test_clear_path_into_a_crate_passes(panda, checker, ik):
    scene = crate_scene()
    t, T = approach_path(panda, scene)
    res = ik.solve(*waypoints(t, T, ik.opt), PANDA.home)
    allowed = allowed_contacts("approach", "crate_a", "crate_b", "block_1")
    world = checker.compile(PlanningScene.from_scene(scene), allowed)
    timed = TimeParametrizer().follow(res.t, res.q, res.T_tcp)
    motion = SweptMotion.timed(res.q, timed.tv, timed.motion, timed.waypoint_times, 1000.0, timed.peaks)
    assert checker.check_path(motion, res.joints, world) is None
    assert checker.check_path(SweptMotion.linear(res.q), res.joints, world) is None
    # Fingers closed to the block's width around it: without the allowed contacts, a collision.
    closed = PlanningScene.from_scene(scene, finger_opening=0.04)
    assert checker.check_path(SweptMotion.linear(res.q), res.joints, checker.compile(closed, allowed)) is None
    hit = checker.check_path(SweptMotion.linear(res.q), res.joints, checker.compile(closed, NONE))
    assert hit is not None and hit.obstacle == "block_1" and hit.body.startswith("panda_")


def test_motion_through_a_thin_wall_between_clear_samples_is_caught(panda, checker, ik):
    qa = ik.solve_pose(tcp_down(panda, [0.5, -0.2, 0.3]), PANDA.home)
    qb = ik.solve_pose(tcp_down(panda, [0.5, 0.2, 0.3]), qa)
    wall = BoxPart("wall/thin", (0.1, 0.0015, 0.1), g.transform(p=[0.5, 0.0, 0.3]), "wall")
    world = checker.compile(PlanningScene([wall]), NONE)
    assert checker.check_config(qa, world) == [] and checker.check_config(qb, world) == []
    q = np.array([qa, qb])
    joints = np.array([panda.joint_poses(x) for x in q])
    hit = checker.check_path(SweptMotion.linear(q), joints, world)
    assert hit is not None and hit.between and hit.sample == 0 and hit.obstacle == "wall/thin"
    # The same through the timed trajectory the robot would execute.
    tp = TimeParametrizer()
    timed = tp.follow(np.array([0.0, 1.0]), q)
    motion = SweptMotion.timed(q, timed.tv, timed.motion, timed.waypoint_times, tp.rate)
    hit = checker.check_path(motion, joints, world)
    assert hit is not None and hit.between and hit.obstacle == "wall/thin"


def test_allowed_contacts_per_step():
    a = allowed_contacts("approach", "src", "snk", "b1")
    assert a.allows(GRIPPER, "b1")
    assert not a.allows("panda_link7", "b1") and not a.allows("held", "src/floor")
    p = allowed_contacts("pickup", "src", "snk", "b1")
    assert p.allows("held", "src/floor") and not p.allows("held", "snk/floor")
    d = allowed_contacts("placedown", "src", "snk", "b1")
    assert d.allows("held", "snk/floor") and d.allows(GRIPPER, "b1")
    assert allowed_contacts("pre_source", "src", "snk", None).allows(GRIPPER, "src/lid")
    assert allowed_contacts("post_sink", "src", "snk", None).allows(GRIPPER, "snk/handle")
    assert allowed_contacts("move", "src", "snk", "b1") == NONE == allowed_contacts("safemove", "src", "snk", "b1")
    assert isinstance(allowed_contacts("leave", "src", "snk", "b1"), AllowedContacts)
    with pytest.raises(ValueError):
        allowed_contacts("dance", "src", "snk", "b1")


def test_planning_scene_from_scene_grasp_and_release():
    box = ContainerSpec("box_a", "box", (0.5, 0.3, 0.0))
    scene = Scene([box, ContainerSpec("crate_a", "crate", (0.5, -0.3, 0.0))],
                  [BlockSpec("b1", inside="crate_a"), BlockSpec("b2", inside="box_a")])
    closed = PlanningScene.from_scene(scene)
    opened = PlanningScene.from_scene(scene, lid_angles={"box_a": 1.2})
    assert {"box_a/lid", "box_a/handle", "table", "b1", "b2"} <= {o.name for o in closed.obstacles}
    assert not np.allclose(closed.obstacle("box_a/lid").T, opened.obstacle("box_a/lid").T)
    assert closed.obstacle("b1").role == "block"
    T_b1 = g.transform(p=[0.5, 0.1, 0.2])
    moved = PlanningScene.from_scene(scene, block_poses={"b1": T_b1})
    assert np.allclose(moved.obstacle("b1").T, T_b1)
    T_tcp = g.transform(p=[0.5, 0.1, 0.21])
    held = moved.grasp("b1", T_tcp, 0.04)
    assert held.held.id == "b1" and "b1" not in {o.name for o in held.obstacles}
    assert np.allclose(T_tcp @ held.held.T_tcp_object, T_b1)
    T_put = g.transform(p=[0.3, 0.0, 0.11])
    back = held.release(T_put, 0.08)
    assert back.held is None and back.finger_opening == 0.08
    assert np.allclose(back.obstacle("b1").T[:3, 3], [0.3, 0.0, 0.1])
    skip = PlanningScene.from_scene(scene, held=HeldObject("b2", (0.02, 0.02, 0.02), np.eye(4)))
    assert "b2" not in {o.name for o in skip.obstacles}


def test_motion_bounds_cover_every_point_of_every_body(panda, checker, ik):
    # Along a timed trajectory, densely sampled: no vertex of any body moves farther than the
    # axis bound from where it started, none strays from its chord by more than the chord
    # bound allows, and the chord's length is within ``moved``.
    t = np.arange(101) / 100.0
    s = t ** 3 * (10 - 15 * t + 6 * t * t)
    T0 = panda.fk(PANDA.home)
    T = np.repeat(T0[None], len(t), axis=0)
    T[:, :3, 3] = T0[:3, 3] + s[:, None] * (np.array([0.5, -0.3, 0.1]) - T0[:3, 3])
    for i, si in enumerate(s):
        T[i, :3, :3] = g.rot_z(0.7 * si) @ T0[:3, :3]
    res = ik.solve(*waypoints(t, T, ik.opt), PANDA.home)
    tp = TimeParametrizer()
    timed = tp.follow(res.t, res.q, res.T_tcp)
    world = checker.compile(PlanningScene([], held=HeldObject("b", (0.02, 0.02, 0.03), np.eye(4))), NONE)
    speed, accel = timed.peaks()
    wt = timed.waypoint_times
    for i in range(0, len(wt) - 1, 3):
        ts = np.linspace(wt[i], wt[i + 1], 41)
        joints = np.array([panda.joint_poses(x) for x in timed.motion.evaluate(ts)[0]])
        Tj = joints[:, world.joint_of]  # (M, B, 4, 4)
        pts = np.einsum("mbij,bjv->mbvi", Tj[..., :3, :3], world.verts) + Tj[:, :, None, :3, 3]  # (M, B, V, 3)
        P = checker._centres(joints[[0, -1]], world)
        D = bounds.axis_distances(P, world.radii, joints[[0, -1]], world.moves)
        tv = timed.tv[i][None]
        axis = bounds.motion_bound(tv, D[:1], D[1:], world.rho_b)[0]
        assert np.all(np.linalg.norm(pts - pts[0], axis=-1).max(axis=(0, 2)) <= axis + 1e-9)
        R = Tj[[0, -1], :, :3, :3]
        moved = bounds.moved(P[:1], P[1:], R[:1], R[1:], world.radii)[0]
        assert np.all(np.linalg.norm(pts[-1] - pts[0], axis=-1).max(axis=1) <= moved + 1e-9)
        h = wt[i + 1] - wt[i]
        chord = bounds.chord_bound(moved[None], np.array([h]), speed[i][None], accel[i][None],
                                   bounds.reach(tv, D[:1], D[1:], world.rho_b), world.rho_b)[0]
        f = ((ts - ts[0]) / h)[:, None, None, None]
        off = np.linalg.norm(pts - (pts[0] + f * (pts[-1] - pts[0])), axis=-1).max(axis=(0, 2))
        assert np.all(2.0 * off <= chord - moved + 1e-9)
