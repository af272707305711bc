"""Scene -> MjSpec -> MjModel: the table, containers, lids, blocks, markers, camera and the Panda.

Every consumer reads the same :class:`executive.scene.Scene`, and this module turns it into
MuJoCo bodies with names that contacts and observations can be reported by:

- ``table``: a geom of the world body, its top face at z = 0.
- A container ``c``: one static body ``c`` at the container's pose, one box geom per
  ``BoxPart`` named as the part (``c/floor``, ``c/wall_left``, ...).
- A box's lid: body ``c/lid_body`` hinged at ``T_hinge`` (joint ``c/hinge``, axis = hinge y,
  0 = closed, up to :data:`LID_OPEN_MAX` rad, past vertical so an opened lid rests open), geoms
  ``c/lid`` and ``c/handle``.
- A block ``b``: a free body ``b`` (free joint ``b/free``) with one box geom ``b``, standing at
  ``BlockSpec.T_container`` in its container. Only contact friction can move it: the model has no
  weld constraints and nothing is attached kinematically.
- ArUco markers: visual-only thin box geoms ``c/marker_<id>`` textured with the marker image;
  each block carries one over its top face, ``b/marker_<id>``
  (:func:`executive.perception.objects.object_markers`);
  the cell's reference markers on the table ``reference/marker_<id>``.
- Camera ``scene_camera`` from ``CameraSpec`` (MuJoCo looks along -z with y up; the spec is in
  the OpenCV convention, z forward and y down).
"""

from __future__ import annotations

import cv2
import mujoco
import numpy as np

from handloop.executive import geometry as g
from handloop.executive.perception import layout
from handloop.executive.perception.objects import object_markers
from handloop.executive.scene import BlockSpec, BoxPart, CameraSpec, ContainerSpec, MarkerSpec, Scene, SceneError
from handloop.sim import panda

CAMERA = "scene_camera"
TABLE = "table"
REFERENCE = "reference"  # owner name of the table's reference markers
LID_OPEN_MAX = 1.8  # rad: about 13 degrees past vertical, where the lid rests on its stop
LID_DAMPING = 0.02  # N m s/rad: a lid swings shut in about a second, not instantly
LID_DENSITY = 600.0  # kg/m^3, plywood
MARKER_PX_PER_CELL = 16
MARKER_HALF_THICKNESS = 0.0002  # m: the printed face floats 0.2 mm above the part
ENV_FRICTION = (0.8, 0.005, 0.0001)
BLOCK_FRICTION = (0.8, 0.01, 0.0001)
OFFSCREEN_SIZE = (1280, 960)

ROLE_RGBA = {
    "table": (0.55, 0.45, 0.35, 1.0),
    "floor": (0.30, 0.50, 0.75, 1.0),
    "wall": (0.35, 0.58, 0.85, 1.0),
    "board": (0.70, 0.55, 0.35, 1.0),
    "lip": (0.70, 0.55, 0.35, 1.0),
    "base": (0.60, 0.47, 0.30, 1.0),
    "lid": (0.80, 0.65, 0.40, 1.0),
    "handle": (0.25, 0.25, 0.25, 1.0),
    "tab": (0.95, 0.95, 0.95, 1.0),
}
BLOCK_RGBA = (0.90, 0.25, 0.20, 1.0)


def lid_body(container_id: str) -> str:
    return f"{container_id}/lid_body"


def hinge_joint(container_id: str) -> str:
    return f"{container_id}/hinge"


def block_joint(block_id: str) -> str:
    return f"{block_id}/free"


def marker_geom(container_id: str, marker_id: int) -> str:
    return f"{container_id}/marker_{marker_id}"


def _pos_quat(T: np.ndarray) -> tuple[list[float], list[float]]:
    return T[:3, 3].tolist(), g.matrix_to_quat(T[:3, :3]).tolist()


def _env_geom(body: mujoco.MjsBody, part: BoxPart, T: np.ndarray | None = None, density: float | None = None) -> mujoco.MjsGeom:
    """A box geom of the environment, named after the part, colliding with robot and blocks."""
    pos, quat = _pos_quat(part.T if T is None else T)
    geom = body.add_geom(
        name=part.name, type=mujoco.mjtGeom.mjGEOM_BOX, size=list(part.half), pos=pos, quat=quat,
        rgba=list(ROLE_RGBA.get(part.role, (0.6, 0.6, 0.6, 1.0))), friction=list(ENV_FRICTION),
    )
    geom.contype = panda.ENV_BIT
    geom.conaffinity = panda.ENV_BIT | panda.ROBOT_BIT
    if density is not None:
        geom.density = density
    return geom


def marker_image(marker_id: int, px_per_cell: int = MARKER_PX_PER_CELL) -> np.ndarray:
    """The printed marker: the DICT_4X4_50 image with a white quiet zone (grey, uint8)."""
    dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50)
    img = cv2.aruco.generateImageMarker(dictionary, marker_id, layout.CELLS * px_per_cell)
    pad = layout.QUIET_CELLS * px_per_cell
    return cv2.copyMakeBorder(img, pad, pad, pad, pad, cv2.BORDER_CONSTANT, value=255)


def marker_half_extent(marker: MarkerSpec) -> float:
    """Half the printed square's edge, quiet zone included (the black square's edge is ``size``)."""
    return 0.5 * layout.printed_size(marker.size)


def _add_marker(spec: mujoco.MjSpec, body: mujoco.MjsBody, name: str, marker: MarkerSpec) -> None:
    """A marker print: a visual-only thin box geom ``name`` on ``body`` at ``marker.T``, textured with its image."""
    texture = f"aruco_{marker.id}"
    if spec.texture(texture) is None:
        # On a box's +z face MuJoCo maps the image's columns to +x and its top row to +y, which
        # is MarkerSpec's convention (checked by rendering and detecting, tests/test_sim_scene.py).
        img = np.ascontiguousarray(marker_image(marker.id))
        rgb = np.repeat(img[:, :, None], 3, axis=2)
        tex = spec.add_texture(name=texture, type=mujoco.mjtTexture.mjTEXTURE_2D, width=img.shape[1], height=img.shape[0], nchannel=3)
        tex.data = rgb.tobytes()
        mat = spec.add_material(name=texture, rgba=[1, 1, 1, 1], specular=0.0, shininess=0.0)
        mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = texture
    h = marker_half_extent(marker)
    pos, quat = _pos_quat(marker.T)
    geom = body.add_geom(
        name=name, type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[h, h, MARKER_HALF_THICKNESS], pos=pos, quat=quat, material=texture, group=1,
    )
    geom.contype = 0
    geom.conaffinity = 0
    geom.mass = 0.0


def add_container(spec: mujoco.MjSpec, container: ContainerSpec) -> None:
    """A static container body with its parts, markers and (for a box) the hinged lid."""
    pos, quat = _pos_quat(container.T_world)
    body = spec.worldbody.add_body(name=container.id, pos=pos, quat=quat)
    for part in container.parts():
        _env_geom(body, part)
    for marker in container.markers:
        _add_marker(spec, body, marker_geom(container.id, marker.id), marker)
    if not container.has_lid:
        return
    pos, quat = _pos_quat(container.T_hinge)
    lid = body.add_body(name=lid_body(container.id), pos=pos, quat=quat)
    joint = lid.add_joint(name=hinge_joint(container.id), type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, 1, 0])
    joint.range = [0.0, LID_OPEN_MAX]
    joint.limited = mujoco.mjtLimited.mjLIMITED_TRUE
    joint.damping = [LID_DAMPING, 0.0, 0.0]
    joint.armature = 0.001
    for part in container.lid_parts():
        _env_geom(lid, part, density=LID_DENSITY)
    # The closed lid lies on the walls' tops; its joint stop holds it, not a contact.
    spec.add_exclude(bodyname1=container.id, bodyname2=lid_body(container.id))


def add_block(spec: mujoco.MjSpec, block: BlockSpec, container: ContainerSpec, marker: MarkerSpec | None = None) -> None:
    """A free block resting in its container (the only thing that can move it is contact), with
    ``marker`` printed on its top (visual only: the print has no mass and touches nothing)."""
    pos, quat = _pos_quat(container.T_world @ block.T_container(container))
    body = spec.worldbody.add_body(name=block.id, pos=pos, quat=quat)
    body.add_freejoint(name=block_joint(block.id))
    geom = body.add_geom(
        name=block.id, type=mujoco.mjtGeom.mjGEOM_BOX, size=[s / 2 for s in block.size],
        rgba=list(BLOCK_RGBA), friction=list(BLOCK_FRICTION), mass=block.mass, condim=4,
    )
    geom.contype = panda.ENV_BIT
    geom.conaffinity = panda.ENV_BIT | panda.ROBOT_BIT
    if marker is not None:
        _add_marker(spec, body, f"{block.id}/marker_{marker.id}", marker)


def add_camera(spec: mujoco.MjSpec, camera: CameraSpec) -> None:
    """The scene camera: OpenCV frame (z forward, y down) turned into MuJoCo's (-z forward, y up)."""
    T = camera.T_world
    R = T[:3, :3] @ np.diag([1.0, -1.0, -1.0])
    cam = spec.worldbody.add_camera(name=CAMERA, pos=T[:3, 3].tolist(), quat=g.matrix_to_quat(R).tolist(), fovy=camera.fovy_deg)
    cam.resolution = [camera.width, camera.height]


def add_lights(spec: mujoco.MjSpec) -> None:
    spec.visual.headlight.ambient = [0.35, 0.35, 0.35]
    spec.visual.headlight.diffuse = [0.3, 0.3, 0.3]
    spec.worldbody.add_light(
        name="sun", pos=[0.4, 0.0, 2.5], dir=[0.0, 0.0, -1.0], type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
        diffuse=[0.55, 0.55, 0.55], castshadow=False,
    )


def _check_names(scene: Scene) -> None:
    """Ids that the model's naming conventions could not tell apart are refused up front."""
    seen: set[str] = set()
    for kind, name in [("container", c.id) for c in scene.containers] + [("block", b.id) for b in scene.blocks]:
        if not name or "/" in name or name.startswith(panda.ROBOT_PREFIX) or name == TABLE:
            raise SceneError(f"{kind} id {name!r}: must be non-empty, without '/', not {TABLE!r} and not start with {panda.ROBOT_PREFIX!r}")
        if name in seen:
            raise SceneError(f"{kind} id {name!r} is used twice")
        seen.add(name)


def build_spec(scene: Scene) -> mujoco.MjSpec:
    """The MjSpec of the whole scene, the Panda at the world origin on the table top."""
    _check_names(scene)
    spec = panda.panda_spec()
    width, height = OFFSCREEN_SIZE
    spec.visual.global_.offwidth = max(width, scene.camera.width)
    spec.visual.global_.offheight = max(height, scene.camera.height)
    _env_geom(spec.worldbody, scene.table.part())
    for container in scene.containers:
        add_container(spec, container)
    for marker in scene.references:
        _add_marker(spec, spec.worldbody, marker_geom(REFERENCE, marker.id), marker)
    markers = object_markers(scene)
    for block in scene.blocks:
        add_block(spec, block, scene.container(block.inside), markers[block.id])
    add_camera(spec, scene.camera)
    add_lights(spec)
    return spec


def build_model(scene: Scene) -> mujoco.MjModel:
    """Compile the scene; a geometry the compiler rejects is reported with MuJoCo's reason."""
    spec = build_spec(scene)
    try:
        return spec.compile()
    except ValueError as e:
        raise ValueError(f"MuJoCo could not compile the scene: {e}") from None


# --- finding the built things again in a compiled model ---------------------------------

ENV, BLOCK, ROBOT = 0, 1, 2
"""Geom kinds: environment (table, containers, lids), blocks, robot."""


class ModelIndex:
    """Addresses of the robot, blocks, containers and lids in a model compiled by :func:`build_model`.

    ``labels[geom_label[g]]`` is what a contact on geom ``g`` is reported as: the body name for
    robot geoms (``panda_hand``, ``panda_leftfinger``), the geom name otherwise
    (``source/wall_left``, ``block_1``, ``table``).
    """

    def __init__(self, model: mujoco.MjModel) -> None:
        self.model = model
        joint = model.joint
        # Slices where the addresses are consecutive (they are for the Panda): cheaper to index.
        self.arm_qpos = _compact([joint(n).qposadr[0] for n in panda.ARM_JOINTS])
        self.arm_dof = _compact([joint(n).dofadr[0] for n in panda.ARM_JOINTS])
        self.finger_qpos = np.array([joint(n).qposadr[0] for n in panda.FINGER_JOINTS])
        self.finger_dof = np.array([joint(n).dofadr[0] for n in panda.FINGER_JOINTS])
        self.arm_act = _compact([model.actuator(n).id for n in panda.ARM_JOINTS])
        self.gripper_act = model.actuator(panda.GRIPPER_ACTUATOR).id
        self.tcp_site = model.site(panda.TCP_SITE).id
        self.arm_range = np.array([model.jnt_range[joint(n).id] for n in panda.ARM_JOINTS])
        self.finger_bodies = tuple(model.body(n).id for n in panda.FINGER_BODIES)

        self.blocks: dict[str, tuple[int, int, int]] = {}  # id -> (body, qpos adr, dof adr)
        self.lids: dict[str, tuple[int, int]] = {}  # container id -> (qpos adr, dof adr)
        for j in range(model.njnt):
            name = model.joint(j).name
            if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE and name.endswith("/free"):
                self.blocks[name[: -len("/free")]] = (int(model.jnt_bodyid[j]), int(model.jnt_qposadr[j]), int(model.jnt_dofadr[j]))
            elif name.endswith("/hinge"):
                self.lids[name[: -len("/hinge")]] = (int(model.jnt_qposadr[j]), int(model.jnt_dofadr[j]))
        self.containers: dict[str, int] = {}
        for b in range(1, model.nbody):
            name = model.body(b).name
            if model.body_parentid[b] == 0 and model.body_weldid[b] == 0 and name and not name.startswith(panda.ROBOT_PREFIX):
                self.containers[name] = b

        self.labels: list[str] = []
        label_of: dict[str, int] = {}
        self.geom_label = np.zeros(model.ngeom, dtype=np.int64)
        self.geom_kind = np.zeros(model.ngeom, dtype=np.int64)
        block_bodies = {body for body, _, _ in self.blocks.values()}
        for gi in range(model.ngeom):
            body = int(model.geom_bodyid[gi])
            bname = model.body(body).name
            if bname.startswith(panda.ROBOT_PREFIX):
                label, kind = bname, ROBOT
            else:
                label = model.geom(gi).name or bname or f"geom{gi}"
                kind = BLOCK if body in block_bodies else ENV
            if label not in label_of:
                label_of[label] = len(self.labels)
                self.labels.append(label)
            self.geom_label[gi] = label_of[label]
            self.geom_kind[gi] = kind
        self.label_kind = np.zeros(len(self.labels), dtype=np.int64)
        self.label_kind[self.geom_label] = self.geom_kind
        self.finger_labels = tuple(label_of[n] for n in panda.FINGER_BODIES)
        self.finger_names = frozenset(panda.FINGER_BODIES)
        self.geom_kind_list: list[int] = self.geom_kind.tolist()
        self.geom_label_list: list[int] = self.geom_label.tolist()


def _compact(idx: list[int]) -> slice | np.ndarray:
    """A slice for consecutive addresses, else an index array."""
    if all(b == a + 1 for a, b in zip(idx, idx[1:])):
        return slice(int(idx[0]), int(idx[-1]) + 1)
    return np.array(idx)
