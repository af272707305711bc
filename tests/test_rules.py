"""The rule table: one entry per step, and every reader of a rule reads it from there."""

from __future__ import annotations

from pathlib import Path

import pytest

from handloop.executive import steps
from handloop.executive.motion.allowed import GRIPPER, allowed_contacts
from handloop.executive.nodes import default_registry
from handloop.executive.rules import PI_GROUPS, RULES, STEP_FRAME, STEPS, rule, rule_table
from handloop.executive.steps import STEP_CLASSES, StepNode
from handloop.skills.rules import LearnedSegment, SkillError, pi_group

DOCS = Path(__file__).resolve().parents[1] / "docs"


def test_the_ten_steps_in_loop_order():
    assert STEPS == ("pre_sink", "pre_source", "approach", "pickup", "move",
                     "placedown", "leave", "post_sink", "post_source", "safemove")


def test_frames_and_pi_groups_are_the_papers():
    assert {s for s, f in STEP_FRAME.items() if f == "world"} == {"move", "safemove"}
    assert {s for s, f in STEP_FRAME.items() if f == "source"} == {"pre_source", "approach", "pickup", "post_source"}
    assert PI_GROUPS == {"pick": ("pre_source", "approach", "pickup"), "place": ("pre_sink", "placedown", "leave"),
                         "move": ("move", "safemove"), "post": ("post_sink", "post_source")}
    assert pi_group("approach") == "pick" and pi_group("task") == "task"


def test_step_nodes_are_declared_classes_named_by_the_table():
    for step, r in RULES.items():
        cls = getattr(steps, r.node)
        assert STEP_CLASSES[step] is cls and cls.rule is r and cls.__module__ == steps.__name__
        assert default_registry().get(r.node).description.startswith(f"{step}: {r.text()}")
    assert set(STEP_CLASSES) == set(RULES)


def test_a_step_node_class_must_carry_its_rules_name():
    with pytest.raises(TypeError, match="whose node is Approach"):
        type("Approachh", (StepNode,), {"rule": RULES["approach"]})


def test_allowed_contacts_come_from_the_table():
    a = allowed_contacts("pickup", "src", "snk", "b1")
    assert a.pairs == {(GRIPPER, "b1"), ("held", "src/floor")}
    assert allowed_contacts("approach", "src", "snk", None).pairs == frozenset()  # no object: nothing to touch
    with pytest.raises(ValueError, match="one of the ten steps"):
        rule("dance")


def test_a_learned_segment_must_be_in_its_rules_frame():
    with pytest.raises(SkillError, match="must be in the sink frame"):
        LearnedSegment("placedown", "source", [], 0.0, 1.0)


def test_the_docs_show_the_table_as_it_is():
    assert rule_table() in (DOCS / "trees.md").read_text()
