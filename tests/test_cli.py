"""The CLI package: every command registered, light commands start without the sim, one error path."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from handloop import cli
from handloop.cli import main


def test_tree_validate_starts_without_mujoco():
    code = ("import sys\nfrom handloop.cli import main\n"
            "code = main(['tree', 'validate', 'crate_to_crate'])\n"
            "print(sorted(m for m in sys.modules if m.split('.')[0] in ('mujoco', 'pinocchio', 'fcl', 'ruckig')))\n"
            "sys.exit(code)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.splitlines() == ["crate_to_crate: ok", "[]"]


def test_every_command_is_listed_and_has_help(capsys):
    assert main([]) == 0
    overview = capsys.readouterr().out
    for command in cli.COMMANDS:
        assert f" {command.NAME} " in overview and command.HELP in overview
        with pytest.raises(SystemExit) as e:
            main([command.NAME, "--help"])
        assert e.value.code == 0
        assert f"usage: handloop {command.NAME}" in capsys.readouterr().out


def test_python_dash_m_is_the_same_command():
    out = subprocess.run([sys.executable, "-m", "handloop.cli", "tree", "models"], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and "<TreeNodesModel>" in out.stdout


def test_a_bug_is_one_line_and_debug_shows_the_traceback(monkeypatch, capsys):
    from handloop.cli import replay

    def broken(path, show_world=False):
        raise KeyError("no such key")  # not one of the project's errors: a bug

    monkeypatch.setattr(replay, "replay", broken)
    assert main(["replay", "x.jsonl"]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert err.startswith("handloop replay: unexpected error KeyError: 'no such key'") and "--debug" in err
    assert main(["replay", "x.jsonl", "--debug"]) == 1
    err = capsys.readouterr().err
    assert "Traceback (most recent call last)" in err and "raise KeyError" in err


def test_usage_errors_exit_2_in_one_line(capsys):
    assert main(["run", "--task", "crate_to_crate", "--config", "2", "--source-pose", "0.5,0,0"]) == 2
    err = capsys.readouterr().err
    assert err == "handloop run: give either --config or --source-pose/--sink-pose, not both\n"
    assert main(["skills", "show", "one"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("handloop skills: argument id: invalid int value: 'one'") and err.count("\n") == 1


def test_bench_figures_are_json(capsys):
    assert main(["bench", "perception", "--tasks", "crate_to_crate", "--repeat", "1", "--json"]) in (0, 1)
    figures = json.loads(capsys.readouterr().out)["figures"]
    assert {f["name"] for f in figures} >= {"position error, max", "containers located"}


def test_run_finds_a_skill_taught_on_an_object_of_any_id(tmp_path, capsys):
    import argparse
    import dataclasses

    from skills_synth import make_demo

    from handloop.cli import run
    from handloop.skills.library import SkillLibrary

    db = str(tmp_path / "skills.db")
    for name, obj in (("cube.json", "cube_7"), ("mug.json", "mug_2")):
        demo = make_demo("crate_to_crate")
        demo.task = dataclasses.replace(demo.task, object_id=obj)
        demo.save(tmp_path / name)
    assert main(["learn", str(tmp_path / "cube.json"), "--library", db]) == 0
    args = argparse.Namespace(task="crate_to_crate", object=None, teach=False)
    with SkillLibrary(db) as lib:
        cube = lib.lookup("crate_to_crate", "crate", "crate", "cube_7")
        assert run._skill(args, lib, "segmented") == str(cube.id)  # not "teach-in needed" for block_1
    assert main(["learn", str(tmp_path / "mug.json"), "--library", db]) == 0
    capsys.readouterr()
    with SkillLibrary(db) as lib:
        mug = lib.lookup("crate_to_crate", "crate", "crate", "mug_2")
        assert run._skill(argparse.Namespace(task="crate_to_crate", object="mug_2", teach=False), lib, "segmented") == str(mug.id)
    assert main(["run", "--task", "crate_to_crate", "--library", db]) == 1
    assert capsys.readouterr().err == ("handloop run: --object: the library holds crate_to_crate skills for objects "
                                       "cube_7, mug_2; say which\n")
