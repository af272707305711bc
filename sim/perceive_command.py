"""``handloop perceive`` and ``handloop bench perception`` with the sim's camera wired in.

The perception commands live in ``executive.perception.commands`` and take a ``scene_frames``
function for the ``--task/--config`` forms; ``executive`` may not import ``sim``, so the sim
hands its scene and renderer in from here.
"""

from __future__ import annotations

import argparse
from typing import Callable

import numpy as np

from handloop.executive.perception import commands
from handloop.executive.scene import Scene

add_perceive_arguments = commands.add_perceive_arguments
add_bench_arguments = commands.add_bench_arguments


def scene_frames(task: str, config: int | None) -> tuple[Scene, Callable[[], np.ndarray]]:
    """The scene of a task's configuration and a function rendering its camera."""
    from handloop.sim.configurations import scene_for
    from handloop.sim.render import render
    from handloop.sim.robot import SimRobot

    scene = scene_for(task, config)
    robot = SimRobot.from_scene(scene)
    return scene, lambda: render(robot)


def run_perceive(args: argparse.Namespace) -> int:
    return commands.run_perceive(args, scene_frames)


def run_bench(args: argparse.Namespace) -> int:
    return commands.run_bench(args, scene_frames)
