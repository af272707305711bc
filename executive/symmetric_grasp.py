"""The symmetric grasp-yaw repair: a block's taught transfer replayed with the hand turned about the block.

A block looks the same turned by its symmetry (90 deg for a square footprint, 180 for an oblong
one, :func:`executive.object_frames.symmetry_of`), so the hand may grasp it turned by that much
relative to how it was taught. A teacher who grasped with the hand turned 90 deg puts joint 7
beyond its limit for most turns of the source; the same grasp turned back by the symmetry is
within range. When the whole-task check refuses a single-object task as taught, the executive
tries the symmetric alternatives (:func:`choose`): approach and pickup run in the source frame
turned by ``turn`` about the block's vertical axis, move, placedown and leave in the sink frame
turned by ``turn`` about the vertical axis through where the taught transfer let the block go.

Held rigidly from grasp to release, the block then ends exactly where it was taught: with ``G``
the grasp (source frame), ``R`` the release (sink frame) and ``M = R inv(G)``, the block's end pose
``B' R inv(A G) T_block = M T_block`` when the hand keeps its tilt between grasp and release
(``A``, ``B'``: the two turns, about axes that ``M`` maps onto each other). That is checked, not
assumed (:func:`grasp_turn`): a turn is used only when the block's end pose under it equals the
taught one modulo the symmetry (a hand that tilts between grasp and release, as out of a shelf,
allows none), and only when the provider's parts do turn with the frames (a method that ignores
the frames' turns cannot use it). The lid rules are not turned: the lid's handle has no symmetry.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from handloop.executive import geometry as g
from handloop.executive.object_frames import GRASP_TURN, PICK_STEPS, PLACE_STEPS, symmetry_of
from handloop.executive.segment import CartesianPath, Frames, NoSegment

TURNED_STEPS = PICK_STEPS | PLACE_STEPS
SAME_MM = 1.0  # the block's end pose under a turn must match the taught one within this (mm)...
SAME_DEG = 1.0  # ... and this (deg), modulo the block's symmetry


@dataclass(frozen=True)
class GraspTurn:
    """The hand turned by ``turn`` (rad) about the block's vertical axis for the whole transfer.

    ``T_source``: the turn about the block's axis where it stands, in the source frame;
    ``T_sink``: the same turn about the axis where the taught transfer let it go, in the sink frame.
    """

    turn: float
    T_source: np.ndarray
    T_sink: np.ndarray

    @property
    def note(self) -> str:
        """What the repair changed, for a step's feedback and the run report."""
        return f"grasp yaw {np.degrees(self.turn):+.0f} deg"

    def frames(self, step: str, frames: Frames) -> Frames:
        """``frames`` turned for ``step``: the source for approach and pickup, the sink for move,
        placedown and leave; the others as they are."""
        source, sink = frames.T_world_source, frames.T_world_sink
        if step in PICK_STEPS:
            source = source @ self.T_source
        if step in PLACE_STEPS:
            sink = sink @ self.T_sink
        return Frames(source, sink)


def about_vertical(point: np.ndarray, angle: float) -> np.ndarray:
    """The turn by ``angle`` about the vertical axis through ``point`` (x, y, z; the z is ignored)."""
    x, y = float(point[0]), float(point[1])
    return g.planar(x, y, 0.0) @ g.planar(0.0, 0.0, angle) @ g.planar(-x, -y, 0.0)


def symmetric_turns(symmetry: float) -> list[float]:
    """The turns (rad) other than none under which a block of ``symmetry`` looks the same, the least first
    (positive before negative): 90 deg, -90 deg, 180 deg for a square footprint; 180 deg for an oblong one."""
    wrapped = [float(np.arctan2(np.sin(i * symmetry), np.cos(i * symmetry))) for i in range(1, int(round(2 * np.pi / symmetry)))]
    turns = [abs(t) if abs(abs(t) - np.pi) < 1e-9 else t for t in wrapped]  # a half turn as +180 deg
    return sorted(turns, key=lambda t: (round(abs(t), 9), -t))


def same_pose(a: np.ndarray, b: np.ndarray, symmetry: float) -> bool:
    """Whether two poses of a block are the same modulo its symmetry about its vertical axis."""
    if np.linalg.norm(a[:3, 3] - b[:3, 3]) > SAME_MM / 1000:
        return False
    R = a[:3, :3].T @ b[:3, :3]
    if np.degrees(np.arccos(np.clip(R[2, 2], -1.0, 1.0))) > SAME_DEG:  # the block's up axis moved
        return False
    yaw = float(np.arctan2(R[1, 0], R[0, 0]))
    off = abs(yaw - symmetry * np.round(yaw / symmetry))
    return bool(np.degrees(off) <= SAME_DEG)


def grasp_turn(turn: float, symmetry: float, T_source_block: np.ndarray, T_source_grasp: np.ndarray,
               T_sink_release: np.ndarray) -> GraspTurn | None:
    """The turn of the taught transfer by ``turn`` (grasp and release of the TCP in their frames, the
    block where it stands in the source), or None when the block does not look the same turned so
    (the fingers would close across other faces) or would not end where it was taught modulo its
    symmetry."""
    if abs(turn - symmetry * np.round(turn / symmetry)) > 1e-6:
        return None
    A = about_vertical(T_source_block[:3, 3], turn)
    M = T_sink_release @ g.inverse(T_source_grasp)  # the held block's way from source to sink
    B = about_vertical(M[:3, :3] @ T_source_block[:3, 3] + M[:3, 3], turn)
    taught = M @ T_source_block
    turned = B @ T_sink_release @ g.inverse(A @ T_source_grasp) @ T_source_block
    return GraspTurn(float(turn), A, B) if same_pose(taught, turned, symmetry) else None


def _end(segments: Any, skill: str, step: str, frames: Frames, tcp: np.ndarray) -> np.ndarray:
    """Where ``step``'s last path ends (world TCP pose) with ``frames``."""
    paths = [p for p in segments.parts(skill, step, frames, tcp) if isinstance(p, CartesianPath)]
    if not paths:
        raise NoSegment(f"{step} has no path")
    return paths[-1].T[-1]


def _close(a: np.ndarray, b: np.ndarray) -> bool:
    return bool(np.linalg.norm(a[:3, 3] - b[:3, 3]) <= SAME_MM / 1000
                and np.degrees(np.arccos(np.clip((np.trace(a[:3, :3].T @ b[:3, :3]) - 1) / 2, -1, 1))) <= SAME_DEG)


def candidates(ctx: Any, roles: Any, skill: str) -> list[GraspTurn]:
    """The symmetric alternatives of the task's grasp the provider can run, least turn first (empty when
    the object or a container is unknown, or the provider has no approach or placedown)."""
    world = ctx.world
    block = world.blocks.get(roles.object or "")
    source, sink = (world.containers.get(c or "") for c in (roles.source, roles.sink))
    if block is None or source is None or sink is None:
        return []
    base = Frames(source.T_world, sink.T_world)
    tcp = world.robot.T_world_tcp
    try:
        grasp, release = (_end(ctx.segments, skill, s, base, tcp) for s in ("approach", "placedown"))
    except (NoSegment, ValueError):
        return []
    symmetry = symmetry_of(block.size)
    T_source_block = g.inverse(source.T_world) @ block.T_world
    out = []
    for turn in symmetric_turns(symmetry):
        t = grasp_turn(turn, symmetry, T_source_block, g.inverse(source.T_world) @ grasp, g.inverse(sink.T_world) @ release)
        if t is None:
            continue
        try:  # the provider's parts must turn with the frames (a frameless or whole-task method does not)
            turned = [_end(ctx.segments, skill, s, t.frames(s, base), tcp) for s in ("approach", "placedown")]
        except (NoSegment, ValueError):
            continue
        if _close(turned[0], source.T_world @ t.T_source @ g.inverse(source.T_world) @ grasp) and \
                _close(turned[1], sink.T_world @ t.T_sink @ g.inverse(sink.T_world) @ release):
            out.append(t)
    return out


def choose(refused: Any, check: Callable[[], Any], ctx: Any, roles: Any, skill: str, steps: list[str]) -> Any:
    """The whole-task check with the first symmetric alternative of the grasp that makes every rule plan,
    else ``refused`` (the check as taught). The chosen turn stays in the context's services, so the
    steps run turned; the first turned rule's ``repair`` says so.

    ``refused``: the check's verdict as taught; ``check``: runs it again (it reads the frames through
    :func:`executive.object_frames.step_frames`); ``steps``: the task's rules in the order they run.
    """
    failed = refused.failed
    turned = [s for s in steps if s in TURNED_STEPS]
    if failed is None or not turned or steps.index(failed.step) < steps.index(turned[0]):
        return refused  # planned, or refused before the first turned rule: no turn changes that
    for t in candidates(ctx, roles, skill):
        ctx.services[GRASP_TURN] = t
        verdict = check()
        if verdict.ok:
            first = next(r for r in verdict.rules if r.step == turned[0])
            first.repair = "; ".join(x for x in (t.note, first.repair) if x)
            return verdict
    ctx.services.pop(GRASP_TURN, None)
    return refused
