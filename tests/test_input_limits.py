"""Untrusted input beyond the limits of executive.input_limits is refused, naming limit and value,
before it costs the memory or time it asks for; and what was accepted wrongly is refused."""

from __future__ import annotations

import gzip
import json
import struct
import tracemalloc
import zlib
from pathlib import Path

import numpy as np
import pytest
from skills_synth import make_demo

from handloop.executive import input_limits
from handloop.executive.log import LogError, replay
from handloop.executive.nodes import default_registry
from handloop.executive.perception.camera import CameraError, CameraModel
from handloop.executive.perception.registry import MarkerRegistry, RegistryError
from handloop.executive.scene import CameraSpec
from handloop.executive.trees.problems import TreeError
from handloop.executive.trees.xml_loader import load_tree
from handloop.skills.demonstration import Demonstration, DemonstrationError


@pytest.fixture(scope="module")
def demo() -> Demonstration:
    return make_demo("crate_to_crate")


def _gzip_of_spaces(n_bytes: int) -> bytes:
    """A gzip file that expands to ``n_bytes`` of JSON whitespace (a thousandfold, like a zip bomb)."""
    c = zlib.compressobj(9, zlib.DEFLATED, 16 + zlib.MAX_WBITS)
    chunk = b" " * (1 << 20)
    parts = [c.compress(chunk) for _ in range(n_bytes >> 20)]
    return b"".join(parts) + c.compress(b"{}") + c.flush()


# --- demonstrations -----------------------------------------------------------------------

def test_a_gzip_bomb_is_stopped_at_the_limit_without_expanding(tmp_path: Path, monkeypatch):
    monkeypatch.setattr(input_limits, "MAX_DEMO_JSON_BYTES", 4 << 20)
    bomb = tmp_path / "bomb.json.gz"
    bomb.write_bytes(_gzip_of_spaces(64 << 20))
    assert bomb.stat().st_size < 200_000
    tracemalloc.start()
    try:
        with pytest.raises(DemonstrationError, match=r"bomb.json.gz: decompresses to more than 4194304 bytes; "
                                                     r"the limit is MAX_DEMO_JSON_BYTES = 4194304"):
            Demonstration.load(bomb)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 16 << 20  # streamed: never near the 64 MB the file asks for


def test_too_many_samples_are_refused(demo: Demonstration, tmp_path: Path, monkeypatch):
    path = demo.save(tmp_path / "d.json")
    n = len(demo.t)
    monkeypatch.setattr(input_limits, "MAX_DEMO_SAMPLES", n - 1)
    with pytest.raises(DemonstrationError, match=f"samples.t: {n} samples; the limit is MAX_DEMO_SAMPLES = {n - 1}"):
        Demonstration.load(path)


def test_a_demonstration_larger_than_the_file_limit_is_not_read(demo: Demonstration, tmp_path: Path, monkeypatch):
    path = demo.save(tmp_path / "d.json")
    monkeypatch.setattr(input_limits, "MAX_DEMO_FILE_BYTES", 1000)
    with pytest.raises(DemonstrationError, match="file is larger than 1000 bytes; the limit is MAX_DEMO_FILE_BYTES"):
        Demonstration.load(path)


def test_deep_json_and_huge_integers_are_demonstration_errors(demo: Demonstration, tmp_path: Path):
    deep = tmp_path / "deep.json"
    deep.write_text("[" * 100_000 + "]" * 100_000)
    with pytest.raises(DemonstrationError, match="deep.json: JSON nested .*the limit is MAX_JSON_DEPTH = 32"):
        Demonstration.load(deep)
    nested = tmp_path / "nested.json"
    nested.write_text("[" * 40 + "]" * 40)
    with pytest.raises(DemonstrationError, match="nested more than 32 levels deep; the limit is MAX_JSON_DEPTH"):
        Demonstration.load(nested)
    d = demo.to_dict()
    d["samples"]["t"][3] = 10**400
    big = tmp_path / "big.json"
    big.write_text(json.dumps(d))
    with pytest.raises(DemonstrationError, match="an integer of 401 digits; the limit is MAX_INTEGER_DIGITS = 18"):
        Demonstration.load(big)
    for where, set_value in (("samples.t", lambda d: d["samples"]["t"].__setitem__(3, 10**400)),
                             ("events[0].t", lambda d: d["events"][0].__setitem__("t", 10**400)),
                             ("task.object.size", lambda d: d["task"]["object"].__setitem__("size", [10**400, 1, 1]))):
        d = demo.to_dict()
        set_value(d)
        with pytest.raises(DemonstrationError, match=where.replace("[", r"\[").replace("]", r"\]")):
            Demonstration.from_dict(d)


def test_duplicate_marks_are_refused(demo: Demonstration):
    d = demo.to_dict()
    first = d["marks"][0]
    d["marks"].append({"t": first["t"] + 0.5, "step": first["step"]})
    with pytest.raises(DemonstrationError, match=f"marks {first['step']} again at t=.*each rule starts once"):
        Demonstration.from_dict(d)


# --- images -----------------------------------------------------------------------------------

def _png_header(width: int, height: int) -> bytes:
    ihdr = struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0)
    chunk = b"IHDR" + ihdr
    return (b"\x89PNG\r\n\x1a\n" + struct.pack(">I", len(ihdr)) + chunk
            + struct.pack(">I", zlib.crc32(chunk)))


def test_a_huge_png_is_refused_from_its_header(tmp_path: Path):
    from handloop.executive.perception.image_file import read_gray

    # The header of a 20000 x 20000 PNG (its pixel data cut short: it must not be decoded at all).
    raw = zlib.compress(b"\x00" * 20001 * 10, 9)
    chunk = b"IDAT" + raw
    png = _png_header(20000, 20000) + struct.pack(">I", len(raw)) + chunk + struct.pack(">I", zlib.crc32(chunk))
    png += struct.pack(">I", 0) + b"IEND" + struct.pack(">I", zlib.crc32(b"IEND"))
    path = tmp_path / "huge.png"
    path.write_bytes(png)
    with pytest.raises(ValueError, match="image of 20000 x 20000 = 400000000 pixels; the limit is MAX_IMAGE_PIXELS"):
        read_gray(path, ValueError)
    assert input_limits.image_size(_png_header(640, 480)) == (640, 480)


def test_image_sizes_are_read_from_jpeg_and_bmp_headers():
    import cv2

    img = np.zeros((48, 64), np.uint8)
    for ext in (".jpg", ".bmp", ".png"):
        ok, data = cv2.imencode(ext, img)
        assert ok and input_limits.image_size(data.tobytes()) == (64, 48), ext


# --- trees --------------------------------------------------------------------------------

def _fan_out(levels: int, fan: int) -> str:
    """Trees that each call the next ``fan`` times: ``fan ** levels`` leaves from a few lines."""
    out = ['<root BTCPP_format="4" main_tree_to_execute="T0">']
    for i in range(levels):
        calls = "".join(f'<SubTree ID="T{i + 1}"/>' for _ in range(fan))
        out.append(f'<BehaviorTree ID="T{i}"><Sequence>{calls}</Sequence></BehaviorTree>')
    out.append(f'<BehaviorTree ID="T{levels}"><GripperEmpty/></BehaviorTree></root>')
    return "".join(out)


def test_a_tree_whose_subtrees_fan_out_is_refused_before_it_is_built():
    xml = _fan_out(4, 10)  # 11111 leaves and their parents
    assert len(xml) < 1500
    with pytest.raises(TreeError, match="'T0' expands to more than 5000 nodes .*the limit is MAX_TREE_NODES = 5000"):
        load_tree(xml, default_registry())
    load_tree(_fan_out(3, 10), default_registry()).release()  # 2221 nodes build


def test_large_trees_are_drawn_as_dot_only(tmp_path: Path):
    from handloop.executive.trees.render import draw

    built = load_tree(_fan_out(3, 10), default_registry())
    try:
        with pytest.raises(ValueError, match="the tree has 2221 nodes; the limit is MAX_DRAWN_NODES = 300"):
            draw(built, tmp_path / "t.svg")
        assert draw(built, tmp_path / "t.dot").read_text().count("->") == 2220
    finally:
        built.release()


def _tree_file(folder: Path, name: str, tree_id: str, include: str | None = None) -> Path:
    inc = f'<include path="{include}"/>' if include else ""
    path = folder / name
    path.write_text(f'<root BTCPP_format="4" main_tree_to_execute="{tree_id}">{inc}'
                    f'<BehaviorTree ID="{tree_id}"><GripperEmpty/></BehaviorTree></root>')
    return path


def test_an_include_cycle_is_named_as_a_cycle(tmp_path: Path):
    a = _tree_file(tmp_path, "a.xml", "A", include="b.xml")
    _tree_file(tmp_path, "b.xml", "B", include="a.xml")
    with pytest.raises(TreeError) as e:
        load_tree(a, default_registry())
    assert "include cycle: a.xml -> b.xml -> a.xml" in str(e.value)
    assert "defined twice" not in str(e.value)


def test_a_diamond_include_is_fine(tmp_path: Path):
    (tmp_path / "a.xml").write_text('<root BTCPP_format="4" main_tree_to_execute="A"><include path="b.xml"/>'
                                    '<include path="c.xml"/><BehaviorTree ID="A"><Sequence><SubTree ID="B"/>'
                                    '<SubTree ID="C"/></Sequence></BehaviorTree></root>')
    _tree_file(tmp_path, "b.xml", "B", include="d.xml")
    _tree_file(tmp_path, "c.xml", "C", include="d.xml")
    _tree_file(tmp_path, "d.xml", "D")
    load_tree(tmp_path / "a.xml", default_registry()).release()


def test_an_include_through_a_symlink_out_of_the_folder_is_refused(tmp_path: Path):
    inner = tmp_path / "trees"
    inner.mkdir()
    _tree_file(tmp_path, "secret.xml", "Secret")
    (inner / "link.xml").symlink_to(tmp_path / "secret.xml")
    main = _tree_file(inner, "main.xml", "Main", include="link.xml")
    with pytest.raises(TreeError, match=r"<include path='link.xml'>: leads to .*secret.xml, outside the including "
                                        r"file's folder"):
        load_tree(main, default_registry())


# --- camera and marker files ------------------------------------------------------------------

def _camera() -> dict:
    return CameraModel.from_spec(CameraSpec()).to_dict()


@pytest.mark.parametrize("change, message", [
    (lambda d: d["K"].__setitem__(2, [0, 0, 0]), r"K must have the form"),  # singular
    (lambda d: d["K"][0].__setitem__(0, float("nan")), "K has a non-finite entry"),
    (lambda d: d["K"][0].__setitem__(0, 1e6), "fx=1e\\+06 px is no lens for a 640 px wide image"),
    (lambda d: d["K"][1].__setitem__(1, 0.5), "fy=0.5 px is no lens"),
    (lambda d: d["K"][0].__setitem__(2, 5000.0), "principal point .* lies outside"),
    (lambda d: d.__setitem__("dist", [float("nan")] * 5), "dist has a non-finite coefficient"),
    (lambda d: d["T_world_camera"][0].__setitem__(3, float("inf")), "T_world_camera has a non-finite entry"),
    (lambda d: d.__setitem__("width", 10**12), "the limit is MAX_IMAGE_PIXELS"),
    (lambda d: d.__setitem__("width", float("inf")), "camera: cannot convert float infinity"),
])
def test_camera_models_that_cannot_be_a_camera_are_refused(change, message):
    d = _camera()
    CameraModel.from_dict(d)
    change(d)
    with pytest.raises(CameraError, match=message):
        CameraModel.from_dict(d)


def _markers() -> dict:
    return {"format": "handloop.markers", "version": 1,
            "containers": [{"id": "crate_a", "kind": "crate"}],
            "markers": [{"id": 3, "container": "crate_a", "size": 0.04, "T": np.eye(4).tolist()}]}


@pytest.mark.parametrize("change, message", [
    (lambda d: d["markers"][0].__setitem__("size", float("nan")), "size must be a positive finite number, got nan"),
    (lambda d: d["markers"][0]["T"][0].__setitem__(3, float("nan")), r"markers\[0\].T has a non-finite entry"),
    (lambda d: d["markers"][0]["T"].__setitem__(3, [0, 0, 1, 1]), "last row must be"),
    (lambda d: d["markers"][0].__setitem__("size", 10**400), r"markers\[0\]: int too large"),
    (lambda d: d.__setitem__("markers", 7), "markers must be a list"),
])
def test_marker_files_with_impossible_numbers_are_refused(change, message):
    d = _markers()
    MarkerRegistry.from_dict(d)
    change(d)
    with pytest.raises(RegistryError, match=message):
        MarkerRegistry.from_dict(d)


def test_a_marker_file_with_nan_is_refused_when_loaded(tmp_path: Path):
    d = _markers()
    d["markers"][0]["size"] = float("nan")
    path = tmp_path / "m.json"
    path.write_text(json.dumps(d))  # Python writes NaN, which its reader takes
    with pytest.raises(RegistryError, match="size must be a positive finite number"):
        MarkerRegistry.load(path)
    path.write_text("[" * 50_000 + "]" * 50_000)
    with pytest.raises(RegistryError, match="the limit is MAX_JSON_DEPTH"):
        MarkerRegistry.load(path)


# --- transition logs ----------------------------------------------------------------------------

@pytest.mark.parametrize("line, message", [
    ('{"t": null, "node": "/a", "from": "INVALID", "to": "RUNNING"}', "t must be a time in seconds .* got null"),
    ('{"t": 1e400, "node": "/a", "from": "INVALID", "to": "RUNNING"}', "got inf"),
    ('{"t": ' + "9" * 400 + ', "node": "/a", "from": "INVALID", "to": "RUNNING"}', "an integer of 400 digits"),
    ('{"t": 1e300, "node": "/a", "from": "INVALID", "to": "RUNNING"}', "got 1e\\+300"),
    ('{"t": 1, "node": ["x"], "from": "INVALID", "to": "RUNNING"}', "node must be a string"),
    ('{"t": 1, "node": "/a", "from": "INVALID", "to": "DONE"}', "to must be one of"),
    ('{"t": 1, "world": {}}', "world entry has no 'robot'"),
    ("[" * 100_000, "the limit is MAX_JSON_DEPTH"),
])
def test_a_bad_log_line_is_a_log_error_naming_its_line(tmp_path: Path, line: str, message: str):
    path = tmp_path / "run.jsonl"
    path.write_text('{"t": 0, "node": "/a", "from": "INVALID", "to": "RUNNING"}\n' + line + "\n")
    with pytest.raises(LogError, match=message) as e:
        replay(path, show_world=True)
    assert f"{path}:2" in str(e.value)


def test_limits_are_documented():
    doc = (Path(__file__).resolve().parent.parent / "docs" / "limits.md").read_text()
    names = [n for n in vars(input_limits) if n.startswith("MAX_")]
    assert len(names) >= 10
    for name in names:
        assert f"`{name}`" in doc, name


def test_a_scene_file_is_read_within_the_limits(tmp_path: Path):
    from handloop.executive.scene import SceneError, Scene

    path = tmp_path / "scene.json"
    path.write_text("[" * 100_000 + "]" * 100_000)
    with pytest.raises(SceneError, match="scene.json: JSON nested .*the limit is MAX_JSON_DEPTH"):
        Scene.load(path)
    with pytest.raises(SceneError, match="absent.json: cannot read: no such file"):
        Scene.load(tmp_path / "absent.json")


@pytest.mark.parametrize("n", [0, 1, (1 << 20) + 7, (3 << 20) + 1])
def test_gzip_streams_of_any_length_and_several_members_decompress_whole(n: int):
    raw = np.random.default_rng(n).integers(0, 256, n // 2, dtype=np.uint8).tobytes() + b"a" * (n - n // 2)
    data = gzip.compress(raw) + gzip.compress(b"xyz")  # output chunks end inside the first member
    assert input_limits.gunzip_limited(data, "MAX_DEMO_JSON_BYTES", ValueError, "w") == raw + b"xyz"
    with pytest.raises(ValueError, match="w: truncated or corrupt gzip data"):
        input_limits.gunzip_limited(data[:-30], "MAX_DEMO_JSON_BYTES", ValueError, "w")
