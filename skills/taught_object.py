"""The taught object of a skill: where the one demonstrated transfer grasped and set it down.

An object loop (:mod:`executive.object_loop`) replays one taught transfer for many objects,
mapped from the taught object to each one (:mod:`executive.object_frames`). What it needs of the
demonstration is read here from the learned rules: the hand's pose at the grasp (approach's goal,
in the source frame) and at the release (placedown's goal, in the sink frame), the width the
fingers opened to, and where the object stood when the hand grasped it and what it is (its id
and size), which the skill records (:class:`~handloop.skills.rules.TaughtPose`, from the
demonstration: the sim's physics or the executive's world at the grasp, docs/skills.md).
"""

from __future__ import annotations

import numpy as np

from handloop.executive import geometry as g
from handloop.executive.object_frames import TaughtObject

from .demonstration import GripperEvent
from .rules import Skill, SkillError


def _goal(skill: Skill, step: str) -> np.ndarray:
    rule = skill.rule(step)
    if rule is None or not rule.motions:
        raise SkillError(f"{skill.describe()} has no {step} motion, so it teaches no object-relative transfer")
    return rule.motions[-1].goal


def taught_object(skill: Skill) -> TaughtObject:
    """The object of ``skill``'s demonstration, where the skill records it stood at the grasp.

    Held rigidly from grasp to release, it was set down at ``T_sink_tcp(release) @
    inv(T_source_tcp(grasp)) @ T_source_object`` in the sink frame (the hand's release, which the
    loop maps to each place; not where it came to rest, which may lie a drop lower).
    Raises :class:`SkillError` naming the skill when it records no taught object pose.
    """
    if skill.taught_pose is None:
        raise SkillError(f"{skill.describe()} records no taught object pose (where its demonstration grasped "
                         f"{skill.task.object_id} in the source), so an object loop cannot repeat it: it was learned "
                         "from a demonstration without one (recorded before handloop kept it); teach "
                         f"{skill.task.kind} again")
    T_source_object = skill.taught_pose.T_source_object
    grasp, release = _goal(skill, "approach"), _goal(skill, "placedown")
    T_sink_object = release @ g.inverse(grasp) @ T_source_object
    leave = skill.rule("leave")
    widths = [p.width for p in (leave.parts if leave is not None else []) if isinstance(p, GripperEvent)]
    if not widths:
        raise SkillError(f"{skill.describe()} has no release in its leave rule, so the fingers' opening is unknown")
    return TaughtObject(
        size=tuple(float(s) for s in skill.task.object_size), T_source_object=np.asarray(T_source_object, float),
        T_sink_object=T_sink_object,
        grasp_yaw=g.planar_of(grasp)[2] - g.planar_of(T_source_object)[2],
        release_yaw=g.planar_of(release)[2], opening=float(max(widths)),
    )
