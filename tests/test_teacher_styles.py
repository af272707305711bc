"""Teacher styles: a family of teachers beyond the scripted one, each judged by physics."""

from __future__ import annotations

import argparse
import copy

import numpy as np
import pytest

from handloop.cli import teach as teach_command
from handloop.sim.configurations import scene_for
from handloop.sim.recorder import Recorder
from handloop.sim.robot import SimRobot
from handloop.sim.styles import RANGES, STYLES, random_style, style
from handloop.sim.teacher import demonstrate
from handloop.skills.learn import learn
from handloop.skills.segmentation import TASK_RULES, segment


def test_random_styles_are_seeded_and_within_their_ranges():
    assert random_style(3) == random_style(3) and random_style(3) != random_style(4)
    for seed in range(40):
        st = random_style(seed)
        for name, (lo, hi) in RANGES.items():
            if name != "pause_lo":
                assert lo <= getattr(st, name) <= hi, (seed, name)
        assert 3.0 <= st.tremor_hz[0] < st.tremor_hz[1] <= 8.0
        assert 0.1 <= st.pause_limits[0] <= st.pause_limits[1] <= 1.0
        assert st.grasp_yaw_deg in (0.0, 90.0, 180.0)
    assert {random_style(s).marks for s in range(40)} == {True, False}
    with pytest.raises(KeyError, match="no teacher style 'shaky'"):
        style("shaky")


def test_teach_command_offers_every_style():
    parser = argparse.ArgumentParser()
    teach_command.add_arguments(parser)
    for name in [*STYLES, "random"]:
        assert parser.parse_args(["--task", "crate_to_crate", "--out", "x.json", "--style", name]).style == name
    assert parser.parse_args(["--task", "crate_to_crate", "--out", "x.json"]).style == "scripted"


def test_recorder_samples_unevenly_and_can_keep_marks_out_of_the_demonstration():
    scene = scene_for("crate_to_crate")
    sim = SimRobot.from_scene(scene)
    rec = Recorder(sim, rate_hz=400.0, jitter=0.3, seed=2, marks=False)
    rec.mark("approach")
    for _ in range(1000):
        sim.step()
        rec.on_step(sim.time)
    demo = rec.finish("crate_to_crate", scene)
    step = np.diff(demo.t)
    assert step.min() >= 0.001 - 1e-9 and step.max() > 1.5 * step.min()  # uneven time stamps
    assert 300.0 <= demo.rate_hz <= 500.0
    assert demo.marks == [] and [s for _, s in rec.marks] == ["approach"]  # kept for the success check
    with pytest.raises(ValueError, match="rate_hz"):
        Recorder(sim, rate_hz=2000.0)


@pytest.fixture(scope="module")
def fast():
    """The other teleoperation driver of issue 15: fast, trembling, grasp turned 90 deg, diagonal."""
    return demonstrate("crate_to_crate", config=1, seed=0, style="fast_tremor")


def test_a_fast_trembling_teacher_succeeds_and_demonstrates_its_style(fast):
    demo = fast.demo
    assert fast.verdict.success
    assert demo.metadata["style"] == "fast_tremor" and demo.metadata["style_parameters"]["peak_speed"] == 0.95
    assert demo.rate_hz == pytest.approx(500.0, rel=0.05) and np.diff(demo.t).std() > 1e-5
    assert [m.step for m in demo.marks] == list(TASK_RULES["crate_to_crate"])
    # The grasp: the hand turned 90 deg about the vertical against the block (and the source).
    i = demo.index_at(demo.events[0].t)
    R = demo.tcp()[i, :3, :3]
    yaw = np.degrees(np.arctan2(R[1, 0], R[0, 0]) - np.arctan2(demo.T_world_source[1, 0], demo.T_world_source[0, 0]))
    assert min(abs((yaw - a + 180) % 360 - 180) for a in (90.0, -90.0)) < 3.0
    # Faster than the scripted teacher's 0.35 m/s: the TCP's shape reaches well beyond it.
    v = np.linalg.norm(np.diff(demo.smoothed(0.05).position, axis=0), axis=1) / np.diff(demo.t)
    assert v.max() > 0.6


def test_a_fast_trembling_teacher_is_segmented_within_a_fifth_of_a_second_of_its_marks(fast):
    seg = segment(fast.demo, auto=True)
    for b in seg.boundaries:
        assert abs(b.error_s) <= 0.2, (b.step, b.offset_s, b.rest_s)  # the mark in the rest cut, or near it
        if b.step != "approach":  # the first rule's mark lies somewhere in the opening rest (docs/skills.md)
            assert abs(b.offset_s) <= 0.2, (b.step, b.offset_s)


def test_without_marks_the_teacher_keeps_where_they_would_have_been(fast):
    demo = copy.copy(fast.demo)
    demo.marks = []
    res = learn(demo)
    assert res.segmentation.method == "auto"
    assert res.skill.steps == list(TASK_RULES["crate_to_crate"])
    assert "unpressed_marks" not in fast.demo.metadata  # this teacher pressed them


def test_a_braced_hand_trembles_only_as_much_as_the_scripted_teacher_and_ramps_there():
    from handloop.sim.teacher import Person
    from handloop.sim.teleop import STEADY_RAMP, Teleop, Tremor

    assert Person(np.random.default_rng(0), style("fast_tremor")).braced() == pytest.approx(0.4 / 1.2)
    assert Person(np.random.default_rng(0), style("scripted")).braced() == 1.0  # its demonstrations unchanged
    assert Person(np.random.default_rng(0), style("careful")).braced() == 1.0
    tremor = Tremor(np.random.default_rng(1), amplitude=0.0012)
    t = np.linspace(0.0, 2.0, 2000)
    p = np.zeros((len(t), 3))
    q = np.tile([1.0, 0.0, 0.0, 0.0], (len(t), 1))
    full = tremor.apply(p, q, t)[0]
    braced = tremor.apply(p, q, t, 1.0 / 3.0)[0]
    assert np.sqrt(np.mean(braced**2)) == pytest.approx(np.sqrt(np.mean(full**2)) / 3.0, rel=1e-9)

    class Still:
        def joint_positions(self):
            return np.array([0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785])

        def set_joint_targets(self, q):
            pass

    class Clock:
        t = 0.0

        def now(self):
            return self.t

        def sleep_until(self, t):
            self.t = t

    from handloop.sim.robot import SimRobot as _Sim
    from handloop.sim.teleop import DifferentialIK

    ik = DifferentialIK(_Sim.from_scene(scene_for("crate_to_crate")).model)
    tele = Teleop(Still(), Clock(), ik, tremor)
    tele.steady = 0.25
    gains = tele._gains(int(2 * STEADY_RAMP / 0.001))
    assert gains[0] < 1.0 and gains[-1] == 0.25 and np.all(np.diff(gains) <= 0)  # no jump: a ramp over STEADY_RAMP
    assert np.flatnonzero(gains == 0.25)[0] == pytest.approx(0.75 * STEADY_RAMP / 0.001, abs=2)


@pytest.mark.slow
@pytest.mark.parametrize("task, name, seed", [
    ("box_to_box", "fast_tremor", 0),  # swung the lid so fast that the handle slipped out of the pads
    ("box_to_box", "diagonal", 0),  # slanted into the sink box from behind: the block hit its open lid
    ("crate_to_crate", "sloppy", 0),  # overshot so late and fast that the arm stopped on a tracking error
    ("crate_to_crate", "random", 2),  # a 1.9 mm tremor pressed the hand onto the source's walls
    # overshot from home with the joint stream at the IK's speed clip: the command reversed at once
    # and the arm, short of torque, fell 0.5 rad behind at joint 4 (tracking-error stop)
    ("crate_to_crate", "random", 0),
])
def test_every_style_teaches_where_it_failed_before(task, name, seed):
    lesson = demonstrate(task, config=1, seed=seed, style=name)
    assert lesson.verdict.success
    assert [m.step for m in lesson.demo.marks] == ([] if not style(name, seed).marks else list(TASK_RULES[task]))


@pytest.mark.slow
def test_a_trembling_teacher_without_marks_is_segmented_within_a_fifth_of_a_second_of_where_it_would_have_pressed():
    # random seed 2: 1.9 mm of tremor at 5-7 Hz, pauses from 0.18 s, no marks. Its tremor moves
    # the TCP at about 4 cm/s: on the raw path the rest before the move did not show, and the
    # move was cut 0.4 s and 8 mm after where the teacher would have marked it.
    demo = copy.copy(demonstrate("shelf_to_crate", config=1, seed=2, style="random").demo)
    from handloop.skills.demonstration import SegmentMark

    demo.marks = [SegmentMark(t, step) for t, step in demo.metadata["unpressed_marks"]]
    seg = segment(demo, auto=True)
    for b in seg.boundaries:
        assert b.error_s is not None and abs(b.error_s) <= 0.2, (b.step, b.offset_s, b.rest_s)


@pytest.mark.slow
def test_teaching_is_a_pure_function_of_its_seed_in_one_process_and_across_processes(tmp_path):
    import json
    import subprocess
    import sys

    from handloop.sim.teacher import teach

    def recorded(path) -> dict:
        d = json.loads(path.read_text())
        d["metadata"].pop("wall_s")  # the wall time it took, the only thing that may differ
        return d

    args = ("crate_to_crate", 1, 5)
    for k in (0, 1):
        teach(*args, out=tmp_path / f"{k}.demo.json", style="fast_tremor")
    code = (f"from handloop.sim.teacher import teach; teach('crate_to_crate', 1, 5, out={str(tmp_path / '2.demo.json')!r}, "
            "style='fast_tremor')")
    subprocess.run([sys.executable, "-c", code], check=True, timeout=600)
    first = recorded(tmp_path / "0.demo.json")
    assert recorded(tmp_path / "1.demo.json") == first and recorded(tmp_path / "2.demo.json") == first
    a, b = (learn_file_dict(tmp_path / f"{k}.demo.json") for k in (0, 2))
    assert a == b


def learn_file_dict(path) -> dict:
    """The learned segmented skill of a demonstration file, without when it was learned and from which file
    (its path, and its hash, which covers the file's wall time)."""
    from handloop.skills.learn import learn_file

    d = learn_file(path).skill.to_dict()
    for k in ("learned_at", "demo_path", "demo_sha256"):
        d["provenance"].pop(k)
    return d
