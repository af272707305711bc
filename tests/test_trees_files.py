"""The shipped task trees, the ``handloop tree`` command, a foreign BT.CPP file and Groot2 round trips."""

from __future__ import annotations

import argparse
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path
from types import SimpleNamespace

import py_trees
import pytest
from py_trees.common import Status

from handloop import trees
from handloop.cli import main
from handloop.cli import tree as tree_cmd
from handloop.executive.nodes import default_registry
from handloop.executive.registry import NodeModel, Registry
from handloop.executive.trees import load_tree, models_xml, validate
from handloop.executive.trees.builtins import builtin_models
from handloop.executive.trees.render import unicode_tree

REPO = Path(__file__).resolve().parents[1]
FOREIGN = Path(__file__).parent / "data" / "foreign_tree.xml"
TASKS = ("crate_to_crate", "shelf_to_crate", "box_to_box")
FULL_LOOP = ["PreSink", "PreSource", "Approach", "Pickup", "Move", "Placedown", "Leave",
             "PostSink", "PostSource", "SafeMove"]
INPUTS = {"source": "box_a", "sink": "box_b", "object": "block_1", "skill": "demo_1"}


@pytest.fixture(scope="module")
def registry() -> Registry:
    return default_registry()


class StandIn(py_trees.behaviour.Behaviour):
    """Takes the place of a step: plays ``context.scripts[name]`` and journals its port values."""

    def __init__(self, args):
        super().__init__(args.name)
        self.ports, self.ctx, self.played = args.ports, args.context, 0

    def update(self):
        script = self.ctx.scripts.get(self.name, "S")
        letter = script[min(self.played, len(script) - 1)]
        self.played += 1
        self.ctx.events.append((self.name, {k: p.get() for k, p in self.ports.items()}))
        return {"S": Status.SUCCESS, "F": Status.FAILURE, "R": Status.RUNNING}[letter]


def stand_in_registry(real: Registry) -> Registry:
    """The real models' names and ports, built as StandIn leaves (no robot, world or skills)."""
    builtin = {m.type_name for m in builtin_models()}
    reg = Registry()
    for m in real.models():
        if m.type_name in builtin:
            reg.add(m)
        else:
            reg.add(NodeModel(m.type_name, m.category, StandIn, m.ports, m.description,
                              m.min_children, m.max_children))
    return reg


def leaves(built) -> list[str]:
    return [built.info(n).type_name for n in built.root.iterate() if not n.children]


def ns(**kw) -> argparse.Namespace:
    return argparse.Namespace(**kw)


# --- the shipped trees ---------------------------------------------------------------------


@pytest.mark.parametrize("task", TASKS)
def test_shipped_tree_validates_with_full_registry(task, registry):
    assert validate(trees.path(task), registry) == []


def test_trees_are_found_from_any_directory(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    for task in TASKS:
        assert tree_cmd.resolve(task) == trees.path(task)
        assert tree_cmd.resolve(task).is_file()


def test_box_to_box_has_the_full_loop_in_order(registry):
    built = load_tree(trees.path("box_to_box"), registry)
    assert leaves(built) == ["Observe"] + FULL_LOOP  # every task first locates its containers
    built.release()


@pytest.mark.parametrize("task", ["crate_to_crate", "shelf_to_crate"])
def test_crate_and_shelf_trees_have_pick_move_place_safemove(task, registry):
    built = load_tree(trees.path(task), registry)
    assert leaves(built) == ["Observe", "Approach", "Pickup", "Move", "Placedown", "Leave", "SafeMove"]
    built.release()


def test_pick_and_place_subtrees_are_identical_in_every_file():
    def subtree(task: str, tree_id: str) -> str:
        root = ET.parse(trees.path(task)).getroot()
        return ET.tostring(next(t for t in root.iter("BehaviorTree") if t.get("ID") == tree_id))

    for tree_id in ("Pick", "Place"):
        assert len({subtree(t, tree_id) for t in TASKS}) == 1, tree_id


def test_every_file_says_what_it_is_for():
    for task in TASKS:
        assert f"<!--\n  {task}: level" in trees.path(task).read_text()


def test_failed_pickup_is_retried_by_reapproaching(registry):
    ctx = SimpleNamespace(scripts={"Pickup": "FS"}, events=[])
    built = load_tree(trees.path("crate_to_crate"), stand_in_registry(registry), ctx, inputs=INPUTS)
    assert built.tick_once() == Status.SUCCESS
    assert [name for name, _ in ctx.events] == ["Observe", "Approach", "Pickup", "Approach", "Pickup", "Move",
                                                "Placedown", "Leave", "SafeMove"]
    assert ctx.events[0][1] == {"source": "box_a", "sink": "box_b"}
    assert ctx.events[1][1] == {"source": "box_a", "sink": "box_b", "object": "block_1", "skill": "demo_1"}
    assert ctx.events[5][1] == {"source": "box_a", "sink": "box_b", "object": "block_1", "skill": "demo_1"}
    built.release()


def test_second_failed_pickup_fails_the_task(registry):
    ctx = SimpleNamespace(scripts={"Pickup": "F"}, events=[])
    built = load_tree(trees.path("crate_to_crate"), stand_in_registry(registry), ctx, inputs=INPUTS)
    assert built.tick_once() == Status.FAILURE
    assert [name for name, _ in ctx.events] == ["Observe", "Approach", "Pickup", "Approach", "Pickup"]
    built.release()


def test_box_to_box_ticks_the_ten_steps_with_their_ports(registry):
    ctx = SimpleNamespace(scripts={"Move": "RRS"}, events=[])
    built = load_tree(trees.path("box_to_box"), stand_in_registry(registry), ctx, inputs=INPUTS)
    statuses = [built.tick_once() for _ in range(3)]
    assert statuses == [Status.RUNNING, Status.RUNNING, Status.SUCCESS]
    order = [name for name, _ in ctx.events]
    assert order == ["Observe"] + FULL_LOOP[:4] + ["Move", "Move", "Move"] + FULL_LOOP[5:]
    every = {"source": "box_a", "sink": "box_b", "object": "block_1", "skill": "demo_1"}
    assert dict(ctx.events)["PreSink"] == every  # each step knows both containers of the task
    assert dict(ctx.events)["SafeMove"] == every
    built.release()


# --- the command ---------------------------------------------------------------------------


def test_cli_validate_shipped_trees(registry, capsys):
    files = [str(trees.path(t)) for t in TASKS]
    assert tree_cmd.run(ns(tree_command="validate", files=files), registry) == 0
    assert capsys.readouterr().out.count(": ok") == 3


def test_cli_validate_reports_problems_and_exits_1(registry, tmp_path, capsys):
    bad = tmp_path / "bad.xml"
    bad.write_text('<root BTCPP_format="4">\n<BehaviorTree ID="M">\n<Aproach/>\n</BehaviorTree></root>')
    code = tree_cmd.run(ns(tree_command="validate", files=[str(trees.path("box_to_box")), str(bad)]), registry)
    err = capsys.readouterr().err.splitlines()
    assert code == 1
    assert err == [f"{bad}:3: unknown node type 'Aproach' (did you mean Approach?)"]


def test_foreign_bt_cpp_file_lists_unknown_types_with_lines(registry, capsys):
    assert tree_cmd.run(ns(tree_command="validate", files=[str(FOREIGN)]), registry) == 1
    err = capsys.readouterr().err.splitlines()
    found = [(line.split(":")[1], line.split("'")[1]) for line in err]
    assert found == [("10", "RecoveryNode"), ("11", "PipelineSequence"), ("12", "RateController"),
                     ("13", "ComputePathToPose"), ("15", "FollowPath"), ("18", "GoalUpdated"),
                     ("20", "ClearEntireCostmap"), ("21", "Wait"), ("22", "BackUp")]
    assert all(line.startswith(f"{FOREIGN}:") and "unknown node type" in line for line in err)


def test_cli_show_prints_ten_steps_in_order(registry, capsys):
    assert tree_cmd.run(ns(tree_command="show", file="box_to_box", dot=None), registry) == 0
    out = capsys.readouterr().out
    names = [line.split("── ")[1].split()[0] for line in out.splitlines() if "── " in line]
    steps = [n for n in names if n in FULL_LOOP]
    assert steps == FULL_LOOP
    assert "├── PreSink\n" in out  # its ports are the defaults: nothing written, nothing shown


def test_cli_show_draws(registry, tmp_path, capsys):
    out = tmp_path / "t.svg"
    assert tree_cmd.run(ns(tree_command="show", file="crate_to_crate", dot=str(out)), registry) == 0
    assert out.read_text().lstrip().startswith("<?xml") and "Approach" in out.read_text()
    capsys.readouterr()
    bad = main(["tree", "show", "crate_to_crate", "--dot", str(tmp_path / "t.gif")])
    assert bad == 1 and "use .svg, .png or .dot" in capsys.readouterr().err


def test_cli_show_of_broken_file_prints_problems(registry, tmp_path, capsys):
    bad = tmp_path / "bad.xml"
    bad.write_text("<root>")
    assert tree_cmd.run(ns(tree_command="show", file=str(bad), dot=None), registry) == 1
    assert capsys.readouterr().err.startswith(f"{bad}:1: malformed XML")


def test_cli_models_lists_handloop_nodes_not_builtins(registry, capsys):
    assert tree_cmd.run(ns(tree_command="models", all=False), registry) == 0
    root = ET.fromstring(capsys.readouterr().out)
    entries = {e.get("ID"): e for e in root.find("TreeNodesModel")}
    assert set(FULL_LOOP) <= set(entries)
    assert {"ObjectIn", "GripperEmpty", "Holding", "ContainerOpen", "ContainerClosed"} <= set(entries)
    assert "Sequence" not in entries and "RetryUntilSuccessful" not in entries
    assert entries["ObjectIn"].tag == "Condition"
    move = {p.get("name"): p for p in entries["Move"]}
    assert list(move) == ["source", "sink", "object", "skill"]
    assert move["source"].tag == "input_port" and move["source"].get("type") == "std::string"
    tree_cmd.run(ns(tree_command="models", all=True), registry)
    assert 'ID="RetryUntilSuccessful"' in capsys.readouterr().out


def test_module_entry_point_never_prints_a_traceback(tmp_path):
    bad = tmp_path / "bad.xml"
    bad.write_bytes(b"<root><BehaviorTree ID='x'>\xff\xfe</root>")
    files = [str(trees.path(t)) for t in TASKS]
    ok = subprocess.run([sys.executable, "-m", "handloop.cli", "tree", "validate", *files],
                        cwd=REPO, capture_output=True, text=True)
    assert ok.returncode == 0, ok.stderr
    broken = subprocess.run([sys.executable, "-m", "handloop.cli", "tree", "validate", str(bad), str(FOREIGN)],
                            cwd=REPO, capture_output=True, text=True)
    assert broken.returncode == 1
    assert "Traceback" not in broken.stderr
    assert broken.stderr.splitlines()[0].startswith(f"{bad}:1: malformed XML")


# --- Groot2 --------------------------------------------------------------------------------


def groot_saved(task: str, registry: Registry) -> str:
    """``task``'s tree as Groot2 writes it back: editor attributes, its own TreeNodesModel."""
    root = ET.parse(trees.path(task)).getroot()
    uid = 0
    for tree in root.iter("BehaviorTree"):
        tree.set("_fullpath", "")
        for element in tree.iter():
            if element is not tree:
                uid += 1
                element.set("_uid", str(uid))
            if element.tag == "SubTree":  # Groot2 writes the _autoremap box as it was loaded
                element.set("_autoremap", element.get("_autoremap", "false"))
                element.set("_fullpath", f"{element.get('ID')}::{uid}")
    old = root.find("TreeNodesModel")
    subtrees = [e for e in old if e.tag == "SubTree"] if old is not None else []
    if old is not None:
        root.remove(old)
    model = ET.fromstring(models_xml(registry)).find("TreeNodesModel")
    for entry in [*model, *subtrees]:
        entry.set("editable", "true")
    model.extend(subtrees)
    root.append(model)
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode")


@pytest.mark.parametrize("task", TASKS)
def test_tree_saved_by_groot2_loads_back_unchanged(task, registry, tmp_path):
    saved = tmp_path / f"{task}.xml"
    saved.write_text(groot_saved(task, registry))
    assert validate(saved, registry) == []
    original, again = load_tree(trees.path(task), registry), load_tree(saved, registry)
    assert unicode_tree(again) == unicode_tree(original)
    assert again.main_tree_id == original.main_tree_id
    original.release()
    again.release()


def test_groot2_model_of_another_handloop_version_is_reported(registry, tmp_path):
    text = groot_saved("crate_to_crate", registry).replace(
        '<Action ID="Move" editable="true">',
        '<Action ID="Move" editable="true"><input_port name="speed" type="double"/><output_port name="sink"/>')
    saved = tmp_path / "c.xml"
    saved.write_text(text)
    messages = [p.message for p in validate(saved, registry)]
    assert messages == ["TreeNodesModel: Move has no port 'speed' (its ports: source, sink, object, skill)",
                        "TreeNodesModel: port 'sink' of Move is an input port, not output"]
