"""Placements a run cannot start from are refused before anything is built or moved, with the
container and the unmet condition named."""

import pytest

from handloop.cli import main
from handloop.executive.placement import PlacementError, check_placement, placement_problems
from handloop.executive.scene import SceneError
from handloop.sim import configurations as cfg

TASK = "crate_to_crate"


@pytest.mark.parametrize("source, words", [
    ((0.55, 0.28, 0.0), "containers 'source' and 'sink' overlap"),  # the sink's own pose
    ((0.55, 0.18, 30.0), "containers 'source' and 'sink' overlap"),  # turned into it
    ((1e300, 0.0, 0.0), "container 'source' at (1e+300, 0.000) stands off the table: its footprint spans x 1e+300..1e+300"),  # was unstable
    ((0.75, -0.5, 90.0), "is out of the panda's reach: its floor's centre is 0.958 m from the shoulder"),
    ((0.55, -0.28, 1e9), "container 'source': yaw must be within +-360 deg, got 1e+09 deg"),
    ((float("nan"), -0.28, 0.0), "container 'source': pose must be finite numbers"),
])
def test_a_bad_placement_is_refused_with_the_reason(source, words):
    with pytest.raises(PlacementError, match="placement refused: ") as e:
        cfg.scene_for(TASK, source_pose=source)
    assert words in str(e.value)


def test_off_the_table_names_the_footprint_and_the_table():
    with pytest.raises(PlacementError, match=r"container 'sink' at \(0\.550, 0\.900\) stands off the table: its footprint spans x 0\.442\.\.0\.778, y 0\.812\.\.0\.988 m, the table x -0\.350\.\.1\.050, y -0\.850\.\.0\.850 m$"):
        cfg.scene_for(TASK, sink_pose=(0.55, 0.9, 0.0))


def test_every_configuration_of_every_task_is_valid():
    for task in cfg.TASKS:
        for n in cfg.CONFIGURATIONS:
            scene = cfg.scene_for(task, n)
            assert placement_problems(scene.containers, scene.table) == []
            check_placement(scene)


def test_a_gap_can_be_asked_for():
    scene = cfg.scene_for(TASK, source_pose=(0.55, 0.0, 0.0), sink_pose=(0.55, 0.181, 0.0))  # 5 mm between walls
    assert placement_problems(scene.containers, scene.table, gap=0.03) == [
        "containers 'source' and 'sink' overlap: their footprints (walls and marker tabs) are not 30 mm apart"]


@pytest.mark.parametrize("text, words", [("", "empty"), ("  ", "empty"), ("0.5,0", "expected x,y,yaw_deg"),
                                         ("0.5,inf,0", "finite")])
def test_the_pose_parser_refuses_empty_and_malformed_text(text, words):
    with pytest.raises(SceneError, match=f"--source-pose: .*{words}"):
        cfg.parse_pose(text, "--source-pose")
    assert cfg.parse_pose("0.5,-0.2,30") == (0.5, -0.2, 30.0)


def test_the_run_command_refuses_before_any_motion(capsys, tmp_path):
    code = main(["run", "--task", TASK, "--source-pose", "0.55,0.28,0", "--library", str(tmp_path / "none.db")])
    err = capsys.readouterr().err
    assert code == 1 and err.count("\n") == 1 and "Traceback" not in err
    assert err.startswith("handloop run: ") and "containers 'source' and 'sink' overlap" in err
    assert not (tmp_path / "none.db").exists()  # refused before the library (and the sim) were opened
