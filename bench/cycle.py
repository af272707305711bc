"""``handloop bench cycle``: cycle time of crate_to_crate and picks per hour of robot time.

Cycle time is the robot-clock duration of the tree's run (approach to safemove) in each of the
eight configurations (:mod:`handloop.bench.runs`), at the taught speed: the only speed built.
Picks per hour = 3600 x successful picks / summed robot time. The issue's targets (cycle <= 1.5x
the time-optimal floor, >= 900 picks/h) are for ``--speed max``, which does not exist yet, and
no floor is computed, so both figures report ``met: false`` with a note saying so.
"""

from __future__ import annotations

from handloop.bench.figure import figure
from handloop.sim.session import RunReport

TASK = "crate_to_crate"
PICKS_TARGET = 900.0
MISSING = "measured at the taught speed; the target is for --speed max and the time-optimal floor, neither built yet"


def figures(reports: list[RunReport]) -> list[dict]:
    """Cycle time per run, picks per hour over all runs, and the share of runs that succeeded."""
    robot_s = sum(r.duration_s for r in reports)
    picks = sum(r.success for r in reports)
    return [
        figure("cycle_s/crate_to_crate (taught speed)", [r.duration_s for r in reports], "s",
               "<= 1.5x time-optimal floor at --speed max", met=False, note=MISSING),
        figure("picks_per_hour/crate_to_crate (taught speed)", 3600.0 * picks / robot_s, "picks/h", PICKS_TARGET,
               met=False, note=MISSING),
        figure("cycle_picks_succeeded/crate_to_crate", 100.0 * picks / len(reports), "%", 100.0, higher_is_better=True),
    ]
