"""Property-based tests of the decoders of untrusted input (hypothesis).

Every decoder of a file that may come from someone else either accepts its input or rejects it
with its own error naming the reason; nothing else may escape (no TypeError, RecursionError,
OverflowError, sqlite3 error ...). The inputs are valid files with one part replaced by an
arbitrary JSON value, arbitrary bytes, or trees written from a small XML grammar. The example
count (60 per test, derandomized so CI runs are repeatable) keeps the suite fast;
``HANDLOOP_FUZZ_EXAMPLES=1000`` searches harder. A failure prints the input that broke the decoder.
"""

from __future__ import annotations

import copy
import os
import json
import sqlite3
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from skills_synth import make_demo

from handloop.executive.log import LogError, replay
from handloop.executive.nodes import default_registry
from handloop.executive.perception.camera import CameraError, CameraModel
from handloop.executive.perception.registry import MarkerRegistry, RegistryError
from handloop.executive.scene import CameraSpec
from handloop.executive.trees.problems import TreeError
from handloop.executive.trees.xml_loader import load_tree
from handloop.skills.demonstration import Demonstration, DemonstrationError
from handloop.skills.learn import learn
from handloop.skills.library import LibraryError, SkillLibrary

FUZZ = settings(max_examples=int(os.environ.get("HANDLOOP_FUZZ_EXAMPLES", "60")), deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])

# Any JSON value Python's reader can produce, including what breaks naive code: NaN, infinities,
# huge integers, empty and nested containers, non-ASCII text.
scalars = st.one_of(
    st.none(), st.booleans(), st.integers(), st.integers(min_value=10**400, max_value=10**401),
    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=12),
)


def _nested(depth: int) -> list:
    v: list = []
    for _ in range(depth):
        v = [v]
    return v


json_values = st.one_of(
    st.recursive(scalars, lambda inner: st.one_of(
        st.lists(inner, max_size=4), st.dictionaries(st.text(max_size=8), inner, max_size=4)), max_leaves=12),
    st.integers(30, 500).map(_nested),  # deeper than any file of handloop's needs
)


def mutate(doc: Any, data: st.DataObject) -> Any:
    """A copy of ``doc`` with one value (found by walking down from the top) replaced or removed."""
    doc = copy.deepcopy(doc)
    parent, key = None, None
    node = doc
    while isinstance(node, (dict, list)) and node and data.draw(st.integers(0, 3), label="descend") > 0:
        keys = list(node) if isinstance(node, dict) else list(range(len(node)))
        parent, key = node, data.draw(st.sampled_from(keys), label="key")
        node = parent[key]
    if parent is None:
        return data.draw(json_values, label="whole")
    if isinstance(parent, dict) and data.draw(st.booleans(), label="delete"):
        del parent[key]
    else:
        parent[key] = data.draw(json_values, label="value")
    return doc


# --- demonstrations -------------------------------------------------------------------------

@pytest.fixture(scope="module")
def demo_dict() -> dict:
    d = make_demo("crate_to_crate").to_dict()
    # Fewer samples keep each example fast; the file is still valid (rate, events, marks).
    n = 400
    for k, v in d["samples"].items():
        d["samples"][k] = v[:n]
    t_end = d["samples"]["t"][-1]
    d["events"] = [e for e in d["events"] if e["t"] <= t_end]
    d["marks"] = [m for m in d["marks"] if m["t"] <= t_end]
    Demonstration.from_dict(d)
    return d


@FUZZ
@given(data=st.data())
def test_a_demonstration_is_read_or_refused_with_a_reason(demo_dict: dict, data: st.DataObject):
    d = mutate(demo_dict, data)
    try:
        Demonstration.from_dict(d)
    except DemonstrationError as e:
        assert str(e)


@FUZZ
@given(data=st.data())
def test_demonstration_file_bytes_are_read_or_refused(tmp_path_factory, demo_dict: dict, data: st.DataObject):
    raw = json.dumps(demo_dict).encode()
    cut = data.draw(st.integers(0, len(raw)), label="cut")
    junk = data.draw(st.binary(max_size=16), label="junk")
    path = tmp_path_factory.mktemp("demo") / "d.json"
    path.write_bytes(raw[:cut] + junk + raw[cut + len(junk):])
    try:
        Demonstration.load(path)
    except DemonstrationError as e:
        assert str(path) in str(e)


# --- skill rows ------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def library_file(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("lib") / "skills.db"
    with SkillLibrary(path) as lib:
        lib.add(learn(make_demo("crate_to_crate")).skill)
    return path


SKILL_COLUMNS = ("variant", "task", "T_world_source", "T_world_sink", "start_pose", "goal_pose", "timeline",
                 "demo_path", "demo_sha256", "learned_at", "segmentation")
cell_values = st.one_of(st.none(), st.integers(-2**63, 2**63 - 1), st.floats(), st.text(max_size=20), st.binary(max_size=8),
                        json_values.map(lambda v: json.dumps(v)))


@FUZZ
@given(data=st.data())
def test_a_skill_row_is_read_or_refused_with_a_reason(tmp_path_factory, library_file: Path, data: st.DataObject):
    path = tmp_path_factory.mktemp("row") / "skills.db"
    path.write_bytes(library_file.read_bytes())
    db = sqlite3.connect(path)
    table = data.draw(st.sampled_from(["skills", "rules", "parts"]), label="table")
    if table == "skills":
        column = data.draw(st.sampled_from(SKILL_COLUMNS), label="column")
    elif table == "rules":
        column = data.draw(st.sampled_from(["step", "frame", "t_start", "t_end"]), label="column")
    else:
        column = data.draw(st.sampled_from(["kind", "params"]), label="column")
    value = data.draw(cell_values, label="value")
    if column in ("task", "params", "timeline") and data.draw(st.booleans(), label="mutate json"):
        original = json.loads(db.execute(f"SELECT {column} FROM {table} LIMIT 1").fetchone()[0])
        value = json.dumps(mutate(original, data))
    try:
        db.execute(f"UPDATE {table} SET {column} = ? WHERE rowid = (SELECT MIN(rowid) FROM {table})", (value,))
        db.commit()
    except sqlite3.IntegrityError:  # the schema's own constraints refuse the value
        return
    finally:
        db.close()
    try:
        with SkillLibrary(path) as lib:
            skills = [lib.get(s.id) for s in lib.summaries()]
    except LibraryError as e:
        assert str(path) in str(e)
        return
    for skill in skills:  # what is accepted can drive a robot: no NaN in it
        for T in (skill.T_world_source, skill.T_world_sink, skill.start_pose, skill.goal_pose):
            assert np.all(np.isfinite(T))


# --- camera and marker files -----------------------------------------------------------------------

@FUZZ
@given(data=st.data())
def test_a_camera_file_is_read_or_refused_with_a_reason(data: st.DataObject):
    d = mutate(CameraModel.from_spec(CameraSpec()).to_dict(), data)
    try:
        camera = CameraModel.from_dict(d) if isinstance(d, dict) else None
    except CameraError as e:
        assert str(e)
        return
    if camera is not None:  # what is accepted is a camera that projects to finite pixels
        assert np.all(np.isfinite(camera.project(camera.T_world[:3, 3] + camera.T_world[:3, 2])))


def _markers() -> dict:
    return {"format": "handloop.markers", "version": 1, "dictionary": "DICT_4X4_50",
            "containers": [{"id": "crate_a", "kind": "crate"}, {"id": "box_b", "kind": "box"}],
            "markers": [{"id": 3, "container": "crate_a", "size": 0.04, "T": np.eye(4).tolist()},
                        {"id": 7, "container": "box_b", "size": 0.03, "T": np.eye(4).tolist()}]}


@FUZZ
@given(data=st.data())
def test_a_marker_file_is_read_or_refused_with_a_reason(data: st.DataObject):
    d = mutate(_markers(), data)
    try:
        registry = MarkerRegistry.from_dict(d) if isinstance(d, dict) else None
    except RegistryError as e:
        assert str(e)
        return
    for m in registry.markers if registry else []:
        assert np.isfinite(m.size) and np.all(np.isfinite(m.corners()))


@FUZZ
@given(text=st.one_of(st.text(max_size=60), json_values.map(json.dumps)))
def test_camera_and_marker_file_text_is_read_or_refused(tmp_path_factory, text: str):
    path = tmp_path_factory.mktemp("files") / "f.json"
    path.write_text(text)
    for load, error in ((CameraModel.load, CameraError), (MarkerRegistry.load, RegistryError)):
        try:
            load(path)
        except error as e:
            assert str(path) in str(e)


# --- transition logs ------------------------------------------------------------------------------

LOG_LINE = {"t": 1.25, "node": "/task/Approach", "from": "RUNNING", "to": "FAILURE", "feedback": "approach: x"}
WORLD_LINE = {"t": 1.25, "world": {"robot": {"holding": None, "inside": "crate_a", "gripper_width": 0.08}}}


@FUZZ
@given(data=st.data())
def test_a_transition_log_is_replayed_or_refused_with_its_line(tmp_path_factory, data: st.DataObject):
    lines = [json.dumps(mutate(LOG_LINE, data)), json.dumps(mutate(WORLD_LINE, data)),
             data.draw(st.text(max_size=30), label="raw line")]
    path = tmp_path_factory.mktemp("log") / "run.jsonl"
    path.write_text("\n".join(lines) + "\n")
    try:
        out = replay(path, show_world=True)
    except LogError as e:
        assert str(path) in str(e)
        return
    assert all(isinstance(line, str) for line in out)


# --- tree XML ---------------------------------------------------------------------------------------

TAGS = ["Sequence", "Fallback", "ReactiveSequence", "Parallel", "Inverter", "Repeat", "Timeout",
        "RetryUntilSuccessful", "SubTree", "Approach", "Pickup", "GripperEmpty", "ObjectIn", "Observe",
        "BehaviorTree", "include", "Unknown", "TreeNodesModel"]
ATTRS = ["ID", "name", "num_cycles", "msec", "num_attempts", "source", "sink", "object", "skill", "path",
         "_autoremap", "success_count", "failure_count"]
ATTR_VALUES = st.one_of(st.sampled_from(["T0", "T1", "{source}", "{x}", "crate_a", "3", "-1", "true", "1e400",
                                         "", "../x.xml", "a.xml", "{", "9" * 30]),
                        st.text(alphabet=st.characters(blacklist_categories=("Cs", "Cc")), max_size=6))


def _element(depth: int) -> st.SearchStrategy[str]:
    def render(tag: str, attrs: dict[str, str], children: list[str]) -> str:
        a = "".join(f' {k}="{_escape(v)}"' for k, v in attrs.items())
        return f"<{tag}{a}>{''.join(children)}</{tag}>" if children else f"<{tag}{a}/>"

    kids = st.lists(_element(depth - 1), max_size=3) if depth > 0 else st.just([])
    return st.builds(render, st.sampled_from(TAGS), st.dictionaries(st.sampled_from(ATTRS), ATTR_VALUES, max_size=3),
                     kids)


def _escape(v: str) -> str:
    return v.replace("&", "&amp;").replace("<", "&lt;").replace('"', "&quot;")


@st.composite
def tree_documents(draw: st.DrawFn) -> str:
    trees = draw(st.lists(st.builds(lambda i, body: f'<BehaviorTree ID="T{i}">{body}</BehaviorTree>',
                                    st.integers(0, 2), _element(3)), min_size=1, max_size=3))
    main = draw(st.sampled_from(['', ' main_tree_to_execute="T0"', ' main_tree_to_execute="T9"']))
    fmt = draw(st.sampled_from([' BTCPP_format="4"', '', ' BTCPP_format="3"']))
    text = f"<root{fmt}{main}>{''.join(trees)}</root>"
    if draw(st.booleans()):  # a typo somewhere in the text
        i = draw(st.integers(0, len(text)))
        text = text[:i] + draw(st.sampled_from(["<", ">", "&", '"', "</x>", "\x00", "é"])) + text[i:]
    return text


@FUZZ
@given(xml=tree_documents())
def test_a_tree_is_built_or_refused_with_located_problems(xml: str):
    try:
        built = load_tree(xml, default_registry())
    except TreeError as e:
        assert e.problems and all(p.message for p in e.problems)
        return
    built.release()
