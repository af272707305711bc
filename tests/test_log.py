"""Transition logs and their replay: which node changed status when, and why."""

import json

import py_trees

from handloop.executive.log import TransitionLog, replay
from handloop.executive.loop import TickLoop
from handloop.executive.steps import STEP_CLASSES
from tests.cell import Cell

ROLES = {"source": "crate_a", "sink": "crate_b", "object": "block_1", "skill": "s1"}


def run(cell: Cell, steps: list[str], path) -> None:
    root = py_trees.composites.Sequence("task", memory=True,
                                        children=[STEP_CLASSES[s](cell.args(s, **ROLES)) for s in steps])
    log = TransitionLog(path)
    TickLoop(root, cell.ctx, log=log).run(timeout_s=30)
    log.close()


def test_log_records_transitions_and_world_at_step_boundaries(tmp_path):
    path = tmp_path / "run.jsonl"
    run(Cell(), ["approach", "pickup"], path)
    entries = [json.loads(line) for line in path.read_text().splitlines()]
    changes = [e for e in entries if "node" in e]
    assert [(e["node"], e["to"]) for e in changes] == [
        ("/task", "RUNNING"), ("/task/approach", "RUNNING"), ("/task/approach", "SUCCESS"),
        ("/task/pickup", "RUNNING"), ("/task/pickup", "SUCCESS"), ("/task", "SUCCESS")]
    worlds = [e for e in entries if "world" in e]
    assert worlds and worlds[-1]["world"]["robot"]["holding"] == "block_1"
    assert changes[2]["t"] > 0


def test_replay_marks_the_failure_and_its_reason(tmp_path):
    path = tmp_path / "run.jsonl"
    run(Cell(), ["pickup"], path)  # the gripper is not in the source yet: A fails
    lines = replay(path)
    failed = [line for line in lines if "-> FAILURE" in line]
    assert failed[0].split()[1] == "x"
    assert "pickup: O(block_1, R(.)) does not hold: the TCP is outside every container" in failed[0]


def test_replay_names_the_line_of_a_broken_log(tmp_path):
    path = tmp_path / "bad.jsonl"
    path.write_text('{"t": 0, "node": "/a", "from": "INVALID", "to": "RUNNING"}\nnot json\n')
    try:
        replay(path)
    except ValueError as e:
        assert f"{path}:2:" in str(e)
    else:
        raise AssertionError("a broken line must be reported")
