"""The sim's camera in one of the paper's configurations, as perception sees it."""

from __future__ import annotations

from typing import Callable

import numpy as np

from handloop.executive.scene import Scene


def configuration_camera(task: str, config: int | None) -> tuple[Scene, Callable[[], np.ndarray]]:
    """The scene of a task's configuration (with its true poses) and a function rendering its camera."""
    from handloop.sim.configurations import scene_for
    from handloop.sim.render import render
    from handloop.sim.robot import SimRobot

    scene = scene_for(task, config)
    robot = SimRobot.from_scene(scene)
    return scene, lambda: render(robot)
