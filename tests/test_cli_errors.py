"""Every subcommand against bad input: a non-zero exit, one line naming the reason, no traceback.

The table covers each kind of bad input: missing files and folders, malformed and foreign JSON,
libraries that are not libraries, skills that do not exist, bad poses, bad tree XML, bad camera
and log files, and usage errors (exit code 2). None of these rows runs the sim: each is refused
before any work.
"""

from __future__ import annotations

import gzip
import io
from contextlib import redirect_stderr, redirect_stdout
from pathlib import Path

import pytest
from skills_synth import make_demo

from handloop.cli import COMMANDS, main

# (argv with {d} for the fixture folder, exit code, text the one line must contain)
BAD = [
    ("demo --config 9", 2, "handloop demo: --config must be 1-8 or 'all', got '9'"),
    ("demo --task nope", 2, "handloop demo: argument --task: invalid choice: 'nope'"),
    ("demo --task empty_crate --objects 10", 2, "handloop demo: argument --objects: must be 1-9, got 10"),
    ("demo --task empty_crate --unsegmented", 2, "handloop demo: --task empty_crate runs without video, with segmented skills only"),
    ("demo --log {d}/none/x.jsonl --library {d}/s.db", 1, "handloop demo: --log {d}/none/x.jsonl: folder {d}/none does not exist"),
    ("demo --video {d}/junk.db/x.mp4 --library {d}/s.db", 1, "folder {d}/junk.db is not a folder"),
    ("demo --task empty_box --objects 4 --library {d}/s.db", 1,
     "handloop demo: 4 blocks do not fit in a 20 x 16 cm box with room for the open fingers around each (at most 3)"),
    ("demo --task empty_crate --stack sideways", 2, "handloop demo: argument --stack: invalid choice: 'sideways'"),
    ("demo --task empty_crate --layout-seed -1", 2, "handloop demo: argument --layout-seed: must be a whole number >= 0, got -1"),
    ("demo --seed x", 2, "handloop demo: argument --seed: must be a whole number >= 0, got 'x'"),
    ("experiment loops --seed -2", 2, "handloop experiment: argument --seed: must be a whole number >= 0, got -2"),
    ("demo --task empty_crate --style nobody", 2, "handloop demo: argument --style: invalid choice: 'nobody'"),
    ("demo --layout-seed 3 --library {d}/s.db", 2, "handloop demo: --layout-seed: only for a loop task (empty_crate"),
    ("demo --task box_to_box --objects 3 --stack always --library {d}/s.db", 2,
     "handloop demo: --objects, --stack: only for a loop task (empty_crate, empty_box, empty_shelf), not for box_to_box"),
    ("teach --task crate_to_crate --out {d}/adir", 1, "handloop teach: --out {d}/adir is a directory"),
    ("teach --task crate_to_crate --out {d}/none/x.json", 1, "handloop teach: --out {d}/none/x.json: folder {d}/none does not exist"),
    ("teach --task crate_to_crate --config 12 --out {d}/x.json", 2, "handloop teach: argument --config: invalid choice: 12"),
    ("teach --task crate_to_crate", 2, "handloop teach: --out DEMO is needed (or --robot NAME --publish/--record for a teach-in over zenoh)"),
    ("teach --task crate_to_crate --publish", 2, "handloop teach: --publish and --record need --robot NAME"),
    ("teach --task crate_to_crate --robot r1", 2, "handloop teach: --robot NAME needs --publish (be the teacher) or --record (be the executive)"),
    ("teach --task crate_to_crate --robot r/1 --record", 2, "handloop teach: --robot: robot name 'r/1': use 1-64 letters"),
    ("teach --task crate_to_crate --robot r1 --publish --out {d}/x.json", 2, "handloop teach: --out goes with --record"),
    ("learn {d}/missing.json --library {d}/s.db", 1, "handloop learn: {d}/missing.json: cannot read: no such file"),
    ("learn {d}/malformed.json --library {d}/s.db", 1, "handloop learn: {d}/malformed.json:1: not valid JSON"),
    ("learn {d}/foreign.json --library {d}/s.db", 1, "not a handloop demonstration"),
    ("learn {d}/bigint.json --library {d}/s.db", 1, "handloop learn: {d}/bigint.json: an integer of 400 digits"),
    ("learn {d}/deep.json --library {d}/s.db", 1, "handloop learn: {d}/deep.json: JSON nested deeper"),
    ("learn {d}/broken.json.gz --library {d}/s.db", 1, "handloop learn: {d}/broken.json.gz: truncated or corrupt gzip"),
    ("learn {d}/good.json --library {d}/junk.db", 1, "handloop learn: {d}/junk.db: not an SQLite skill library"),
    ("learn", 2, "handloop learn: the following arguments are required: DEMO"),
    ("skills list --library {d}/junk.db", 1, "handloop skills: {d}/junk.db: not an SQLite skill library"),
    ("skills show 42 --library {d}/ok.db", 1, "handloop skills: no skill with id 42 in {d}/ok.db"),
    ("skills show one --library {d}/ok.db", 2, "handloop skills: argument id: invalid int value: 'one'"),
    ("skills remove 42 --library {d}/ok.db", 1, "handloop skills: no skill with id 42"),
    ("skills export 1 --library {d}/ok.db --out {d}/none/x.json", 1, "handloop skills: --out {d}/none/x.json: folder {d}/none does not exist"),
    ("skills export 42 --library {d}/ok.db", 1, "handloop skills: no skill with id 42"),
    ("skills", 2, "handloop skills: the following arguments are required: ACTION"),
    ("run --task crate_to_crate --library {d}/empty.db", 1, "handloop run: no skill for crate_to_crate (crate -> crate, object block_1): teach-in needed"),
    ("run --task crate_to_crate --library {d}/junk.db", 1, "handloop run: {d}/junk.db: not an SQLite skill library"),
    ("run --task crate_to_crate --source-pose a,b --library {d}/s.db", 1, "handloop run: --source-pose: expected x,y,yaw_deg"),
    ("run --task crate_to_crate --source-pose= --library {d}/s.db", 1, "handloop run: --source-pose: empty; expected x,y,yaw_deg"),
    ("run --task crate_to_crate --sink-pose 0.5,nan,0 --library {d}/s.db", 1, "handloop run: --sink-pose: x, y and yaw must be finite numbers"),
    ("run --task crate_to_crate --config 2 --source-pose 0.5,-0.3,0", 2, "handloop run: give either --config or --source-pose/--sink-pose, not both"),
    ("run --task crate_to_crate --log {d}/none/x.jsonl --library {d}/s.db", 1, "handloop run: --log {d}/none/x.jsonl: folder {d}/none does not exist"),
    ("run --task nope", 2, "handloop run: argument --task: invalid choice: 'nope'"),
    ("plot demo {d}/missing.json --out {d}/x.png", 1, "handloop plot: {d}/missing.json: cannot read: no such file"),
    ("plot demo {d}/good.json --out {d}/none/x.png", 1, "handloop plot: --out {d}/none/x.png: folder {d}/none does not exist"),
    ("plot demo {d}/malformed.json --out {d}/x.png", 1, "handloop plot: {d}/malformed.json:1: not valid JSON"),
    ("tree validate {d}/bad.xml", 1, "{d}/bad.xml:1: unknown node type 'Nope'"),
    ("tree validate {d}/missing.xml", 1, "{d}/missing.xml:0: cannot read file"),
    ("tree validate {d}/notxml.xml", 1, "{d}/notxml.xml:1: malformed XML"),
    ("tree show {d}/bad.xml", 1, "{d}/bad.xml:1: unknown node type 'Nope'"),
    ("tree", 2, "handloop tree: the following arguments are required"),
    ("replay {d}/missing.jsonl", 1, "handloop replay: {d}/missing.jsonl: cannot read: no such file"),
    ("replay {d}/bad.jsonl", 1, "handloop replay: {d}/bad.jsonl:1: not a transition"),
    ("replay {d}/notjson.jsonl", 1, "not valid JSON"),
    ("perceive {d}/x.png --camera {d}/missing.json --markers {d}/m.json", 1, "handloop perceive: {d}/missing.json: cannot read: no such file"),
    ("perceive {d}/x.png --camera {d}/foreign.json --markers {d}/m.json", 1, "handloop perceive: {d}/foreign.json: format must be 'handloop.camera'"),
    ("perceive {d}/x.png --camera {d}/malformed.json --markers {d}/m.json", 1, "handloop perceive: {d}/malformed.json:1: not valid JSON"),
    ("perceive {d}/x.png", 2, "handloop perceive: give IMAGE... with --camera CAM and --markers MARKERS, or --task T"),
    ("perceive {d}/x.png --task crate_to_crate", 2, "handloop perceive: give either image files or --task, not both"),
    ("bench motion --repeat 0", 2, "handloop bench: --repeat must be at least 1, got 0"),
    ("bench perception --repeat 0", 2, "handloop bench: --repeat must be at least 1, got 0"),
    ("bench", 2, "handloop bench: the following arguments are required"),
    ("experiment study --n 0", 2, "handloop experiment: --n must be at least 1, got 0"),
    ("experiment study --jobs 0", 2, "handloop experiment: --jobs must be at least 1, got 0"),
    ("experiment study --out {d}/none/study", 1, "handloop experiment: --out {d}/none/study: folder {d}/none does not exist"),
    ("experiment study --methods nope", 2, "handloop experiment: argument --methods: invalid choice: 'nope'"),
    ("experiment loops --layouts 0 --out {d}/loops", 2, "handloop experiment: --layouts must be at least 1, got 0"),
    ("experiment loops --styles nobody", 2, "handloop experiment: --styles: no teacher style 'nobody'"),
    ("experiment loops --task empty_crate --objects 10", 2, "handloop experiment: argument --objects: must be 1-9, got 10"),
    ("experiment loops --spread-styles --layouts 2", 2, "handloop experiment: --spread-styles gives each placement its own layout"),
    ("experiment loops --out {d}/none/loops", 1, "handloop experiment: --out {d}/none/loops: folder {d}/none does not exist"),
    ("experiment series1 --configs 9", 2, "handloop experiment: --configs: 9 is not a configuration of series 1 (have 1-8)"),
    ("experiment series2 --configs 0", 2, "handloop experiment: --configs: 0 is not a configuration of series 2 (have 1-9)"),
    ("experiment series2 --jobs 0", 2, "handloop experiment: --jobs must be at least 1, got 0"),
    ("experiment series1 --out {d}/none/s1", 1, "handloop experiment: --out {d}/none/s1: folder {d}/none does not exist"),
    ("experiment series1 --perception nope", 2, "handloop experiment: argument --perception: invalid choice: 'nope'"),
    ("experiment", 2, "handloop experiment: the following arguments are required"),
    ("sim", 2, "handloop sim: the following arguments are required"),
    ("sim serve --task crate_to_crate", 2, "handloop sim: the following arguments are required: --robot"),
    ("sim serve --robot r1 --task crate_to_crate --state-rate 10", 2, "handloop sim: --state-rate must be at least 250 Hz, got 10"),
    ("sim serve --robot r1 --task crate_to_crate --config 2 --sink-pose 0.5,0.3,0", 2, "handloop sim: give either --config or --source-pose/--sink-pose, not both"),
    ("sim serve --robot r1 --task empty_crate --objects 0", 2, "handloop sim: argument --objects: must be 1-9, got 0"),
    ("sim serve --robot r1 --task crate_to_crate --objects 3", 2, "handloop sim: --objects goes with a loop task (empty_crate, "),
    ("sim serve --robot r1 --task crate_to_crate --layout-seed 3", 2, "handloop sim: --layout-seed goes with a loop task (empty_crate, "),
    ("serve --robot r1 --scene box_to_box --layout-seed 3 --library {d}/ok.db", 2, "handloop serve: --layout-seed goes with a loop task (empty_crate, "),
    ("serve --robot r1 --scene {d}/cell.json --objects 3 --library {d}/ok.db", 2, "handloop serve: --objects goes with a loop task (empty_crate, "),
    ("serve --robot a/b", 2, "handloop serve: --robot: robot name 'a/b': use 1-64 letters"),
    ("serve --robot r1 --queue-size 0", 2, "handloop serve: --queue-size must be at least 1, got 0"),
    ("serve --robot r1 --library {d}/junk.db", 1, "handloop serve: {d}/junk.db: not an SQLite skill library"),
    ("serve --robot r1 --scene {d}/missing.json --library {d}/ok.db", 1, "handloop serve: {d}/missing.json: cannot read: no such file"),
    ("serve --robot r1 --library {d}/ok.db --trees {d}/none", 1, "handloop serve: tree folder {d}/none does not exist"),
    ("task submit --robot r1", 2, "handloop task: submit needs --task KIND (or --tree NAME)"),
    ("task submit --robot r1 --task crate_to_crate --priority 12", 2, "handloop task: --priority must be 0-9, got 12"),
    ("task submit --robot r1 --task crate_to_crate --sink a/b", 2, "handloop task: --sink: task request: Expected `str` matching regex"),
    ("task cancel --robot r1", 2, "handloop task: the following arguments are required: TASK_ID"),
    ("task", 2, "handloop task: the following arguments are required"),
    ("nope", 2, "handloop: unknown command 'nope'"),
]


@pytest.fixture(scope="module")
def folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("bad")
    (d / "malformed.json").write_text("{not json")
    (d / "foreign.json").write_text('{"format": "something else", "version": 1}')
    (d / "bigint.json").write_text('{"format": "handloop.demonstration", "version": ' + "9" * 400 + "}")
    (d / "deep.json").write_text("[" * 100_000 + "]" * 100_000)
    (d / "broken.json.gz").write_bytes(gzip.compress(b'{"format": "handloop.demonstration"')[:-8])
    (d / "junk.db").write_text("no database here" * 50)
    (d / "bad.jsonl").write_text('{"t": 1}\n')
    (d / "notjson.jsonl").write_text("nope\n")
    (d / "bad.xml").write_text('<root BTCPP_format="4"><BehaviorTree ID="A"><Sequence><Nope/></Sequence></BehaviorTree></root>\n')
    (d / "notxml.xml").write_text("<root>")
    (d / "adir").mkdir()
    make_demo("crate_to_crate").save(d / "good.json")
    assert _main(f"learn {d}/good.json --library {d}/ok.db")[0] == 0
    return d


def _main(line: str) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with redirect_stdout(out), redirect_stderr(err):
        code = main(line.split())
    return code, out.getvalue(), err.getvalue()


@pytest.mark.parametrize("line, code, reason", BAD, ids=[row[0].split(" {d}")[0] for row in BAD])
def test_bad_input_is_one_line_naming_the_reason(folder: Path, line: str, code: int, reason: str):
    got, out, err = _main(line.format(d=folder))
    assert got == code, err
    assert "Traceback" not in out + err
    first = err.strip().splitlines()[0]
    assert reason.format(d=folder) in first
    if line != "nope":  # the unknown command also prints the overview
        assert len(err.strip().splitlines()) == 1, err


def test_the_table_covers_every_command():
    covered = {row[0].split()[0] for row in BAD}
    assert {c.NAME for c in COMMANDS} <= covered
