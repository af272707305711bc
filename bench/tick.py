"""``handloop bench tick``: what one tick of the box_to_box tree costs, world-state refresh included.

The tree runs to its end against the MuJoCo sim (configuration 1, skill taught by the sim's
scripted teacher), the way ``handloop demo`` runs it, but with a clock that notes when each wait
for the next period ends. A tick's work is the span from that moment to the end of the tick
(``on_tick``): refreshing the world state from the sensors, ticking the tree, writing the
transition log. The physics step is excluded: it happens inside the wait, where a real robot
moves on its own. Ticks in which a step plans its motion are included (the lock-step sim plans
inline, in the tick: there it costs no robot time), so they show in the spread and the max; the
tick on the wall clock over zenoh, where steps plan in the worker, is ``bench/remote_tick.py``.

Figures: tick work median (target <= 0.5 ms) and p95 - median as spread, the max, the share of
ticks over 0.5 ms, and the tree's status at the end (a run that did not succeed is reported).
"""

from __future__ import annotations

import time

import numpy as np

from handloop import trees
from handloop.bench.figure import figure
from handloop.executive.planning import WorldStepPlanner
from handloop.executive.robot import Clock
from handloop.executive.task import RATE_HZ, run_task
from handloop.sim.configurations import BLOCK, SINK, SOURCE

TASK = "box_to_box"
TICK_TARGET_MS = 0.5


class MarkingClock:
    """A clock that remembers the wall time at which the last wait ended (the next tick's start)."""

    def __init__(self, clock: Clock) -> None:
        self.clock = clock
        self.lock_step = clock.lock_step
        self.woke = time.perf_counter()

    def now(self) -> float:
        return self.clock.now()

    def sleep_until(self, t: float) -> None:
        self.clock.sleep_until(t)
        self.woke = time.perf_counter()


def tick_work_ms(task: str = TASK, config: int = 1) -> tuple[list[float], bool]:
    """Work per tick of one run of ``task``'s tree in the sim (ms, first tick excluded), and its success."""
    from handloop.bench.motion import taught_skill
    from handloop.sim.configurations import scene_for
    from handloop.sim.observe import observe
    from handloop.sim.robot import SimClock, SimRobot
    from handloop.skills.reproduce import LibraryProvider

    _, skill = taught_skill(task)
    scene = scene_for(task, config)
    sim = SimRobot.from_scene(scene)
    clock = MarkingClock(SimClock(sim))
    work: list[float] = []

    def ended(k: int) -> None:
        if k > 1:  # the first tick's start is not a wake-up
            work.append((time.perf_counter() - clock.woke) * 1e3)

    report = run_task(trees.path(task), sim, clock, lambda: observe(sim).to_world(), LibraryProvider(skills=[skill]),
                      WorldStepPlanner(), scene=scene, inputs={"source": SOURCE, "sink": SINK, "object": BLOCK, "skill": str(skill.id)},
                      rate_hz=RATE_HZ, on_tick=ended)
    return work, report.success


def measure(runs: int = 1) -> list[dict]:
    """Run the benchmark (``runs`` whole runs of the tree, their ticks pooled) and return its figures."""
    work: list[float] = []
    ok = 0
    for _ in range(runs):
        w, success = tick_work_ms()
        work += w
        ok += success
    ms = np.asarray(work)
    return [
        figure("tick_ms/box_to_box (refresh + tick + log, sim, physics excluded)", ms, "ms", TICK_TARGET_MS),
        figure("tick_ms_max/box_to_box", float(ms.max()), "ms",
               note="the ticks in which a step plans its motion (inline in the lock-step sim; on the wall clock in the worker: bench/remote_tick.py)"),
        figure("tick_over_budget_share/box_to_box", 100.0 * float(np.mean(ms > TICK_TARGET_MS)), "%"),
        figure("tick_count/box_to_box", float(len(ms)), "ticks"),
        figure("tick_runs_succeeded/box_to_box", 100.0 * ok / runs, "%", 100.0, higher_is_better=True),
    ]
