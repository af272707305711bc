"""The task service without a robot: the request decoder, admission, the queue, the task log, the desk's calls."""

from __future__ import annotations

import msgspec
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from handloop.service import messages as m
from handloop.service.admission import Rejected, TreeCatalog, admit
from handloop.service.queue import QueueFull, TaskQueue
from handloop.service.runner import TaskService
from handloop.service.tasklog import RESTARTED, TaskLog
from handloop.sim.configurations import scene_for
from handloop.skills.library import NoSkill
from tests.published import Published

FIELDS = ("task_id", "kind", "tree", "source", "sink", "object", "priority", "version")


def request(task_id: str = "t1", **kw) -> m.TaskRequest:
    return m.TaskRequest(version=m.VERSION, task_id=task_id, **{"kind": "crate_to_crate", **kw})


class Library:
    """A skill library that holds crate_to_crate for block_1 between crates, and nothing else."""

    class _Skill:
        id = 7

    def lookup(self, task_kind, source_kind, sink_kind, object, variant="segmented"):
        if (task_kind, source_kind, sink_kind, object) != ("crate_to_crate", "crate", "crate", "block_1"):
            raise NoSkill(f"no skill for {task_kind} ({source_kind} -> {sink_kind}, object {object}): teach-in needed")
        return self._Skill()


# --- the decoder: untrusted bytes -------------------------------------------------------------
@settings(max_examples=300, deadline=None)
@given(st.sampled_from([m.TaskRequest, m.InstantAction, m.StatusQuery, m.TaskReply, m.TaskState, m.TaskList]),
       st.binary(max_size=2048))
def test_any_bytes_decode_to_a_message_or_a_message_error(cls, payload):
    try:
        m.decode(cls, payload)
    except m.MessageError:
        pass


values = st.one_of(st.none(), st.booleans(), st.integers(-2**63, 2**64 - 1), st.floats(allow_nan=True),
                   st.text(max_size=80), st.binary(max_size=20), st.lists(st.integers(-2**63, 2**63), max_size=3))


@settings(max_examples=400, deadline=None)
@given(st.dictionaries(st.sampled_from(FIELDS + ("extra", "path")), values, max_size=9))
def test_a_refused_request_names_its_field(fields):
    payload = msgspec.msgpack.encode(fields)
    try:
        got = m.decode(m.TaskRequest, payload)
    except m.MessageError as e:
        field = m.field_of(e)
        assert field in fields or field in FIELDS, str(e)  # the field at fault, or the missing one
        return
    # Accepted: every field is within its schema.
    assert got.version == m.VERSION and 1 <= len(got.task_id) <= 64 and 0 <= got.priority <= 9
    assert got.kind or got.tree
    assert all("/" not in getattr(got, f) and len(getattr(got, f)) <= 64 for f in ("kind", "tree", "source", "sink", "object"))


@settings(max_examples=200, deadline=None)
@given(st.dictionaries(st.sampled_from(("version", "action", "task_id", "extra")), values, max_size=4))
def test_an_instant_action_is_one_of_four_or_refused_naming_the_field(fields):
    try:
        got = m.decode(m.InstantAction, msgspec.msgpack.encode(fields))
    except m.MessageError as e:
        # the field at fault, or (two long fields of 4-byte characters) the whole message too large
        assert m.field_of(e) in ("version", "action", "task_id", "extra") or "more than the 256" in str(e), str(e)
        return
    assert got.action in ("cancel", "pause", "resume", "teach") and len(got.task_id) <= 64


def test_requests_are_refused_field_by_field_with_a_size_limit():
    def refusal(**fields):
        with pytest.raises(m.MessageError) as e:
            m.decode(m.TaskRequest, msgspec.msgpack.encode({"version": 1, "task_id": "t", "kind": "k", **fields}))
        return m.field_of(e.value), str(e.value)

    assert refusal(sink="../../etc")[0] == "sink"  # no paths: one key chunk only
    assert refusal(tree="<root/>")[0] == "tree"
    assert refusal(priority=10)[0] == "priority"
    assert refusal(kind="")[0] == "kind"  # neither kind nor tree
    assert refusal(version=2)[1].endswith("protocol version 2 is not supported (this side speaks version 1) - at `$.version`")
    assert refusal(command="rm")[0] == "command"
    with pytest.raises(m.MessageError, match="more than the 1024"):
        m.decode(m.TaskRequest, msgspec.msgpack.encode({"version": 1, "task_id": "t", "kind": "k", "x": "y" * 2000}))


# --- admission --------------------------------------------------------------------------------
def test_admission_resolves_left_out_roles_and_rejects_with_the_field():
    scene = scene_for("crate_to_crate")
    catalog = TreeCatalog()
    ok = admit(request(), scene, catalog, Library(), teach_in=False)
    assert (ok.source, ok.sink, ok.object, ok.skill, ok.tree.name) == ("source", "sink", "block_1", "7", "crate_to_crate.xml")
    for kw, field, text in [
        ({"kind": "fly"}, "kind", "unknown task kind 'fly' (known: box_to_box, crate_to_crate, "),
        ({"tree": "nope"}, "tree", "unknown tree 'nope'"),
        ({"source": "shelf_9"}, "source", "unknown container 'shelf_9' (the cell holds: source, sink)"),
        ({"sink": "source"}, "sink", "the sink 'source' is the source"),
        ({"object": "block_2"}, "object", "unknown object 'block_2' (the cell holds: block_1)"),
        ({"kind": "shelf_to_crate"}, "kind", "no skill for shelf_to_crate (crate -> crate, object block_1): teach-in needed (and this executive has no teach-in)"),
    ]:
        with pytest.raises(Rejected) as e:
            admit(request(**kw), scene, catalog, Library(), teach_in=False)
        assert e.value.field == field and text in str(e.value), str(e.value)
    waits = admit(request(kind="shelf_to_crate", tree="crate_to_crate"), scene, catalog, Library(), teach_in=True)
    assert waits.skill is None and waits.task_kind == "shelf_to_crate"  # admitted; it will wait for its teach-in


def test_a_configured_tree_is_found_by_name_only(tmp_path):
    (tmp_path / "my_cell.xml").write_text((TreeCatalog().path("crate_to_crate")).read_text())
    catalog = TreeCatalog([tmp_path])
    assert catalog.path("my_cell") == tmp_path / "my_cell.xml" and "crate_to_crate" in catalog.names
    assert catalog.path("../my_cell") is None


# --- the queue --------------------------------------------------------------------------------
def test_the_queue_runs_higher_priority_first_and_fifo_within_one():
    q = TaskQueue(4)
    assert [q.push("a", 0), q.push("b", 5), q.push("c", 0), q.push("d", 5)] == [1, 1, 3, 2]
    assert q.ids() == ["b", "d", "a", "c"]
    with pytest.raises(QueueFull):
        q.push("e", 9)
    assert q.remove("a") and not q.remove("a") and q.position("c") == 3
    assert [q.pop(), q.pop(), q.pop(), q.pop()] == ["b", "d", "c", None]


# --- the task log -----------------------------------------------------------------------------
def _state(task_id: str, status: str) -> m.TaskState:
    return m.TaskState(version=m.VERSION, task_id=task_id, seq=1, stamp=1.0, status=status, step="move")


def test_after_a_restart_the_log_fails_the_task_under_way_and_keeps_the_rest(tmp_path):
    log = TaskLog(tmp_path / "tasks.db")
    for tid, status in [("done", "succeeded"), ("going", "running"), ("held", "paused"), ("next", "queued")]:
        log.add(request(tid), _state(tid, status))
    log.close()
    again = TaskLog(tmp_path / "tasks.db")
    got = {r.task_id: s for r, s in again.recover(now=5.0)}
    assert {k: s.status for k, s in got.items()} == {"done": "succeeded", "going": "failed", "held": "failed", "next": "queued"}
    assert got["going"].reason == RESTARTED and got["going"].failed_step == "move" and got["going"].ended_at == 5.0
    assert {s.task_id: s.status for _, s in TaskLog(tmp_path / "tasks.db").load()}["going"] == "failed"  # written back


def test_a_file_that_is_no_task_log_is_refused(tmp_path):
    (tmp_path / "junk.db").write_text("no database" * 100)
    with pytest.raises(Exception, match="not a handloop task log"):
        TaskLog(tmp_path / "junk.db")


# --- the desk's calls, without a robot ----------------------------------------------------------
def service(tmp_path, queue_size: int = 2) -> tuple[TaskService, Published]:
    pub = Published()
    svc = TaskService("r1", scene_for("crate_to_crate"), cell=lambda: None, library=Library, log=TaskLog(tmp_path / "t.db"),
                      publish=pub, queue_size=queue_size)  # not started: nothing runs
    return svc, pub


def test_a_repeated_task_id_is_acknowledged_or_refused_and_a_full_queue_rejects(tmp_path):
    svc, pub = service(tmp_path)
    first = svc.submit(request("a"))
    assert first.accepted and first.position == 1 and not first.duplicate and (first.source, first.sink) == ("source", "sink")
    same = svc.submit(request("a"))
    assert same.accepted and same.duplicate and same.position == 1
    other = svc.submit(request("a", sink="source"))
    assert not other.accepted and other.field == "sink" and "task_id 'a' was already used for another request" in other.reason
    assert svc.submit(request("b", priority=4)).position == 1  # ahead of a
    full = svc.submit(request("c"))
    assert not full.accepted and full.reason == "queue full (2 tasks waiting)"
    assert [s.position for s in pub.tasks if s.task_id == "a"][-1] == 2  # a was told it moved back
    assert [t.task_id for t in svc.status(m.StatusQuery(version=m.VERSION)).tasks] == ["a", "b"]


def test_instant_actions_on_queued_tasks(tmp_path):
    svc, pub = service(tmp_path)
    svc.submit(request("a"))
    svc.submit(request("b"))

    def act(action, task_id=""):
        return svc.act(m.InstantAction(version=m.VERSION, action=action, task_id=task_id))

    assert act("cancel", "a").accepted
    a = svc.status(m.StatusQuery(version=m.VERSION, task_id="a")).tasks[0]
    assert a.status == "cancelled" and a.reason == "cancelled while queued"
    assert svc.status(m.StatusQuery(version=m.VERSION, task_id="b")).tasks[0].position == 1
    assert act("cancel", "a").reason == "task 'a' has already ended (cancelled)"
    assert act("cancel").reason == "cancel needs the task_id"
    assert act("cancel", "zz").reason == "no task 'zz'"
    assert act("pause", "b").reason.startswith("task 'b' is not running (it is queued)")
    assert act("teach", "b").reason == "task 'b' does not wait for a teach-in (it is queued)"
    assert act("pause").accepted
    # (never started, so no robot was found: that outranks the pause in the executive's state)
    assert pub.executives[-1].state == "robot_lost" and pub.executives[-1].reason == "robot not found yet"
    assert pub.executives[-1].queued == 1
    assert act("resume").accepted
    assert svc.status(m.StatusQuery(version=m.VERSION, task_id="zz")).reason == "no task 'zz'"
