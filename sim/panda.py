"""The Franka Emika Panda as a MuJoCo model: built from example-robot-data's URDF, with actuators.

The URDF is imported by MuJoCo itself (``MjSpec.from_string``) after two edits it cannot do
alone: the ``.dae`` visual meshes are dropped (MuJoCo reads STL, not COLLADA), and the mesh
file names point into the collision mesh folder. The collision STL meshes (convex hulls) are the
links' geometry for contacts and for rendering; the fingers keep the URDF's box collision
shapes, whose rubber tips become the grasping pads.

What is added on top of the URDF:
- joint armature on the arm (the motors' reflected inertia, which the URDF lacks; it also makes
  the 1 kHz torque loop stiffer without going unstable);
- torque motors on the seven arm joints, limited to the URDF efforts (87 / 12 Nm): the sim robot
  (``sim.robot``) closes a computed-torque loop around them every physics step;
- the gripper: both finger joints coupled by the URDF's mimic (an equality constraint), and one
  force motor on a fixed tendon whose length is the finger width, so the motor's force is the
  force each finger presses with;
- a ``tcp`` site between the fingertips (the URDF's ``panda_hand_tcp`` frame, 0.1034 m from the
  hand flange, z out of the hand), the same point the motion layer's inverse kinematics uses.

Collision bits: robot geoms have ``contype=ROBOT_BIT`` and ``conaffinity=ENV_BIT``, so the robot
touches the environment (``contype=ENV_BIT, conaffinity=ENV_BIT|ROBOT_BIT``) but never itself:
the Panda's own joint limits keep its links apart, and the convex hulls of neighbouring links
overlap at many ordinary poses.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import mujoco
import numpy as np

from handloop.executive.motion import kinematics
from handloop.executive.robot_model import PANDA

# Names and figures of the executive's robot model: the sim builds the same arm.
ARM_JOINTS: tuple[str, ...] = PANDA.arm_joints
FINGER_JOINTS: tuple[str, ...] = PANDA.finger_joints
FINGER_BODIES: tuple[str, ...] = PANDA.finger_links
HAND_BODY = PANDA.hand_links[0]
TCP_BODY = PANDA.tcp_frame
TCP_SITE = "tcp"
GRIPPER_TENDON = "panda_gripper_width"
GRIPPER_ACTUATOR = "panda_gripper"
ROBOT_PREFIX = "panda_"

HOME = PANDA.home.copy()
"""The motion layer's home posture (elbow up, hand above the table pointing down); the sim starts there."""

EFFORT_LIMITS = np.array([87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0])  # Nm, from the URDF
ARM_ARMATURE = np.array([0.1, 0.1, 0.1, 0.1, 0.05, 0.05, 0.05])  # kg m^2, reflected rotor inertia
MAX_WIDTH = PANDA.max_opening  # m, both fingers fully open
MAX_GRIPPER_FORCE = 70.0  # N per finger, the Franka hand's continuous force

# The fingers' rubber tips: the fourth collision box of each finger in the URDF.
PAD_COLLISION_INDEX = 3
PAD_FRICTION = (1.2, 0.02, 0.0001)  # sliding, torsional, rolling
PAD_SOLREF = (0.004, 1.0)  # stiff rubber: little sinking under a 20-70 N squeeze
PAD_SOLIMP = (0.95, 0.99, 0.001, 0.5, 2.0)
FINGER_DAMPING = 40.0  # N s/m per finger: integrated implicitly, keeps the force loop calm
FINGER_ARMATURE = 0.05  # kg

ROBOT_BIT = 2
ENV_BIT = 1
ROBOT_RGBA = (0.92, 0.92, 0.94, 1.0)
JOINT_RGBA = (0.25, 0.25, 0.28, 1.0)
PAD_RGBA = (0.15, 0.15, 0.15, 1.0)


class PandaModelError(RuntimeError):
    """The Panda description could not be found or imported."""


def panda_urdf_path() -> Path:
    """The Panda URDF shipped by example-robot-data: the motion layer's, so both use one model."""
    try:
        return Path(kinematics.urdf_path(PANDA))
    except FileNotFoundError as e:
        raise PandaModelError(str(e)) from None


def _urdf_for_mujoco(urdf: Path) -> str:
    """The URDF text with visuals dropped and mesh names resolved against the collision folder."""
    root = ET.parse(urdf).getroot()
    for link in root.findall("link"):
        for visual in link.findall("visual"):
            link.remove(visual)
    for mesh in root.iter("mesh"):
        mesh.set("filename", mesh.get("filename", "").rsplit("/", 1)[-1])
    meshdir = urdf.parent.parent / "meshes" / "collision"
    if not meshdir.is_dir():
        raise PandaModelError(f"no collision meshes next to {urdf} (expected {meshdir})")
    ext = ET.SubElement(root, "mujoco")
    # fusestatic off: the hand, the TCP frame and link8 stay bodies, so contacts name the hand.
    ET.SubElement(ext, "compiler", meshdir=str(meshdir), fusestatic="false", discardvisual="false")
    return ET.tostring(root, encoding="unicode")


def _style_geoms(spec: mujoco.MjSpec) -> None:
    """Name every robot geom after its body, set collision bits, and make the pads grip."""
    for body in spec.bodies:
        if not body.name.startswith(ROBOT_PREFIX):
            continue
        for i, geom in enumerate(body.geoms):
            geom.contype, geom.conaffinity = ROBOT_BIT, ENV_BIT
            geom.rgba = ROBOT_RGBA if body.name not in ("panda_link7", "panda_link0") else JOINT_RGBA
            geom.name = f"{body.name}/{i}"
            if body.name in FINGER_BODIES and i == PAD_COLLISION_INDEX:
                if geom.type != mujoco.mjtGeom.mjGEOM_BOX:
                    raise PandaModelError(f"{body.name}: collision {i} should be the rubber tip box, found {geom.type}")
                geom.name = f"{body.name}/pad"
                geom.friction = PAD_FRICTION
                geom.condim = 4
                geom.solref = PAD_SOLREF
                geom.solimp = PAD_SOLIMP
                geom.priority = 1  # the pad's contact parameters win against the block's
                geom.rgba = PAD_RGBA


def _add_actuation(spec: mujoco.MjSpec) -> None:
    """Arm torque motors, the coupled-finger tendon with its force motor, and the TCP site."""
    for name, effort, armature in zip(ARM_JOINTS, EFFORT_LIMITS, ARM_ARMATURE):
        joint = spec.joint(name)
        joint.armature = float(armature)
        act = spec.add_actuator(name=name, target=name, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        act.set_to_motor()
        act.ctrllimited = True
        act.ctrlrange = [-effort, effort]
    for name in FINGER_JOINTS:
        joint = spec.joint(name)
        joint.damping = [FINGER_DAMPING, 0.0, 0.0]
        joint.armature = FINGER_ARMATURE
    tendon = spec.add_tendon(name=GRIPPER_TENDON)
    for name in FINGER_JOINTS:
        tendon.wrap_joint(name, 1.0)
    act = spec.add_actuator(name=GRIPPER_ACTUATOR, target=GRIPPER_TENDON, trntype=mujoco.mjtTrn.mjTRN_TENDON)
    act.set_to_motor()
    act.ctrllimited = True
    act.ctrlrange = [-MAX_GRIPPER_FORCE, MAX_GRIPPER_FORCE]
    for eq in spec.equalities:  # the URDF mimic: finger 2 follows finger 1
        eq.name = "panda_finger_mimic"
        eq.solref = [0.005, 1.0]
    spec.body(TCP_BODY).add_site(name=TCP_SITE, size=[0.004, 0.0, 0.0], rgba=[1.0, 0.2, 0.2, 0.6], group=4)


def set_physics_options(spec: mujoco.MjSpec) -> None:
    """1 kHz physics with the solver settings that let friction hold a grasped block."""
    opt = spec.option
    opt.timestep = 0.001
    opt.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    opt.cone = mujoco.mjtCone.mjCONE_ELLIPTIC  # no pyramid approximation: less creep under friction
    opt.impratio = 10.0  # stiffer friction than normal: grasped blocks do not slide
    opt.iterations = 50
    opt.ls_iterations = 20


def panda_spec() -> mujoco.MjSpec:
    """A fresh MjSpec with the Panda standing at the world origin (its base on z = 0)."""
    urdf = panda_urdf_path()
    try:
        spec = mujoco.MjSpec.from_string(_urdf_for_mujoco(urdf))
    except ValueError as e:
        raise PandaModelError(f"MuJoCo could not import {urdf}: {e}") from None
    spec.modelname = "handloop"
    spec.compiler.degree = False
    set_physics_options(spec)
    _style_geoms(spec)
    _add_actuation(spec)
    return spec
