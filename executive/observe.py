"""The Observe node: refresh source and sink poses from the camera before (or during) a task.

With ``--perception camera`` the world state does not get container poses from the sim's
ground truth; this node is the only way they enter. It asks the perception service (see
:mod:`executive.perception`) to locate the containers, writes every located pose into the world
state, and marks the rest as not located, so a step that reaches into them fails its start
state (``located(crate_a)``) instead of driving into a wall at a stale pose.
A box located before and not seen now while its lid is open (the opened lid stands over the
marker tab behind it: the object loop observes every cycle with the lids open) keeps the pose
the last picture gave it; the robot's own lid motions do not move a box.

Where the run also has an object perception service (``services["object_perception"]``,
:class:`executive.perception.objects.ObjectLocator`), the node then locates every object in the
located containers and on the table around them, and writes their poses into the world state.
What it does not find is weighed against what the world knows:

- a block hidden under one seen stacked on it (one block higher, over its last known pose), or
  under the lid (not open) of the box the world knows it in, keeps its last known pose;
- a block seen stacked on another must stand over a block the world knows there (the one below
  is hidden under it): a block seen one block high with nothing under it is rejected (a marker of
  another size seen on the floor looks exactly so);
- a block already *lost* (it slipped out of the hand unseen, :attr:`executive.world.BlockState.lost`)
  and still not found stays lost, and the node says so and goes on: the loop reports it
  (:class:`executive.recovery.ObjectGone`) instead of ending on it;
- any other block not located (not seen where the world last knew it, or seen and rejected)
  fails the node with the reason, as a container does: nothing moves on an untrusted picture.

The object loop observes at the start of every cycle and after every recovery, so each transfer
starts from a fresh picture.

The camera looks down from above the robot, so the arm can stand between it and what a picture
is to show. Where the perception service gives its camera model, the node knows the arm's
silhouette in the picture from the joints (:mod:`executive.perception.arm_view`) and says what
it covers: a block not seen where the arm covers where the world last knew it, or a container
whose markers it covers, is reported with that reason (still not located: never guessed), and a
block located where the arm touches its marker is rejected (an arm edge across a marker can move
its corners). :class:`ViewClear` is the condition a tree asks before a picture: the arm covers
nothing of source and sink (``trees/empty_box.xml``: else SafeMove first).
"""

from __future__ import annotations

from typing import Any, Mapping, Protocol

import numpy as np
import py_trees
from py_trees.common import Status

from handloop.executive import geometry as g
from handloop.executive import causes
from handloop.executive.context import Context, StepRecord
from handloop.executive.perception.arm_view import ArmSilhouette, arm_view, container_inside, in_world, top_face
from handloop.executive.perception.camera import CameraModel
from handloop.executive.registry import NodeArgs, NodeModel, Port

STACKED_Z = 0.01  # m: a block this close to one block height above another stands on it


class ContainerEstimate(Protocol):
    id: str
    status: str  # "located" | "not_seen" | "rejected"
    pose: tuple[float, float, float] | None  # x, y (m), yaw (rad)
    reason: str


class Locator(Protocol):
    def locate(self) -> list[ContainerEstimate]: ...


class ObjectEstimate(Protocol):
    id: str
    status: str  # "located" | "not_seen" | "rejected"
    reason: str
    container: str | None  # where it was found: a container's id, or "table"
    level: int  # how many blocks high it stands there (0: on the floor or the table)

    @property
    def T_world(self) -> np.ndarray | None: ...


class ObjectLocator(Protocol):
    def locate(self, containers: Mapping[str, np.ndarray]) -> list[ObjectEstimate]: ...


class Observe(py_trees.behaviour.Behaviour):
    """Locates the named containers; SUCCESS when all are located, FAILURE naming those that are not."""

    def __init__(self, args: NodeArgs) -> None:
        super().__init__(name=args.name or "Observe")
        self.ports = args.ports
        self.ctx: Context = args.context
        self.silhouette: ArmSilhouette | None = None  # the arm in the last picture, when the camera's model is known
        self.objects_located: int | None = None  # by the last tick, when the run locates objects
        self.notes: list[str] = []  # by the last tick: objects lost, or hidden under others

    def _wanted(self) -> list[str]:
        return _wanted(self.ports)

    def update(self) -> Status:
        locator: Locator | None = self.ctx.services.get("perception")
        if locator is None:
            self.feedback_message = "observe: ground truth (no camera configured)"
            return Status.SUCCESS
        self.silhouette = silhouette(self.ctx)
        estimates = {e.id: e for e in locator.locate()}
        world = self.ctx.world
        problems, kept = [], []
        for cid in self._wanted():
            e = estimates.get(cid)
            if e is not None and e.status == "not_seen" and world.containers[cid].located and world.is_open(cid) \
                    and world.containers[cid].lid_angle is not None:
                # Opened by the robot since the last picture, the lid stands over the marker tab behind the box;
                # nothing here moves a box, so it stands where the picture before the opening found it.
                kept.append(f"{cid} kept where the last picture located it (not seen with its lid open: {e.reason})")
                continue
            if e is None or e.status != "located" or e.pose is None:
                world.set_located(cid, False)
                problems.append(f"{cid} {e.status.replace('_', ' ') if e else 'not seen'}" + (f" ({e.reason})" if e and e.reason else "")
                                + _covered(container_cover(self.ctx, self.silhouette, cid)))
                continue
            if not np.all(np.isfinite(e.pose)):  # a broken estimate must not move a container
                world.set_located(cid, False)
                problems.append(f"{cid} rejected (pose {tuple(e.pose)} is not finite)")
                continue
            world.containers[cid].T_world = g.planar(*e.pose)
            world.set_located(cid, True)
        self.notes = []
        if not problems:
            problems = self._objects()
        world.update_derived()
        if problems:
            self.feedback_message = "observe: " + "; ".join(problems)
            # Recorded like a failed step, so a report says the camera stopped the task before anything moved.
            now = self.ctx.clock.now()
            self.ctx.records.append(StepRecord("observe", self.name, "FAILURE", now, now, self.feedback_message,
                                               cause=causes.PERCEPTION_REJECTED))
            return Status.FAILURE
        self.feedback_message = "observe: " + ", ".join(
            f"{cid} at ({world.containers[cid].T_world[0, 3]:.3f}, {world.containers[cid].T_world[1, 3]:.3f}, "
            f"{np.degrees(g.planar_of(world.containers[cid].T_world)[2]):.1f} deg)" for cid in self._wanted()) + (
            f"; {self.objects_located} objects located" if self.objects_located is not None else "") + (
            "; " + "; ".join(kept + self.notes) if kept or self.notes else "")
        return Status.SUCCESS

    def _objects(self) -> list[str]:
        """Locate the objects in the located containers and on the table, write their poses; why some could not be."""
        locator: ObjectLocator | None = self.ctx.services.get("object_perception")
        if locator is None:
            return []
        world = self.ctx.world
        located = {cid: c.T_world for cid, c in world.containers.items() if c.located}
        # A held object is where the grip is (the fingers hide its marker).
        estimates = [e for e in locator.locate(located) if e.id in world.blocks and e.id != world.robot.holding]
        seen: dict[str, np.ndarray] = {}
        problems, self.notes = [], []
        sil = self.silhouette
        for e in estimates:
            T = e.T_world
            if e.status == "located" and T is not None and not np.all(np.isfinite(T)):
                problems.append(f"{e.id} rejected (pose is not finite)")
            elif e.status == "located" and T is not None and sil is not None \
                    and (cover := sil.cover(top_face(world.blocks[e.id].size, T))):
                # An arm edge across a marker can move its corners: what the arm touches in the picture is not trusted.
                problems.append(f"{e.id} rejected ({cover.describe('its marker')} in the picture)")
            elif e.status == "located" and T is not None:
                seen[e.id] = T
        for e in estimates:
            if e.id in seen and e.level > 0 and _under(world, e.id, seen[e.id], seen, -1) is None:
                problems.append(f"{e.id} rejected (seen {e.level} block{'s' * (e.level > 1)} high in {e.container}, but no "
                                "block is known under it: a marker of another size?)")
                del seen[e.id]
            elif e.id in seen or e.status == "located":
                continue
            elif e.status == "not_seen" and world.blocks[e.id].lost:
                self.notes.append(f"{e.id} lost (it slipped out of the hand, and {e.reason})")
            elif e.status == "not_seen" and (above := _under(world, e.id, world.blocks[e.id].T_world, seen, +1)) is not None:
                self.notes.append(f"{e.id} hidden under {above}")
            elif e.status == "not_seen" and (lid := _under_lid(world, e.id)) is not None:
                self.notes.append(f"{e.id} hidden under the lid of {lid}")
            else:
                where = None if sil is None or e.id not in world.blocks else sil.cover(top_face(world.blocks[e.id].size,
                                                                                                 world.blocks[e.id].T_world))
                problems.append(f"{e.id} {e.status.replace('_', ' ')}" + (f" ({e.reason})" if e.reason else "")
                                + _out_of_view(world, e.id) + _covered(where and where.describe("where it was last known")))
        for bid, T in seen.items():
            world.locate_block(bid, T)
        self.objects_located = None if problems else len(seen)
        return problems


class ViewClear(py_trees.behaviour.Behaviour):
    """SUCCESS when the arm covers nothing of source and sink in the camera's picture (their insides and
    their markers, where the world knows them), or when the run has no camera; FAILURE naming what it covers."""

    def __init__(self, args: NodeArgs) -> None:
        super().__init__(name=args.name or "ViewClear")
        self.ports = args.ports
        self.ctx: Context = args.context

    def update(self) -> Status:
        sil = silhouette(self.ctx)
        if sil is None:
            self.feedback_message = "view clear: no camera to keep clear"
            return Status.SUCCESS
        covered = [c for cid in _wanted(self.ports) if (c := container_cover(self.ctx, sil, cid))]
        self.feedback_message = ("view clear does not hold: " + "; ".join(covered) + " in the camera's picture") if covered \
            else "view clear: the arm covers nothing of " + " and ".join(_wanted(self.ports)) + " in the camera's picture"
        return Status.FAILURE if covered else Status.SUCCESS


def _wanted(ports) -> list[str]:
    """The container ids a node's ``source`` and ``sink`` ports name."""
    names: list[Any] = [p.get() for k, p in ports.items() if k in ("source", "sink")]
    return [n for n in names if n]


def silhouette(ctx: Context) -> ArmSilhouette | None:
    """The arm in the picture the run's camera would take now, from the joints and the gripper's opening
    (None: the perception service gives no camera model, e.g. a stand-in that only answers)."""
    locator = ctx.services.get("perception")
    camera = getattr(locator, "camera", None)
    if not isinstance(camera, CameraModel):
        return None
    robot = ctx.world.robot
    return arm_view(ctx.world.robot_model).silhouette(camera, robot.q, robot.gripper_width)


def container_cover(ctx: Context, sil: ArmSilhouette | None, cid: str) -> str:
    """What of container ``cid`` (where the world knows it) the arm covers in the picture: its inside
    and its markers, as a sentence part ("" when nothing)."""
    if sil is None:
        return ""
    c = ctx.world.containers[cid]
    inside = sil.cover(container_inside(c.spec, c.T_world))
    registry = getattr(ctx.services.get("perception"), "registry", None)
    markers = [(m.id, sil.cover(in_world(m.corners(), c.T_world))) for m in (registry.of(cid) if registry else [])]
    markers = [(i, m) for i, m in markers if m]
    if not inside and not markers:
        return ""
    links = dict.fromkeys(n for cover in [inside, *(m for _, m in markers)] for n in cover.links)
    what = ([f"{inside.share} of {cid}'s inside"] if inside else []) + (
        [f"its marker{'s' * (len(markers) > 1)} {', '.join(str(i) for i, _ in markers)}"] if markers else [])
    return f"the arm ({', '.join(links)}) covers {' and '.join(what)}"


def _covered(cover: str | None) -> str:
    return f"; {cover} in the picture" if cover else ""


def _under(world, bid: str, T: np.ndarray, seen: Mapping[str, np.ndarray], up: int) -> str | None:
    """The block standing one block height below (``up`` -1) or above (+1) ``bid`` at ``T``, squarely
    (centres within a quarter of its width): among those seen now (above) or as the world last knew
    them (below: not held, not lost), or None."""
    size = world.blocks[bid].size
    for other, b in world.blocks.items():
        if other == bid or other == world.robot.holding:
            continue
        if up > 0:
            U = seen.get(other)
        else:
            U = seen.get(other, None if b.lost else b.T_world)
        if U is None:
            continue
        if np.hypot(*(U[:2, 3] - T[:2, 3])) < min(size[:2]) / 4 and abs(U[2, 3] - T[2, 3] - up * size[2]) < STACKED_Z:
            return other
    return None


def _under_lid(world, bid: str) -> str | None:
    """The container whose lid, not open, hides ``bid`` where the world last knew it, or None."""
    return next((c.id for c in world.containers.values() if bid in c.contents and c.lid_angle is not None
                 and not world.is_open(c.id)), None)


def _out_of_view(world, bid: str) -> str:
    """Why no picture from above can show ``bid`` where the world last knew it ("" when nothing says so)."""
    c = next((c for c in world.containers.values() if bid in c.contents), None)
    if c is not None and any(p.role == "board" for p in c.spec.parts()):
        return f"; the camera above does not see into {c.id}: its board covers it"
    return ""


def observe_models() -> list[NodeModel]:
    ports = (Port("source", str, required=False, default="{source}", description="id of the source container to locate"),
             Port("sink", str, required=False, default="{sink}", description="id of the sink container to locate"))
    return [NodeModel("Observe", "Action", Observe, ports, Observe.__doc__ or ""),
            NodeModel("ViewClear", "Condition", ViewClear, ports, ViewClear.__doc__ or "")]
