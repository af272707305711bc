"""Which contacts a step may make: everything else the collision check reports as a collision.

Contacts are pairs (robot side, obstacle name). The robot side is a body name of
:mod:`executive.motion.collision` (``panda_hand``, ``panda_leftfinger``, ...) or ``"held"`` for the
object in the gripper. Per step (paper 3.2.2):

- approach: the hand and fingers with the object about to be grasped (they close around it);
- pickup: the same until the grasp, then the held object with its support (the source floor it
  is lifted off);
- placedown: the held object with its support (the sink floor it is set on), then after the
  release the hand and fingers with the object they let go of;
- leave: the hand and fingers with the object just placed;
- pre_source / post_source (pre_sink / post_sink): the hand and fingers with that container's lid
  and handle. The lid moves with the robot when it is opened or closed; the planner does not
  model that motion (the lid stays where the scene says), so these contacts cannot be checked;
- move, safemove: nothing.
"""

from __future__ import annotations

from dataclasses import dataclass, field

GRIPPER_BODIES: tuple[str, ...] = ("panda_hand", "panda_leftfinger", "panda_rightfinger")
HELD = "held"


@dataclass(frozen=True)
class AllowedContacts:
    """An explicit set of (robot side, obstacle name) pairs that are not collisions."""

    pairs: frozenset[tuple[str, str]] = field(default_factory=frozenset)

    def allows(self, body: str, obstacle: str) -> bool:
        return (body, obstacle) in self.pairs

    def __or__(self, other: "AllowedContacts") -> "AllowedContacts":
        return AllowedContacts(self.pairs | other.pairs)

    def describe(self) -> str:
        return ", ".join(f"{a}~{b}" for a, b in sorted(self.pairs)) or "none"


NONE = AllowedContacts()


def gripper_with(obstacles: list[str]) -> AllowedContacts:
    """Hand and fingers may touch each of ``obstacles``."""
    return AllowedContacts(frozenset((b, o) for b in GRIPPER_BODIES for o in obstacles))


def held_with(obstacles: list[str]) -> AllowedContacts:
    """The held object may touch each of ``obstacles``."""
    return AllowedContacts(frozenset((HELD, o) for o in obstacles))


def allowed_contacts(step: str, source: str, sink: str, obj: str | None) -> AllowedContacts:
    """The contacts ``step`` may make with container ids ``source``/``sink`` and object ``obj``."""
    objs = [obj] if obj else []
    if step == "approach":
        return gripper_with(objs)
    if step == "pickup":
        return gripper_with(objs) | held_with([f"{source}/floor"])
    if step == "placedown":
        return gripper_with(objs) | held_with([f"{sink}/floor"])
    if step == "leave":
        return gripper_with(objs)
    if step in ("pre_source", "post_source"):
        return gripper_with([f"{source}/lid", f"{source}/handle"])
    if step in ("pre_sink", "post_sink"):
        return gripper_with([f"{sink}/lid", f"{sink}/handle"])
    if step in ("move", "safemove"):
        return NONE
    raise ValueError(f"unknown step {step!r} (expected one of the ten steps of the loop)")
