"""Validation: every kind of problem, one ``FILE:LINE: message`` each; untrusted XML refused."""

from __future__ import annotations

from pathlib import Path

import pytest

from handloop.executive.trees import Problem, validate
from handloop.executive.trees.testing import scripted_registry
from handloop.executive.trees.xmldoc import MAX_BYTES

REG = scripted_registry()


def problems(tmp_path: Path, text: str, name: str = "t.xml") -> list[str]:
    f = tmp_path / name
    f.write_text(text, encoding="utf-8")
    return [str(p).replace(str(tmp_path) + "/", "") for p in validate(f, REG)]


def tree(body: str) -> str:
    """A one-tree file; the body starts on line 3."""
    return f'<root BTCPP_format="4">\n<BehaviorTree ID="Main">\n{body}\n</BehaviorTree>\n</root>\n'


def test_valid_file_has_no_problems(tmp_path):
    assert problems(tmp_path, tree('<Sequence><Script script="S"/></Sequence>')) == []


def test_problem_prints_file_line_message():
    assert str(Problem("a.xml", 7, "bad")) == "a.xml:7: bad"


def test_malformed_xml_reports_line(tmp_path):
    assert problems(tmp_path, '<root BTCPP_format="4">\n<BehaviorTree ID="Main">\n<Sequence>\n</BehaviorTree>\n</root>') \
        == ["t.xml:4: malformed XML: mismatched tag (column 3)"]


@pytest.mark.parametrize("text, message", [
    ('<?xml version="1.0"?>\n<!DOCTYPE root [<!ENTITY x "xxxxxxxx">]>\n<root/>',
     "t.xml:2: DOCTYPE declarations are not allowed in tree files"),
    ('<root>\n&x;</root>', "t.xml:2: malformed XML: undefined entity (column 1)"),
    ('', "t.xml:1: malformed XML: no element found (column 1)"),
    ('\x00\x01garbage', "t.xml:1: malformed XML: not well-formed (invalid token) (column 1)"),
])
def test_untrusted_constructs_are_refused(tmp_path, text, message):
    assert problems(tmp_path, text) == [message]


def test_billion_laughs_is_refused_before_expansion(tmp_path):
    lol = ('<?xml version="1.0"?>\n<!DOCTYPE lolz [\n<!ENTITY lol "lol">\n'
           '<!ENTITY lol2 "&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;">\n]>\n<root>&lol2;</root>')
    assert problems(tmp_path, lol) == ["t.xml:2: DOCTYPE declarations are not allowed in tree files"]


def test_oversized_file_is_refused(tmp_path):
    big = tree('<Script script="S"/>') + "<!--" + "x" * MAX_BYTES + "-->"
    out = problems(tmp_path, big)
    assert len(out) == 1 and out[0].startswith("t.xml:0: file is") and "the limit is MAX_TREE_FILE_BYTES = 1048576" in out[0]


def test_missing_file(tmp_path):
    out = [str(p) for p in validate(tmp_path / "nope.xml", REG)]
    assert len(out) == 1 and out[0].endswith("nope.xml:0: cannot read file: No such file or directory")


def test_unknown_node_type_suggests_closest_names(tmp_path):
    assert problems(tmp_path, tree('<Sequence>\n<Scrip script="S"/>\n<sequence><Script script="S"/></sequence>\n'
                                   '<Zzzz/>\n</Sequence>')) == [
        "t.xml:4: unknown node type 'Scrip' (did you mean Script?)",
        "t.xml:5: unknown node type 'sequence' (did you mean Sequence, ReactiveSequence, SequenceWithMemory?)",
        "t.xml:6: unknown node type 'Zzzz'",
    ]


def test_port_problems(tmp_path):
    assert problems(tmp_path, tree(
        '<Sequence>\n<Script/>\n<Script script="S" vaule="x"/>\n<RetryUntilSuccessful num_attempts="two">'
        '<Script script="S"/></RetryUntilSuccessful>\n<Script script="S" out="literal"/>\n'
        '<Script script="S" value="{broken"/>\n</Sequence>')) == [
        "t.xml:4: Script: missing required port 'script'",
        "t.xml:5: Script has no port 'vaule' (did you mean value?) (its ports: script, value, out)",
        "t.xml:6: RetryUntilSuccessful.num_attempts: 'two' is not a valid int (the port takes int)",
        "t.xml:7: Script.out is an output port and needs a {key}, not 'literal'",
        "t.xml:8: Script.value: malformed blackboard reference '{broken' (expected {key}, {@key} or {=})",
    ]


def test_children_counts(tmp_path):
    assert problems(tmp_path, tree(
        '<Sequence>\n<Inverter><Script script="S"/><Script script="S"/></Inverter>\n<Sequence/>\n'
        '<Script script="S"><Script script="S"/></Script>\n</Sequence>')) == [
        "t.xml:4: Inverter must have exactly 1 child, it has 2",
        "t.xml:5: Sequence must have at least 1 child, it has 0",
        "t.xml:6: Script must have no children, it has 1",
    ]


def test_behavior_tree_needs_exactly_one_child(tmp_path):
    assert problems(tmp_path, tree('<Script script="S"/>\n<Script script="S"/>')) == [
        "t.xml:2: BehaviorTree 'Main' must have exactly 1 child, it has 2"]


def test_subtree_problems(tmp_path):
    text = ('<root BTCPP_format="4" main_tree_to_execute="Main">\n'
            '<BehaviorTree ID="Main"><Sequence>\n<SubTree ID="Pik"/>\n<SubTree ID="A" _autoremap="maybe"/>\n'
            '</Sequence></BehaviorTree>\n'
            '<BehaviorTree ID="A"><SubTree ID="B"/></BehaviorTree>\n'
            '<BehaviorTree ID="B">\n<SubTree ID="A"/></BehaviorTree>\n'
            '<BehaviorTree ID="Pick"><Script script="S"/></BehaviorTree>\n</root>')
    assert problems(tmp_path, text) == [
        "t.xml:3: SubTree names unknown BehaviorTree 'Pik' (did you mean Pick?) (BehaviorTrees: Main, A, B, Pick)",
        "t.xml:4: _autoremap='maybe' is not a boolean",
        "t.xml:8: recursive SubTree: A -> B -> A",
    ]


def test_self_recursion(tmp_path):
    assert problems(tmp_path, tree('<Sequence><SubTree ID="Main"/></Sequence>')) == [
        "t.xml:3: recursive SubTree: Main -> Main"]


def test_long_subtree_chain_is_limited_without_crashing(tmp_path):
    n = 300
    trees = "".join(f'<BehaviorTree ID="T{i}"><SubTree ID="T{i + 1}"/></BehaviorTree>\n' for i in range(n))
    text = f'<root BTCPP_format="4" main_tree_to_execute="T0">\n{trees}<BehaviorTree ID="T{n}"><Script script="S"/></BehaviorTree></root>'
    assert problems(tmp_path, text) == [
        "t.xml:2: BehaviorTree 'T0' nests nodes 301 levels deep, SubTrees included (limit 128)"]


def test_main_tree_problems(tmp_path):
    two = '<BehaviorTree ID="A"><Script script="S"/></BehaviorTree><BehaviorTree ID="B"><Script script="S"/></BehaviorTree>'
    assert problems(tmp_path, f'<root BTCPP_format="4">{two}</root>') == [
        "t.xml:1: missing main tree: 2 BehaviorTrees (A, B) and no main_tree_to_execute on <root>"]
    assert problems(tmp_path, f'<root BTCPP_format="4" main_tree_to_execute="C">{two}</root>') == [
        "t.xml:1: main tree 'C' is not defined (BehaviorTrees: A, B)"]
    assert problems(tmp_path, '<root BTCPP_format="4"/>') == ["t.xml:1: no <BehaviorTree> in the file"]


def test_root_problems(tmp_path):
    assert problems(tmp_path, '<tree/>') == ["t.xml:1: the top element must be <root>, not <tree>"]
    out = problems(tmp_path, '<root BTCPP_format="3">\n<BehaviorTree ID="A"><Script script="S"/></BehaviorTree>\n<Extra/></root>')
    assert out == ["t.xml:1: BTCPP_format='3': handloop reads BehaviorTree.CPP format 4 only",
                   "t.xml:3: unexpected element <Extra> under <root> (expected BehaviorTree, TreeNodesModel or include)"]


def test_duplicate_tree_id(tmp_path):
    out = problems(tmp_path, '<root main_tree_to_execute="A">\n<BehaviorTree ID="A"><Script script="S"/></BehaviorTree>\n'
                             '<BehaviorTree ID="A"><Script script="S"/></BehaviorTree></root>')
    assert out == ["t.xml:3: BehaviorTree ID 'A' is defined twice (first at t.xml:2)"]


def test_generic_form_category_mismatch_and_missing_id(tmp_path):
    assert problems(tmp_path, tree('<Sequence>\n<Condition ID="Sequence"><Script script="S"/></Condition>\n'
                                   '<Action/>\n</Sequence>')) == [
        "t.xml:4: <Condition ID='Sequence'>: Sequence is a Control",
        "t.xml:5: <Action> needs an ID attribute",
    ]


def test_script_attributes_refused_editor_attributes_ignored(tmp_path):
    assert problems(tmp_path, tree('<Sequence _uid="3" _fullpath="x">\n<Script script="S" _skipIf="x==1" _description="d"/>'
                                   '\n</Sequence>')) == [
        "t.xml:4: _skipIf: BT.CPP script conditions are not supported by handloop"]


def test_tree_nodes_model_consistency(tmp_path):
    text = ('<root BTCPP_format="4">\n<BehaviorTree ID="Main"><Script script="S"/></BehaviorTree>\n<TreeNodesModel>\n'
            '<Action ID="Script" editable="true">\n<input_port name="script"/>\n<input_port name="nope"/>\n'
            '<input_port name="out"/>\n</Action>\n<Action ID="Sequence"/>\n<Action ID="Fly"/>\n'
            '<SubTree ID="Ghost"/>\n<Thing ID="X"/>\n</TreeNodesModel>\n</root>')
    assert problems(tmp_path, text) == [
        "t.xml:6: TreeNodesModel: Script has no port 'nope' (its ports: script, value, out)",
        "t.xml:7: TreeNodesModel: port 'out' of Script is an output port, not input",
        "t.xml:9: TreeNodesModel declares 'Sequence' as Action, but it is a Control",
        "t.xml:10: TreeNodesModel declares Action 'Fly', which handloop does not provide",
        "t.xml:11: TreeNodesModel declares SubTree 'Ghost', but no BehaviorTree has that ID",
        "t.xml:12: TreeNodesModel: unexpected element <Thing> (expected Action, Condition, Control, Decorator or SubTree)",
    ]


def test_subtree_model_mandatory_port(tmp_path):
    text = ('<root BTCPP_format="4" main_tree_to_execute="Main">\n<BehaviorTree ID="Main"><Sequence>\n'
            '<SubTree ID="Sub"/>\n<SubTree ID="Sub" _autoremap="true"/>\n<SubTree ID="Sub" value="{v}"/>\n'
            '</Sequence></BehaviorTree>\n<BehaviorTree ID="Sub"><Script script="S" value="{value}"/></BehaviorTree>\n'
            '<TreeNodesModel><SubTree ID="Sub"><input_port name="value"/></SubTree></TreeNodesModel></root>')
    assert problems(tmp_path, text) == [
        "t.xml:3: SubTree Sub: missing port 'value' (declared without default in TreeNodesModel)"]


def test_include_relative_file(tmp_path):
    (tmp_path / "lib").mkdir()
    (tmp_path / "lib" / "pick.xml").write_text(
        '<root BTCPP_format="4"><BehaviorTree ID="Pick"><Script script="S"/></BehaviorTree></root>')
    main = ('<root BTCPP_format="4" main_tree_to_execute="Main">\n<include path="lib/pick.xml"/>\n'
            '<BehaviorTree ID="Main"><SubTree ID="Pick"/></BehaviorTree></root>')
    assert problems(tmp_path, main) == []


def test_include_outside_folder_or_missing_is_refused(tmp_path):
    main = ('<root BTCPP_format="4" main_tree_to_execute="Main">\n<include path="../secret.xml"/>\n'
            '<include path="/etc/passwd"/>\n<include path="missing.xml"/>\n'
            '<BehaviorTree ID="Main"><Script script="S"/></BehaviorTree></root>')
    assert problems(tmp_path, main) == [
        "t.xml:2: <include path='../secret.xml'>: only relative paths below the including file's folder are allowed",
        "t.xml:3: <include path='/etc/passwd'>: only relative paths below the including file's folder are allowed",
        "t.xml:4: <include path='missing.xml'>: cannot read file: No such file or directory",
    ]


def test_validate_reports_every_problem_sorted(tmp_path):
    out = problems(tmp_path, tree('<Sequence>\n<Nope/>\n<Script/>\n<Inverter/>\n</Sequence>'))
    assert [int(line.split(":")[1]) for line in out] == [4, 5, 6]
