"""The world state and the paper's state predicates, refreshed from observations every tick.

The paper writes start and end states of a rule as sets of facts: ``O(o_j)`` (the source holds
o_j), ``I(.)`` (the sink has room), ``R(.)`` (the gripper is empty), ``R(o_j)`` (it holds o_j),
``O(o_j, R(.))`` (the empty gripper is in the source around o_j), ``I(R(o_j))`` (the loaded
gripper is in the sink). Here each is a function of the *observed* world returning a
:class:`Check`, so a pickup whose block slipped fails its end-state check even though the tree
believes it grasped.

What is observed (an :class:`Observation`) depends on the robot: the sim gives ground truth for
everything; a real cell gives joint state, gripper width and camera estimates of the
containers, and block poses only where something sees them. Facts that cannot be observed fall
back to the last known value, and the check messages say which facts were used. What the hand
holds is the robot's own state (gripper width, finger contacts), never a picture's: an unseen
block that leaves the hand without being let go (it slipped) is *lost*, its pose unknown, until
an observation finds it again (:attr:`BlockState.lost`).
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field

import numpy as np

from handloop.executive import geometry as g
from handloop.executive.robot_model import PANDA, RobotModel
from handloop.executive.scene import ContainerSpec, Scene

LID_OPEN = np.radians(70.0)  # a lid opened at least this far lets a gripper in
LID_CLOSED = np.radians(4.0)  # a lid within this of its seat counts as closed
GRASP_TOLERANCE = 0.006  # m: gripper width within this of the block's width means "holding"
NEAR_TCP = 0.03  # m: a block centre this close to the TCP is between the fingers
INSIDE_MARGIN = 0.01  # m: how far outside a container's inner space still counts as inside
MAX_GRIPPER_WIDTH = 0.2  # m: no parallel gripper of an arm this size opens wider; more is a sensor fault
# Fingers that close on nothing press on each other and read a little below zero (a sim's contact
# penetration, a real hand's calibration): that is a closed gripper, not a sensor fault.
MIN_GRIPPER_WIDTH = -0.001  # m


@dataclass
class Observation:
    """One snapshot of what the robot and its sensors report.

    Missing entries mean "not observed this tick" (the world keeps the last known value).
    ``finger_contacts`` maps a block id to how many fingers touch it (None: not sensed).
    """

    time: float
    q: np.ndarray
    gripper_width: float
    T_world_tcp: np.ndarray
    containers: dict[str, np.ndarray] = field(default_factory=dict)
    lid_angles: dict[str, float] = field(default_factory=dict)
    blocks: dict[str, np.ndarray] = field(default_factory=dict)
    finger_contacts: dict[str, int] | None = None

    def problem(self) -> str | None:
        """Why this observation must not be believed (a non-finite or impossible value), or None.

        A robot or sensor that reports NaN is broken; planning from its numbers would send NaN
        to the motors, so the world refuses the whole observation (:attr:`WorldState.fault`).
        """
        if self._plainly_fine():
            return None
        checks: list[tuple[str, object, tuple[int, ...] | None]] = [
            ("time", self.time, ()), ("joint positions", self.q, None), ("gripper width", self.gripper_width, ()),
            ("TCP pose", self.T_world_tcp, (4, 4)),
            *((f"pose of {k}", v, (4, 4)) for k, v in self.containers.items()),
            *((f"lid angle of {k}", v, ()) for k, v in self.lid_angles.items()),
            *((f"pose of {k}", v, (4, 4)) for k, v in self.blocks.items()),
        ]
        for name, value, shape in checks:
            try:
                a = np.asarray(value, float)
            except (TypeError, ValueError):
                return f"{name} is not numeric"
            if (shape is not None and a.shape != shape) or (shape is None and a.ndim != 1):
                return f"{name} has shape {a.shape}"
            if np.isfinite(a).all():  # every tick, for every value: the common case first
                continue
            bad = np.flatnonzero(~np.isfinite(a))
            if len(bad):
                at = f"[{bad[0]}]" if a.ndim == 1 else (f"{list(map(int, np.unravel_index(bad[0], a.shape)))}" if a.ndim else "")
                return f"{name}{at} is {a.flat[bad[0]]}"
        if not MIN_GRIPPER_WIDTH <= float(self.gripper_width) <= MAX_GRIPPER_WIDTH:
            return f"gripper width {float(self.gripper_width)} m is outside [{MIN_GRIPPER_WIDTH}, {MAX_GRIPPER_WIDTH}] m"
        return None

    def _plainly_fine(self) -> bool:
        """The common case of :meth:`problem` in one cheap pass (it runs every tick): every value
        an array or float of its shape, all of them finite (a NaN or inf makes their sum
        non-finite), the gripper width in range. False sends the observation through the
        value-by-value checks, which name what is wrong (or find nothing: a sum can overflow)."""
        q, T = self.q, self.T_world_tcp
        if not (type(q) is np.ndarray and q.ndim == 1 and q.dtype == np.float64
                and type(T) is np.ndarray and T.shape == (4, 4) and T.dtype == np.float64):
            return False
        time, width = self.time, self.gripper_width
        if not (isinstance(time, float) and isinstance(width, float) and MIN_GRIPPER_WIDTH <= width <= MAX_GRIPPER_WIDTH):
            return False
        total = time + width + float(q.sum()) + float(T.sum())
        for poses in (self.containers, self.blocks):
            for v in poses.values():
                if type(v) is not np.ndarray or v.shape != (4, 4) or v.dtype != np.float64:
                    return False
                total += float(v.sum())
        for a in self.lid_angles.values():
            if not isinstance(a, float):
                return False
            total += a
        return math.isfinite(total)


@dataclass(frozen=True)
class Check:
    """The value of one state predicate, with the paper's notation and the reason it fails."""

    holds: bool
    statement: str  # e.g. "O(block_1)"
    detail: str = ""  # e.g. "source crate_a is empty"

    def __bool__(self) -> bool:
        return self.holds


@dataclass
class ContainerState:
    """A source or sink as currently known: its frozen geometry and the one pose it is found at.

    ``T_world`` is the only run-time pose of the container; the planning scene, the inside tests
    and the step frames read it here (the spec's ``pose`` is only where the scene laid it out).
    """

    spec: ContainerSpec
    T_world: np.ndarray
    lid_angle: float | None = None
    located: bool = True
    contents: set[str] = field(default_factory=set)
    # How far above its inner space a gripper still counts as in it: an object loop that stacks
    # objects higher than the walls sets it (executive.object_loop.FreePlace); 0 otherwise.
    above: float = 0.0

    def holds_tcp(self, p_world: np.ndarray, margin: float) -> bool:
        """Whether the TCP at ``p_world`` is in the inner space (grown by ``margin``, and by
        :attr:`above` upwards)."""
        if self.spec.contains_point(self.T_world, p_world, margin):
            return True
        return self.above > 0 and self.spec.contains_point(self.T_world, p_world - np.array([0.0, 0.0, self.above]), margin)

    @property
    def id(self) -> str:
        return self.spec.id


@dataclass
class BlockState:
    """An object to be handled, as last observed.

    ``lost``: it left the hand without being let go (the fingers closed past where it was, not
    opened: it slipped) while nothing saw it, and no observation has found it since. Its ``T_world`` is then
    only where the hand last held it: it counts in no container and is no obstacle to plan
    around, until perception finds it again (:meth:`WorldState.locate_block`).
    """

    id: str
    size: tuple[float, float, float]
    T_world: np.ndarray
    observed: bool = True
    lost: bool = False


@dataclass
class RobotState:
    """Where the robot is and what it holds."""

    q: np.ndarray
    gripper_width: float
    T_world_tcp: np.ndarray
    holding: str | None = None
    inside: str | None = None  # the container the TCP is in, if any


class WorldState:
    """Containers, blocks and robot, derived from observations; the blackboard's ground.

    ``robot`` is the robot model: until the first observation the arm is at its home (or ``q0``)
    with the gripper fully open, and a gripper width is read against its range.
    """

    def __init__(self, scene: Scene, q0: np.ndarray | None = None, robot: RobotModel = PANDA) -> None:
        self.scene = copy.deepcopy(scene)
        self.robot_model = robot
        self.time = 0.0
        self.containers = {
            c.id: ContainerState(c, c.T_world, 0.0 if c.has_lid else None) for c in self.scene.containers
        }
        self.blocks: dict[str, BlockState] = {}
        for b in self.scene.blocks:
            c = self.scene.container(b.inside) if b.inside else None
            T = c.T_world @ b.T_container(c) if c else np.eye(4)
            self.blocks[b.id] = BlockState(b.id, b.size, T, observed=False)
        q = robot.home.copy() if q0 is None else np.asarray(q0, float)
        self.robot = RobotState(q, robot.max_opening, np.eye(4))
        self._contacts: dict[str, int] | None = None
        self._leaving: str | None = None  # a block that just left the hand, until the fingers open or close past it
        self._grip = np.eye(4)  # T_tcp_block of an unseen held block, as it was when grasped
        self.fault: str | None = None  # why the last observation was refused, if it was
        self._derive()

    # --- refresh --------------------------------------------------------------------
    def update(self, obs: Observation) -> None:
        """Take in one observation and re-derive every fact from it.

        An observation with a non-finite or impossible value is not taken in: the world keeps
        the last good one and :attr:`fault` says what was wrong (a running step fails on it).
        """
        self.fault = obs.problem()
        if self.fault is not None:
            self.fault = f"observation at t={obs.time}: {self.fault}"
            return
        self.time = obs.time
        r = self.robot
        was_holding = r.holding
        r.q, r.gripper_width, r.T_world_tcp = np.asarray(obs.q, float), float(obs.gripper_width), obs.T_world_tcp
        for cid, T in obs.containers.items():
            if cid in self.containers:
                self.containers[cid].T_world = T
        for cid, a in obs.lid_angles.items():
            if cid in self.containers:
                self.containers[cid].lid_angle = float(a)
        for b in self.blocks.values():
            # Unseen this tick: keep the last known pose, but do not treat it as an observation.
            T = obs.blocks.get(b.id)
            b.observed = T is not None
            if T is not None:
                b.T_world, b.lost = T, False
        self._contacts = obs.finger_contacts
        self._derive(obs.finger_contacts)
        held = self.blocks.get(self.robot.holding or "")
        if held is not None:
            held.lost = False
            if not held.observed:
                if held.id != was_holding:
                    # Just grasped: it sits in the hand where it was last known, if that is between the fingers.
                    T = g.inverse(r.T_world_tcp) @ held.T_world
                    self._grip = T if float(np.linalg.norm(T[:3, 3])) < NEAR_TCP else np.eye(4)
                held.T_world = r.T_world_tcp @ self._grip  # an unseen held block moves with the grip
        if was_holding is not None and r.holding != was_holding:
            self._leaving = was_holding
        self._left_hand()

    def _left_hand(self) -> None:
        """Settle a block that has just left the hand: let go where the grip was when the fingers
        open past it; lost when they close past it instead (it slipped out), unless something saw it."""
        b = self.blocks.get(self._leaving or "")
        if b is None:
            return
        r = self.robot
        if r.holding == b.id or b.observed or r.gripper_width > max(b.size[:2]) + GRASP_TOLERANCE:
            self._leaving = None
        elif r.gripper_width < min(b.size[:2]) - GRASP_TOLERANCE:
            b.lost, self._leaving = True, None
            self._derive(self._contacts)

    def locate_block(self, bid: str, T_world: np.ndarray) -> None:
        """Perception found block ``bid`` at ``T_world`` (no longer lost); contents follow at
        :meth:`update_derived`."""
        b = self._block(bid)
        b.T_world, b.lost = T_world, False

    def container_poses(self) -> dict[str, np.ndarray]:
        """Where every container is now (container id -> ``T_world``)."""
        return {cid: c.T_world for cid, c in self.containers.items()}

    def update_derived(self) -> None:
        """Re-derive contents and holding after container poses were changed (e.g. by perception)."""
        self._derive(self._contacts)

    def set_located(self, cid: str, located: bool) -> None:
        """Mark whether perception currently trusts the container's pose."""
        self.containers[cid].located = located

    def _derive(self, finger_contacts: dict[str, int] | None = None) -> None:
        r = self.robot
        tcp = r.T_world_tcp[:3, 3]
        was, r.holding = r.holding, None
        for b in self.blocks.values():
            if not self._held(b, finger_contacts):
                continue
            # Unseen blocks without contact sensing all fit the width: keep the one held, else the nearest.
            if r.holding is None or (r.holding != was and (b.id == was or self._nearer(b, self.blocks[r.holding]))):
                r.holding = b.id
        for c in self.containers.values():
            c.contents = {
                b.id for b in self.blocks.values()
                if b.id != r.holding and not b.lost and c.spec.contains_point(c.T_world, b.T_world[:3, 3], INSIDE_MARGIN)
            }
        r.inside = next((c.id for c in self.containers.values() if c.holds_tcp(tcp, INSIDE_MARGIN)), None)

    def _nearer(self, a: BlockState, b: BlockState) -> bool:
        tcp = self.robot.T_world_tcp[:3, 3]
        return float(np.linalg.norm(a.T_world[:3, 3] - tcp)) < float(np.linalg.norm(b.T_world[:3, 3] - tcp))

    def _held(self, b: BlockState, finger_contacts: dict[str, int] | None) -> bool:
        width_ok = min(b.size[:2]) - GRASP_TOLERANCE <= self.robot.gripper_width <= max(b.size[:2]) + GRASP_TOLERANCE
        if not width_ok:
            return False
        if finger_contacts is not None and finger_contacts.get(b.id, 0) < 2:
            return False
        if b.observed:  # every tick: plain floats
            return math.dist(b.T_world[:3, 3].tolist(), self.robot.T_world_tcp[:3, 3].tolist()) < NEAR_TCP
        # Unseen: the width alone says "holding" only of a block not known to have left the hand.
        return finger_contacts is not None or not b.lost

    # --- the paper's predicates ----------------------------------------------------------
    def container(self, cid: str) -> ContainerState:
        """The container ``cid``; a KeyError naming the containers there are if it is not here."""
        return self._container(cid)

    def _container(self, cid: str) -> ContainerState:
        if cid not in self.containers:
            raise KeyError(f"no container {cid!r} in the world (have: {', '.join(self.containers)})")
        return self.containers[cid]

    def _block(self, bid: str) -> BlockState:
        if bid not in self.blocks:
            raise KeyError(f"no object {bid!r} in the world (have: {', '.join(self.blocks)})")
        return self.blocks[bid]

    def _role(self, cid: str) -> str:
        return f"{self._container(cid).spec.kind} {cid}"

    def contains(self, cid: str, bid: str, letter: str = "O") -> Check:
        """``O(o_j)`` / ``I(o_j)``: container ``cid`` holds block ``bid``."""
        c, _ = self._container(cid), self._block(bid)
        st = f"{letter}({bid})"
        if bid in c.contents:
            return Check(True, st)
        if self.robot.holding == bid:
            return Check(False, st, f"{bid} is in the gripper, not in {self._role(cid)}")
        if not c.contents:
            return Check(False, st, f"{self._role(cid)} is empty")
        return Check(False, st, f"{self._role(cid)} holds {', '.join(sorted(c.contents))}, not {bid}")

    def lacks(self, cid: str, bid: str, letter: str = "O") -> Check:
        """``O(.)`` after pickup: block ``bid`` has left container ``cid``."""
        c = self._container(cid)
        st = f"{letter}(.)"
        if bid in c.contents:
            return Check(False, st, f"{bid} is still in {self._role(cid)}")
        return Check(True, st)

    def has_room(self, cid: str, letter: str = "I") -> Check:
        """``I(.)``: container ``cid`` has capacity for one more object."""
        c = self._container(cid)
        st = f"{letter}(.)"
        if len(c.contents) < c.spec.capacity:
            return Check(True, st)
        return Check(False, st, f"{self._role(cid)} is full ({', '.join(sorted(c.contents))}, capacity {c.spec.capacity})")

    def is_empty(self, cid: str, ignore: frozenset[str] | set[str] = frozenset()) -> Check:
        """``empty(cid)``: container ``cid`` holds no object (other than those in ``ignore``, e.g.
        objects a loop gave up on); the loop over a source ends when it holds."""
        c = self._container(cid)
        st = f"empty({cid})"
        left = sorted(c.contents - set(ignore))
        if not left:
            return Check(True, st)
        return Check(False, st, f"{self._role(cid)} still holds {', '.join(left)}")

    def is_full(self, cid: str) -> Check:
        """``full(cid)``: container ``cid`` holds as many objects as its capacity (no I(.))."""
        c = self._container(cid)
        st = f"full({cid})"
        if len(c.contents) >= c.spec.capacity:
            return Check(True, st, f"{self._role(cid)} holds {len(c.contents)} of {c.spec.capacity}")
        return Check(False, st, f"{self._role(cid)} holds {len(c.contents)} of {c.spec.capacity}")

    def gripper_empty(self) -> Check:
        """``R(.)``: the gripper holds nothing."""
        if self.robot.holding is None:
            return Check(True, "R(.)")
        return Check(False, "R(.)", f"the gripper holds {self.robot.holding}")

    def holding(self, bid: str) -> Check:
        """``R(o_j)``: the gripper holds block ``bid``."""
        b = self._block(bid)
        st = f"R({bid})"
        if self.robot.holding == bid:
            return Check(True, st)
        w = self.robot.gripper_width
        if self.robot.holding:
            return Check(False, st, f"the gripper holds {self.robot.holding}, not {bid}")
        if b.lost:
            return Check(False, st, f"the gripper is empty (width {w * 1000:.1f} mm; {bid} left the hand without being "
                                    "let go, and where it lies is not known)")
        dist = np.linalg.norm(b.T_world[:3, 3] - self.robot.T_world_tcp[:3, 3])
        return Check(False, st, f"the gripper is empty (width {w * 1000:.1f} mm, {bid} is {dist * 1000:.0f} mm from the TCP)")

    def tcp_inside(self, cid: str) -> Check:
        """The TCP is inside container ``cid``'s inner space."""
        st = f"TCP in {cid}"
        if self.robot.inside == cid:
            return Check(True, st)
        where = f"in {self.robot.inside}" if self.robot.inside else "outside every container"
        return Check(False, st, f"the TCP is {where}")

    def tcp_free(self) -> Check:
        """The TCP is outside every container (a free position)."""
        if self.robot.inside is None:
            return Check(True, "TCP free")
        return Check(False, "TCP free", f"the TCP is still in {self.robot.inside}")

    def around(self, cid: str, bid: str, letter: str = "O") -> Check:
        """``O(o_j, R(.))``: the empty gripper is in container ``cid`` around block ``bid``."""
        st = f"{letter}({bid}, R(.))"
        for sub in (self.contains(cid, bid, letter), self.gripper_empty(), self.tcp_inside(cid)):
            if not sub:
                return Check(False, st, sub.detail)
        d = np.linalg.norm(self._block(bid).T_world[:3, 3] - self.robot.T_world_tcp[:3, 3])
        if d > NEAR_TCP:
            return Check(False, st, f"{bid} is {d * 1000:.0f} mm from the TCP, not between the fingers")
        return Check(True, st)

    def loaded_inside(self, cid: str, bid: str, letter: str = "I") -> Check:
        """``I(R(o_j))``: the gripper holding ``bid`` is inside container ``cid``."""
        st = f"{letter}(R({bid}))"
        for sub in (self.holding(bid), self.tcp_inside(cid)):
            if not sub:
                return Check(False, st, sub.detail)
        return Check(True, st)

    def is_open(self, cid: str) -> Check:
        """The container can be reached into: it has no lid, or its lid is open."""
        c = self._container(cid)
        st = f"open({cid})"
        if c.lid_angle is None or c.lid_angle >= LID_OPEN:
            return Check(True, st)
        return Check(False, st, f"the lid of {self._role(cid)} is at {np.degrees(c.lid_angle):.0f} deg (open is >= {np.degrees(LID_OPEN):.0f})")

    def is_closed(self, cid: str) -> Check:
        """The container's lid is closed (a container without lid never counts as closed)."""
        c = self._container(cid)
        st = f"closed({cid})"
        if c.lid_angle is None:
            return Check(False, st, f"{self._role(cid)} has no lid")
        if c.lid_angle <= LID_CLOSED:
            return Check(True, st)
        return Check(False, st, f"the lid of {self._role(cid)} is at {np.degrees(c.lid_angle):.0f} deg (closed is <= {np.degrees(LID_CLOSED):.0f})")

    def is_located(self, cid: str) -> Check:
        """Perception trusts the container's pose."""
        st = f"located({cid})"
        if self._container(cid).located:
            return Check(True, st)
        return Check(False, st, f"{self._role(cid)} is not reliably located")

    def snapshot(self) -> dict:
        """A JSON-able summary for transition logs and reports."""
        return {
            "time": round(self.time, 4),
            "robot": {
                "holding": self.robot.holding, "inside": self.robot.inside,
                "gripper_width": round(self.robot.gripper_width, 4),
                "tcp": [round(float(v), 4) for v in self.robot.T_world_tcp[:3, 3]],
            },
            "containers": {
                c.id: {
                    "pose": [round(v, 4) for v in g.planar_of(c.T_world)[:2]] + [round(float(np.degrees(g.planar_of(c.T_world)[2])), 2)],
                    "contents": sorted(c.contents),
                    **({"lid_deg": round(float(np.degrees(c.lid_angle)), 1)} if c.lid_angle is not None else {}),
                }
                for c in self.containers.values()
            },
            "blocks": {b.id: [round(float(v), 4) for v in b.T_world[:3, 3]] for b in self.blocks.values()},
        }
