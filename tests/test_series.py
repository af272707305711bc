"""The paper's experiment series: the grid, the causes, and a reduced run of each series' command."""

from __future__ import annotations

import csv

import pytest

from handloop.cli import main
from handloop.sim.configurations import configuration
from handloop.sim.series import CAUSES, FIELDS, grid, paper_cause, series2_placements
from handloop.sim.study import Job, _row
from handloop.sim.placements import Placement


def test_series2_grid_is_nine_source_shifts_with_configuration_1_at_the_centre():
    points = grid()
    assert [p.number for p in points] == list(range(1, 10))
    assert {(p.dx, p.dy) for p in points} == {(dx, dy) for dx in (-0.1, 0.0, 0.1) for dy in (-0.1, 0.0, 0.1)}
    assert (points[0].dx, points[0].dy) == (0.0, 0.0)
    src, snk = configuration(1).poses("shelf_to_crate")
    shifted = series2_placements([9])["shelf_to_crate"][0]
    assert shifted.source == pytest.approx((src[0] + 0.1, src[1] + 0.1, src[2])) and shifted.sink == snk


@pytest.mark.parametrize(("cause", "reason", "reachable", "expected"), [
    ("refused:approach:unreachable", "rule approach not planned: unreachable", True, "unreachable"),
    ("", "source grasp pose unreachable", False, "unreachable"),
    ("approach:limits", "approach: not planned: joint 3 would jump 0.37 rad between waypoints", True, "unreachable"),
    ("refused:move:collision", "rule move not planned: collision of hand with sink", True, "predicted collision"),
    ("judge:collision", "collision hand - source during approach at t=3.1 s (40 N)", True, "collision in sim"),
    ("judge:lid open", "lid of sink is open (70.0 deg)", True, "lid not closed"),
    ("move:other", "move: precondition the gripper holds the object: R(o_j) does not hold", True, "grasp lost"),
    ("judge:not in sink", "block_1 is not inside sink", True, "end state failed"),
    ("observe:other", "observe: source rejected: reprojection error 9 px", True, "perception rejected"),
])
def test_a_failed_run_is_given_the_papers_cause(cause, reason, reachable, expected):
    job = Job("crate_to_crate", "scripted", 0, Placement(1, (0.5, -0.3, 0.0), (0.5, 0.3, 0.0)), "segmented")
    row = _row(job, reachable, False if reachable else None, cause, "", 0.0, 0.0, 0.0, reason)
    assert paper_cause(row) == expected
    assert paper_cause(_row(job, True, True, "", "", 0.0, 0.0, 0.0, "")) == ""


def _table(out) -> list[dict]:
    with open(out / "runs.csv", newline="") as f:
        return list(csv.DictReader(f))


def _check_rows(table: list[dict]) -> None:
    for t in table:
        assert t["success"] in ("true", "false") and t["perception"] == "truth"
        assert (t["cause"] == "") == (t["success"] == "true")
        assert t["cause"] in ("", *CAUSES)


@pytest.mark.slow
def test_reduced_series_write_their_tables(tmp_path, capsys):
    s1 = tmp_path / "s1"
    assert main(["experiment", "series1", "--tasks", "crate_to_crate", "--configs", "1", "2", "--out", str(s1), "--no-progress"]) == 0
    table = _table(s1)
    assert tuple(table[0]) == FIELDS
    assert [(t["task"], t["method"], t["config"]) for t in table] == [("crate_to_crate", "segmented", "1"), ("crate_to_crate", "segmented", "2")]
    _check_rows(table)
    assert table[0]["success"] == "true"  # the taught configuration reproduces
    summary = (s1 / "summary.md").read_text()
    assert "| crate_to_crate | segmented |" in summary and "- 2: source turned +45 deg" in summary
    assert (s1 / "success_per_configuration.png").stat().st_size > 0

    s2 = tmp_path / "s2"
    assert main(["experiment", "series2", "--configs", "1", "8", "--out", str(s2), "--no-progress"]) == 0
    table = _table(s2)
    assert [(t["task"], t["method"], t["config"]) for t in table] == [
        ("shelf_to_crate", m, c) for c in ("1", "8") for m in ("segmented", "unsegmented")]
    _check_rows(table)
    assert [t["success"] for t in table[:2]] == ["true", "true"]  # both methods reproduce where they were taught
    src = configuration(1).poses("shelf_to_crate")[0]
    x, y, yaw = map(float, table[2]["source_pose"].split(","))
    assert (x, y, yaw) == pytest.approx((src[0] + 0.1, src[1], src[2]))
    summary = (s2 / "summary.md").read_text()
    assert "| shelf_to_crate | unsegmented |" in summary and "- 8: source shifted +10 cm in x, +0 cm in y" in summary
    assert "Series 2" in capsys.readouterr().out
