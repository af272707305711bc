"""Pictures of a tree: unicode text (with statuses), DOT, SVG and PNG."""

from __future__ import annotations

import pytest
from py_trees.common import Status

from handloop.executive.trees import load_tree, tick_once
from handloop.executive.trees.render import dot, draw, unicode_tree
from handloop.executive.trees.testing import Journal, scripted_registry

XML = ('<root BTCPP_format="4" main_tree_to_execute="Main">'
       '<BehaviorTree ID="Main"><Sequence name="task"><SubTree ID="Sub" name="first" value="{v}"/>'
       '<Script name="b" script="R"/><Script script="S"/></Sequence></BehaviorTree>'
       '<BehaviorTree ID="Sub"><Inverter><Check name="c" script="F" value="{value}"/></Inverter></BehaviorTree></root>')


@pytest.fixture
def built():
    b = load_tree(XML, scripted_registry(), Journal(), inputs={"v": "x"})
    yield b
    b.release()


def test_unicode_tree_shows_types_names_and_ports(built):
    assert unicode_tree(built) == (
        'Sequence "task"\n'
        '├── SubTree Sub "first"  value={v}\n'
        '│   └── Inverter\n'
        '│       └── Check "c"  script=F value={value}\n'
        '├── Script "b"  script=R\n'
        '└── Script  script=S\n'
    )


def test_unicode_tree_with_statuses(built):
    assert tick_once(built) == Status.RUNNING
    lines = unicode_tree(built, show_status=True).splitlines()
    assert lines[0] == '[*] Sequence "task"'
    assert lines[1].endswith('[✓] SubTree Sub "first"  value={v}')
    assert lines[3].endswith('[✕] Check "c"  script=F value={value}')
    assert lines[4].endswith('[*] Script "b"  script=R')
    assert lines[5].endswith("[-] Script  script=S")


def test_dot_has_every_node_and_edge(built):
    text = dot(built)
    assert text.startswith('digraph "Main" {')
    assert text.count("[label=") == 6 and text.count(" -> ") == 5
    assert 'label="SubTree Sub \\"first\\"\\nvalue={v}"' in text


@pytest.mark.parametrize("suffix, magic", [(".png", b"\x89PNG"), (".svg", b"<?xml"), (".dot", b"digraph")])
def test_draw_formats(built, tmp_path, suffix, magic):
    out = draw(built, tmp_path / f"tree{suffix}")
    assert out.read_bytes().startswith(magic)


def test_draw_rejects_unknown_format(built, tmp_path):
    with pytest.raises(ValueError, match="use .svg, .png or .dot"):
        draw(built, tmp_path / "tree.jpg")
