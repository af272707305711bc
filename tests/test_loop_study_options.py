"""``handloop demo --task empty_crate --style S --seed T --layout-seed L``: the teacher's style and
seed reach the teacher, the layout seed (and only it) reaches the scene of blocks."""

from __future__ import annotations

import pytest

from handloop.cli import main
from handloop.sim import configurations, teacher


@pytest.fixture
def calls(monkeypatch):
    """The teacher's and the scene generator's arguments; the teach-in fails at once (nothing runs)."""
    seen: dict[str, list] = {"teach": [], "layout": []}
    real_scene = configurations.objects_scene

    def scene(config=None, n=6, seed=0, *args, **kwargs):
        seen["layout"].append(seed)
        return real_scene(config, n, seed, *args, **kwargs)

    def teach(task, config=1, seed=0, out=None, progress=None, style="scripted"):
        seen["teach"].append((task, seed, style))
        raise teacher.TeachError("stopped by the test")

    monkeypatch.setattr(configurations, "objects_scene", scene)
    monkeypatch.setattr(teacher, "teach", teach)
    return seen


@pytest.mark.parametrize("argv, teach, layout", [
    ("--style careful --seed 4 --layout-seed 7", ("crate_to_crate", 4, "careful"), 7),
    ("--style random --seed 2", ("crate_to_crate", 2, "random"), 2),  # the layout follows --seed when not given
    ("", ("crate_to_crate", 0, "scripted"), 0),  # today's command: today's teacher and layout
])
def test_style_and_seeds_reach_the_teacher_and_the_layout(calls, tmp_path, argv, teach, layout):
    code = main(["demo", "--task", "empty_crate", "--objects", "2", "--library", str(tmp_path / "s.db"), *argv.split()])
    assert code == 1  # the teach-in failed, as the fake teacher says
    assert calls["teach"] == [teach]
    assert calls["layout"] == [layout]


def test_two_layout_seeds_give_two_layouts():
    a, b = (configurations.objects_scene(1, 4, s) for s in (0, 1))
    assert [blk.offset for blk in a.blocks] != [blk.offset for blk in b.blocks]
