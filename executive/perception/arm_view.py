"""Where the robot's own arm lies in the camera's picture, and what it covers there.

The camera looks down on the workspace from above the robot, so the arm can stand between it
and what a picture is to show: right after opening a box's lid the hand is over that box, and
the blocks in it are not seen (docs/objects.md, "Blocks from the camera"). A real cell knows
where its arm is from its joints, without looking; so does this module. The URDF's collision
meshes (convex, within about a millimetre of the visual ones), placed by forward kinematics at
the joints and the gripper opening, are projected through the camera model: a convex body's
image is the convex hull of its vertices' images, so the arm's silhouette is the union of one
hull per link (:class:`ArmView`).

What a picture is to show are places in the world: a container's inside from its floor to its
rim, a marker's printed square, a block's top (:func:`container_inside`, :func:`in_world`,
:func:`top_face`). Everything such a place holds lies on or above the table and below the
camera, and the arm cannot reach under the table, so an arm link drawn over a place in the
image stands between the camera and it; no depth test is needed. :meth:`ArmSilhouette.cover` says which links cover how much of it.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from typing import TYPE_CHECKING

import cv2
import numpy as np

from handloop.executive.perception.camera import CameraModel
from handloop.executive.robot_model import PANDA, RobotModel
from handloop.executive.scene import ContainerSpec

if TYPE_CHECKING:  # pinocchio and fcl load only when an arm is first projected (a tree validation starts without them)
    from handloop.executive.motion.kinematics import ArmKinematics

MARGIN_PX = 3.0  # the silhouette grown by this: meshes within ~1 mm of the visual, edges blurred by a pixel or two
NEAR_M = 0.02  # vertices nearer the camera than this (in its viewing direction) are not projected


@dataclass(frozen=True)
class Cover:
    """How much of a place in the picture the arm covers: the ``fraction`` of its image area
    (0 to 1) and the ``links`` drawn over it (URDF link names, base to hand)."""

    fraction: float
    links: tuple[str, ...]

    def __bool__(self) -> bool:
        return self.fraction > 0.0

    @property
    def share(self) -> str:
        """The fraction as words: ``all``, ``64 %`` (at least ``1 %``: a sliver is not nothing)."""
        return "all" if self.fraction >= 0.995 else f"{max(self.fraction * 100, 1):.0f} %"

    def describe(self, what: str) -> str:
        """A sentence part: ``the arm (panda_link7, panda_hand) covers 64 % of source's inside``."""
        return f"the arm ({', '.join(self.links)}) covers {self.share} of {what}"


@dataclass(frozen=True)
class ArmSilhouette:
    """The arm's image in one camera at one configuration: per link the convex hull (K, 2) of its
    projected vertices, in pixels, and the union of them grown by :data:`MARGIN_PX` as a mask."""

    camera: CameraModel
    hulls: tuple[tuple[str, np.ndarray], ...]
    mask: np.ndarray  # (height, width) uint8, 1 where the arm is drawn

    def cover(self, points_world: np.ndarray) -> Cover:
        """How much of the convex place spanned by ``points_world`` (N, 3) the arm covers in the picture."""
        pix = self.camera.project(np.asarray(points_world, float).reshape(-1, 3))
        region = np.zeros_like(self.mask)
        cv2.fillConvexPoly(region, cv2.convexHull(np.round(pix).astype(np.int32)), 1)
        area = int(region.sum())
        if area == 0:  # the place lies outside the picture: nothing of it to cover
            return Cover(0.0, ())
        covered = int(np.count_nonzero(region & self.mask))
        if covered == 0:
            return Cover(0.0, ())
        hull = cv2.convexHull(pix.astype(np.float32))
        grown = cv2.dilate(region, np.ones((2 * int(MARGIN_PX) + 1,) * 2, np.uint8))
        links = tuple(name for name, h in self.hulls if _overlaps(h, hull, grown))
        return Cover(covered / area, links)


def _overlaps(link: np.ndarray, region: np.ndarray, grown: np.ndarray) -> bool:
    """Whether a link's hull meets a place's hull (or comes within the margin of it)."""
    area, _ = cv2.intersectConvexConvex(link.astype(np.float32), region)
    if area > 0.0:
        return True
    m = np.zeros_like(grown)
    cv2.fillConvexPoly(m, np.round(link).astype(np.int32), 1)
    return bool(np.any(m & grown))


class ArmView:
    """The arm of a robot model as a camera sees it: :meth:`silhouette` at given joints."""

    def __init__(self, kinematics: ArmKinematics) -> None:
        from handloop.executive.motion.collision import urdf_collision_geoms

        self.kinematics = kinematics
        robot = kinematics.robot
        geoms = urdf_collision_geoms(kinematics.urdf)
        self._fingers = [(name, geoms[name]) for name in robot.finger_links if name in geoms]
        self._links = []  # (link, joint index, its vertices (3, V) in the joint's frame), base to hand
        for name, gs in geoms.items():
            if name in robot.finger_links:
                continue
            joint, T = kinematics.frame_in_joint(name)
            self._links.append((name, joint, _vertices(T, gs)))

    def silhouette(self, camera: CameraModel, q: np.ndarray, opening: float) -> ArmSilhouette:
        """The arm's image at joints ``q`` with the fingers ``opening`` metres apart."""
        joints = self.kinematics.joint_poses(np.asarray(q, float))
        last = len(joints) - 1
        placed = [(name, joints[j], V) for name, j, V in self._links]
        placed += [(name, joints[last], _vertices(self.kinematics.T_joint7_finger(name, opening), gs))
                   for name, gs in self._fingers]
        hulls = []
        mask = np.zeros((camera.height, camera.width), np.uint8)
        for name, T, V in placed:
            P = (T[:3, :3] @ V).T + T[:3, 3]
            depth = (camera.T_camera_world[2, :3] @ P.T) + camera.T_camera_world[2, 3]
            P = P[depth > NEAR_M]
            if len(P) < 3:
                continue
            hull = cv2.convexHull(camera.project(P).astype(np.float32))[:, 0]
            hulls.append((name, hull))
            cv2.fillConvexPoly(mask, np.round(hull).astype(np.int32), 1)
        mask = cv2.dilate(mask, np.ones((2 * int(MARGIN_PX) + 1,) * 2, np.uint8))
        return ArmSilhouette(camera, tuple(hulls), mask)


def _vertices(T_joint_link: np.ndarray, geoms) -> np.ndarray:
    """A link's collision vertices (3, V) in its joint's frame."""
    return np.hstack([(T_joint_link @ gm.T_body)[:3, :3] @ gm.points.T + (T_joint_link @ gm.T_body)[:3, 3:] for gm in geoms])


_per_thread = threading.local()


def arm_view(robot: RobotModel = PANDA) -> ArmView:
    """The :class:`ArmView` of a robot model, one per thread: reading the meshes takes a while, and
    its kinematics (one pinocchio ``Data``) must not be shared between threads."""
    from handloop.executive.motion.kinematics import ArmKinematics

    views: dict[str, ArmView] = _per_thread.__dict__.setdefault("views", {})
    if robot.name not in views:
        views[robot.name] = ArmView(ArmKinematics(robot))
    return views[robot.name]


def container_inside(spec: ContainerSpec, T_world: np.ndarray) -> np.ndarray:
    """The corners (8, 3) of a container's inside, from its floor up to its rim, in the world."""
    l, w, _ = spec.inner
    top = spec.outer[2]
    return in_world(np.array([[sx * l / 2, sy * w / 2, z] for sx in (-1, 1) for sy in (-1, 1) for z in (spec.floor_z, top)]),
                    T_world)


def in_world(points: np.ndarray, T_world: np.ndarray) -> np.ndarray:
    """Points (N, 3) given in a frame placed at ``T_world`` (a container's, a block's), in the world."""
    return (T_world[:3, :3] @ np.asarray(points, float).T).T + T_world[:3, 3]


def top_face(size: tuple[float, float, float], T_world: np.ndarray) -> np.ndarray:
    """The corners (4, 3) of a block's top face in the world (the print of its marker covers all of it)."""
    x, y, z = (s / 2 for s in size)
    return in_world(np.array([[-x, -y, z], [x, -y, z], [x, y, z], [-x, y, z]]), T_world)
