"""One robot model feeds kinematics, collision, planner limits and the world state: a second
model (the same arm with another home, joint limits and gripper range) is followed by all."""

from dataclasses import replace

import numpy as np
import pytest

from handloop.executive import geometry as g
from handloop.executive.motion.allowed import NONE
from handloop.executive.motion.collision import PlanningScene
from handloop.executive.motion.kinematics import ArmKinematics
from handloop.executive.motion.planner import TrajectoryPlanner
from handloop.executive.robot_model import PANDA, RobotModelError
from handloop.executive.scene import BlockSpec, ContainerSpec, Scene
from handloop.executive.segment import CartesianPath
from handloop.executive.world import WorldState

_LO, _HI = PANDA.q_min.copy(), PANDA.q_max.copy()
_LO[0], _HI[0] = 0.0, 0.6  # the base may only turn to the left
OTHER = replace(PANDA, name="panda_left", home=PANDA.home + np.array([0.2, 0, 0, 0, 0, 0, 0]),
                q_min=_LO, q_max=_HI, gripper_range=(0.0, 0.05))
TARGET = [0.3, -0.5, 0.3]  # to the right of the base: the Panda turns its base joint there


def _line(T0: np.ndarray, p1: list[float], n: int = 30, duration: float = 1.5) -> CartesianPath:
    s = np.linspace(0.0, 1.0, n)
    return CartesianPath("move.1", s * duration,
                         np.array([g.transform(T0[:3, :3], (1 - a) * T0[:3, 3] + a * np.asarray(p1)) for a in s]))


def _plan(robot):
    arm = ArmKinematics(robot)
    planner = TrajectoryPlanner(panda=arm)
    plan = planner.plan("move", [_line(arm.fk(robot.home), TARGET)], robot.home, PlanningScene.from_scene(Scene([], [])), NONE)
    return planner, np.concatenate([item.q for item in plan.items])


def test_the_planner_follows_the_robot_models_home_and_limits():
    panda_planner, q_panda = _plan(PANDA)
    other_planner, q_other = _plan(OTHER)
    assert np.allclose(other_planner.ik.home, OTHER.home) and np.allclose(other_planner.limits.q_min, OTHER.q_min)
    assert np.allclose(q_other[0], OTHER.home) and np.allclose(q_panda[0], PANDA.home)
    assert q_panda[:, 0].min() < -0.1  # the Panda's own solution leaves the other model's range ...
    assert q_other[:, 0].min() >= OTHER.q_min[0] + other_planner.limits.position_margin - 1e-3  # ... its planner's does not


def test_the_collision_model_and_world_state_follow_the_gripper_range_and_home():
    arm = ArmKinematics(OTHER)
    finger = OTHER.finger_links[0]
    assert np.allclose(arm.T_joint7_finger(finger, 0.08), arm.T_joint7_finger(finger, 0.05))
    assert not np.allclose(ArmKinematics().T_joint7_finger(finger, 0.08), arm.T_joint7_finger(finger, 0.08))
    scene = Scene([ContainerSpec("crate_a", "crate", (0.5, -0.25, 0.0))], [BlockSpec("block_1", inside="crate_a")])
    world = WorldState(scene, robot=OTHER)
    assert np.allclose(world.robot.q, OTHER.home) and world.robot.gripper_width == pytest.approx(0.05)
    assert world.robot_model is OTHER and WorldState(scene).robot.gripper_width == pytest.approx(0.08)


def test_a_robot_model_that_does_not_fit_together_is_refused():
    with pytest.raises(RobotModelError, match="home puts panda_joint1"):
        replace(PANDA, home=PANDA.home + np.array([3.0, 0, 0, 0, 0, 0, 0]))
    with pytest.raises(RobotModelError, match="gripper_range"):
        replace(PANDA, gripper_range=(0.05, 0.01))
    with pytest.raises(RobotModelError, match="gripper_speed must be > 0"):
        replace(PANDA, gripper_speed=0.0)
    with pytest.raises(RobotModelError, match="q_min must be 7 finite numbers"):
        replace(PANDA, q_min=np.zeros(6))
