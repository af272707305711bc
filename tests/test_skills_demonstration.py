"""The demonstration file format: round trip, and bad files failing with a message that names the problem."""

from __future__ import annotations

import gzip
import json
from pathlib import Path

import numpy as np
import pytest
from skills_synth import make_demo

from handloop.executive.geometry import planar
from handloop.skills.demonstration import Demonstration, DemonstrationError, DemonstrationRecorder, TaskDescription


@pytest.fixture(scope="module")
def demo() -> Demonstration:
    return make_demo("crate_to_crate")


def _same(a: Demonstration, b: Demonstration) -> None:
    for name in ("t", "position", "quaternion", "joints", "gripper_width", "gripper_command", "T_world_source", "T_world_sink"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    assert a.task == b.task
    assert a.events == b.events
    assert a.marks == b.marks
    assert a.metadata == b.metadata


@pytest.mark.parametrize("name", ["demo.json", "demo.json.gz"])
def test_round_trip(tmp_path: Path, demo: Demonstration, name: str):
    path = demo.save(tmp_path / name)
    back = Demonstration.load(path)
    _same(demo, back)
    assert back.rate_hz == pytest.approx(100.0)
    if name.endswith(".gz"):
        assert path.read_bytes()[:2] == b"\x1f\x8b"
    else:
        head = json.loads(path.read_text())
        assert head["format"] == "handloop.demonstration" and head["version"] == 1


def test_truncated_file(tmp_path: Path, demo: Demonstration):
    path = demo.save(tmp_path / "demo.json")
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(DemonstrationError, match=r"demo\.json: truncated at line 1"):
        Demonstration.load(path)


def test_truncated_gzip(tmp_path: Path, demo: Demonstration):
    path = demo.save(tmp_path / "demo.json.gz")
    data = path.read_bytes()
    path.write_bytes(data[: len(data) - 200])
    with pytest.raises(DemonstrationError, match="truncated or corrupt gzip"):
        Demonstration.load(path)


def _write(tmp_path: Path, d: dict) -> Path:
    path = tmp_path / "edited.json"
    path.write_text(json.dumps(d))
    return path


def test_other_version(tmp_path: Path, demo: Demonstration):
    d = demo.to_dict()
    d["version"] = 2
    with pytest.raises(DemonstrationError, match="version 2 is not supported .*reads version 1"):
        Demonstration.load(_write(tmp_path, d))


def test_not_a_demonstration(tmp_path: Path, demo: Demonstration):
    d = demo.to_dict()
    d["format"] = "something.else"
    with pytest.raises(DemonstrationError, match="not a handloop demonstration"):
        Demonstration.load(_write(tmp_path, d))


@pytest.mark.parametrize("path, field", [
    (("samples", "quaternion"), "samples.quaternion"),
    (("task", "sink"), "task.sink"),
    (("source_pose",), "source_pose"),
    (("marks",), "marks"),
])
def test_missing_field_is_named(tmp_path: Path, demo: Demonstration, path: tuple[str, ...], field: str):
    d = demo.to_dict()
    target = d
    for key in path[:-1]:
        target = target[key]
    del target[path[-1]]
    with pytest.raises(DemonstrationError, match=f"edited.json: missing field '{field}'"):
        Demonstration.load(_write(tmp_path, d))


def test_bad_contents_are_named(tmp_path: Path, demo: Demonstration):
    cases = []
    d = demo.to_dict()
    d["samples"]["joints"] = d["samples"]["joints"][:-3]
    cases.append((d, r"samples.joints has shape \(1777, 7\), expected \(1780, N\)"))
    d = demo.to_dict()
    d["samples"]["t"][10] = d["samples"]["t"][9]
    cases.append((d, "samples.t does not increase at sample 10"))
    d = demo.to_dict()
    d["samples"]["t"] = [x * 2.0 for x in d["samples"]["t"]]
    cases.append((d, "recorded at 50.0 Hz, at least 100 Hz needed"))
    d = demo.to_dict()
    d["samples"]["quaternion"][5] = [0.5, 0.0, 0.0, 0.0]
    cases.append((d, r"samples.quaternion\[5\] has norm 0.5000"))
    d = demo.to_dict()
    d["samples"]["position"][7][1] = None
    cases.append((d, r"samples.position\[7\] is not a finite number"))
    d = demo.to_dict()
    d["events"][0]["kind"] = "squeeze"
    cases.append((d, r"events\[0\].kind is 'squeeze'"))
    d = demo.to_dict()
    d["marks"][1]["step"] = "teleport"
    cases.append((d, r"marks\[1\].step is 'teleport'"))
    d = demo.to_dict()
    d["marks"][1]["t"] = 1e6
    cases.append((d, r"marks\[1\] \(move\) at t=1000000.000 s lies outside the recording"))
    d = demo.to_dict()
    d["sink_pose"][0][0] = 2.0
    cases.append((d, "sink_pose is not a rigid transform"))
    d = demo.to_dict()
    d["task"]["object"]["size"] = [0.04, 0.04]
    cases.append((d, r"task.object.size has shape \(2,\), expected \(3,\)"))
    for d, message in cases:
        with pytest.raises(DemonstrationError, match=message):
            Demonstration.load(_write(tmp_path, d))


def test_not_json_and_missing_file(tmp_path: Path):
    path = tmp_path / "junk.json"
    path.write_bytes(b"\x00\x01binary")
    with pytest.raises(DemonstrationError, match="junk.json"):
        Demonstration.load(path)
    with pytest.raises(DemonstrationError, match="cannot read"):
        Demonstration.load(tmp_path / "absent.json")


def test_planar_pose_form_is_accepted(tmp_path: Path, demo: Demonstration):
    d = demo.to_dict()
    d["source_pose"] = {"x": 0.5, "y": -0.2, "yaw_deg": 30.0}
    back = Demonstration.load(_write(tmp_path, d))
    assert np.allclose(back.T_world_source, planar(0.5, -0.2, np.radians(30.0)))


def test_recorder_builds_a_valid_demonstration(tmp_path: Path):
    rec = DemonstrationRecorder()
    for k in range(200):
        t = k * 0.005
        T = planar(0.4 + 0.1 * t, 0.0, 0.0, 0.3)
        T[:3, :3] = T[:3, :3] @ np.diag([1.0, -1.0, -1.0])
        rec.sample(t, T, np.zeros(7), 0.08, 0.08)
    rec.mark(0.0, "approach")
    rec.event(0.5, "grasp", width=0.04, force=20.0)
    task = TaskDescription("crate_to_crate", "b1", (0.04, 0.04, 0.04), "c1", "crate", "c2", "crate")
    demo = rec.finish(task, planar(0.5, -0.2, 0.0), planar(0.5, 0.2, 0.0), {"teacher": "test"})
    back = Demonstration.load(demo.save(tmp_path / "rec.json"))
    assert len(back.t) == 200 and back.rate_hz == pytest.approx(200.0)
    assert np.allclose(back.tcp()[10][:3, 3], [0.4 + 0.1 * 0.05, 0.0, 0.3])
    assert back.events[0].kind == "grasp" and back.marks[0].step == "approach"


def test_constructor_validates_too(demo: Demonstration):
    with pytest.raises(DemonstrationError, match="samples.position has shape"):
        Demonstration(task=demo.task, t=demo.t, position=demo.position[:, :2], quaternion=demo.quaternion,
                      joints=demo.joints, gripper_width=demo.gripper_width, gripper_command=demo.gripper_command,
                      T_world_source=demo.T_world_source, T_world_sink=demo.T_world_sink)
    with pytest.raises(DemonstrationError, match="task.source_kind"):
        TaskDescription("crate_to_crate", "b1", (0.04, 0.04, 0.04), "c1", "", "c2", "crate")


def test_save_is_atomic_on_failure(tmp_path: Path, demo: Demonstration, monkeypatch: pytest.MonkeyPatch):
    path = demo.save(tmp_path / "keep.json")
    before = path.read_bytes()

    def boom(*a, **k):
        raise OSError("disk full")

    monkeypatch.setattr(gzip, "compress", boom)
    with pytest.raises(OSError):
        demo.save(tmp_path / "keep.json.gz")
    assert path.read_bytes() == before
    assert not list(tmp_path.glob(".*tmp"))
