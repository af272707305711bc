"""The generalization study: placements, the reachability class, one tiny study and its table."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from handloop.cli import main
from handloop.sim.configurations import TASKS, container
from handloop.executive.placement import footprints_apart
from handloop.sim.placements import GAP, YAW_DEG, draw
from handloop.sim.study import FIELDS, METHODS, run_study
from handloop.sim.study_report import summary, wilson


def test_wilson_interval_matches_the_textbook_values():
    lo, hi = wilson(8, 10)
    assert lo == pytest.approx(0.4902, abs=1e-4) and hi == pytest.approx(0.9433, abs=1e-4)
    assert wilson(0, 0) == (0.0, 1.0)
    lo, hi = wilson(20, 20)
    assert hi == 1.0 and lo == pytest.approx(0.8389, abs=1e-4)


@pytest.mark.parametrize("task", TASKS)
def test_placements_are_seeded_turned_within_60_degrees_and_apart(task):
    ps = [draw(task, 7, i) for i in range(40)]
    assert ps == [draw(task, 7, i) for i in range(40)]  # placement i depends only on seed and i
    assert ps[3] != draw(task, 8, 3)
    for p in ps:
        assert abs(p.source[2]) <= YAW_DEG and abs(p.sink[2]) <= YAW_DEG
        assert p.source[1] <= p.sink[1]
        assert footprints_apart(container("source", "crate", p.source, 0), container("sink", "crate", p.sink, 2), GAP)
    yaws = np.array([p.source[2] for p in ps])
    assert yaws.min() < -30 and yaws.max() > 30  # the whole range is used, not the paper's grid


def test_the_summary_lists_only_the_methods_a_study_ran():
    from handloop.sim.placements import Placement
    from handloop.sim.study import Job, _row

    p = Placement(0, (0.5, -0.3, 0.0), (0.5, 0.3, 0.0))
    rows = [_row(Job("crate_to_crate", "scripted", 0, p, "segmented"), True, True, "", "", 20.0, 40.0, 5.0, ""),
            _row(Job("crate_to_crate", "scripted", 0, Placement(1, p.source, p.sink), "segmented"),
                 False, None, "unreachable", "", 0.0, 0.0, 0.0, "source grasp pose unreachable")]
    text = summary(rows, {})
    assert "| crate_to_crate | scripted | segmented | 1 of 2 | 1/1 | 100 % | 21-100 % |" in text
    assert "frameless" not in text and "unsegmented" not in text
    assert "- crate_to_crate, scripted: 1 of 2" in text


def test_spread_styles_reproduce_placement_i_from_style_i_mod_k_and_each_style_everywhere_without():
    from handloop.sim.study import assign

    ps = {"crate_to_crate": [draw("crate_to_crate", 0, i) for i in range(5)], "box_to_box": [draw("box_to_box", 0, 0)]}
    styles = ["careful", "no_marks"]
    spread = assign(ps, styles, spread=True)
    assert [(t, s, p.index) for t, s, p in spread] == [
        ("crate_to_crate", "careful", 0), ("crate_to_crate", "no_marks", 1), ("crate_to_crate", "careful", 2),
        ("crate_to_crate", "no_marks", 3), ("crate_to_crate", "careful", 4), ("box_to_box", "careful", 0)]
    full = assign(ps, styles)
    assert len(full) == 12 and {(t, s) for t, s, _ in full} == {(t, s) for t in ps for s in styles}


def test_the_summary_adds_every_style_of_a_task_together():
    from handloop.sim.placements import Placement
    from handloop.sim.study import Job, _row

    def row(i, style, ok):
        return _row(Job("crate_to_crate", style, 0, Placement(i, (0.5, -0.3, 0.0), (0.5, 0.3, 0.0)), "segmented"),
                    True, ok, "" if ok else "move:collision", "", 20.0, 40.0, 5.0, "" if ok else "collision")

    text = summary([row(0, "careful", True), row(1, "no_marks", False), row(2, "careful", True)], {})
    assert "| crate_to_crate | careful | segmented | 2 of 2 | 2/2 | 100 % | 34-100 % |" in text
    assert "| crate_to_crate | no_marks | segmented | 1 of 1 | 0/1 | 0 % | 0-79 % |" in text
    assert "| crate_to_crate | all 2 styles | segmented | 3 of 3 | 2/3 | 67 % | 21-94 % |" in text
    assert "| crate_to_crate | move:collision | 1 |" in text.replace("| segmented ", "")


def test_a_study_with_an_unknown_style_or_without_ray_is_refused_before_teaching(tmp_path, capsys, monkeypatch):
    assert main(["experiment", "study", "--task", "crate_to_crate", "--styles", "scripted", "hasty",
                 "--out", str(tmp_path / "s"), "--no-progress"]) == 2
    assert "no teacher style 'hasty'" in capsys.readouterr().err
    import builtins

    real = builtins.__import__

    def no_ray(name, *a, **k):
        if name == "ray":
            raise ImportError("No module named 'ray'")
        return real(name, *a, **k)

    monkeypatch.setattr(builtins, "__import__", no_ray)
    assert main(["experiment", "study", "--task", "crate_to_crate", "--ray", "auto", "--out", str(tmp_path / "s"),
                 "--no-progress"]) != 0
    assert "pip install 'handloop[ray]'" in capsys.readouterr().err
    assert not (tmp_path / "s").exists()


def test_overlapping_footprints_are_not_apart():
    a = container("a", "crate", (0.5, 0.0, 0.0), 0)
    assert not footprints_apart(a, container("b", "crate", (0.5, 0.15, 30.0), 2))
    assert footprints_apart(a, container("b", "crate", (0.5, 0.40, 0.0), 2))


@pytest.mark.slow
def test_a_tiny_study_writes_one_row_per_run_and_the_same_rows_with_two_workers(tmp_path, capsys):
    rows, untaught = run_study(["crate_to_crate"], 2, 0, ["scripted"], jobs=1, progress=False)
    assert untaught == {}
    assert len(rows) == 2 * len(METHODS)
    assert [(r.placement, r.method) for r in rows] == [(i, m) for i in range(2) for m in METHODS]
    for r in rows:
        assert r.task == "crate_to_crate" and r.style == "scripted" and r.seed == 0
        assert (r.source_x, r.source_y, r.source_yaw) == draw("crate_to_crate", 0, r.placement).source
        if r.reachable:
            assert isinstance(r.success, bool) and (r.cause == "") == r.success
            assert r.success == (r.reason == "")
            assert r.duration_s >= 0 and r.plan_ms > 0
        else:
            assert r.success is None and r.cause == "unreachable" and "pose" in r.reason
    assert "| crate_to_crate | scripted | segmented |" in summary(rows, untaught)

    out = tmp_path / "study"
    assert main(["experiment", "study", "--task", "crate_to_crate", "--n", "2", "--jobs", "2", "--out", str(out),
                 "--no-progress"]) == 0
    with open(out / "runs.csv", newline="") as f:
        table = list(csv.DictReader(f))
    assert tuple(table[0]) == FIELDS
    stable = [k for k in FIELDS if k not in ("wall_s", "plan_ms")]  # times measured, not results
    assert [[t[k] for k in stable] for t in table] == [[("" if getattr(r, k) is None else str(getattr(r, k))) for k in stable]
                                                       for r in rows]
    for name in ("summary.md", "success_vs_yaw.png", "success_vs_offset.png", "causes.png"):
        assert (out / name).stat().st_size > 0
    assert "Wilson 95 %" in capsys.readouterr().out
    # The table says what the rows say: per method, runs on reachable placements and their successes.
    text = (out / "summary.md").read_text()
    for m in METHODS:
        done = [r for r in rows if r.method == m and r.reachable]
        k = sum(bool(r.success) for r in done)
        lo, hi = wilson(k, len(done))
        rate = f"{100 * k / len(done):.0f} %" if done else "-"
        assert (f"| crate_to_crate | scripted | {m} | {len(done)} of 2 | {k}/{len(done)} | {rate} | "
                f"{100 * lo:.0f}-{100 * hi:.0f} % |") in text
    for r in rows:
        if r.reachable and not r.success:
            assert f"| crate_to_crate | {r.method} | {r.cause} |" in text


@pytest.mark.slow
def test_a_study_on_ray_gives_the_rows_of_one_process(tmp_path):
    ray = pytest.importorskip("ray")
    stable = [k for k in FIELDS if k not in ("wall_s", "plan_ms")]
    args = (["crate_to_crate"], 2, 0, ["scripted", "no_marks"], ["segmented"])
    here, untaught = run_study(*args, jobs=1, progress=False, spread=True)
    assert untaught == {} and [(r.placement, r.style) for r in here] == [(0, "scripted"), (1, "no_marks")]
    try:
        ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    except RuntimeError as e:  # e.g. "Timed out while waiting for GCS to become available" on a loaded machine
        pytest.skip(f"a local Ray instance did not start: {e}")
    try:
        there, untaught = run_study(*args, progress=False, spread=True, ray="local")
    finally:
        ray.shutdown()
    assert untaught == {}
    assert [[getattr(r, k) for k in stable] for r in there] == [[getattr(r, k) for k in stable] for r in here]


@pytest.mark.slow
def test_a_box_with_its_lid_opened_as_taught_is_reachable_at_the_teaching_pose(tmp_path):
    from handloop.executive.planning import CLEARANCE
    from handloop.executive.motion.planner import TrajectoryPlanner
    from handloop.sim.configurations import configuration
    from handloop.sim.placements import Placement, reachable
    from handloop.sim.study import teach_style
    from handloop.skills.rules import Skill

    skill = Skill.from_dict(teach_style("box_to_box", "scripted", 0)["segmented"])
    taught = Placement(0, *configuration(1).poses("box_to_box"))
    planner = TrajectoryPlanner(clearance=CLEARANCE)
    reach = reachable("box_to_box", taught, skill, planner)
    assert reach.ok, reach.why  # with the lid closed the hand would meet it: every box placement was "unreachable"
    # The sink 0.70 m out to the left: its entry and grasp poses are reachable, but the handle's arc
    # as the lid swings open is not, on any IK branch (classed reachable, then refused, before).
    far = Placement(12, (0.3141, 0.2769, 9.97), (0.308, 0.6287, 3.55))
    reach = reachable("box_to_box", far, skill, planner)
    assert not reach.ok and reach.why.startswith("sink lid arc has no continuous IK branch"), reach.why
    # The source turned 27 deg, 0.72 m out: its lid opens (that arc has a branch), but the arc that
    # closes it again starts from the open lid at its stop and has none (classed reachable and then
    # refused at post_source, before).
    shut = Placement(18, (0.5181, -0.4972, 26.6), (0.4935, -0.0297, 48.39))
    reach = reachable("box_to_box", shut, skill, planner)
    assert not reach.ok and reach.why.startswith("source closing lid arc has no continuous IK branch"), reach.why


def _fake_reach(monkeypatch, ok):
    """The study's reachability class replaced by ``ok(placement index)``: drawing without teaching or IK."""
    from handloop.sim import study
    from handloop.sim.placements import Reach

    monkeypatch.setattr(study, "_reach_check", lambda: lambda task, p, skill: Reach(ok(p.index), "" if ok(p.index) else "x"))


def test_drawing_until_r_reachable_takes_the_placements_in_order_and_counts_them(monkeypatch):
    from handloop.sim.study import draw_reachable
    from handloop.sim.study_report import summary

    _fake_reach(monkeypatch, lambda i: i % 3 == 0)
    skills = {("crate_to_crate", "careful"): {}, ("crate_to_crate", "no_marks"): {}}
    got = draw_reachable("crate_to_crate", 4, 5, ["careful", "no_marks"], skills, ["segmented"], spread=True, progress=False)
    assert [(j.placement.index, j.style, r.ok) for j, r in got] == [
        (i, ("careful", "no_marks")[i % 2], i % 3 == 0) for i in range(10)]  # 0, 3, 6, 9 reachable: stop at 9
    assert [j.placement for j, _ in got] == [draw("crate_to_crate", 5, i) for i in range(10)]
    from handloop.sim.study import _row

    rows = [_row(j, r.ok, None if not r.ok else True, "" if r.ok else "unreachable", "", 1.0, 1.0, 1.0, r.why) for j, r in got]
    assert "- crate_to_crate: 10 placements drawn, 6 classed unreachable, 4 reachable (--reachable 4)" in summary(rows, {}, wanted=4)
    # Without spread every style reproduces every placement, and a placement counts when all classes accept it.
    _fake_reach(monkeypatch, lambda i: i >= 2)
    got = draw_reachable("crate_to_crate", 1, 5, ["careful", "no_marks"], skills, ["segmented", "frameless"], progress=False)
    assert sorted({j.placement.index for j, _ in got}) == [0, 1, 2] and len(got) == 3 * 2 * 2


def test_drawing_stops_at_its_bound_and_the_summary_says_so(monkeypatch):
    from handloop.sim.study import DRAWS_PER_REACHABLE, _row, draw_reachable
    from handloop.sim.study_report import summary

    _fake_reach(monkeypatch, lambda i: i == 1)
    got = draw_reachable("box_to_box", 2, 0, ["scripted"], {("box_to_box", "scripted"): {}}, ["segmented"], progress=False)
    assert len(got) == DRAWS_PER_REACHABLE * 2
    rows = [_row(j, r.ok, None, "", "", 0.0, 0.0, 0.0, r.why) for j, r in got]
    assert (f"- box_to_box: 40 placements drawn, 39 classed unreachable, 1 reachable: fewer than the 2 asked for, "
            f"drawing stopped at its bound of {DRAWS_PER_REACHABLE * 2} draws") in summary(rows, {}, wanted=2)
    # A style that did not teach has no placements drawn for it.
    assert draw_reachable("box_to_box", 2, 0, ["scripted"], {}, ["segmented"], progress=False) == []


def test_study_options_reachable_and_speed_reach_the_study_and_its_runs(tmp_path, capsys, monkeypatch):
    import math

    from handloop.sim import session, study
    from handloop.sim.placements import Placement

    assert main(["experiment", "study", "--n", "3", "--reachable", "2", "--out", str(tmp_path / "s"), "--no-progress"]) == 2
    assert "not allowed with argument" in capsys.readouterr().err
    assert main(["experiment", "study", "--reachable", "0", "--out", str(tmp_path / "s"), "--no-progress"]) == 2
    asked = {}

    def fake_study(tasks, n, seed, styles, methods, jobs, progress, **kw):
        asked.update(n=n, **kw)
        j = study.Job("crate_to_crate", "scripted", seed, Placement(0, (0.5, -0.3, 0.0), (0.5, 0.3, 0.0)), "segmented")
        return [study._row(j, True, True, "", "", 1.0, 1.0, 1.0, "")], {}

    monkeypatch.setattr(study, "run_study", fake_study)
    out = tmp_path / "s"
    assert main(["experiment", "study", "--task", "crate_to_crate", "--reachable", "3", "--speed", "max",
                 "--methods", "segmented", "--out", str(out), "--no-progress"]) == 0
    assert asked["n"] is None and asked["reachable"] == 3 and math.isinf(asked["speed"])
    text = (out / "summary.md").read_text()
    assert "placements drawn until 3 are reachable" in text and "speed max" in text
    assert "- crate_to_crate: 1 placements drawn, 0 classed unreachable, 1 reachable: fewer than the 3 asked for" in text
    # A job's speed is the pace its reproduction is planned at.
    seen = {}

    class Report:
        feasibility, success, duration_s, plan_ms, wall_s, reasons, cause = None, True, 1.0, 1.0, 1.0, [], ""

    def fake_reproduce(task, scene, provider, ref, **kw):
        seen["planner"] = kw["planner"]
        return Report()

    monkeypatch.setattr(session, "reproduce", fake_reproduce)
    monkeypatch.setattr(study, "_provider", lambda method, skill: (None, "1"))
    study._init_worker({("crate_to_crate", "scripted"): {}})
    job = study.Job("crate_to_crate", "scripted", 0, draw("crate_to_crate", 0, 0), "segmented", speed=2.0)
    assert study.run_job(job).success is True
    assert seen["planner"].planner.speed == 2.0

