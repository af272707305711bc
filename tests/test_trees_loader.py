"""Loading: ports and the blackboard, SubTree remapping and _autoremap, factories, namespaces."""

from __future__ import annotations

import py_trees
import pytest
from py_trees.common import Status

from handloop.executive.registry import NodeModel, Port
from handloop.executive.trees import BuiltTree, PortError, TreeError, load_tree
from handloop.executive.trees.testing import Journal, scripted_registry

S = Status.SUCCESS


class Typed(py_trees.behaviour.Behaviour):
    """Reads its int and float ports at every tick into ``seen``."""

    def __init__(self, args):
        super().__init__(args.name)
        self.ports = args.ports
        self.context = args.context
        self.seen: list[tuple] = []

    def update(self):
        self.seen.append((self.ports["count"].get(), self.ports["ratio"].get(), self.ports["flag"].get()))
        return S


TYPED = NodeModel("Typed", "Action", Typed, ports=(
    Port("count", int), Port("ratio", float, required=False, default=0.5),
    Port("flag", bool, required=False, default="true"),
))
REG = scripted_registry([TYPED])


def load(xml: str, **inputs) -> tuple[BuiltTree, Journal]:
    journal = Journal()
    return load_tree(xml, REG, context=journal, inputs=inputs), journal


def doc(*trees: str, main: str = "Main") -> str:
    return f'<root BTCPP_format="4" main_tree_to_execute="{main}">{"".join(trees)}</root>'


def reads(journal: Journal) -> list:
    return [e[2] for e in journal.events if e[0] == "read"]


def test_reference_is_read_at_tick_time():
    built, j = load(doc('<BehaviorTree ID="Main"><Script script="S" value="{v}"/></BehaviorTree>'), v="first")
    built.tick_once()
    built.set("v", "second")
    built.tick_once()
    assert reads(j) == ["first", "second"]


def test_unset_reference_reads_none():
    built, j = load(doc('<BehaviorTree ID="Main"><Script script="S" value="{missing}"/></BehaviorTree>'))
    assert built.tick_once() == S
    assert reads(j) == []  # the Script journals only values that are set


def test_output_port_writes_main_tree_key():
    built, _ = load(doc('<BehaviorTree ID="Main"><Script name="w" script="S" out="{result}"/></BehaviorTree>'))
    built.tick_once()
    assert built.get("result") == "w#1"
    assert built.get("nothing", "dflt") == "dflt"


def test_literals_and_blackboard_strings_convert_to_port_type():
    built, _ = load(doc('<BehaviorTree ID="Main"><Sequence><Typed name="lit" count="3" ratio="0.25" flag="false"/>'
                        '<Typed name="ref" count="{n}"/></Sequence></BehaviorTree>'), n="4")
    built.tick_once()
    lit, ref = [n for n in built.root.iterate() if isinstance(n, Typed)]
    assert lit.seen == [(3, 0.25, False)]
    assert ref.seen == [(4, 0.5, True)]  # declared defaults, the text one converted


def test_blackboard_text_of_wrong_type_raises_port_error():
    built, _ = load(doc('<BehaviorTree ID="Main"><Typed count="{n}"/></BehaviorTree>'), n="many")
    with pytest.raises(PortError, match="'many' is not a valid int"):
        built.tick_once()


def test_literal_port_cannot_be_written():
    built, _ = load(doc('<BehaviorTree ID="Main"><Typed count="3"/></BehaviorTree>'))
    node = next(n for n in built.root.iterate() if isinstance(n, Typed))
    with pytest.raises(PortError, match="holds a literal"):
        node.ports["count"].set(4)


def test_factory_gets_name_context_and_all_ports():
    built, j = load(doc('<BehaviorTree ID="Main"><Typed count="1"/></BehaviorTree>'))
    node = built.root
    assert node.name == "Typed" and node.context is j
    assert set(node.ports) == {"count", "ratio", "flag"}


def test_equals_shorthand_and_root_reference():
    built, j = load(doc(
        '<BehaviorTree ID="Main"><Sequence><Script script="S" value="{=}"/><SubTree ID="Sub" value="{other}"/>'
        '</Sequence></BehaviorTree>',
        '<BehaviorTree ID="Sub"><Sequence><Script script="S" value="{value}"/><Script script="S" value="{@value}"/>'
        '</Sequence></BehaviorTree>'), value="top", other="remapped")
    built.tick_once()
    assert reads(j) == ["top", "remapped", "top"]


def test_subtree_remapping_and_isolation():
    built, j = load(doc(
        '<BehaviorTree ID="Main"><Sequence><SubTree ID="Sub" value="{v}" out="{result}"/>'
        '<Script name="after" script="S" value="{tmp}"/></Sequence></BehaviorTree>',
        '<BehaviorTree ID="Sub"><Sequence><Script name="in" script="S" value="{value}" out="{out}"/>'
        '<Script name="scratch" script="S" out="{tmp}"/></Sequence></BehaviorTree>'), v="crate_a")
    built.tick_once()
    assert reads(j) == ["crate_a"]  # "after" sees no {tmp}: the subtree's own keys stay inside
    assert built.get("result") == "in#1"
    assert built.get("tmp") is None


def test_subtree_literal_input():
    built, j = load(doc('<BehaviorTree ID="Main"><SubTree ID="Sub" value="crate_b"/></BehaviorTree>',
                        '<BehaviorTree ID="Sub"><Script script="S" value="{value}"/></BehaviorTree>'))
    built.tick_once()
    assert reads(j) == ["crate_b"]


def test_subtree_autoremap_shares_parent_keys():
    built, j = load(doc('<BehaviorTree ID="Main"><SubTree ID="Sub" _autoremap="true"/></BehaviorTree>',
                        '<BehaviorTree ID="Sub"><Script name="s" script="S" value="{v}" out="{w}"/></BehaviorTree>'),
                    v="shared")
    built.tick_once()
    assert reads(j) == ["shared"]
    assert built.get("w") == "s#1"


def test_autoremap_literal_stays_local():
    built, j = load(doc(
        '<BehaviorTree ID="Main"><Sequence><SubTree ID="Sub" _autoremap="true" v="inner"/>'
        '<Script script="S" value="{v}"/></Sequence></BehaviorTree>',
        '<BehaviorTree ID="Sub"><Script script="S" value="{v}"/></BehaviorTree>'), v="outer")
    built.tick_once()
    assert reads(j) == ["inner", "outer"]


def test_nested_subtrees_pass_keys_through():
    built, j = load(doc(
        '<BehaviorTree ID="Main"><SubTree ID="A" x="{top}"/></BehaviorTree>',
        '<BehaviorTree ID="A"><SubTree ID="B" y="{x}"/></BehaviorTree>',
        '<BehaviorTree ID="B"><Script script="S" value="{y}"/></BehaviorTree>'), top="deep")
    built.tick_once()
    assert reads(j) == ["deep"]


def test_subtree_model_default_fills_unmapped_port():
    built, j = load(doc(
        '<BehaviorTree ID="Main"><SubTree ID="Sub"/></BehaviorTree>',
        '<BehaviorTree ID="Sub"><Script script="S" value="{value}"/></BehaviorTree>',
        '<TreeNodesModel><SubTree ID="Sub"><input_port name="value" default="from_model"/></SubTree></TreeNodesModel>'))
    built.tick_once()
    assert reads(j) == ["from_model"]


def test_same_subtree_twice_gets_separate_blackboards():
    built, j = load(doc(
        '<BehaviorTree ID="Main"><Sequence><SubTree ID="Sub" name="one" v="1"/><SubTree ID="Sub" name="two" v="2"/>'
        '</Sequence></BehaviorTree>',
        '<BehaviorTree ID="Sub"><Sequence><Script script="S" value="{v}"/></Sequence></BehaviorTree>'))
    built.tick_once()
    assert reads(j) == ["1", "2"]
    assert [n.name for n in built.root.children] == ["one", "two"]


def test_two_loaded_trees_do_not_share_keys():
    xml = doc('<BehaviorTree ID="Main"><Script script="S" value="{v}"/></BehaviorTree>')
    a, ja = load(xml, v="a")
    b, jb = load(xml, v="b")
    a.tick_once()
    b.tick_once()
    assert (reads(ja), reads(jb)) == (["a"], ["b"])
    assert a.namespace != b.namespace


def test_explicit_namespace_and_release():
    built, _ = load(doc('<BehaviorTree ID="Main"><Script script="S" out="{r}"/></BehaviorTree>'))
    built.tick_once()
    key = built.key("r")
    assert py_trees.blackboard.Blackboard.exists(key)
    built.release()
    assert not py_trees.blackboard.Blackboard.exists(key)
    named = load_tree(doc('<BehaviorTree ID="Main"><Script script="S"/></BehaviorTree>'), REG, Journal(),
                      namespace="/my_task")
    assert named.key("source") == "/my_task/source"
    named.release()


def test_main_tree_choice():
    xml = ('<root BTCPP_format="4"><BehaviorTree ID="Only"><Script name="x" script="S"/></BehaviorTree></root>')
    built, _ = load(xml)
    assert built.main_tree_id == "Only"
    two = doc('<BehaviorTree ID="Main"><Script script="S"/></BehaviorTree>',
              '<BehaviorTree ID="Other"><Script name="o" script="F"/></BehaviorTree>')
    other = load_tree(two, REG, Journal(), main_tree="Other")
    assert other.main_tree_id == "Other" and other.tick_once() == Status.FAILURE


def test_factory_errors_become_located_problems():
    with pytest.raises(TreeError) as e:
        load(doc('<BehaviorTree ID="Main">\n<Script script="SX"/></BehaviorTree>'))
    assert [str(p) for p in e.value.problems] == ["<string>:2: Script: script='SX' must be letters R, S, F"]


def test_load_from_file_path(tmp_path):
    f = tmp_path / "t.xml"
    f.write_text(doc('<BehaviorTree ID="Main"><Script script="S"/></BehaviorTree>'))
    built = load_tree(f, REG, Journal())
    assert built.file == str(f) and built.tick_once() == S
    assert built.info(built.root).line == 1
