"""A block let go in physics comes to rest a little off its place: its neighbours stay free."""

from __future__ import annotations

import numpy as np
import pytest

from handloop.executive.grasp_footprint import CLEARANCE, SETTLE, GraspFootprint
from handloop.executive.sink_places import free_places, place_taken, places

FP = GraspFootprint((0.04, 0.04), 0.08)
INNER = (0.26, 0.24, 0.06)  # the loop's crate: 10 places


def _neighbours_across_the_fingers(grid):
    """Two places side by side along the fingers' closing axis (the sink's y with the hand square)."""
    a = grid[0]
    b = next(p for p in grid if p.index != a.index and abs(p.x - a.x) < 1e-9)
    return a, b


@pytest.mark.parametrize("off", [0.0001, 0.001, SETTLE - 0.0002])
def test_a_block_resting_up_to_settle_off_its_place_leaves_the_neighbour_free(off):
    grid = places(INNER, FP, 0.0, 0.0)
    a, b = _neighbours_across_the_fingers(grid)
    towards = np.sign(b.y - a.y)
    lying = {"block_1": FP.block(a.x, a.y + towards * off, a.yaw)}
    assert place_taken(b, FP, lying) is None
    assert len(free_places(grid, FP, lying)) == len(grid) - 1  # only its own place is taken


def test_a_block_resting_farther_off_than_settle_takes_the_neighbour_from_the_fingers():
    grid = places(INNER, FP, 0.0, 0.0)
    a, b = _neighbours_across_the_fingers(grid)
    towards = np.sign(b.y - a.y)
    lying = {"block_1": FP.block(a.x, a.y + towards * (SETTLE + 0.0005), a.yaw)}
    assert place_taken(b, FP, lying) == "block_1"


def test_the_fingers_keep_at_least_the_planners_clearance_from_what_lies_there():
    grid = places(INNER, FP, 0.0, 0.0)
    a, b = _neighbours_across_the_fingers(grid)
    towards = np.sign(b.y - a.y)
    lying = {"block_1": FP.block(a.x, a.y + towards * SETTLE, a.yaw)}
    assert place_taken(b, FP, lying) is None
    assert place_taken(b, FP, lying, margin=CLEARANCE + SETTLE + 0.0002) == "block_1"
