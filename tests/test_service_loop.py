"""Loop tasks from a supervisor, without a robot: admission, the loop's messages and their decoder, its progress."""

from __future__ import annotations

import msgspec
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from handloop.executive import geometry as g
from handloop.executive.object_loop import ObjectLoop, ObjectResult
from handloop.service import messages as m
from handloop.service.admission import LoopKind, Rejected, TreeCatalog, admit
from handloop.service.progress import loop_progress
from handloop.service.runner import TaskService
from handloop.service.tasklog import TaskLog
from handloop.sim.configurations import objects_scene, scene_for
from handloop.skills.demonstration import ObjectPoses
from handloop.skills.learn import learn
from tests.published import Published
from tests.skills_synth import make_demo
from tests.test_service import Library as SingleLibrary
from tests.test_service import request

LOOPS = {"empty_crate": LoopKind("crate_to_crate", "block_1"), "empty_box": LoopKind("box_to_box", "block_1")}
SCENE = objects_scene(1, 3, 0, "empty_crate")
TAUGHT_AT = g.planar(0.012, -0.02, 0.3, 0.02)  # where the demonstration grasped its block, in the source frame


def _learned(pose: bool):
    """crate_to_crate learned (as skill 7) from a synthetic demonstration, with or without its object's pose."""
    demo = make_demo("crate_to_crate")
    demo.object_poses = ObjectPoses(demo.T_world_source @ TAUGHT_AT, None, "test") if pose else None
    skill = learn(demo).skill
    skill.id = 7
    return skill


class Library(SingleLibrary):
    """The service tests' library, its crate_to_crate a learned skill (a loop reads its taught object)."""

    skill = _learned(pose=True)

    def lookup(self, *key, **kw):
        super().lookup(*key, **kw)  # (NoSkill for anything else)
        return self.skill


class OldLibrary(Library):
    skill = _learned(pose=False)


def loop_request(task_id: str = "l1", **kw) -> m.TaskRequest:
    return request(task_id, **{"kind": "empty_crate", **kw})


# --- admission ----------------------------------------------------------------------------------
def test_a_loop_task_is_admitted_with_every_object_of_its_source_and_its_transfers_skill():
    catalog = TreeCatalog()
    for asked in (loop_request(), loop_request(object="all"), loop_request(kind="", tree="empty_crate")):
        ok = admit(asked, SCENE, catalog, Library(), teach_in=False, loops=LOOPS)
        assert (ok.source, ok.sink, ok.object, ok.skill, ok.tree.name) == ("source", "sink", "all", "7", "empty_crate.xml")
        assert ok.task_kind == "crate_to_crate" and ok.loop is LOOPS["empty_crate"]
        assert ok.objects == ("block_1", "block_2", "block_3")
        # The object the loop maps to every block is the one the skill records, not the cell's layout.
        assert np.allclose(ok.taught.T_source_object, TAUGHT_AT) and ok.taught.size == Library.skill.task.object_size


def test_a_loop_task_whose_skill_records_no_taught_object_is_rejected_naming_the_skill():
    with pytest.raises(Rejected) as e:
        admit(loop_request(), SCENE, TreeCatalog(), OldLibrary(), teach_in=False, loops=LOOPS)
    assert e.value.field == "kind"
    assert str(e.value).startswith("skill 7 (segmented) for crate_to_crate (crate -> crate, object block_1) "
                                   "records no taught object pose"), str(e.value)
    ok = admit(request(kind="crate_to_crate"), scene_for("crate_to_crate"), TreeCatalog(), OldLibrary(), teach_in=False, loops=LOOPS)
    assert ok.skill == "7" and ok.taught is None  # its one task it still runs


def test_a_bad_loop_request_is_rejected_naming_the_field():
    catalog = TreeCatalog()
    for kw, field, text, loops, teach_in in [
        ({"object": "block_2"}, "object", "a loop task moves every object of its source: leave object out or give 'all', not 'block_2'", LOOPS, False),
        ({"tree": "crate_to_crate"}, "tree", "tree 'crate_to_crate' moves one object (it has no NextObject), so it cannot run the loop task empty_crate", LOOPS, False),
        ({}, "kind", "empty_crate is a loop tree, and this executive runs no loop task 'empty_crate' (its loop tasks: none)", {}, False),
        ({"source": "sink"}, "source", "the source 'sink' holds no object in this cell", LOOPS, False),
        ({"source": "bin"}, "source", "unknown container 'bin' (the cell holds: source, sink)", LOOPS, False),
        ({"sink": "source"}, "sink", "the sink 'source' is the source", LOOPS, False),
        ({"kind": "empty_box"}, "kind", "no skill for box_to_box (crate -> crate, object block_1): teach-in needed (and this executive has no teach-in)", LOOPS, False),
        ({"kind": "empty_box"}, "kind", "teach-in needed (teach box_to_box first (a box_to_box task and the teach action", LOOPS, True),
        ({"kind": "crate_to_crate", "object": "all"}, "object", "object 'all' asks for a loop task, and crate_to_crate moves one object", LOOPS, False),
    ]:
        with pytest.raises(Rejected) as e:
            admit(loop_request(**kw), SCENE if kw.get("kind") != "crate_to_crate" else scene_for("crate_to_crate"), catalog,
                  Library(), teach_in=teach_in, loops=loops)
        assert e.value.field == field and text in str(e.value), (kw, str(e.value))


def test_a_cells_own_loop_tree_repeats_the_transfer_its_kind_names_and_an_unreadable_one_is_refused(tmp_path):
    (tmp_path / "my_loop.xml").write_text(TreeCatalog().path("empty_crate").read_text())
    (tmp_path / "broken.xml").write_text("<root BTCPP_format='4'>\n<BehaviorTree ID='X'>\n</root>\n")
    catalog = TreeCatalog([tmp_path])
    ok = admit(request(kind="crate_to_crate", tree="my_loop"), SCENE, catalog, Library(), teach_in=False, loops=LOOPS)
    assert ok.tree == tmp_path / "my_loop.xml" and ok.object == "all" and ok.loop is LOOPS["empty_crate"]
    with pytest.raises(Rejected) as e:
        admit(request(kind="crate_to_crate", tree="broken"), SCENE, catalog, Library(), teach_in=False, loops=LOOPS)
    assert e.value.field == "tree" and "tree 'broken' cannot be read" in str(e.value) and "broken.xml:" in str(e.value)


# --- the messages and their decoder ---------------------------------------------------------------
def test_a_single_object_tasks_state_carries_no_loop_field_and_a_loop_tasks_does():
    single = m.TaskState(version=m.VERSION, task_id="t", seq=1, stamp=1.0, status="queued")
    assert "loop" not in msgspec.msgpack.decode(m.encode(single))  # the wire format of version 1, unchanged
    assert m.decode(m.TaskState, m.encode(single)).loop is msgspec.UNSET
    single.loop = m.LoopProgress(current="block_2", moved=1, left=1, objects=[
        m.ObjectState(object="block_1", status="moved", attempts=1, place=0, lies="sink"),
        m.ObjectState(object="block_2", status="moving")], ended="")
    got = m.decode(m.TaskState, m.encode(single)).loop
    assert got == single.loop and got.objects[0].status == "moved"


STATE = {"version": 1, "task_id": "l1", "seq": 3, "stamp": 1.0, "status": "running"}
OBJECT_FIELDS = ("object", "status", "attempts", "place", "reason", "cause", "lies", "failures", "cycle_s", "extra")
LOOP_FIELDS = ("current", "moved", "left", "objects", "ended", "extra")
values = st.one_of(st.none(), st.booleans(), st.integers(-2**63, 2**64 - 1), st.floats(allow_nan=True), st.text(max_size=600),
                   st.sampled_from(["moved", "skipped", "not pickable", "dropped", "waiting", "moving", "block_1", "../x"]),
                   st.lists(st.text(max_size=600), max_size=6))
objects = st.dictionaries(st.sampled_from(OBJECT_FIELDS), values, max_size=10)
loops = st.fixed_dictionaries({}, optional={"current": values, "moved": values, "left": values, "ended": values, "extra": values,
                                            "objects": st.one_of(values, st.lists(objects, max_size=4))})


@settings(max_examples=400, deadline=None)
@given(loops)
def test_a_refused_loop_progress_names_its_field_and_an_accepted_one_is_within_bounds(loop):
    try:
        got = m.decode(m.TaskState, msgspec.msgpack.encode({**STATE, "loop": loop}))
    except m.MessageError as e:
        text = str(e)
        assert m.field_of(e) == "loop" and "$.loop" in text, text
        # the nested field at fault is named: its path, or the unknown / missing field's name
        named = [f for f in LOOP_FIELDS + OBJECT_FIELDS if f"$.loop.{f}" in text or f"`{f}`" in text or f"].{f}" in text]
        assert named or "Expected `object`" in text, text
        return
    p = got.loop
    assert 0 <= p.moved <= m.MAX_LOOP_OBJECTS and 0 <= p.left <= m.MAX_LOOP_OBJECTS and len(p.objects) <= m.MAX_LOOP_OBJECTS
    assert len(p.current) <= 64 and "/" not in p.current and len(p.ended) <= 2000
    for o in p.objects:
        assert o.status in ("waiting", "moving", "moved", "skipped", "not pickable", "dropped")
        assert 1 <= len(o.object) <= 64 and "/" not in o.object and "/" not in o.lies and len(o.reason) <= 500
        assert 0 <= o.attempts <= 1000 and len(o.failures) <= 4 and all(len(f) <= 500 for f in o.failures)
        assert o.cycle_s is None or 0.0 <= o.cycle_s <= 1e7


def test_loop_progress_fields_are_refused_one_by_one():
    def refusal(**loop):
        with pytest.raises(m.MessageError) as e:
            m.decode(m.TaskState, msgspec.msgpack.encode({**STATE, "loop": loop}))
        return str(e.value)

    ok = {"object": "block_1", "status": "moved"}
    assert "at `$.loop.objects[0].status`" in refusal(objects=[{**ok, "status": "lost"}])
    assert "at `$.loop.objects[0].object`" in refusal(objects=[{**ok, "object": "a/b"}])
    assert "`$.loop.objects[0]`" in refusal(objects=[{"status": "moved"}]) and "`object`" in refusal(objects=[{"status": "moved"}])
    assert "at `$.loop.moved`" in refusal(moved=-1)
    assert "at `$.loop.objects`" in refusal(objects=[ok] * (m.MAX_LOOP_OBJECTS + 1))
    assert "at `$.loop.objects[0].failures`" in refusal(objects=[{**ok, "failures": ["x"] * 5}])
    assert "`hidden`" in refusal(hidden=1)


# --- progress and the desk --------------------------------------------------------------------------
def test_loop_progress_counts_the_objects_and_gives_each_ones_result():
    loop = ObjectLoop(taught=None)
    loop.results = {"block_1": ObjectResult("block_1", "moved", attempts=1, t_chosen=1.0, t_done=9.5, place=0, lies="sink"),
                    "block_2": ObjectResult("block_2", "dropped", attempts=2, reason="x" * 900, lies="table",
                                            failures=["pickup: grasp lost"] * 6),
                    "block_3": ObjectResult("block_3", "moving"), "block_4": ObjectResult("block_4")}
    loop.current = "block_3"
    p = loop_progress(loop)
    assert (p.current, p.moved, p.left, p.ended) == ("block_3", 1, 2, "")
    assert [(o.object, o.status) for o in p.objects] == [("block_1", "moved"), ("block_2", "dropped"), ("block_3", "moving"), ("block_4", "waiting")]
    assert p.objects[0].cycle_s == 8.5 and p.objects[1].lies == "table" and len(p.objects[1].reason) == 500
    assert len(p.objects[1].failures) == 4
    m.decode(m.TaskState, m.encode(m.TaskState(version=1, task_id="l", seq=1, stamp=1.0, status="running", loop=p)))  # within bounds


def test_the_desk_accepts_a_loop_task_with_its_objects_waiting(tmp_path):
    pub = Published()
    svc = TaskService("r1", SCENE, cell=lambda: None, library=Library, log=TaskLog(tmp_path / "t.db"), publish=pub, loops=LOOPS)
    reply = svc.submit(loop_request())
    assert reply.accepted and (reply.object, reply.source, reply.sink) == ("all", "source", "sink")
    first = pub.of("l1")[0]
    assert first.object == "all" and first.loop.left == 3 and [o.status for o in first.loop.objects] == ["waiting"] * 3
    assert not svc.submit(loop_request("l2", object="block_1")).accepted
    # The task log keeps the loop's progress (a restart answers with it).
    logged = {s.task_id: s for _, s in TaskLog(tmp_path / "t.db").load()}
    assert logged["l1"].loop == first.loop


def test_progress_publishes_when_what_a_supervisor_sees_of_the_loop_changes_and_only_then():
    from handloop.service.progress import Progress

    loop = ObjectLoop(taught=None)  # (the progress reads only the results)
    for b in ("block_1", "block_2"):
        loop.result(b)
    progress = Progress(loop)
    assert progress.read() and progress.last.loop == loop_progress(loop)  # the first read: every object waiting
    assert not progress.read()  # nothing changed
    loop.current, loop.result("block_1").status = "block_1", "moving"
    assert progress.read() and progress.last.loop.current == "block_1" and progress.last.loop.objects[0].status == "moving"
    loop.result("block_1").failures.append("pickup: the grasp closed on nothing")
    assert progress.read() and progress.last.loop.objects[0].failures == ["pickup: the grasp closed on nothing"]
    assert not progress.read()


# --- stacking, as the demo's --stack -----------------------------------------------------------
def test_a_loop_task_may_ask_for_stacking_and_its_run_sees_a_sink_that_holds_twice_its_floor():
    from handloop.executive.sink_places import STACK_LEVELS

    for stack in ("when_full", "always"):
        ok = admit(loop_request(stack=stack), SCENE, TreeCatalog(), Library(), teach_in=False, loops=LOOPS)
        assert ok.stack == stack and ok.scene.container("sink").capacity == SCENE.container("sink").capacity * STACK_LEVELS
        assert ok.scene.container("source") == SCENE.container("source") and ok.scene.blocks == SCENE.blocks
    plain = admit(loop_request(), SCENE, TreeCatalog(), Library(), teach_in=False, loops=LOOPS)
    assert plain.stack == "never" and plain.scene is None  # the cell's own scene
    explicit = admit(loop_request(stack="never"), SCENE, TreeCatalog(), Library(), teach_in=False, loops=LOOPS)
    assert explicit.stack == "never" and explicit.scene is None


def test_stacking_for_a_single_object_task_and_an_unknown_mode_are_refused_naming_the_field():
    with pytest.raises(Rejected) as e:
        admit(request(stack="always"), scene_for("crate_to_crate"), TreeCatalog(), Library(), teach_in=False, loops=LOOPS)
    assert e.value.field == "stack" and str(e.value) == "stacking is for loop tasks (here: empty_box, empty_crate); crate_to_crate moves one object"
    raw = msgspec.msgpack.encode({"version": 1, "task_id": "s1", "kind": "empty_crate", "stack": "sideways"})
    with pytest.raises(m.MessageError) as bad:
        m.decode(m.TaskRequest, raw)
    assert str(bad.value) == "task request: Invalid enum value 'sideways' - at `$.stack`" and m.field_of(bad.value) == "stack"


def test_the_stack_field_is_on_the_wire_only_when_asked_and_left_out_it_means_never():
    from handloop.executive.sink_places import STACK_MODES

    assert set(STACK_MODES) == {"never", "when_full", "always"}  # the protocol's modes are the loop's
    assert "stack" not in msgspec.msgpack.decode(m.encode(loop_request()))  # version 1's encoding, unchanged
    asked = m.decode(m.TaskRequest, m.encode(loop_request(stack="when_full")))
    assert asked.stack == "when_full" and asked.stacking == "when_full"
    assert loop_request().content() == loop_request(stack="never").content() != loop_request(stack="always").content()


def test_a_resubmitted_loop_task_with_other_stacking_is_refused_naming_stack(tmp_path):
    svc = TaskService("r1", SCENE, cell=lambda: None, library=Library, log=TaskLog(tmp_path / "t.db"), publish=Published(), loops=LOOPS)
    first = svc.submit(loop_request("s1", stack="always"))
    assert first.accepted
    assert svc.submit(loop_request("s1", stack="always")).duplicate
    again = svc.submit(loop_request("s1"))
    assert not again.accepted and again.field == "stack" and "stack was 'always', now 'never'" in again.reason
    states = [s for _, s in TaskLog(tmp_path / "t.db").load()]
    assert states[0].stack == "always"  # every state repeats what was asked
