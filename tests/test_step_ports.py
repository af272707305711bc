"""Step node ports default to the blackboard keys of their own names; SubTrees use _autoremap."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import pytest

from handloop import trees
from handloop.executive.nodes import default_registry
from handloop.executive.registry import Registry
from handloop.executive.rules import RULES
from handloop.executive.steps import ROLE_PORTS, StepNode
from handloop.executive.trees import load_tree, models_xml

INPUTS = {"source": "crate_a", "sink": "crate_b", "object": "block_1", "skill": "demo_1"}


@pytest.fixture(scope="module")
def registry() -> Registry:
    return default_registry()


def doc(body: str, extra: str = "") -> str:
    return f'<root BTCPP_format="4" main_tree_to_execute="Main"><BehaviorTree ID="Main">{body}</BehaviorTree>{extra}</root>'


def steps_of(built) -> dict[str, StepNode]:
    return {n.name: n for n in built.root.iterate() if isinstance(n, StepNode)}


def values(node: StepNode) -> dict[str, object]:
    return {k: p.get() for k, p in node.ports.items()}


def test_a_step_without_port_attributes_reads_the_keys_of_its_port_names(registry):
    built = load_tree(doc("<Approach/>"), registry, inputs=INPUTS)
    assert values(steps_of(built)["Approach"]) == INPUTS
    built.set("object", "block_2")  # a reference: read at tick time, not copied at load time
    assert values(steps_of(built)["Approach"])["object"] == "block_2"
    built.release()


def test_a_default_key_that_is_not_set_reads_as_not_set(registry):
    built = load_tree(doc("<Move/>"), registry, inputs={"skill": "demo_1"})
    assert values(steps_of(built)["Move"]) == {"source": None, "sink": None, "object": None, "skill": "demo_1"}
    built.release()


def test_an_explicit_port_overrides_the_default(registry):
    built = load_tree(doc('<Sequence><Pickup name="a" object="{other}"/><Pickup name="b" object="block_9"/></Sequence>'),
                      registry, inputs={**INPUTS, "other": "block_7"})
    nodes = steps_of(built)
    assert values(nodes["a"]) == {**INPUTS, "object": "block_7"}
    assert values(nodes["b"]) == {**INPUTS, "object": "block_9"}
    built.release()


def test_autoremap_lets_a_subtree_see_the_callers_keys(registry):
    pick = '<BehaviorTree ID="Pick"><Sequence><Approach/><Pickup/></Sequence></BehaviorTree>'
    built = load_tree(doc('<SubTree ID="Pick" _autoremap="true"/>', pick), registry, inputs=INPUTS)
    assert [values(n) for n in steps_of(built).values()] == [INPUTS, INPUTS]
    built.release()
    private = load_tree(doc('<SubTree ID="Pick"/>', pick), registry, inputs=INPUTS)  # no remapping: own keys
    assert all(v is None for n in steps_of(private).values() for v in values(n).values())
    private.release()


@pytest.mark.parametrize("task", ["crate_to_crate", "shelf_to_crate", "box_to_box"])
def test_shipped_trees_name_no_step_ports(task, registry):
    root = ET.parse(trees.path(task)).getroot()
    step_tags = {r.node for r in RULES.values()} | {"Observe"}
    for e in root.iter():
        if e.tag in step_tags:
            assert not set(e.attrib) & set(ROLE_PORTS), f"{task}: {e.tag} repeats {e.attrib}"
        if e.tag == "SubTree":
            assert e.get("_autoremap") == "true" and set(e.attrib) == {"ID", "_autoremap"}
    built = load_tree(trees.path(task), registry, inputs=INPUTS)
    assert steps_of(built) and all(values(n) == INPUTS for n in steps_of(built).values())
    built.release()


def test_the_groot2_models_export_the_defaults(registry):
    models = ET.fromstring(models_xml(registry)).find("TreeNodesModel")
    for r in RULES.values():
        entry = models.find(f"Action[@ID='{r.node}']")
        assert {p.get("name"): p.get("default") for p in entry} == {n: f"{{{n}}}" for n in ROLE_PORTS}
    observe = models.find("Action[@ID='Observe']")
    assert {p.get("name"): p.get("default") for p in observe} == {"source": "{source}", "sink": "{sink}"}
