"""Which contacts a step may make: everything else the collision check reports as a collision.

Contacts are pairs (robot side, obstacle name). The robot side is a link of the robot model,
``"gripper"`` for all of its hand and finger bodies (the collision check expands it with the
robot model's ``gripper_bodies``, so no step names an arm's links), or ``"held"`` for the
object in the gripper. Which contacts each step may make is a column of the rule table
(:data:`executive.rules.RULES`, ``Rule.contacts``); :func:`allowed_contacts` turns it into the
pairs of one run's robot sides and obstacle names.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from handloop.executive.rules import Roles, rule

GRIPPER = "gripper"
HELD = "held"


@dataclass(frozen=True)
class AllowedContacts:
    """An explicit set of (robot side, obstacle name) pairs that are not collisions."""

    pairs: frozenset[tuple[str, str]] = field(default_factory=frozenset)

    def allows(self, side: str, obstacle: str) -> bool:
        """Whether robot side ``side`` (a body name, :data:`GRIPPER` or :data:`HELD`) may touch ``obstacle``."""
        return (side, obstacle) in self.pairs

    def __or__(self, other: "AllowedContacts") -> "AllowedContacts":
        return AllowedContacts(self.pairs | other.pairs)

    def without(self, obstacles: set[str] | frozenset[str]) -> "AllowedContacts":
        """These contacts except any with one of ``obstacles``."""
        return AllowedContacts(frozenset(p for p in self.pairs if p[1] not in obstacles))

    def describe(self) -> str:
        return ", ".join(f"{a}~{b}" for a, b in sorted(self.pairs)) or "none"


NONE = AllowedContacts()


def allowed_contacts(step: str, source: str, sink: str, obj: str | None) -> AllowedContacts:
    """The contacts ``step`` may make with container ids ``source``/``sink`` and object ``obj``."""
    roles = Roles(source, sink, obj)
    pairs: set[tuple[str, str]] = set()
    for contact in rule(step).contacts:
        obstacle = contact.obstacle(roles)
        if obstacle is not None:
            pairs.add((GRIPPER if contact.side == "gripper" else HELD, obstacle))
    return AllowedContacts(frozenset(pairs))
