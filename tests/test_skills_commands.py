"""The learn / skills / plot demo commands, called as the handloop CLI calls them."""

from __future__ import annotations

import io
import json
from contextlib import redirect_stderr, redirect_stdout
from pathlib import Path

import pytest
from skills_synth import make_demo

from handloop.cli import main


def _cli(*argv: str) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with redirect_stdout(out), redirect_stderr(err):
        code = main(list(argv))
    return code, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def files(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("demos")
    out = {
        "crate": make_demo("crate_to_crate").save(d / "crate.json"),
        "crate2": make_demo("crate_to_crate", seed=3, uneven=0.3, tremor_mm=0.2).save(d / "crate2.json"),
        "shelf": make_demo("shelf_to_crate", marks=False, tremor_mm=0.2, seed=1).save(d / "shelf.json.gz"),
        "box": make_demo("box_to_box").save(d / "box.json"),
    }
    return out


def test_learn_prints_rules_frames_samples_errors_and_offsets(tmp_path: Path, files):
    db = tmp_path / "skills.db"
    code, out, err = _cli("learn", str(files["crate"]), "--library", str(db))
    assert code == 0, err
    assert "learned skill 1 (segmented) for crate_to_crate (crate -> crate, object block_1)" in out
    for step, frame in (("approach", "source"), ("move", "world"), ("leave", "sink"), ("safemove", "world")):
        assert any(line.split()[:2] == [step, frame] for line in out.splitlines()), step
    assert "grasp, motion" in out and "release, motion" in out
    assert "boundaries (automatic vs marked):" in out
    assert "samples (" in out and " mm" in out
    assert "baseline: skill 2 (unsegmented" in out


def test_learn_json_and_skills_list_json_show_all_rules(tmp_path: Path, files):
    db = tmp_path / "skills.db"
    code, out, err = _cli("learn", str(files["box"]), str(files["shelf"]), "--library", str(db), "--json")
    assert code == 0, err
    learned = json.loads(out)
    assert [d["key"] for d in learned] == ["box_to_box/box/box/block_1", "shelf_to_crate/shelf/crate/block_1"]
    box = learned[0]
    assert [r["step"] for r in box["rules"]] == [
        "pre_sink", "pre_source", "approach", "pickup", "move", "placedown", "leave", "post_sink", "post_source", "safemove"]
    assert all(r["error_mm"] < 1.0 for r in box["rules"])
    assert box["rules"][0]["parts"] == ["motion", "grasp", "motion", "release", "motion"]
    assert learned[1]["segmentation"] == "auto"
    offsets = [b for b in box["boundaries"] if b["offset_samples"] is not None]
    assert offsets and all(abs(b["offset_mm"]) < 5 for b in offsets)
    code, out, _ = _cli("skills", "list", "--library", str(db), "--json")
    rows = json.loads(out)
    assert code == 0 and len(rows) == 4
    seg = next(r for r in rows if r["variant"] == "segmented" and r["task_kind"] == "box_to_box")
    assert seg["rules"] == [r["step"] for r in box["rules"]]


def test_skills_list_show_export_remove(tmp_path: Path, files):
    db = tmp_path / "skills.db"
    assert _cli("learn", str(files["crate"]), "--library", str(db))[0] == 0
    code, out, _ = _cli("skills", "list", "--library", str(db))
    assert code == 0 and "crate_to_crate" in out and "segmented" in out and "unsegmented" in out
    code, out, _ = _cli("skills", "show", "1", "--library", str(db))
    assert code == 0 and "Pi_pick = approach + pickup" in out and "pickup.1 grasp 40 mm" in out
    assert "taught object: not recorded (an object loop cannot repeat this skill" in out  # (a demonstration without object_pose)
    code, out, _ = _cli("skills", "show", "1", "--library", str(db), "--json")
    shown = json.loads(out)
    assert shown["taught_pose"] is None
    assert [r["frame"] for r in shown["rules"]] == ["source", "source", "world", "sink", "sink", "world"]
    target = tmp_path / "skill.json"
    code, _, err = _cli("skills", "export", "1", "--out", str(target), "--library", str(db))
    exported = json.loads(target.read_text())
    assert code == 0 and exported["rules"][0]["parts"][0]["motion"]["position"]["weights"]
    code, out, _ = _cli("skills", "remove", "1", "--library", str(db))
    assert code == 0 and "removed skill 1" in out
    code, out, _ = _cli("skills", "list", "--library", str(db), "--json")
    assert [r["id"] for r in json.loads(out)] == [2]


def test_errors_are_one_line_and_exit_1(tmp_path: Path, files):
    db = tmp_path / "skills.db"
    broken = tmp_path / "broken.json"
    broken.write_bytes(files["crate"].read_bytes()[:5000])
    code, out, err = _cli("learn", str(broken), "--library", str(db))
    assert code == 1 and err.count("\n") == 1
    assert err.startswith(f"handloop learn: {broken}: truncated")
    code, _, err = _cli("skills", "show", "42", "--library", str(db))
    assert code == 1 and err.strip() == f"handloop skills: no skill with id 42 in {db}"
    junk = tmp_path / "junk.db"
    junk.write_text("no database here" * 50)
    code, _, err = _cli("skills", "list", "--library", str(junk))
    assert code == 1 and "not an SQLite skill library" in err and err.count("\n") == 1
    # One bad file does not stop the others.
    code, out, err = _cli("learn", str(broken), str(files["crate"]), "--library", str(db))
    assert code == 1 and "learned skill" in out and err.count("\n") == 1


def test_auto_segment_flag(tmp_path: Path, files):
    code, out, _ = _cli("learn", str(files["crate2"]), "--library", str(tmp_path / "s.db"), "--auto-segment", "--json")
    assert code == 0 and json.loads(out)[0]["segmentation"] == "auto"
    sources = {b["step"]: b["source"] for b in json.loads(out)[0]["boundaries"]}
    assert sources == {"approach": "auto", "pickup": "event", "move": "auto", "placedown": "auto", "leave": "event", "safemove": "auto"}


def test_plot_demo_writes_a_png(tmp_path: Path, files):
    target = tmp_path / "fig2.png"
    code, out, err = _cli("plot", "demo", str(files["crate"]), str(files["crate2"]), str(files["shelf"]), "--out", str(target))
    assert code == 0, err
    assert target.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and target.stat().st_size > 20_000
    code, _, err = _cli("plot", "demo", str(tmp_path / "none.json"), "--out", str(target))
    assert code == 1 and "cannot read" in err
