"""Free places in the sink: where the next object can be set down, side by side, never on another.

The places form a grid over the sink's inner floor, computed from the floor's size, the object's
size and the room the open fingers need around it (:class:`executive.grasp_footprint.GraspFootprint`):

- along the fingers' closing axis, neighbouring places are ``reach + margin + half the block``
  apart (the fingers letting go of one block must not touch the next), and a place keeps the
  fingers' reach plus the margin from the walls;
- across it, neighbours are one block plus two margins apart, and a place keeps half a block
  plus the margin from the walls;
- the hand lets go turned as it was taught (its yaw in the sink frame snapped to the floor's
  axes), or turned by 90 degrees when that fits more places (a block is symmetric under it).

The sink's capacity is the number of places. A place is free when neither the block set down
there nor the fingers around it would touch an object already lying in the sink (an object
placed elsewhere by hand, or one that slid, takes the places it covers). Places are filled from
the back of the sink (+x) to its front, left to right, so the hand never reaches over a block it
has just set down towards the robot.

Stacking, only when asked for (:data:`STACK_MODES`): a place on top of an object lying in the
sink (:func:`stack_places`), at the height of its top as observed, square on it, up to
:data:`STACK_LEVELS` objects high; the floor's spacing keeps the fingers clear of the
neighbours there too. When stacking, places are filled far to near from the robot's base
(:func:`far_to_near`), so a stack already standing is never between the arm and the place it
reaches for. Whether the hand can set the object down at a place (beside a stack it may not:
it is wider than the fingers' room) is for the planner to say (:mod:`executive.place_check`).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from handloop.executive import geometry as g
from handloop.executive.grasp_footprint import MARGIN, SETTLE, GraspFootprint, grasp_blocked


FIT_TOLERANCE = 0.0005  # m: of the margins, this much may go to fitting one more row
ROUNDING = 1e-9  # m: how far a neighbour exactly at the grid's spacing may be off by rounding
STACK_MODES = ("never", "when_full", "always")
"""never: side by side only; when_full: on top of the lying objects once no floor place is free;
always: on top of a lying object first, on the floor when no top is free."""
STACK_LEVELS = 2  # objects one on another at most (two 4 cm blocks already rise 2 cm above 6 cm walls)
LEVEL_TOLERANCE = 0.25  # of an object's height: how far off its level a stacked object may lie
# A stacked place is this much above the top it goes on: the taught placedown ends a few mm above
# the floor, and the held object must keep the planner's clearance (3 mm) from the one below (the
# rule allows it to touch only the floor); let go, it drops the few millimetres onto it.
STACK_CLEARANCE = 0.004  # m


@dataclass(frozen=True)
class Place:
    """One place on the sink's floor: the object's centre ``(x, y)`` and yaw in the sink frame,
    and the yaw of the hand (the grasp frame) when it lets go there."""

    index: int
    x: float
    y: float
    yaw: float
    grasp_yaw: float
    z: float = 0.0  # how far above the floor the object's underside goes: the top of what it is set on
    on: str | None = None  # the object it is set on (stacking), None on the floor
    turn: float = 0.0  # rad: how far the place is turned from the grid's (by the object's symmetry)

    def T_sink(self) -> np.ndarray:
        """The object's pose in the sink frame: planar, raised by ``z`` (the frames keep the taught
        height above it)."""
        return g.planar(self.x, self.y, self.yaw, self.z)

    def turned(self, by: float) -> Place:
        """The same place with the object and the hand turned by ``by`` (rad) about its centre:
        under the object's symmetry the object ends at the same footprint, the hand comes in
        from another side."""
        return replace(self, yaw=self.yaw + by, grasp_yaw=self.grasp_yaw + by, turn=self.turn + by)

    def describe(self) -> str:
        where = f"on {self.on}, {self.z * 100:.1f} cm up" if self.on else "on the floor"
        deg = float(np.degrees(np.arctan2(np.sin(self.turn), np.cos(self.turn))))
        turned = f", turned {deg:.0f} deg" if abs(deg) > 0.5 else ""
        return f"place {self.index} at ({self.x * 100:.1f}, {self.y * 100:.1f}) cm {where}{turned}"


def _positions(half: float, keep: float, pitch: float, spread: bool = False) -> np.ndarray:
    """Centres spaced ``pitch`` apart, symmetric about 0, each at least ``keep`` inside ``half``.

    ``spread``: the room left over is shared out equally between the gaps and the two ends, so
    no neighbour and no wall is at exactly the least distance (the source's slots: blocks that
    settled a hair off them must still be graspable).
    """
    room = half - keep
    if room < 0:
        return np.zeros(0)
    # Half a millimetre of tolerance: a block taught a hair off square must not cost a row.
    n = int(np.floor((2 * room + FIT_TOLERANCE) / pitch)) + 1
    if spread:
        pitch += max(0.0, 2 * room - (n - 1) * pitch) / (n + 1)
    return (np.arange(n) - (n - 1) / 2) * pitch


def _grid(floor_half: tuple[float, float], fp: GraspFootprint, grasp_yaw: float, object_yaw: float,
          margin: float, spread: bool = False) -> list[Place]:
    """The places with the hand turned to ``grasp_yaw`` (a multiple of 90 deg in the sink frame)."""
    across_x = abs(np.sin(grasp_yaw)) > 0.5  # the closing axis (the grasp frame's y) lies along the sink's x
    R = np.array([[np.cos(object_yaw), -np.sin(object_yaw)], [np.sin(object_yaw), np.cos(object_yaw)]])
    extent = np.abs(R) @ (np.asarray(fp.size) / 2)  # the block's half extent along the sink's x and y
    closing, other = (0, 1) if across_x else (1, 0)
    pitch_c = fp.reach() + margin + extent[closing]
    pitch_o = 2 * extent[other] + 2 * margin
    # Spread only along the closing axis: across it a neighbour is two margins off the block and
    # farther off its narrower fingers.
    along = {closing: _positions(floor_half[closing], fp.reach() + margin, pitch_c, spread),
             other: _positions(floor_half[other], extent[other] + margin, pitch_o)}
    xs, ys = along[0][::-1], along[1]  # from the back (+x) to the front, then left to right
    return [Place(i, float(x), float(y), object_yaw, grasp_yaw)
            for i, (x, y) in enumerate((x, y) for x in xs for y in ys)]


def places(inner: tuple[float, float, float], fp: GraspFootprint, taught_grasp_yaw: float,
           grasp_to_object_yaw: float, margin: float = MARGIN, spread: bool = False) -> list[Place]:
    """Every place of the sink's grid (its capacity is their number).

    ``taught_grasp_yaw``: the hand's yaw in the sink frame when it let go in the demonstration;
    ``grasp_to_object_yaw``: the object's yaw relative to the hand (as it was grasped);
    ``spread``: share the room left over along the fingers' closing axis between the places and
    the walls (:func:`_positions`).
    """
    floor_half = (inner[0] / 2, inner[1] / 2)
    snapped = float(np.round(taught_grasp_yaw / (np.pi / 2)) * (np.pi / 2))
    best: list[Place] = []
    for turn in (0.0, np.pi / 2):  # as taught first: a turned block is only taken when it fits more
        yaw = snapped + turn
        grid = _grid(floor_half, fp, yaw, yaw + grasp_to_object_yaw, margin, spread)
        if len(grid) > len(best):
            best = grid
    return best


def place_turns(place: Place, symmetry: float) -> list[Place]:
    """``place`` at every turn of the object's ``symmetry`` (rad), as the grid has it first."""
    return [place.turned(k * symmetry) for k in range(int(round(2 * np.pi / symmetry)))]


def outline_in(T_frame_world: np.ndarray, T_world_object: np.ndarray, fp: GraspFootprint) -> np.ndarray:
    """An object's outline (4, 2) on the floor of a container, in that container's frame."""
    x, y, yaw = g.planar_of(T_frame_world @ T_world_object)
    return fp.block(x, y, yaw)


def place_taken(place: Place, fp: GraspFootprint, lying: dict[str, np.ndarray], margin: float = MARGIN,
                floor_half: tuple[float, float] = (np.inf, np.inf)) -> str | None:
    """Which object lying in the sink (id -> outline in the sink frame) takes ``place``, or None
    (or "a wall" when ``floor_half`` is given and the fingers would touch one: the grid keeps them
    off the walls at its own yaw, a place turned by 90 deg need not).

    The grid spaces neighbours exactly ``margin`` apart, and ``margin`` holds :data:`SETTLE` for
    the block that is still to settle. What lies there has settled already (it is observed where
    it came to rest), so only the block set down at ``place`` may still shift towards it: the
    block keeps the whole margin from what lies there, the fingers, which do not settle, keep it
    less :data:`SETTLE`. So a neighbour that came to rest up to :data:`SETTLE` off its place, as
    a block let go in physics does, leaves this place free (with the margin exact, a tenth of a
    millimetre towards it took a place from the fingers and ended the loop with the sink half
    full); the place check still plans the fingers there with the planner's clearance.
    """
    margin -= ROUNDING
    block = fp.block(place.x, place.y, place.yaw)
    for oid, outline in lying.items():
        if not g.convex_apart(block, outline, margin):
            return oid
    hit = grasp_blocked(fp, (place.x, place.y, place.grasp_yaw), floor_half, lying, margin - SETTLE)
    return hit.removeprefix("a finger would touch ") if hit else None


def free_places(all_places: list[Place], fp: GraspFootprint, lying: dict[str, np.ndarray],
                margin: float = MARGIN) -> list[Place]:
    """The places no lying object takes, in filling order."""
    return [p for p in all_places if place_taken(p, fp, lying, margin) is None]


def stack_places(grid: list[Place], objects: dict[str, np.ndarray], size: tuple[float, float, float],
                 floor_z: float, symmetry: float, levels: int = STACK_LEVELS) -> list[Place]:
    """Places on top of the objects lying in the sink (id -> pose in the sink frame), in filling order.

    An object offers its top when it stands upright on the floor or squarely on another object,
    nothing lies on it and fewer than ``levels`` objects stand in its stack. The place is square
    on it (its yaw, turned by the object's ``symmetry`` to the nearest of the grid's yaw) at the
    height of its top above the floor; the hand lets go turned as on the floor. Numbered after the
    grid's places, nearest the grid's filling order first (the back of the sink first).
    """
    if not grid:
        return []
    h = size[2]
    turn = grid[0].grasp_yaw - grid[0].yaw
    order = {(p.x, p.y): p.index for p in grid}
    tops = []
    for oid, T in objects.items():
        upright = abs(T[2, 2]) > np.cos(np.radians(10.0))
        underside = T[2, 3] - h / 2 - floor_z
        level = underside / h
        if not upright or abs(level - round(level)) > LEVEL_TOLERANCE or round(level) + 1 >= levels:
            continue
        x, y, yaw = g.planar_of(T)
        covered = any(o != oid and np.hypot(U[0, 3] - x, U[1, 3] - y) < max(size[:2]) and U[2, 3] > T[2, 3] + h / 2
                      for o, U in objects.items())
        if covered:
            continue
        yaw = float(yaw + np.round((grid[0].yaw - yaw) / symmetry) * symmetry)
        nearest = min(order, key=lambda p: np.hypot(p[0] - x, p[1] - y))
        tops.append((order[nearest], oid, x, y, yaw, underside + h))
    tops.sort()
    return [Place(len(grid) + k, float(x), float(y), yaw, yaw + turn, float(z) + STACK_CLEARANCE, oid)
            for k, (_, oid, x, y, yaw, z) in enumerate(tops)]


def far_to_near(candidates: list[Place], T_world_sink: np.ndarray) -> list[Place]:
    """``candidates`` ordered by the horizontal distance of their centres from the robot's base
    (the world's origin), farthest first; places as far keep their order.

    The arm reaches a place from its base. Filled far to near, every stack already standing, up
    to two objects high, is farther out than the place the hand goes to, never between it and
    the base, where the forearm and the hand coming down would pass over or beside it.
    """
    def distance(p: Place) -> float:
        x, y = (T_world_sink @ np.array([p.x, p.y, 0.0, 1.0]))[:2]
        return -round(float(np.hypot(x, y)), 6)  # rounded: equal distances keep the grid's order

    return sorted(candidates, key=distance)
