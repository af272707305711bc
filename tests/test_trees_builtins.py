"""Tick-by-tick semantics of the BT.CPP built-ins (as in BehaviorTree.CPP 4.10's sources).

Leaves are ``Script`` nodes that play back statuses (R, S, F) and journal every tick and halt.
"""

from __future__ import annotations

import time

import pytest
from py_trees.common import Status

from handloop.executive.trees import TreeError, load_tree
from handloop.executive.trees.builtins import clock_of
from handloop.executive.trees.testing import Journal, scripted_registry

REG = scripted_registry()
R, S, F, INVALID = Status.RUNNING, Status.SUCCESS, Status.FAILURE, Status.INVALID


def build(body: str, **inputs):
    journal = Journal()
    xml = f'<root BTCPP_format="4"><BehaviorTree ID="T">{body}</BehaviorTree></root>'
    return load_tree(xml, REG, context=journal, inputs=inputs), journal


def step(built, journal):
    """One tick: (root status, scripted nodes ticked during it)."""
    journal.clear()
    status = built.tick_once()
    return status, journal.ticks()


# --- Sequence family -----------------------------------------------------------------------


def test_sequence_resumes_at_running_child():
    built, j = build('<Sequence><Script name="a" script="S"/><Script name="b" script="RS"/>'
                     '<Script name="c" script="S"/></Sequence>')
    assert step(built, j) == (R, ["a", "b"])
    assert step(built, j) == (S, ["b", "c"])  # a is not ticked again


def test_sequence_restarts_from_first_child_after_failure():
    built, j = build('<Sequence><Script name="a" script="S"/><Script name="b" script="FS"/></Sequence>')
    assert step(built, j) == (F, ["a", "b"])
    assert step(built, j) == (S, ["a", "b"])


def test_sequence_with_memory_does_not_restart_after_failure():
    built, j = build('<SequenceWithMemory><Script name="a" script="S"/><Script name="b" script="FS"/>'
                     '</SequenceWithMemory>')
    assert step(built, j) == (F, ["a", "b"])
    assert step(built, j) == (S, ["b"])  # the failed child again, a is remembered
    assert step(built, j) == (S, ["a", "b"])  # after success it starts over


def test_sequence_with_memory_keeps_position_over_a_halt():
    built, j = build('<SequenceWithMemory><Script name="a" script="S"/><Script name="b" script="RRS"/>'
                     '</SequenceWithMemory>')
    assert step(built, j) == (R, ["a", "b"])
    built.halt()
    assert j.halts() == ["b"]
    assert built.root.status == INVALID
    assert step(built, j) == (R, ["b"])  # BT.CPP's halt() leaves current_child_idx_ alone


def test_reactive_sequence_reticks_conditions_every_tick():
    built, j = build('<ReactiveSequence><Check name="ok" script="S"/><Script name="act" script="RRS"/>'
                     '</ReactiveSequence>')
    assert step(built, j) == (R, ["ok", "act"])
    assert step(built, j) == (R, ["ok", "act"])
    assert step(built, j) == (S, ["ok", "act"])


def test_reactive_sequence_halts_running_child_when_condition_fails():
    built, j = build('<ReactiveSequence><Check name="ok" script="SF"/><Script name="act" script="R"/>'
                     '</ReactiveSequence>')
    assert step(built, j) == (R, ["ok", "act"])
    assert step(built, j) == (F, ["ok"])
    assert j.halts() == ["act"]


def test_reactive_sequence_halts_later_child_when_earlier_runs():
    built, j = build('<ReactiveSequence><Script name="a" script="SR"/><Script name="b" script="R"/>'
                     '</ReactiveSequence>')
    assert step(built, j) == (R, ["a", "b"])
    assert step(built, j) == (R, ["a"])
    assert j.halts() == ["b"]


# --- Fallback family -----------------------------------------------------------------------


def test_fallback_tries_next_child_and_resumes_at_running_one():
    built, j = build('<Fallback><Script name="a" script="F"/><Script name="b" script="RS"/></Fallback>')
    assert step(built, j) == (R, ["a", "b"])
    assert step(built, j) == (S, ["b"])
    assert step(built, j) == (S, ["a", "b"])  # restarted after finishing


def test_fallback_fails_when_all_children_fail():
    built, j = build('<Fallback><Script name="a" script="F"/><Script name="b" script="F"/></Fallback>')
    assert step(built, j) == (F, ["a", "b"])


def test_reactive_fallback_halts_running_child_when_earlier_succeeds():
    built, j = build('<ReactiveFallback><Check name="done" script="FS"/><Script name="work" script="R"/>'
                     '</ReactiveFallback>')
    assert step(built, j) == (R, ["done", "work"])
    assert step(built, j) == (S, ["done"])
    assert j.halts() == ["work"]


# --- Parallel ------------------------------------------------------------------------------


def test_parallel_default_needs_all_successes_and_skips_finished_children():
    built, j = build('<Parallel><Script name="a" script="RS"/><Script name="b" script="S"/>'
                     '<Script name="c" script="RRS"/></Parallel>')
    assert step(built, j) == (R, ["a", "b", "c"])
    assert step(built, j) == (R, ["a", "c"])  # b finished and is not ticked again
    assert step(built, j) == (S, ["c"])


def test_parallel_success_count_halts_the_rest():
    built, j = build('<Parallel success_count="1"><Script name="a" script="R"/><Script name="b" script="RS"/>'
                     '</Parallel>')
    assert step(built, j) == (R, ["a", "b"])
    assert step(built, j) == (S, ["a", "b"])
    assert j.halts() == ["a"]


def test_parallel_failure_count():
    built, j = build('<Parallel success_count="1" failure_count="2"><Script name="a" script="F"/>'
                     '<Script name="b" script="R"/><Script name="c" script="F"/></Parallel>')
    assert step(built, j) == (F, ["a", "b", "c"])
    assert j.halts() == ["b"]


def test_parallel_default_fails_at_first_failure():
    built, j = build('<Parallel><Script name="a" script="F"/><Script name="b" script="R"/></Parallel>')
    assert step(built, j) == (F, ["a"])  # success of all is impossible: b is never started


def test_parallel_threshold_reads_blackboard():
    built, j = build('<Parallel success_count="{need}"><Script name="a" script="S"/>'
                     '<Script name="b" script="R"/></Parallel>', need="1")
    assert step(built, j) == (S, ["a"])


def test_parallel_threshold_above_children_is_rejected():
    with pytest.raises(TreeError) as e:
        build('<Parallel success_count="3"><Script name="a" script="S"/><Script name="b" script="S"/></Parallel>')
    assert "success_count=3 needs more than its 2 children" in str(e.value)


# --- simple decorators ---------------------------------------------------------------------


@pytest.mark.parametrize("tag, script, expected", [
    ("Inverter", "S", F), ("Inverter", "F", S), ("Inverter", "R", R),
    ("ForceSuccess", "F", S), ("ForceSuccess", "S", S), ("ForceSuccess", "R", R),
    ("ForceFailure", "S", F), ("ForceFailure", "F", F), ("ForceFailure", "R", R),
])
def test_status_decorators(tag, script, expected):
    built, j = build(f'<{tag}><Script name="a" script="{script}"/></{tag}>')
    assert step(built, j) == (expected, ["a"])


# --- RetryUntilSuccessful ------------------------------------------------------------------


def test_retry_reticks_failed_child_within_the_same_tick():
    built, j = build('<RetryUntilSuccessful num_attempts="3"><Script name="a" script="FFS"/></RetryUntilSuccessful>')
    assert step(built, j) == (S, ["a", "a", "a"])


def test_retry_fails_when_attempts_are_used_up():
    built, j = build('<RetryUntilSuccessful num_attempts="2"><Script name="a" script="FFS"/></RetryUntilSuccessful>')
    assert step(built, j) == (F, ["a", "a"])
    assert built.root.feedback_message == "attempt 2 of 2 failed"
    assert step(built, j) == (S, ["a"])  # the count restarts for the next run


def test_retry_with_running_child():
    built, j = build('<RetryUntilSuccessful num_attempts="2"><Script name="a" script="RFS"/></RetryUntilSuccessful>')
    assert step(built, j) == (R, ["a"])
    assert step(built, j) == (S, ["a", "a"])


def test_retry_of_pick_reapproaches_after_failed_pickup():
    built, j = build('<RetryUntilSuccessful num_attempts="2"><Sequence><Script name="approach" script="S"/>'
                     '<Script name="pickup" script="FS"/></Sequence></RetryUntilSuccessful>')
    assert step(built, j) == (S, ["approach", "pickup", "approach", "pickup"])


def test_retry_attempts_from_blackboard_not_set_fails_with_message():
    built, j = build('<RetryUntilSuccessful num_attempts="{n}"><Script name="a" script="S"/></RetryUntilSuccessful>')
    assert step(built, j) == (F, [])
    assert "num_attempts" in built.root.feedback_message and "{n}" in built.root.feedback_message


# --- Repeat --------------------------------------------------------------------------------


def test_repeat_runs_child_num_cycles_times():
    built, j = build('<Repeat num_cycles="3"><Script name="a" script="S"/></Repeat>')
    assert step(built, j) == (S, ["a", "a", "a"])


def test_repeat_stops_at_first_failure():
    built, j = build('<Repeat num_cycles="3"><Script name="a" script="SF"/></Repeat>')
    assert step(built, j) == (F, ["a", "a"])


def test_repeat_with_running_child():
    built, j = build('<Repeat num_cycles="2"><Script name="a" script="RSS"/></Repeat>')
    assert step(built, j) == (R, ["a"])
    assert step(built, j) == (S, ["a", "a"])


# --- Timeout -------------------------------------------------------------------------------


def test_timeout_halts_child_and_fails_on_injected_clock():
    built, j = build('<Timeout msec="100"><Script name="slow" script="R"/></Timeout>')
    assert step(built, j) == (R, ["slow"])
    j.clock.advance(0.05)
    assert step(built, j) == (R, ["slow"])
    j.clock.advance(0.05)
    assert step(built, j) == (F, [])
    assert j.halts() == ["slow"]
    assert built.root.feedback_message == "timed out after 100 ms"
    assert step(built, j) == (R, ["slow"])  # a new run gets a new deadline


def test_timeout_passes_child_result_before_deadline():
    built, j = build('<Timeout msec="100"><Script name="a" script="RS"/></Timeout>')
    assert step(built, j) == (R, ["a"])
    j.clock.advance(0.099)
    assert step(built, j) == (S, ["a"])


def test_timeout_zero_means_no_limit():
    built, j = build('<Timeout msec="0"><Script name="a" script="R"/></Timeout>')
    step(built, j)
    j.clock.advance(1e6)
    assert step(built, j) == (R, ["a"])


def test_timeout_negative_literal_is_rejected():
    with pytest.raises(TreeError, match="msec=-1 is invalid"):
        build('<Timeout msec="-1"><Script name="a" script="R"/></Timeout>')


def test_clock_comes_from_context_or_is_monotonic():
    journal = Journal()
    assert clock_of(journal)() == journal.clock.now()
    assert clock_of(None) is time.monotonic
    assert clock_of(object()) is time.monotonic


# --- halting and generic forms -------------------------------------------------------------


def test_halting_the_tree_stops_only_running_nodes():
    built, j = build('<Sequence><Script name="a" script="S"/><Timeout msec="1000">'
                     '<Script name="b" script="R"/></Timeout></Sequence>')
    assert step(built, j) == (R, ["a", "b"])
    built.halt()
    assert j.halts() == ["b"]
    statuses = {n.name: n.status for n in built.root.iterate()}
    assert statuses["b"] == INVALID and statuses["a"] == S  # finished nodes keep their result
    assert built.root.status == INVALID


def test_generic_forms_action_control_decorator():
    built, j = build('<Control ID="Sequence"><Decorator ID="Inverter"><Condition ID="Check" name="c" script="F"/>'
                     '</Decorator><Action ID="Script" name="a" script="S"/></Control>')
    assert step(built, j) == (S, ["c", "a"])
