"""The scripted teacher: a human stand-in that demonstrates each task kind once in the sim.

In the paper (section 4.1) a person teleoperates the Panda with a VR controller: each movement
of the hand is executed by the robot, a button closes and opens the gripper, and the teacher's
input marks where a rule starts (section 3.3). This module plays that person in MuJoCo:

- **Where to reach** is the teacher's choice, made from the scene geometry the way a person
  looks at the containers: above the block, down around it, lift clear of the walls, across,
  down into the sink... (:func:`script`). These waypoints exist only here; reproduction uses
  nothing but what :mod:`skills.learn` extracts from the recorded demonstration.
- **How** is human: every reach takes a slightly different time (seeded), follows a skewed
  minimum-jerk profile and, in free space, a slightly bowed path; the teacher pauses after
  pressing a mark and before grasping, and the hand trembles (:class:`sim.teleop.Tremor`).
  How fast, how shaky, how it enters a container, turns and places the grasp, carries and lets
  go of the block, how it is sampled and whether it presses the marks at all is the teacher's
  :class:`~sim.styles.Style` (``scripted``, the teacher of the paper's experiments, by default).
- **The buttons**: the gripper button grasps with force (block, lid handle) or opens; the mark
  button is pressed at the start of each rule in the paper's order (``executive.rules.STEPS``),
  only the rules the task has. Pickup starts at the grasp, leave at the release.

The robot follows the hand through :class:`sim.teleop.Teleop` (differential IK, 1 kHz joint
targets into :meth:`sim.robot.SimRobot.set_joint_targets`); :class:`sim.recorder.Recorder`
writes down what the robot did. Physics is real: the block is held by friction, lids are swung
open by their handles. At the end the teacher checks with :func:`sim.judge.judge` that the task
really succeeded, and raises :class:`TeachError` if not: a demonstration of a failure is useless.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Union

import numpy as np

from handloop.executive import geometry as g
from handloop.executive.robot import Action
from handloop.executive.scene import BlockSpec, ContainerSpec, Scene
from handloop.sim import panda
from handloop.sim.builder import LID_OPEN_MAX
from handloop.sim.configurations import BLOCK, SINK, SOURCE, TASK_KINDS, scene_for
from handloop.sim.judge import Verdict, judge
from handloop.sim.observe import observe
from handloop.sim.recorder import Recorder
from handloop.sim.robot import SimClock, SimRobot
from handloop.sim.styles import SCRIPTED, Style
from handloop.sim.styles import style as named_style
from handloop.sim.teleop import CONTROL_DT, DifferentialIK, Reach, Teleop, Tremor, human_progress
from handloop.skills.demonstration import Demonstration

# --- what the teacher knows about the hand (measured on the Panda model, TCP frame) -----------
HAND_BELOW_TCP = 0.0374  # m: the hand body's lowest face, above the TCP along the approach axis
PAD_HALF_HEIGHT = 0.0095  # m: the finger pads reach this far beyond the TCP along the approach axis
OPEN_WIDTH = panda.MAX_WIDTH

# --- the teacher's choices ------------------------------------------------------------------
WALL_CLEARANCE = 0.0045  # m: the hand's underside stays this far above crate walls while grasping ...
TREMOR_MARGIN = 2.5  # ... plus this many times the hand's RMS tremor beyond ...
SCRIPTED_TREMOR = 0.0004  # ... the scripted teacher's (m)
LID_LIFT_CLEARANCE = 0.08  # m: ... or this, out of or into a box (its open lid stands beside the path)
LID_SWING = 0.2  # m: the move between boxes swings up and over by this much
ABOVE = 0.10  # m: the hand comes to a stop this far above where it will grasp or place
BLOCK_FORCE = 20.0  # N per finger on the block
HANDLE_FORCE = 15.0  # N per finger on a lid handle
SHELF_TILT = np.radians(45.0)  # the hand points into the shelf tilted this far down
SHELF_STANDOFF = 0.05  # m: in front of the shelf's front face before sliding in
SHELF_SLIDE_RAISE = 0.015  # m: slide in this much above the grasp (the pads clear the lip)
SHELF_OUT = 0.19  # m: the block is pulled out until the TCP is this far in front of the shelf's centre
SHELF_LIP_CLEARANCE = 0.012  # m: the block's underside clears the lip by this (the board is above)
SHELF_TOP_CLEARANCE = 0.03  # m: turned down in front of the shelf, the held block rises this far over its top
SHELF_GRIP_ABOVE_CENTRE = 0.007  # m: the TCP this far above the block's centre (the pads clear the floor)
SHELF_INSET = 0.004  # m: the TCP stops this much short of the block's centre (hand stays out)
HANDLE_ABOVE_LID = 0.021  # m: the TCP above the lid plate when pinching the handle
LID_OPEN_ANGLE = LID_OPEN_MAX - np.radians(1.5)  # swung past vertical to just short of its stop
LID_SHUT_ANGLE = -0.005  # rad: pressed just into its seat when closed
HANDLE_CLEAR_CLOSED = 0.05  # m: above a closed lid's handle the hand stops this high before and after
HANDLE_CLEAR_OPEN = 0.02  # m: ... along an open lid (its top edge is near), the pads just off the handle
HANDLE_DROP = 0.05  # m: ... having come down onto that point from this much above it
EDGE_GAP = 0.007  # m: the pads pass this far above an open lid's top edge
EDGE_APPROACH = 0.10  # m: the hand comes to the open lid's top edge from this far in front ...
EDGE_RISE = 0.03  # m: ... and this much higher
EDGE_LEAN = np.radians(15.0)  # the hand leans over an open lid's top edge by this much ...
OFF_LEAN = np.radians(10.0)  # ... and this much just off the handle of an open lid
HANDLE_FACE_GAP = 0.005  # m: extra distance from an open lid's face when sliding along it
LID_TEMPO_MIN = 1.0  # a lid's arc is swung no faster than its nominal duration, whatever the teacher's tempo
# (How fast the hand moves and turns, how it trembles, pauses, enters, grasps and lets go, and
# how high it carries the block, is the teacher's style: sim.styles.)
BIG_TURN = np.radians(150.0)  # a hand turn beyond this is made in two reaches, the way the wrist can go
OVERSHOOT_MAX = 0.04  # m: the longest overshoot of a free move
GRIPPER_TIMEOUT = 3.0  # s
FOLLOW_TOLERANCE = 0.003  # m: the robot's command lags the hand by less than this after a move
FOLLOW_ANGLE = np.radians(1.5)
CATCH_UP_TIMEOUT = 1.0  # s the teacher waits for the robot before giving up


class TeachError(RuntimeError):
    """The scripted teacher could not demonstrate the task (the message says where and why)."""


# --- the teacher's actions ------------------------------------------------------------------
PoseSource = Union[np.ndarray, Callable[[], np.ndarray]]


@dataclass(frozen=True)
class MoveTo:
    """Move the hand to ``pose`` (world) in about ``seconds``.

    ``free`` moves sweep with a human bow; precise ones go straight. ``rise`` and ``drop``
    swing the path over things: it leaves the start heading up towards a point ``rise`` above
    it, and comes down onto the goal from ``drop`` above it (a cubic Bezier curve).
    ``pose`` may be a callable, evaluated when the move starts (what the teacher sees then).
    """

    pose: PoseSource
    seconds: float
    free: bool = False
    rise: float = 0.0
    drop: float = 0.0
    what: str = ""


@dataclass(frozen=True)
class LidArc:
    """Swing the lid of ``container`` (its handle held) to ``angle`` along the hinge's arc."""

    container: str
    angle: float
    seconds: float
    grip: np.ndarray  # the TCP's pose in the lid frame while it holds the handle


@dataclass(frozen=True)
class Pause:
    seconds: float


@dataclass(frozen=True)
class Brace:
    """For fine work the teacher rests the forearm (``on``), or lifts it again: a hand trembling
    more than the scripted teacher's trembles only as much as that while it is rested."""

    on: bool


@dataclass(frozen=True)
class Mark:
    """The segment-mark button: rule ``step`` starts now."""

    step: str


@dataclass(frozen=True)
class Grasp:
    """The gripper button: close on ``what``, ``width`` wide, with ``force`` per finger."""

    width: float
    force: float
    what: str


@dataclass(frozen=True)
class Open:
    """The gripper button again: open the fingers (letting go of what they hold)."""

    what: str
    width: float = OPEN_WIDTH


Step = Union[MoveTo, LidArc, Pause, Brace, Mark, Grasp, Open]


# --- the teacher as a person ----------------------------------------------------------------
@dataclass
class Person:
    """Human variability, drawn from one seed: durations, speed profiles, bows and pauses,
    within the ranges of the teacher's :class:`~sim.styles.Style`."""

    rng: np.random.Generator
    style: Style = SCRIPTED
    tremor: Tremor = field(init=False)

    def __post_init__(self) -> None:
        st = self.style
        self.tremor = Tremor(self.rng, amplitude=st.tremor_mm / 1000.0, angle=np.radians(st.tremor_deg),
                             f_lo=st.tremor_hz[0], f_hi=st.tremor_hz[1])

    def seconds(self, nominal: float) -> float:
        return nominal * float(self.rng.uniform(0.85, 1.2))

    def skew(self) -> float:
        return float(self.rng.uniform(*self.style.skew))

    def braced(self) -> float:
        """The tremor's gain while the hand is braced: down to the scripted teacher's level."""
        return min(1.0, 1000.0 * SCRIPTED_TREMOR / self.style.tremor_mm) if self.style.tremor_mm > 0 else 1.0

    def pause(self, nominal: float) -> float:
        lo, hi = self.style.pause_limits
        return float(np.clip(nominal * self.style.pause_scale * float(self.rng.uniform(0.7, 1.4)), lo, hi))

    def bow(self, p0: np.ndarray, p1: np.ndarray) -> np.ndarray:
        """A sweeping move bulges up and a little sideways: a few percent of its length."""
        d = p1 - p0
        n = float(np.linalg.norm(d))
        if n < 1e-6:
            return np.zeros(3)
        side = np.cross(d / n, [0.0, 0.0, 1.0])
        side = side / np.linalg.norm(side) if np.linalg.norm(side) > 1e-6 else np.zeros(3)
        up = np.array([0.0, 0.0, 1.0])
        return n * (float(self.rng.uniform(0.03, 0.08)) * up + float(self.rng.uniform(-0.03, 0.03)) * side)


# --- where the teacher reaches: hand poses from the scene geometry ------------------------------
def _rot_y(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def hand_down(container: ContainerSpec, yaw: float = 0.0, lean: float = 0.0) -> np.ndarray:
    """Hand pointing down, fingers closing along the container's y axis (turned by ``yaw``).

    ``lean`` tilts the fingertips towards the container's back (+x) by that angle (rad).
    """
    return container.T_world[:3, :3] @ g.rot_z(yaw) @ _rot_y(-lean) @ np.diag([1.0, -1.0, -1.0])


def hand_into_shelf(shelf: ContainerSpec, tilt: float = SHELF_TILT) -> np.ndarray:
    """Hand pointing into the shelf (+x of its frame), tilted down by ``tilt``, fingers along y."""
    level = np.column_stack([[0.0, 0.0, 1.0], [0.0, -1.0, 0.0], [1.0, 0.0, 0.0]])
    return shelf.T_world[:3, :3] @ _rot_y(tilt) @ level


def _in(container: ContainerSpec, R: np.ndarray, p_container: np.ndarray) -> np.ndarray:
    """World pose with rotation ``R`` (world) at point ``p_container`` of the container frame."""
    return g.transform(R, (container.T_world @ np.append(p_container, 1.0))[:3])


def _up(T: np.ndarray, dz: float) -> np.ndarray:
    out = T.copy()
    out[2, 3] += dz
    return out


def wall_top(container: ContainerSpec) -> float:
    return container.floor_z + container.inner[2]


def _clearance(container: ContainerSpec, style: Style) -> float:
    return max(LID_LIFT_CLEARANCE, style.lift_clearance) if container.has_lid else style.lift_clearance


@dataclass(frozen=True)
class Choices:
    """What one teacher of a style chose for this demonstration (drawn once from its own seed):
    where on the block it grasps and which way it leans into the containers."""

    style: Style = SCRIPTED
    grasp_offset: tuple[float, float] = (0.0, 0.0)  # m, in the block's plane (container x, y)
    entry_sign: float = 1.0  # the slanted descent comes from +x or -x of the hand

    @classmethod
    def draw(cls, style: Style, seed: int) -> Choices:
        rng = np.random.default_rng([seed, 0xC401])
        a = float(rng.uniform(0.0, 2 * np.pi))
        r = style.grasp_offset_mm / 1000.0 * float(np.sqrt(rng.uniform(0.25, 1.0)))
        return cls(style, (r * np.cos(a), r * np.sin(a)), float(rng.choice([-1.0, 1.0])))


def _entry(T: np.ndarray, height: float, choices: Choices, container: ContainerSpec) -> np.ndarray:
    """The pose ``height`` above ``T`` from which a descent to ``T`` leans by the style's entry
    angle, along the hand's x axis (the fingers straddle the block along its y).

    Into a box the slant comes from its front whatever side the teacher favours: its open lid
    stands at the back.
    """
    out = _up(T, height)
    lean = np.tan(np.radians(choices.style.entry_deg))
    side = choices.entry_sign
    if container.has_lid and side * float(T[:3, 0] @ container.T_world[:3, 0]) > 0:
        side = -side
    out[:3, 3] += side * lean * height * T[:3, 0] * np.array([1.0, 1.0, 0.0])
    return out


def grasp_height(container: ContainerSpec, block: BlockSpec, tremor: float = 0.0) -> float:
    """TCP height (container frame) for a top-down grasp: low on the block, hand above the walls.

    :data:`WALL_CLEARANCE` is chosen for the scripted teacher's 0.4 mm tremor; a hand trembling
    more (``tremor`` m RMS) keeps :data:`TREMOR_MARGIN` times the excess more clearance over the
    walls, as far as the pads still hold the block.
    """
    centre = container.floor_z + block.size[2] / 2
    top = container.floor_z + block.size[2]
    over_walls = wall_top(container) + WALL_CLEARANCE + TREMOR_MARGIN * max(0.0, tremor - SCRIPTED_TREMOR) - HAND_BELOW_TCP
    return min(max(centre, over_walls), top - PAD_HALF_HEIGHT - 0.002)


@dataclass(frozen=True)
class Pick:
    """The approach and pickup of a script, and how the hand holds the block afterwards."""

    steps: list[Step]
    T_block_tcp: np.ndarray  # the grasp: the TCP in the frame of the block (as it stood)
    yaw: float = 0.0  # rad: how far the hand is turned about the vertical against the block's own yaw


def _block_pose(container: ContainerSpec, block: BlockSpec) -> np.ndarray:
    return container.T_world @ block.T_container(container)


def _held(block: BlockSpec, T_block_tcp: np.ndarray, R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """With the hand at orientation ``R`` holding the block by ``T_block_tcp``: the block's
    corners (8, 3) and centre (3,) relative to the TCP, in world axes."""
    T_tcp_block = g.inverse(T_block_tcp)
    corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]) * np.asarray(block.size) / 2
    return (R @ (T_tcp_block[:3, :3] @ corners.T + T_tcp_block[:3, 3:4])).T, R @ T_tcp_block[:3, 3]


def pick_from_above(source: ContainerSpec, block: BlockSpec, choices: Choices = Choices()) -> Pick:
    """Approach and pickup from a crate or an open box: down around the block, lift it clear."""
    x, y, yaw = block.offset
    R = hand_down(source, yaw + np.radians(choices.style.grasp_yaw_deg))
    z = grasp_height(source, block, choices.style.tremor_mm / 1000.0)
    dx, dy = choices.grasp_offset
    grasp = _in(source, R, np.array([x + dx, y + dy, z]))
    lift = source.inner[2] + _clearance(source, choices.style)  # the block's underside rises from the floor to above the walls
    return Pick([
        Mark("approach"), Pause(0.3),
        MoveTo(_entry(grasp, ABOVE, choices, source), 1.8, free=True, what="above the block"),
        # Down between the walls is fine work: the teacher rests the forearm for it.
        Brace(True), MoveTo(grasp, 1.1, what="down around the block"),
        Pause(0.55),
        Mark("pickup"), Grasp(block.size[1], BLOCK_FORCE, block.id), Pause(0.25), Brace(False),
        MoveTo(_up(grasp, lift), 1.0, what="lift clear of the walls"),
    ], g.inverse(_block_pose(source, block)) @ grasp, np.radians(choices.style.grasp_yaw_deg))


def pick_from_shelf(shelf: ContainerSpec, block: BlockSpec, choices: Choices = Choices()) -> Pick:
    """Approach and pickup from a shelf: in at block height, grasp, lift over the lip, pull out."""
    R = hand_into_shelf(shelf)
    x, y, _ = block.offset
    y += choices.grasp_offset[1]  # across the shelf; in and out is the inset's business
    z = shelf.floor_z + block.size[2] / 2 + SHELF_GRIP_ABOVE_CENTRE
    front = -(shelf.inner[0] / 2 + shelf.wall)
    grasp = _in(shelf, R, np.array([x - SHELF_INSET, y, z]))
    slide = _in(shelf, R, np.array([x - SHELF_INSET, y, z + SHELF_SLIDE_RAISE]))
    before = _in(shelf, R, np.array([front - SHELF_STANDOFF, y, z + SHELF_SLIDE_RAISE]))
    lift = shelf.lip + SHELF_LIP_CLEARANCE
    lifted = _up(grasp, lift)
    out = _in(shelf, R, np.array([-SHELF_OUT, y, z + lift]))
    T_block_tcp = g.inverse(_block_pose(shelf, block)) @ grasp
    down = hand_down(shelf)
    lowest = _held(block, T_block_tcp, down)[0][:, 2].min()
    top = (shelf.T_world @ np.array([0.0, 0.0, shelf.outer[2], 1.0]))[2]
    turned = g.transform(down, out[:3, 3])
    turned[2, 3] = max(out[2, 3], top + SHELF_TOP_CLEARANCE - lowest)
    return Pick([
        Mark("approach"), Pause(0.3),
        MoveTo(_up(before, 0.12), 2.0, free=True, what="high in front of the shelf"),
        MoveTo(before, 1.2, what="down to the compartment"),
        MoveTo(slide, 1.4, what="slide into the shelf"),
        MoveTo(grasp, 0.7, what="down around the block"),
        Pause(0.55),
        Mark("pickup"), Grasp(block.size[1], BLOCK_FORCE, block.id), Pause(0.25),
        MoveTo(lifted, 0.8, what="lift over the lip"),
        MoveTo(out, 1.4, what="pull straight out"),
        # Out in front of the shelf the hand turns to point down (as over a crate) and rises
        # until the block hanging from it clears the shelf's top.
        MoveTo(turned, 1.3, what="turn the hand down and up over the shelf's height"),
    ], T_block_tcp)


PICKS: dict[str, Callable[..., Pick]] = {"pick_from_above": pick_from_above, "pick_from_shelf": pick_from_shelf}
"""The teacher's routines for taking a block out, by the name a container kind's registry entry
gives (``executive.container_kinds.ContainerKind.teacher``)."""


def place_into(sink: ContainerSpec, block: BlockSpec, T_block_tcp: np.ndarray, over: float = 0.0,
               choices: Choices = Choices(), yaw: float = 0.0) -> list[Step]:
    """Move, placedown and leave into a crate or an open box.

    Over the sink's middle the hand points down (turned as the block stood in the source) and
    still holds the block as it grasped it; it goes down until the block's lowest corner is
    the style's ``release_drop`` above the floor, or the hand just above the walls. A block taken from the
    shelf with the leaning hand hangs tilted then: let go, it tips onto its face, as a person's
    would. ``over``: the move swings up by this much and comes down onto the sink (a cubic
    curve) instead of a plain bowed sweep. ``yaw``: the hand stays turned this far against the
    block (as it grasped it).
    """
    R = hand_down(sink, block.offset[2] + yaw)
    held, centre = _held(block, T_block_tcp, R)
    drop = choices.style.release_drop
    z_floor = sink.floor_z + drop - held[:, 2].min()  # TCP height (sink frame) putting the corner there
    z_walls = wall_top(sink) + WALL_CLEARANCE - HAND_BELOW_TCP
    place = _in(sink, R, np.array([0.0, 0.0, max(z_floor, z_walls)]))
    place[:2, 3] -= centre[:2]  # the block's centre, not the TCP, over the sink's middle
    above = _entry(place, wall_top(sink) + _clearance(sink, choices.style) + 0.02 - (sink.floor_z + drop), choices,
                   sink)
    return [
        Mark("move"), Pause(0.2),
        MoveTo(above, 2.0, free=True, rise=over, drop=over, what="across to above the sink"),
        Mark("placedown"), Pause(0.25),
        MoveTo(place, 1.1, what="down into the sink"),
        Pause(0.4),
        Mark("leave"), Open("the block"), Pause(0.25),
        MoveTo(_up(place, ABOVE), 0.9, what="up out of the sink"),
    ]


class Handle:
    """Where the teacher's hand goes around the handle of a box's lid, at any lid angle.

    The hand points down and pinches the handle across its width (along the hinge axis), so
    the handle can turn between the pads while the hand keeps its orientation.
    """

    def __init__(self, box: ContainerSpec) -> None:
        self.box = box
        part = next(p for p in box.lid_parts() if p.role == "handle")
        self.width = 2 * part.half[1]
        p = part.T[:3, 3].copy()
        p[2] = box.wall + HANDLE_ABOVE_LID
        self.grip = g.transform(np.diag([1.0, -1.0, -1.0]), p)  # TCP in the lid frame
        self.plate_length = 2 * (box.inner[0] / 2 + box.wall)

    def lid(self, angle: float) -> np.ndarray:
        """``T_world_lid`` at a lid angle."""
        return self.box.T_world @ self.box.T_hinge @ self.box.T_hinge_lid(angle)

    def pose(self, angle: float) -> np.ndarray:
        """The gripping pose: TCP at the handle, the hand pointing down."""
        return g.transform(hand_down(self.box), (self.lid(angle) @ self.grip)[:3, 3])

    def off(self, angle: float) -> np.ndarray:
        """Where the hand is when it has just let go of (or is about to take) the handle.

        On a closed lid the fingers come straight down onto it; on an open, nearly upright lid
        they slide along the plate (towards its free edge, a few millimetres off its face), so
        that they never sweep through it.
        """
        R = self.lid(angle)[:3, :3]
        if angle > np.radians(45.0):
            away = HANDLE_CLEAR_OPEN * (R @ [-1.0, 0.0, 0.0]) + HANDLE_FACE_GAP * (R @ [0.0, 0.0, 1.0])
        else:
            away = HANDLE_CLEAR_CLOSED * (R @ [0.0, 0.0, 1.0])
        T = self.pose(angle)
        T[:3, 3] += away
        if angle > np.radians(45.0):
            # Leaning a little keeps the arm off full stretch: the handle is far out there.
            T[:3, :3] = hand_down(self.box, lean=OFF_LEAN)
        return T

    def over_edge(self, angle: float) -> np.ndarray:
        """Above :meth:`off` with the pads just over the open lid's top edge.

        The hand leans over the edge like a person reaching over a wall: it keeps the wrist
        closer to the robot (an open lid's handle is near the edge of the Panda's reach).
        """
        T = self.off(angle)
        edge = self.lid(angle) @ np.array([-self.plate_length, 0.0, self.box.wall, 1.0])
        T[2, 3] = max(T[2, 3], edge[2] + PAD_HALF_HEIGHT + EDGE_GAP)
        T[:3, :3] = hand_down(self.box, lean=EDGE_LEAN)
        return T

    def before_edge(self, angle: float) -> np.ndarray:
        """In front of :meth:`over_edge` (towards the box's front), clear of the lid."""
        T = self.over_edge(angle)
        T[:3, 3] -= EDGE_APPROACH * self.box.T_world[:3, 0]
        T[2, 3] += EDGE_RISE
        return T


def swing_lid(box: ContainerSpec, angle_now: Callable[[], float], to: float, mark: str) -> list[Step]:
    """Pre/post rule of a box: grasp the handle, swing the lid along the hinge arc, let go, retreat.

    A closed lid's handle is approached from above; an open lid stands nearly upright, so the
    hand comes from the front, over its top edge and down behind it to the handle (and leaves
    the same way after opening it).
    """
    h = Handle(box)
    edge_in = [
        MoveTo(lambda: h.before_edge(angle_now()), 1.9, free=True, what=f"in front of the lid of {box.id}"),
        MoveTo(lambda: h.over_edge(angle_now()), 0.8, what=f"over the top edge of the lid of {box.id}"),
        MoveTo(lambda: h.off(angle_now()), 0.5, what=f"behind the lid of {box.id}"),
    ]
    closing = to < np.radians(45.0)
    steps: list[Step] = [Mark(mark), Pause(0.3)]
    if closing:
        steps += edge_in
    else:
        steps += [MoveTo(lambda: h.off(angle_now()), 1.9, drop=HANDLE_DROP, what=f"above the handle of {box.id}")]
    steps += [
        MoveTo(lambda: h.pose(angle_now()), 1.0, what=f"onto the handle of {box.id}"),
        # Pinching a handle fixed to the lid is fine work: the teacher rests the forearm (a
        # hand's full tremor would shake the fingers against the handle, which does not give way).
        Brace(True), Pause(0.45),
        Grasp(h.width, HANDLE_FORCE, f"the handle of {box.id}"), Pause(0.2),
        LidArc(box.id, to, 2.6, h.grip),
        Pause(0.3),
        Open(f"the handle of {box.id}"), Brace(False), Pause(0.2),
        MoveTo(lambda: h.off(angle_now()), 0.9, what=f"off the handle of {box.id}"),
    ]
    if not closing:
        steps += [
            MoveTo(lambda: h.over_edge(angle_now()), 0.5, what=f"up over the top edge of the lid of {box.id}"),
            MoveTo(lambda: h.before_edge(angle_now()), 0.8, what=f"away in front of the lid of {box.id}"),
        ]
    return steps


def script(task: str, scene: Scene, T_home: np.ndarray, lid_angle: Callable[[str], float],
           choices: Choices = Choices()) -> list[Step]:
    """Everything the teacher does for one task kind, from the HOME pose back to it."""
    if task not in TASK_KINDS:
        raise TeachError(f"the scripted teacher knows no task {task!r} (tasks: {', '.join(TASK_KINDS)})")
    source, sink, block = scene.container(SOURCE), scene.container(SINK), scene.block(BLOCK)
    steps: list[Step] = [Pause(0.5)]
    if task == "box_to_box":
        steps += swing_lid(sink, lambda: lid_angle(SINK), LID_OPEN_ANGLE, "pre_sink")
        steps += swing_lid(source, lambda: lid_angle(SOURCE), LID_OPEN_ANGLE, "pre_source")
    pick = PICKS[source.kind_entry.teacher](source, block, choices)
    steps += pick.steps
    # Between two boxes the open lids stand beside the way: the block goes up and over.
    steps += place_into(sink, block, pick.T_block_tcp, over=LID_SWING if source.has_lid or sink.has_lid else 0.0,
                        choices=choices, yaw=pick.yaw)
    if task == "box_to_box":
        steps += swing_lid(sink, lambda: lid_angle(SINK), LID_SHUT_ANGLE, "post_sink")
        steps += swing_lid(source, lambda: lid_angle(SOURCE), LID_SHUT_ANGLE, "post_source")
    steps += [Mark("safemove"), Pause(0.25), MoveTo(T_home, 2.0, free=True, what="back home"), Pause(0.6)]
    return steps


# --- running the script in the sim ----------------------------------------------------------
class Teacher:
    """Performs a script in the sim through teleoperation while the recorder writes it down."""

    def __init__(self, sim: SimRobot, person: Person, progress: Callable[[str], None] | None = None,
                 seed: int = 0) -> None:
        self.sim, self.person, self.progress = sim, person, progress
        self.style = person.style
        self.clock = SimClock(sim)
        self.recorder = Recorder(sim, self.style.rate_hz, self.style.jitter, seed=seed, marks=self.style.marks)
        self.ik = DifferentialIK(sim.model)
        self.teleop = Teleop(sim, self.clock, self.ik, person.tremor, on_step=self.recorder.on_step)
        self.step = "start"

    def lid_angle(self, container: str) -> float:
        return observe(self.sim).lid_angles[container]

    def perform(self, steps: list[Step]) -> None:
        for s in steps:
            if isinstance(s, Mark):
                self.step = s.step
                self.recorder.mark(s.step)
                if self.progress:
                    self.progress(f"{s.step} (t={self.sim.time:.1f} s)")
            elif isinstance(s, Pause):
                self.teleop.hold(self.person.pause(s.seconds))
            elif isinstance(s, Brace):
                self.teleop.steady = self.person.braced() if s.on else 1.0
            elif isinstance(s, MoveTo):
                self._move(s)
            elif isinstance(s, LidArc):
                self._arc(s)
            elif isinstance(s, Grasp):
                self._grasp(s)
            elif isinstance(s, Open):
                self._open(s)
            self._check_arm(s)

    def _move(self, s: MoveTo) -> None:
        T0 = self.teleop.target
        T1 = s.pose() if callable(s.pose) else s.pose
        p0, p1 = T0[:3, 3], T1[:3, 3]
        controls = None
        if s.rise > 0 or s.drop > 0:
            c1 = p0 + [0.0, 0.0, s.rise] if s.rise > 0 else p0 + (p1 - p0) / 3
            c2 = p1 + [0.0, 0.0, s.drop] if s.drop > 0 else p1 + (p0 - p1) / 3
            controls = (c1, c2)
        bow = self.person.bow(p0, p1) if s.free and controls is None else np.zeros(3)
        turn = float(g.quat_angle(g.matrix_to_quat(T0[:3, :3]), g.matrix_to_quat(T1[:3, :3])))
        if turn > BIG_TURN:
            # A half turn is ambiguous along the geodesic: the teacher turns the wrist the way it
            # can go (joint 7 away from its limits), in two reaches.
            T_mid = self._half_turn(T0, T1)
            self._reach(T0, T_mid, s.seconds / 2, np.zeros(3), None, s.what)
            self._reach(T_mid, T1, s.seconds / 2, np.zeros(3), None, s.what)
            return
        over = None
        length = float(np.linalg.norm(p1 - p0))
        if s.free and controls is None and self.style.overshoot > 0 and length > 0.05:
            # Overshoot and correct: past the goal along the way there, and back onto it.
            over = (p1 - p0) / length * (min(OVERSHOOT_MAX, self.style.overshoot * length) + 0.1 * length)
        self._reach(T0, T1, s.seconds, bow, controls, s.what, over)

    def _half_turn(self, T0: np.ndarray, T1: np.ndarray) -> np.ndarray:
        """Halfway (position and rotation) between two poses a half turn apart, on the side
        the arm reaches with joint 7 furthest from its limits."""
        q0 = g.matrix_to_quat(T0[:3, :3])
        turn = g.quat_log(g.quat_mul(g.matrix_to_quat(T1[:3, :3]), g.quat_conj(q0)))
        angle = float(np.linalg.norm(turn))
        axis = turn / angle
        best, margin = None, -np.inf
        for sign in (1.0, -1.0):
            w = axis * sign * (angle if sign > 0 else angle - 2 * np.pi) / 2  # the short and the long way round
            T = g.pose_to_transform(0.5 * (T0[:3, 3] + T1[:3, 3]), g.quat_mul(g.quat_exp(w), q0))
            q, err = self.ik.solve(self.teleop.q_cmd, T, iterations=400, tol=1e-4)
            m = float(np.min(np.minimum(q - self.ik.q_lo, self.ik.q_hi - q))) - 10.0 * err
            if m > margin:
                best, margin = T, m
        assert best is not None
        return best

    def _reach(self, T0: np.ndarray, T1: np.ndarray, nominal: float, bow: np.ndarray,
               controls: tuple[np.ndarray, np.ndarray] | None, what: str, overshoot: np.ndarray | None = None) -> None:
        st = self.style
        path = Reach(T0, T1, 1.0, 1.0, bow, controls, overshoot).positions(np.linspace(0.0, 1.0, 50))
        length = float(np.sum(np.linalg.norm(np.diff(path, axis=0), axis=1)))
        turn = float(g.quat_angle(g.matrix_to_quat(T0[:3, :3]), g.matrix_to_quat(T1[:3, :3])))
        # A minimum-jerk move peaks at 1.875 times its mean speed. Where the arm has to turn its
        # joints far for little hand motion (near the edge of its reach) the teacher, watching
        # the robot, slows down too.
        q_goal, _ = self.ik.solve(self.teleop.q_cmd, T1, iterations=400, tol=1e-4)
        joints = float(np.max(np.abs(q_goal - self.teleop.q_cmd) / self.ik.dq_step)) * CONTROL_DT
        seconds = max(nominal * st.tempo, 1.875 * length / st.peak_speed,
                      1.875 * turn / np.radians(st.peak_turn_deg), 1.875 * joints / st.joint_pace)
        if overshoot is not None:
            # Running past the goal and back happens late and quickly: the hand's peak speed is
            # there, not at mid-way, and the teacher keeps that under the style's peak too.
            seconds = max(seconds, _peak_speed(Reach(T0, T1, 1.0, 1.0, bow, controls, overshoot)) / st.peak_speed)
            # So are the joints' peaks, which the net joint motion above does not see: at the
            # IK's speed clip the command would reverse at once and the arm, asked for more torque
            # than it has, fall behind (random seed 0's first move stopped on 0.5 rad at joint 4).
            seconds = max(seconds, *(self._joint_peak(Reach(T0, T1, 1.0, k, bow, controls, overshoot)) for k in st.skew))
        self.teleop.follow_reach(Reach(T0, T1, self.person.seconds(seconds), self.person.skew(), bow, controls, overshoot))
        self._catch_up(what)

    def _joint_peak(self, reach: Reach, samples: int = 100) -> float:
        """The commanded joints' highest speed along ``reach`` (from where they are now), as a
        fraction of the IK's joint speed clip: the shortest duration (s) per second of ``reach``
        that keeps the joint stream under the clip."""
        t = np.linspace(0.0, reach.duration, samples)
        p, quat = reach.sample(t)
        q, path = self.teleop.q_cmd.copy(), []
        for pi, qi in zip(p, quat):
            q, _ = self.ik.solve(q, g.pose_to_transform(pi, qi), iterations=400, tol=1e-4)
            path.append(q)
        rate = np.abs(np.diff(np.array(path), axis=0)) / np.diff(t)[:, None]
        return float(np.max(rate / (self.ik.dq_step / CONTROL_DT))) * reach.duration

    def _arc(self, s: LidArc) -> None:
        box = self.sim.scene.container(s.container)
        a0 = self.lid_angle(s.container)
        # Swinging a lid by a pinched handle, every teacher slows down to the nominal pace: a
        # quicker swing flings the handle out of the pads (or the lid past them).
        duration = self.person.seconds(s.seconds * max(self.style.tempo, LID_TEMPO_MIN))
        n = max(1, int(round(duration / CONTROL_DT)))
        angles = a0 + human_progress(CONTROL_DT * np.arange(1, n + 1), duration, self.person.skew()) * (s.angle - a0)
        # The grip point circles the hinge axis (y of the hinge frame); the hand keeps its
        # orientation and the handle turns between the pads.
        grip = s.grip[:3, 3]
        c, si = np.cos(angles), np.sin(angles)
        in_hinge = np.column_stack([c * grip[0] + si * grip[2], np.full(n, grip[1]), -si * grip[0] + c * grip[2]])
        T = box.T_world @ box.T_hinge
        p = in_hinge @ T[:3, :3].T + T[:3, 3]
        self.teleop.follow(p, np.repeat(self.teleop.quat[None], n, axis=0))
        self._catch_up(f"swinging the lid of {s.container}")
        reached = self.lid_angle(s.container)
        if abs(reached - s.angle) > np.radians(8.0):
            raise TeachError(
                f"{self.step}: the lid of {s.container} ended at {np.degrees(reached):.0f} deg, "
                f"the teacher swung it to {np.degrees(s.angle):.0f} deg (the handle slipped?)"
            )

    def _grasp(self, s: Grasp) -> None:
        t_press = self.sim.time
        self.recorder.grasping(s.what)
        self.sim.gripper_grasp(s.width, s.force)
        self.recorder.gripper_command = s.width
        self._wait_gripper(f"grasp {s.what}")
        if self.sim.status().gripper != Action.SUCCEEDED:
            raise TeachError(f"{self.step}: the teacher's grasp of {s.what} failed: {self.sim.status().message}")
        self.recorder.event(t_press, "grasp", self.sim.gripper_width(), s.force)

    def _open(self, s: Open) -> None:
        t_press = self.sim.time
        self.sim.gripper_move(s.width)
        self.recorder.gripper_command = s.width
        self._wait_gripper(f"open the gripper on {s.what}")
        if self.sim.status().gripper != Action.SUCCEEDED:
            raise TeachError(f"{self.step}: opening the gripper on {s.what} failed: {self.sim.status().message}")
        self.recorder.event(t_press, "release", s.width)

    def _wait_gripper(self, what: str) -> None:
        if not self.teleop.hold_until(lambda: self.sim.status().gripper != Action.RUNNING, GRIPPER_TIMEOUT):
            raise TeachError(f"{self.step}: {what}: the gripper did not finish within {GRIPPER_TIMEOUT:.0f} s")

    def _catch_up(self, what: str) -> None:
        """Wait (as a teleoperator watching the robot would) until the robot has caught up with
        the hand; if it cannot, the hand went where the robot does not reach."""
        def close() -> bool:
            pos, rot = self.teleop.lag()
            return pos <= FOLLOW_TOLERANCE and rot <= FOLLOW_ANGLE

        if not self.teleop.hold_until(close, CATCH_UP_TIMEOUT):
            pos, rot = self.teleop.lag()
            raise TeachError(
                f"{self.step}: the robot cannot follow the teacher's hand {what}: "
                f"{pos * 1000:.1f} mm / {np.degrees(rot):.1f} deg short (joint limits or out of reach)"
            )

    def _check_arm(self, s: Step) -> None:
        st = self.sim.status()
        if st.arm == Action.FAILED:
            raise TeachError(f"{self.step}: the arm stopped while the teacher did {type(s).__name__}: {st.message}")


def _peak_speed(reach: Reach, samples: int = 400) -> float:
    """The hand's highest speed along ``reach`` (m/s), at its duration and skew."""
    p, _ = reach.sample(np.linspace(0.0, reach.duration, samples))
    return float(np.max(np.linalg.norm(np.diff(p, axis=0), axis=1))) * (samples - 1) / reach.duration


@dataclass
class Lesson:
    """One finished demonstration with the sim it happened in (for checks beyond the file)."""

    demo: Demonstration
    sim: SimRobot
    scene: Scene
    verdict: Verdict


def check_success(teacher: Teacher, task: str, scene: Scene) -> Verdict:
    """Judge the demonstration by physics (block in the sink, no collision, lids shut where the
    task shuts them); raises :class:`TeachError` with every reason if it failed."""
    verdict = judge(teacher.sim, task, scene, step_of_time=teacher.recorder.intervals())
    if not verdict.success:
        raise TeachError(f"the scripted teacher's demonstration of {task} failed in the sim: " + "; ".join(verdict.reasons))
    return verdict


def demonstrate(task: str, config: int = 1, seed: int = 0, progress: Callable[[str], None] | None = None,
                style: Style | str = SCRIPTED) -> Lesson:
    """Let the scripted teacher demonstrate ``task`` in configuration ``config``; see :func:`teach`."""
    wall0 = time.perf_counter()
    st = style if isinstance(style, Style) else named_style(style, seed)
    scene = scene_for(task, config)
    sim = SimRobot.from_scene(scene)
    teacher = Teacher(sim, Person(np.random.default_rng(seed), st), progress, seed=seed)
    choices = Choices.draw(st, seed)
    teacher.perform(script(task, scene, teacher.teleop.target.copy(), teacher.lid_angle, choices))
    # The script ends with the hand resting at home: the block has long come to rest.
    verdict = check_success(teacher, task, scene)
    metadata = {
        "teacher": "scripted", "style": st.name, "style_parameters": st.parameters(), "seed": int(seed), "config": int(config),
        "grasp_offset_mm": [round(1000.0 * v, 2) for v in choices.grasp_offset],
        "judged": {"success": True, "block_position": [round(float(v), 4) for v in verdict.block_pose[:3, 3]]},
        "wall_s": round(time.perf_counter() - wall0, 2),
    }
    if not st.marks:
        # Not segment marks (the teacher did not press them): where they would have been, for
        # measuring automatic segmentation against them.
        metadata["unpressed_marks"] = [[round(t, 4), step] for t, step in teacher.recorder.marks]
    return Lesson(teacher.recorder.finish(task, scene, metadata), sim, scene, verdict)


def teach(task: str, config: int = 1, seed: int = 0, out: Path | str | None = None,
          progress: Callable[[str], None] | None = None, style: Style | str = SCRIPTED) -> Demonstration:
    """Demonstrate ``task`` once in configuration ``config`` and return the recorded demonstration.

    ``style`` is the teacher (:mod:`sim.styles`: a name, ``random``, or a :class:`Style`); its
    human timing, tremor and choices come from ``seed``. With ``out`` the demonstration is
    also saved there. ``progress`` receives one short message per rule as the teacher marks it.
    Raises :class:`TeachError` if the demonstration did not succeed in the sim.
    """
    demo = demonstrate(task, config, seed, progress, style).demo
    if out is not None:
        demo.save(out)
    return demo
