"""The MuJoCo world: scenes, the sim robot, the paper's configurations, the scripted teacher."""

import os

# Offscreen rendering (camera images, videos) needs a GL backend chosen before mujoco loads.
os.environ.setdefault("MUJOCO_GL", "egl")
