"""Where along its pads the hand holds the object: the taught grasp slid along the fingers' width.

A parallel gripper holds a block between two pads; the pads are 22 mm wide across the closing
axis (:data:`executive.grasp_footprint.FINGER_WIDTH`, the TCP's x), the block's face is wider
(4 cm). The taught grasp holds the block near the pads' centre, but any grasp whose pads stay
wholly on the block's faces holds it as well: the hand may take it up to
``(face - pad) / 2`` off centre along the pads' width (9 mm for a 4 cm block, less
:data:`SLIDE_MARGIN`). That is a freedom of the grasp itself, not a new motion: the whole taught
approach and pickup are shifted by the slide (no turn, every taught height and shape kept), so
everything still comes from the demonstration, and the planner checks the shifted segment as any
other.

Why it is needed: a top-entry container can have something standing over its rim, as a box's
lid opened behind it. The hand is 20 cm long along the closing axis; turned with a block near
the back, its end swings out over the back wall, and at the grasp itself it meets the lid
(``empty_box``, layout seed 3: a block 5.2 cm behind the centre, turned 28 deg: hand and lid
touch at the grasp; slid 5 mm forward the hand keeps 4.0 mm, 3 mm required). Turning the hand
by the block's other symmetric yaw puts a finger on a wall; turning only the upper part of the
approach changes nothing at its end. The slide moves the hand without turning it.

The hand holds the block slid, so it lets go of it slid as well: the place steps are shifted
by the same offset, so the block, not the hand, lands where its place is.

Which slide: the centred (taught) one first, then the largest either way (:func:`slides`); the
loop's choice takes the first whose pick plans (:mod:`executive.object_loop`).
"""

from __future__ import annotations

import numpy as np

from handloop.executive import geometry as g
from handloop.executive.grasp_footprint import FINGER_WIDTH

SLIDE_MARGIN = 0.001  # m: the pads stay this far inside the block's face


def max_slide(size: tuple[float, ...], grasp_yaw: float, pad: float = FINGER_WIDTH) -> float:
    """How far (m) the hand may hold a block of ``size`` off centre along its pads' width, with
    the pads wholly on its faces: the block's extent along the hand's x (the taught grasp turned
    by ``grasp_yaw`` relative to the block), less a pad, halved, less :data:`SLIDE_MARGIN`."""
    c, s = abs(np.cos(grasp_yaw)), abs(np.sin(grasp_yaw))
    # Held square (the pads flat on two faces) the face across the pads is the side along the hand's x.
    face = size[0] if c >= s else size[1]
    return max(0.0, (face - pad) / 2 - SLIDE_MARGIN)


def slides(size: tuple[float, ...], grasp_yaw: float) -> tuple[float, ...]:
    """The slides (m, along the hand's x) to try: as taught (0) first, then the largest each way."""
    m = max_slide(size, grasp_yaw)
    return (0.0,) if m <= 0.0 else (0.0, -m, m)


def offset_in_object(grasp_yaw: float, slide: float) -> np.ndarray:
    """The hand's offset (x, y) in the object's frame when it holds it ``slide`` along its own x."""
    return slide * np.array([np.cos(grasp_yaw), np.sin(grasp_yaw)])


def slid(T_world_frame: np.ndarray, T_frame_object: np.ndarray, offset: np.ndarray) -> np.ndarray:
    """The frame ``T_world_frame`` of an object-relative segment moved so that every pose taught
    relative to the object at ``T_frame_object`` (planar) lands ``offset`` (x, y, in the object's
    frame) from where it would: a translation, the segment's shape and heights as taught."""
    shift = g.planar(float(offset[0]), float(offset[1]), 0.0)
    return T_world_frame @ T_frame_object @ shift @ g.inverse(T_frame_object)
