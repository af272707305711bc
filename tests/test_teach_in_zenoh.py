"""Teach-in over zenoh: the scripted teacher publishes its hand, the executive drives the sim and records.

Three processes on loopback (multicast scouting off, explicit endpoints, free ports, each bounded
in time and stopped by the test): ``handloop sim serve`` (the robot), ``handloop teach --record``
(the executive: it alone commands the robot) and ``handloop teach --publish`` (the teacher).
The recorded demonstration is learned and stored, and the new skill reproduces the task in
another configuration, judged by physics.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from handloop.sim.configurations import BLOCK, SINK, SOURCE, scene_for
from handloop.skills.demonstration import Demonstration
from handloop.skills.learn import learn_file
from handloop.skills.library import SkillLibrary
from tests.bridge_procs import endpoint, free_port, process, sim_serve

pytestmark = pytest.mark.slow
TASK = "crate_to_crate"


def _serve(robot: str, port: int, config: int):
    return sim_serve(robot, port, TASK, config, 170.0)


def test_a_teach_in_over_zenoh_records_a_demonstration_that_learns_and_reproduces(tmp_path):
    robot, sim_port, exec_port = "teach_sim", free_port(), free_port()
    library, demo_path = tmp_path / "skills.db", tmp_path / "taught.demo.json"
    with _serve(robot, sim_port, 1) as serve:
        # --stale-after 2: a machine too busy to keep the state stream within 100 ms must not count the
        # robot lost (this test is about the teach-in, not the staleness limit; as in the bridge tests).
        with process(["-m", "handloop.cli", "teach", "--robot", robot, "--record", "--task", TASK,
                      "--listen", endpoint(exec_port), "--connect", endpoint(sim_port),
                      "--library", str(library), "--out", str(demo_path), "--timeout", "150",
                      "--stale-after", "2.0"], timeout=170) as record, \
             process(["-m", "handloop.cli", "teach", "--robot", robot, "--publish", "--task", TASK, "--seed", "2",
                      "--connect", endpoint(sim_port), "--connect", endpoint(exec_port), "--timeout", "150"], timeout=170) as teacher:
            t_out, t_err = teacher.communicate(timeout=170)
            r_out, r_err = record.communicate(timeout=60)
        served, _ = serve.communicate(timeout=20) if serve.poll() is not None else ("", "")
    assert teacher.returncode == 0 and record.returncode == 0, (t_err[-3000:], r_err[-3000:])
    told = json.loads(t_out.strip().splitlines()[-1])
    recorded = json.loads(r_out.strip().splitlines()[-1])
    assert told["phase"] == "stored" and told["skill"] == str(recorded["skill_ids"][0])
    assert recorded["judged"] and recorded["marks"] == 6 and recorded["events"] == 2
    # The hand came at 250 Hz: a 20-30 s demonstration is thousands of forwarded targets.
    assert recorded["targets"] > 100 * 15

    demo = Demonstration.load(demo_path)
    assert demo.rate_hz >= 100 and demo.metadata["teacher"] == "teleop stream"
    assert [e.kind for e in demo.events] == ["grasp", "release"]
    assert [mk.step for mk in demo.marks] == ["approach", "pickup", "move", "placedown", "leave", "safemove"]
    # Where the block stood when the grasp closed, from the sim's truth over zenoh (the layout, settled),
    # and where it came to rest: in the sink.
    scene = scene_for(TASK, 1)
    block, source, sink = scene.block(BLOCK), scene.container(SOURCE), scene.container(SINK)
    assert demo.object_poses.seen_by == "sim truth"
    assert np.linalg.norm(demo.object_poses.grasp[:3, 3] - (source.T_world @ block.T_container(source))[:3, 3]) < 1e-3
    assert np.all(np.abs((np.linalg.inv(sink.T_world) @ demo.object_poses.placed)[:2, 3]) < np.asarray(sink.inner[:2]) / 2)
    learned = learn_file(demo_path)
    assert [r.step for r in learned.skill.rules] == ["approach", "pickup", "move", "placedown", "leave", "safemove"]
    assert {s.key.task_kind for s in SkillLibrary(library).summaries()} == {TASK}

    # Reproduced in another configuration, judged by physics (in-process: the bridge's own run is
    # tested in test_bridge_e2e.py; this is about the skill).
    with process(["-m", "handloop.cli", "run", "--task", TASK, "--config", "3", "--library", str(library), "--json"],
                 timeout=170) as run:
        out, err = run.communicate(timeout=170)
    report = json.loads(out)
    assert run.returncode == 0 and report["success"], (report["reasons"], err[-2000:])
