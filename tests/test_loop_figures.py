"""The loop study's figure: blocks moved per style counted from the rows, drawn with an earlier study beside it."""

from __future__ import annotations

from handloop.cli import main
from handloop.sim.loop_figures import FIGURE, causes, plot, tally
from handloop.sim.loop_study import FIELDS, LoopRow
from handloop.sim.study_report import read_csv, write_csv


def _row(style: str, moved: int | None, reachable: bool = True, causes: str = "") -> LoopRow:
    return LoopRow("empty_crate", style, 0, 0, 0, "0.5,-0.3,0", "0.5,0.3,0", reachable, 6, moved, 0, "", causes, "", 1.0, 1.0, "")


ROWS = [_row("scripted", 6), _row("diagonal", 4, causes="not pickable: the fingers fit at no yaw; not tried"),
        _row("diagonal", 5, causes="not tried"), _row("diagonal", None, reachable=False)]


def test_blocks_are_counted_per_style_and_over_all_styles_from_the_runs_that_ran():
    assert tally(ROWS) == {("empty_crate", "scripted"): (6, 6), ("empty_crate", "diagonal"): (9, 12),
                           ("empty_crate", "all"): (15, 18)}
    assert causes(ROWS) == {("empty_crate", "not tried"): 2, ("empty_crate", "not pickable: the fingers fit at no yaw"): 1}


def test_rows_read_back_from_a_csv_count_as_the_rows_they_were(tmp_path):
    write_csv(ROWS, tmp_path / "runs.csv", FIELDS)
    back = read_csv(tmp_path / "runs.csv")
    assert tally(back) == tally(ROWS) and causes(back) == causes(ROWS)


def test_the_figure_is_written_with_and_without_an_earlier_study(tmp_path):
    png = plot(ROWS, tmp_path)
    assert png == tmp_path / FIGURE and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    size = png.stat().st_size
    plot(ROWS, tmp_path, before=ROWS[:1])
    assert png.stat().st_size != size  # the earlier study's bars are drawn too


def test_a_compare_file_that_is_not_there_is_refused_before_anything_runs(tmp_path, capsys):
    assert main(["experiment", "loops", "--compare", str(tmp_path / "nope.csv"), "--out", str(tmp_path / "out")]) != 0
    assert "--compare: no such file" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()
